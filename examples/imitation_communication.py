"""Imitation, step by step: the communication network (docs/networks.md#communication-network) learns what to say.

The robots exchange a message with their neighbours. Nobody tells them what it should mean: only
the speed is supervised, and the message is a latent variable shaped by back-propagation through
time, over sequences of consecutive steps of the whole row.

    python examples/imitation_communication.py               # a couple of minutes
    python examples/imitation_communication.py --preset thesis --runs 1000
"""

import argparse
from pathlib import Path

import torch

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.evaluation import (
    closed_loop,
    distance_over_time,
    make_controller,
    offline_predictions,
    thesis_r2,
)
from imitation.export import export_onnx
from imitation.models import load_model
from imitation.training import FAST, QUICK, THESIS, sequence_samples, train
from thymio_swarm_env.tasks.rows import RowSpec

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--runs", type=int, default=300)
parser.add_argument("--preset", default="fast", choices=("thesis", "fast", "quick"), help="hyper-parameters")
PRESETS = {p.name: p for p in (THESIS, FAST, QUICK)}
parser.add_argument("--epochs", type=int, default=40)
parser.add_argument("--input", default="prox_values", choices=("prox_values", "prox_comm", "all_sensors"))
parser.add_argument("--unroll", type=int, default=2, help="steps per training sequence (the thesis: 2)")
parser.add_argument("--out", type=Path, default=Path("runs/examples/communication"))
args = parser.parse_args()
torch.set_num_threads(1)

rows = RowSpec(n_robots=5, avg_gap=8.0)
dataset = load_dataset(
    collect(DatasetConfig("distribute", rows, runs=args.runs, seed=0), args.out / "datasets")
)

# What one training sample looks like: a sequence of `unroll` steps of a whole row, padded to the
# largest row, with masks for the agents and for the steps that were recorded.
sample = sequence_samples(dataset.split("train")[:1].to_tensordict(), args.input, args.unroll)[0]
print("one sample:", {k: tuple(v.shape) for k, v in sample.items()})

# Training unrolls one shared per-robot network over the row and over time; the ends send 0, the
# agents start from random messages U(0, 1), and the loss sees only the speeds.
config = PRESETS[args.preset].config("communication", args.input, epochs=args.epochs, unroll=args.unroll)
result = train(dataset, config, args.out / "model")
model = load_model(result.model_path)
pred, target = offline_predictions(model, dataset.split("val"))
print(f'"R²" on validation runs (unrolled over whole runs): {thesis_r2(pred, target):.2f}')

# Deployed, the message m is sent as the payload int(m * 1024) and read back as payload / 1024.
for name in ("omniscient", "manual", "communication"):
    td = closed_loop(
        make_controller(name, "distribute", model=model, sensing=args.input),
        "distribute",
        rows,
        100,
        seed=12345,
    )
    median = distance_over_time(td)["p50"]
    print(
        f"{name:>13}: median distance at steps 0/3/5/40: "
        + " / ".join(f"{median[t]:.2f}" for t in (0, 3, 5, 40))
        + " cm"
    )

# The per-robot step as ONNX, the form the thesis ran on the real Thymios.
print("ONNX:", export_onnx(model, args.out / "communication.onnx"))
