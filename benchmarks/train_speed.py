"""Training speed of the thesis's networks on a 1000-run dataset (N = 5, avg_gap 8).

Times a few epochs of each network with the thesis's hyper-parameters on the thesis's data (runs
recorded until solved), on 2-step windows (`thesis`) and over whole runs (`thesis-bptt`), and
extrapolates to the thesis's epoch counts (the original code needed about 20 minutes for the 500
epochs of one communication network on this kind of machine), the same for `thesis-fixed` (the
`thesis-bptt` hyper-parameters on whole-episode data, the longest training of the grid), and times
the `fast` preset's communication and colour training in full, on its whole-episode data. Each row
gives the CPU time of the process (what a shared machine does not inflate much) and the wall time.

    python benchmarks/train_speed.py            # about 2 minutes
    python benchmarks/train_speed.py --epochs 10

Prints a table and writes ``benchmarks/results/train_speed.json``.

With ``--seeds K`` it times instead K seeds of each of `beyond`'s networks trained together
(`imitation.training.train_seeds`, as `reproduce --seeds` does) against the same K seeds trained
one after another in the same process, on K datasets of c18's rows (N 5 - 10, gap 5 - 24, whole
episodes), each seed's own: the median CPU time of `--repeats` repeats of each, the two taking
turns, their ratio, and whether the two gave the same weights (they must):

    python benchmarks/train_speed.py --seeds 3 --runs 300 --epochs 3 --repeats 3

writes ``benchmarks/results/train_speed_seeds.json``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from results_file import write_results

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.experiments.grid import PRESETS
from imitation.training import train, train_seeds
from thymio_swarm_env.tasks.rows import RowSpec


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--epochs", type=int, default=5, help="epochs timed per thesis network (default 5)")
    parser.add_argument("--seeds", type=int, help="time K seeds trained together against one after another")
    parser.add_argument("--runs", type=int, default=1000, help="with --seeds: runs per seed's dataset (default 1000)")
    parser.add_argument("--repeats", type=int, default=3, help="with --seeds: repeats of each (default 3)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.seeds is not None:
        seeds_together(args.seeds, args.runs, args.epochs, args.repeats)
        return
    rows = RowSpec(5, 8.0)
    results = []
    with tempfile.TemporaryDirectory() as root:
        # The fast preset's demonstrations record whole episodes, the thesis presets' stop once
        # solved (imitation.experiments.grid.PRESETS).
        datasets = {(task, full): load_dataset(collect(DatasetConfig(task, rows, runs=1000, seed=0, stop_when_done=False if full else None),
                                                       root, progress=False))
                    for task in ("distribute", "colour") for full in (False, True)}  # fmt: skip
        # (grid preset, training preset, network, input): the thesis's networks, the same unrolled
        # over whole runs, on the thesis's data and on whole episodes (thesis-fixed), and fast's.
        jobs = [("thesis", "thesis", "distributed", "prox_values"), ("thesis", "thesis", "communication", "prox_values"),
                ("thesis", "thesis", "colour", "messages"), ("thesis-bptt", "thesis-bptt", "communication", "prox_values"),
                ("thesis-bptt", "thesis-bptt", "colour", "messages"),
                ("thesis-fixed", "thesis-bptt", "communication", "prox_values"),
                ("fast", "fast", "communication", "prox_values"), ("fast", "fast", "colour", "messages")]  # fmt: skip
        for grid_preset, preset, model, input_name in jobs:
            full_epochs = getattr(PRESETS[grid_preset].training, model).epochs
            epochs = min(args.epochs, full_epochs) if preset.startswith("thesis") else full_epochs
            config = PRESETS[grid_preset].training.config(model, input_name, epochs=epochs)
            dataset = datasets[config.task, grid_preset in ("fast", "thesis-fixed")]
            start, cpu_start = time.perf_counter(), time.process_time()
            result = train(dataset, config, Path(root) / f"{grid_preset}_{model}", progress=False)
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu_start
            unroll = "whole runs" if config.unroll is None else f"{config.unroll} steps"
            row = {"preset": grid_preset, "model": model, "unroll": unroll if model != "distributed" else None,
                   "epochs_timed": epochs, "seconds": seconds, "seconds_for_preset": seconds / epochs * full_epochs,
                   "cpu_seconds": cpu, "cpu_seconds_for_preset": cpu / epochs * full_epochs,
                   "preset_epochs": full_epochs, "best_val_loss": result.best_val_loss}  # fmt: skip
            results.append(row)
            label = f"{model} ({unroll})" if model != "distributed" else model
            print(f"{grid_preset:<13}{label:<30}{epochs:>4} epochs: CPU {cpu:7.1f} s -> {row['cpu_seconds_for_preset']:7.1f} s, "
                  f"wall {seconds:7.1f} s -> {row['seconds_for_preset']:7.1f} s for {full_epochs} epochs, "
                  f"val loss {result.best_val_loss:.4g}")  # fmt: skip
    print(write_results(results, name="train_speed"))


def seeds_together(k: int, runs: int, epochs: int, repeats: int) -> None:
    """K seeds of `beyond`'s networks: trained together against one after another, CPU time."""
    preset = PRESETS["beyond"]
    rows = RowSpec((5, 10), (5.0, 24.0))
    results = []
    with tempfile.TemporaryDirectory() as root:
        datasets = {task: [load_dataset(collect(DatasetConfig(task, rows, runs=runs, seed=s, stop_when_done=False), root,
                                                progress=False)) for s in range(k)]
                    for task in ("distribute", "colour")}  # fmt: skip
        for model, input_name in (("distributed", "all_sensors"), ("communication", "all_sensors"), ("colour", "messages")):
            configs = [preset.training.config(model, input_name, seed=s, epochs=epochs) for s in range(k)]
            data = datasets[configs[0].task]
            times: dict[str, list[float]] = {"together": [], "one_by_one": []}
            weights = {}
            for r in range(repeats):
                # Taking turns, so that a drift of the machine's load falls on both.
                for mode in (("together", "one_by_one") if r % 2 == 0 else ("one_by_one", "together")):
                    outs = [Path(root) / f"{model}_{mode}_{r}_{s}" for s in range(k)]
                    cpu = time.process_time()
                    if mode == "together":
                        done = train_seeds(data, configs, outs, progress=False)
                    else:
                        done = [train(d, c, o, progress=False) for d, c, o in zip(data, configs, outs)]
                    times[mode].append(time.process_time() - cpu)
                    weights[mode] = [torch.load(x.model_path, weights_only=True)["state_dict"] for x in done]
            same = all(torch.equal(a[n], b[n]) for a, b in zip(weights["together"], weights["one_by_one"]) for n in a)
            median = {mode: statistics.median(v) for mode, v in times.items()}
            row = {"model": model, "seeds": k, "runs": runs, "epochs": epochs, "repeats": repeats,
                   "cpu_seconds_together": times["together"], "cpu_seconds_one_by_one": times["one_by_one"],
                   "median_together": median["together"], "median_one_by_one": median["one_by_one"],
                   "ratio": median["one_by_one"] / median["together"], "same_weights": same,
                   "load_average": os.getloadavg()}  # fmt: skip
            results.append(row)
            print(f"{model:<14} {k} seeds, {epochs} epochs: together {median['together']:6.1f} CPU-s, one by one "
                  f"{median['one_by_one']:6.1f} CPU-s (medians of {repeats}): {row['ratio']:.2f}x, "
                  f"same weights: {same}, load {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(write_results(results, name="train_speed_seeds"))


if __name__ == "__main__":
    main()
