"""Simulator speed in an arena: `world.step(0.1)` per CPU second, N robots turning on the spot among
walls and 8 static obstacles, beside Enki's figures for the same scene.

    python benchmarks/arena_speed.py [--sizes 10 50 200] [--repeats 5] [--seconds 0.5] [--baseline-src DIR]

The scene is Enki's (measured on this kind of machine, normal build with noise): for N robots and
c = ceil(sqrt(N)) columns,

* a square arena `World(s, s)`, s = 20 (c + 1) + 40 cm (140, 220 and 360 cm for N = 10, 50, 200);
* 8 static obstacles 10 cm high: 4 boxes of 10 x 10 cm at (10 + k (s - 20) / 3, 8) and 4 circles
  of radius 4 cm at (10 + k (s - 20) / 3, s - 8), k = 0 ... 3;
* robot i at (30 + 20 (i mod c), 30 + 20 floor(i / c)), heading 0, communication on,
  transmitting i;
* wheel targets (+5, -5) cm/s for even i and (-5, +5) for odd i: every robot turns on the spot,
  so every step senses a new configuration.

Sensor and motor noise are on. Each figure is the median of `--repeats` timed runs of at least
`--seconds` of CPU time (`time.process_time`) each, after a warm-up; the target is 3x, 20x and 100x
Enki's rate for N = 10, 50 and 200. `--baseline-src DIR` also times the simulator of another
source tree (for example `git archive <commit> | tar -x -C DIR`) on the same scene, its runs
alternating with ours in the same process, and prints the ratio. Results go to
benchmarks/results/arena_speed.json, with the load average of the machine (other processes share
its cores).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from pathlib import Path
from types import ModuleType

import numpy as np
from results_file import RESULTS_DIR, write_results
from sim_speed import load_sim

import thymio_swarm_env
from thymio_swarm_env import sim

#: Enki, steps per second of this scene (median of three runs of its script), and the targets.
ENKI_STEPS_PER_S = {10: 1_834, 50: 147, 200: 11.4}
TARGET_RATIO = {10: 3, 50: 20, 200: 100}
TURN_SPEED_CM_S = 5.0


def make_scene(n: int, seed: int = 0, simulator: ModuleType = sim) -> sim.World:
    columns = math.ceil(math.sqrt(n))
    side = 20.0 * (columns + 1) + 40.0
    spacing = (side - 20.0) / 3
    obstacles = [simulator.Rectangle(10.0 + k * spacing, 8.0, 10.0, 10.0) for k in range(4)]
    obstacles += [simulator.Circle(10.0 + k * spacing, side - 8.0, 4.0) for k in range(4)]
    world = simulator.World(side, side, seed=seed, obstacles=obstacles)
    i = np.arange(n)
    world.add_robots(np.column_stack([30.0 + 20.0 * (i % columns), 30.0 + 20.0 * (i // columns)]), 0.0)
    world.comm_enabled[:] = True
    world.comm_tx[:] = i
    turn = np.where(i % 2 == 0, 1.0, -1.0) * TURN_SPEED_CM_S
    world.motor_targets[:] = np.column_stack([turn, -turn])
    return world


def steps_per_second(world: sim.World, seconds: float) -> float:
    steps, start = 0, time.process_time()
    while (elapsed := time.process_time() - start) < seconds:
        for _ in range(5):
            world.step(0.1)
        steps += 5
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 200], help="robots N")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure (the median is kept)")
    parser.add_argument("--seconds", type=float, default=0.5, help="minimum CPU time of one timed run")
    parser.add_argument("--baseline-src", type=Path, help="also time the simulator of this source tree")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "arena_speed.json")
    args = parser.parse_args()
    if min(args.sizes) < 1 or args.repeats < 1 or args.seconds <= 0:
        parser.error("--sizes and --repeats must be >= 1 and --seconds > 0")
    baseline = load_sim(args.baseline_src) if args.baseline_src else None
    load_before = os.getloadavg()
    rows = []
    print(
        f"{'N':>4} {'steps/s':>10} {'runs':>28} {'Enki':>8} {'vs Enki':>8} {'target':>7}"
        + (f" {'baseline':>10} {'speedup':>8}" if baseline else "")
    )
    for n in args.sizes:
        worlds = {"ours": make_scene(n)} | ({"baseline": make_scene(n, simulator=baseline)} if baseline else {})
        for world in worlds.values():
            steps_per_second(world, 0.2)  # warm-up (and the kernels' compilation, the first time)
        timed: dict[str, list[float]] = {key: [] for key in worlds}
        for _ in range(args.repeats):  # alternated, so that both see the same load
            for key, world in worlds.items():
                timed[key].append(steps_per_second(world, args.seconds))
        world, runs = worlds["ours"], timed["ours"]
        median = statistics.median(runs)
        enki = ENKI_STEPS_PER_S.get(n)
        ratio = median / enki if enki else None
        rows.append(
            {
                "n_robots": n,
                "steps_per_s": median,
                "runs_steps_per_s": runs,
                "enki_steps_per_s": enki,
                "ratio_to_enki": ratio,
                "target_ratio": TARGET_RATIO.get(n),
                "collision_passes_last_step": world.stats.collision_passes,
            }
        )
        spread = f"{min(runs):,.0f} - {max(runs):,.0f}"
        line = (
            f"{n:>4} {median:>10,.1f} {spread:>28} {enki if enki else '-':>8} "
            f"{f'{ratio:.1f}x' if ratio else '-':>8} {f'{TARGET_RATIO[n]}x' if n in TARGET_RATIO else '-':>7}"
        )
        if baseline:
            base = statistics.median(timed["baseline"])
            # The speedup of each repeat (the two timed back to back), then their median.
            speedups = [a / b for a, b in zip(runs, timed["baseline"])]
            rows[-1] |= {
                "baseline_steps_per_s": base, "runs_baseline": timed["baseline"],
                "speedup": statistics.median(speedups), "runs_speedup": speedups,
            }
            line += f" {base:>10,.1f} {statistics.median(speedups):>7.2f}x"
        print(line)
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {load_before}, after {load_after}")
    report = {
        "benchmark": "arena_speed",
        "version": thymio_swarm_env.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "repeats": args.repeats,
        "seconds_per_run": args.seconds,
        "baseline_src": str(args.baseline_src) if args.baseline_src else None,
        "results": rows,
        "load_average": {"before": load_before, "after": load_after},
    }
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
