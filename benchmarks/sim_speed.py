"""Simulator speed: `world.step(0.1)` per second for a row of N robots, communication on and off.

    python benchmarks/sim_speed.py [--repeats 7] [--seconds 0.5] [--sizes 5 10 50 200]

The row is Enki's benchmark row: N robots on the x-axis, centre spacing 20 cm, facing +x, sensor
and motor noise on. Two cases:

* "moving": every robot drives forward at 5 cm/s, so every step senses a new configuration. This
  is the work Enki does at every step, and the figure to compare with Enki's.
* "static": motors at 0. The world notices that nothing moved and only redraws the noise
  (task "colour" runs like this).

Each figure is the median over `--repeats` timed runs of at least `--seconds` each, after a
warm-up. Enki's figures (measured on this kind of machine for the same row) are printed beside the
moving ones. Results go to benchmarks/results/sim_speed.json.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from results_file import RESULTS_DIR, write_results

import thymio_swarm_env
from thymio_swarm_env.sim import World

#: Enki, steps per second (comm off, comm on), from the issue that set the targets.
ENKI_STEPS_PER_S = {5: (44_000, 14_000), 10: (18_000, 5_000), 50: (3_800, 390), 200: (575, 28)}


#: Wheel speed of the robots in the "moving" case (cm/s).
MOVING_SPEED_CM_S = 5.0


def make_row(n: int, comm: bool, moving: bool, seed: int = 0) -> World:
    world = World(seed=seed, sensor_noise=True, motor_noise=True)
    world.add_robots(np.column_stack([np.arange(n) * 20.0, np.zeros(n)]))
    world.comm_enabled[:] = comm
    world.comm_tx[:] = np.arange(n) % 2048
    world.motor_targets[:] = MOVING_SPEED_CM_S if moving else 0.0
    return world


def steps_per_second(world: World, seconds: float) -> float:
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(10):
            world.step(0.1)
        steps += 10
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 50, 200], help="row sizes N")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per figure (the median is kept)")
    parser.add_argument("--seconds", type=float, default=0.5, help="minimum duration of one timed run")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "sim_speed.json")
    args = parser.parse_args()

    rows = []
    for n in args.sizes:
        for comm in (False, True):
            for moving in (True, False):
                world = make_row(n, comm, moving)
                steps_per_second(world, 0.1)  # warm-up
                runs = [steps_per_second(world, args.seconds) for _ in range(args.repeats)]
                median = statistics.median(runs)
                enki = ENKI_STEPS_PER_S.get(n, (None, None))[comm] if moving else None
                rows.append(
                    {
                        "n_robots": n,
                        "comm": comm,
                        "case": "moving" if moving else "static",
                        "steps_per_s": median,
                        "agent_steps_per_s": median * n,
                        "runs_steps_per_s": runs,
                        "enki_steps_per_s": enki,
                        "ratio_to_enki": median / enki if enki else None,
                    }
                )
    header = f"{'N':>4} {'comm':>5} {'case':>7} {'steps/s':>10} {'agent-steps/s':>14} {'Enki steps/s':>13} {'vs Enki':>8}"
    print(header)
    for r in rows:
        enki = f"{r['enki_steps_per_s']:,}" if r["enki_steps_per_s"] else "-"
        ratio = f"{r['ratio_to_enki']:.2f}x" if r["ratio_to_enki"] else "-"
        print(
            f"{r['n_robots']:>4} {'on' if r['comm'] else 'off':>5} {r['case']:>7} {r['steps_per_s']:>10,.0f} "
            f"{r['agent_steps_per_s']:>14,.0f} {enki:>13} {ratio:>8}"
        )
    report = {
        "benchmark": "sim_speed",
        "version": thymio_swarm_env.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "repeats": args.repeats,
        "seconds_per_run": args.seconds,
        "results": rows,
    }
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
