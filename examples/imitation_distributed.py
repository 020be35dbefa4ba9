"""Imitation, step by step: the distributed network (docs/networks.md#distributed-network) learns the omniscient expert.

Read top to bottom. It collects demonstrations, trains the network that sees only its own sensors,
and runs it in closed loop against the expert and the manual controller on the same rows.

    python examples/imitation_distributed.py                 # about a minute
    python examples/imitation_distributed.py --runs 1000 --epochs 50 --input all_sensors
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.evaluation import (
    closed_loop,
    distance_over_time,
    make_controller,
    offline_predictions,
    plain_r2,
    thesis_r2,
)
from imitation.models import load_model
from imitation.training import THESIS, train
from thymio_swarm_env.tasks.rows import RowSpec

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--runs", type=int, default=300, help="demonstration runs")
parser.add_argument("--epochs", type=int, default=30, help="training epochs (the thesis: 50)")
parser.add_argument("--input", default="prox_values", choices=("prox_values", "prox_comm", "all_sensors"))
parser.add_argument("--avg-gap", type=float, default=8.0)
parser.add_argument("--out", type=Path, default=Path("runs/examples/distributed"))
args = parser.parse_args()
torch.set_num_threads(1)

# 1. Demonstrations: N = 5 robots, the omniscient expert, every run on its own seeded row. The
#    dataset is a folder of memory-mapped tensors; a second run of this script reuses it.
rows = RowSpec(n_robots=5, avg_gap=args.avg_gap)
dataset = load_dataset(
    collect(DatasetConfig("distribute", rows, runs=args.runs, seed=0), args.out / "datasets")
)
print(
    "dataset:", dataset.path, "- recorded steps per run:", float(dataset.data["valid"].sum(1).float().mean())
)

# 2. Behavioural cloning with torchrl's BCLoss: each (agent, step) is one sample, MSE on the speed.
config = THESIS.config("distributed", args.input, epochs=args.epochs)
result = train(dataset, config, args.out / "model")
model = load_model(result.model_path)
print(
    f"best epoch {result.best_epoch}, validation MSE {result.best_val_loss:.2f} (cm/s)^2, {result.seconds:.1f} s"
)

# 3. How well does it fit the expert on the validation runs? The thesis's "R²" is the squared
#    correlation; the plain R² also punishes offset and scale errors.
pred, target = offline_predictions(model, dataset.split("val"))
print(f'"R²" {thesis_r2(pred, target):.2f}, plain R² {plain_r2(pred, target):.2f}')

# 4. Closed loop: the same 100 fresh rows for every controller.
for name in ("omniscient", "manual", "distributed"):
    controller = make_controller(name, "distribute", model=model, sensing=args.input)
    td = closed_loop(controller, "distribute", rows, runs=100, seed=12345)
    median = distance_over_time(td)["p50"]
    print(
        f"{name:>12}: median distance from goal at steps 0/5/10/40: "
        + " / ".join(f"{median[t]:.2f}" for t in (0, 5, 10, 40))
        + " cm"
    )
    np.save(args.out / f"distance_{name}.npy", np.asarray(median))
