"""Demonstration collection speed: seconds per 1000 runs of 40 steps with the omniscient expert.

Compares torchrl's `PettingZooWrapper` over one row (``env.rollout``, the baseline the issue
mentions) with `make_vec_env`, which steps many rows in one world, under a torchrl `Collector` for
several batch sizes; and times `imitation.collect.collect` end to end (simulation,
memory-mapped writes, checksum) for a full 1000-run dataset, in one process and in two, with the
default 100 rows per world and with 250: as the thesis recorded them (each run until it is solved,
the default for task "distribute") and as whole 40-step episodes. The original code needed
12 - 86 s per 1000-run dataset.

    python benchmarks/collect_speed.py                 # a few minutes
    python benchmarks/collect_speed.py --quick         # collect() only
    python benchmarks/collect_speed.py --runs 1000     # the baselines on more runs

Each collect() figure is the median of `--repeats` datasets; on a shared machine compare figures
from the same run only. Prints a table and writes ``benchmarks/results/collect_speed.json``.
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import statistics
import tempfile
import time

import torch
from results_file import write_results
from torchrl.collectors import Collector

from imitation.collect import collect
from imitation.dataset import DatasetConfig
from imitation.experts import omniscient_distribute
from imitation.rollouts import RobotPolicy, make_env
from thymio_swarm_env import OmniscientDistribute
from thymio_swarm_env.envs.torchrl import TorchRLPolicy, make_torchrl_env
from thymio_swarm_env.tasks.rows import RowSpec

STEPS = 40


def pettingzoo_wrapper(rows: RowSpec, runs: int) -> float:
    """Seconds per 1000 runs with torchrl's PettingZooWrapper, one row at a time."""
    env = make_torchrl_env("distribute", n_robots=rows.n_robots, avg_gap=rows.avg_gap, max_cycles=STEPS,
                           terminate_when_solved=False)  # fmt: skip
    policy = TorchRLPolicy(OmniscientDistribute(), env)
    env.set_seed(0)
    start = time.perf_counter()
    for _ in range(runs):
        env.rollout(STEPS, policy, break_when_any_done=False)
    return (time.perf_counter() - start) / runs * 1000


def rows_env(rows: RowSpec, batch_rows: int, runs: int) -> float:
    """Seconds per 1000 runs with the vector env (and its per-robot record) under a torchrl Collector."""
    env = make_env("distribute", rows, batch_rows, seed=0, max_steps=STEPS)
    batches = max(1, runs // batch_rows)
    collector = Collector(env, RobotPolicy(omniscient_distribute(), env), frames_per_batch=batch_rows * STEPS,
                          total_frames=batches * batch_rows * STEPS, auto_register_policy_transforms=False)  # fmt: skip
    start = time.perf_counter()
    for _ in collector:
        pass
    seconds = time.perf_counter() - start
    collector.shutdown()
    return seconds / (batches * batch_rows) * 1000


def collect_seconds(rows: RowSpec, workers: int, batch_rows: int, stop: bool, repeats: int) -> float:
    """Median seconds of `collect` for a fresh 1000-run dataset."""
    config = DatasetConfig("distribute", rows, runs=1000, seed=0, batch_rows=batch_rows, stop_when_done=stop)
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as root:
            start = time.perf_counter()
            collect(config, root, progress=False, workers=workers)
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=200, help="runs timed per configuration (default 200)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="datasets timed per collect() figure (default 3)"
    )
    parser.add_argument("--quick", action="store_true", help="time collect() only, not the baselines")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
               "torch": torch.__version__, "repeats": args.repeats, "rows": []}  # fmt: skip
    print(f"{'rows':<16}{'method':<44}{'s / 1000 runs':>14}")
    for rows in (RowSpec(5, 8.0), RowSpec(8, 8.0), RowSpec((5, 10), (5, 24))):
        timings = {}
        if not args.quick:
            timings["PettingZooWrapper, 1 row"] = pettingzoo_wrapper(rows, max(10, args.runs // 10))
            for b in (1, 10, 100, 250):
                timings[f"make_vec_env + Collector, {b} rows"] = rows_env(rows, b, max(args.runs, b))
        for stop, workers, batch_rows in itertools.product((True, False), (1, 2), (100, 250)):
            label = f"collect() {'until solved' if stop else 'whole'}, b{batch_rows}, {workers} proc."
            timings[label] = collect_seconds(rows, workers, batch_rows, stop, args.repeats)
        for method, seconds in timings.items():
            print(f"{rows.label():<16}{method:<44}{seconds:>14.2f}")
        results["rows"].append({"rows": rows.label(), "seconds_per_1000_runs": timings})
    print(write_results(results, name="collect_speed"))


if __name__ == "__main__":
    main()
