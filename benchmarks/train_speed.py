"""Training speed of the thesis's networks on a 1000-run dataset (N = 5, avg_gap 8).

Times a few epochs of each network with the thesis's hyper-parameters on the thesis's data (runs
recorded until solved), on 2-step windows (`thesis`) and over whole runs (`thesis-bptt`), and
extrapolates to the thesis's epoch counts (the original code needed about 20 minutes for the 500
epochs of one communication network on this kind of machine), and times the `fast` preset's
communication and colour training in full, on its whole-episode data.

    python benchmarks/train_speed.py            # about 2 minutes
    python benchmarks/train_speed.py --epochs 10

Prints a table and writes ``benchmarks/results/train_speed.json``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from results_file import write_results

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.training import PRESETS, TrainConfig, train
from thymio_swarm_env.tasks.rows import RowSpec


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--epochs", type=int, default=5, help="epochs timed per thesis network (default 5)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = RowSpec(5, 8.0)
    results = []
    with tempfile.TemporaryDirectory() as root:
        # The fast preset's demonstrations record whole episodes, the thesis presets' stop once
        # solved (imitation.experiments.grid.PRESETS).
        datasets = {(task, full): load_dataset(collect(DatasetConfig(task, rows, runs=1000, seed=0, stop_when_done=False if full else None),
                                                       root, progress=False))
                    for task in ("distribute", "colour") for full in (False, True)}  # fmt: skip
        # (preset, network, input): the thesis's networks, the same unrolled over whole runs, and fast's.
        jobs = [("thesis", "distributed", "prox_values"), ("thesis", "communication", "prox_values"),
                ("thesis", "colour", "messages"), ("thesis-bptt", "communication", "prox_values"),
                ("thesis-bptt", "colour", "messages"), ("fast", "communication", "prox_values"),
                ("fast", "colour", "messages")]  # fmt: skip
        for preset, model, input_name in jobs:
            full_epochs = PRESETS[preset][model]["epochs"]
            epochs = min(args.epochs, full_epochs) if preset.startswith("thesis") else full_epochs
            config = TrainConfig.preset(preset, model, input_name, epochs=epochs)
            dataset = datasets[config.task, preset == "fast"]
            start = time.perf_counter()
            result = train(dataset, config, Path(root) / f"{preset}_{model}", progress=False)
            seconds = time.perf_counter() - start
            unroll = "whole runs" if config.unroll is None else f"{config.unroll} steps"
            row = {"preset": preset, "model": model, "unroll": unroll if model != "distributed" else None,
                   "epochs_timed": epochs, "seconds": seconds, "seconds_for_preset": seconds / epochs * full_epochs,
                   "preset_epochs": full_epochs, "best_val_loss": result.best_val_loss}  # fmt: skip
            results.append(row)
            label = f"{model} ({unroll})" if model != "distributed" else model
            print(f"{preset:<12}{label:<30}{epochs:>4} epochs {seconds:7.1f} s -> {row['seconds_for_preset']:7.1f} s for {full_epochs} epochs, "
                  f"val loss {result.best_val_loss:.4g}")  # fmt: skip
    print(write_results(results, name="train_speed"))


if __name__ == "__main__":
    main()
