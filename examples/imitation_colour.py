"""Imitation, step by step: the colour network (docs/networks.md#colour-network) finds out which half of the row it is in.

Robots do not move and sense nothing but the two messages of their neighbours. The network learns
P(blue) from the goal colours and, through the latent message, a way to pass position information
along the row.

    python examples/imitation_colour.py                      # about a minute
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.evaluation import (
    auc,
    closed_loop,
    colour_accuracy,
    make_controller,
    offline_predictions,
    wrong_colours,
)
from imitation.models import load_model
from imitation.training import FAST, train
from thymio_swarm_env.tasks.rows import RowSpec

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--runs", type=int, default=200)
parser.add_argument("--n-robots", type=int, default=5)
parser.add_argument("--epochs", type=int, default=15)
parser.add_argument("--out", type=Path, default=Path("runs/examples/colour"))
args = parser.parse_args()
torch.set_num_threads(1)

# Colour demonstrations run the full 40 steps (nothing to stop early: the robots never move).
rows = RowSpec(n_robots=args.n_robots, avg_gap=(5, 24))
dataset = load_dataset(collect(DatasetConfig("colour", rows, runs=args.runs, seed=0), args.out / "datasets"))

# BCE on P(blue) at every step of the unrolled sequence; the message stays latent.
result = train(
    dataset, FAST.config("colour", "messages", epochs=args.epochs), args.out / "model"
)
model = load_model(result.model_path)
p_blue, blue = offline_predictions(model, dataset.split("val"))
print(f"validation AUC {auc(p_blue, blue):.3f}, accuracy {colour_accuracy(p_blue, blue):.3f}")

# Closed loop against the expert and the hand-written counting protocol, on the same rows.
for name in ("omniscient", "manual", "colour"):
    td = closed_loop(make_controller(name, "colour", model=model), "colour", rows, runs=100, seed=12345)
    wrong = wrong_colours(td).mean(0)
    first_right = int(np.argmax(wrong == 0)) if (wrong == 0).any() else None
    print(f"{name:>10}: wrong colours at steps 0/1/2/5/39: " + " / ".join(f"{wrong[t]:.2f}" for t in (0, 1, 2, 5, 39))
          + f"; all right from step {first_right}")  # fmt: skip
