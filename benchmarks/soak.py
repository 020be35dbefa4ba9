"""Memory soak: step the raw world and each environment for a long time and print RSS against steps.

    python benchmarks/soak.py [--targets world arena distribute colour batched] [--steps 1000000]
        [--seconds 600] [--warmup 50000] [--every 50000]

Each target runs in a process of its own, so that their memory does not mix:

* "world": a `World` of 10 robots in a row, communication and noise on, whose wheels swing back
  and forth so that the robots also collide;
* "arena": 10 robots in a 100 x 100 cm arena with a box and a circle, communication and noise on,
  driving about at random, so that they also run into the walls and the obstacles;
* "distribute", "colour": the PettingZoo parallel envs `pettingzoo.make("parallel",
  "thymio/<task>-v1")`, random actions, reset at the end of each episode;
* "batched": the batched env `thymio_swarm_env.make_vec_env`, 16 rows of 5 robots, random
  actions; a step advances all rows.

A target stops after `--steps` steps or `--seconds` of wall time, whichever comes first. Every
`--every` steps it prints the resident set size, then runs a full garbage collection and prints it
again, so that objects in reference cycles, which wait for Python's full collections (rare in a
process that holds as many objects as one with torch), do not count as growth. Memory must stay flat: the
growth of the resident set after a collection, from the end of the warm-up to the end, is the
figure, and the target passes with at most 5 MB. Results go to benchmarks/results/soak.json.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from results_file import RESULTS_DIR, write_results

TARGETS = ("world", "arena", "distribute", "colour", "batched")
#: Most growth of the resident set after the warm-up that counts as flat (MB).
FLAT_MB = 5.0
#: Rows of the batched target.
BATCHED_ROWS = 16


def rss_mb() -> float:
    """Resident set size of this process, MB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def world_steps() -> Iterator[None]:
    import numpy as np

    from thymio_swarm_env.sim import World

    n = 10
    world = World(seed=0)
    world.add_robots(np.column_stack([np.arange(n) * 14.0, np.zeros(n)]))
    world.comm_enabled[:] = True
    phase = np.arange(n)
    t = 0
    while True:
        world.comm_tx[:] = (phase + t) % 2048
        world.motor_targets[:] = (12.0 * np.sin(0.05 * t + phase))[:, None]
        world.step(0.1)
        t += 1
        yield


def arena_steps() -> Iterator[None]:
    import numpy as np

    from thymio_swarm_env.sim import Circle, Rectangle, World

    n = 10
    world = World(100.0, 100.0, seed=0, obstacles=[Rectangle(30.0, 50.0, 15.0, 10.0, 0.5), Circle(70.0, 50.0, 6.0)])
    world.add_robots(np.column_stack([10.0 + 9.0 * np.arange(n), np.full(n, 15.0)]), np.linspace(0, 3, n))
    world.comm_enabled[:] = True
    rng = np.random.default_rng(0)
    t = 0
    while True:
        if t % 20 == 0:
            world.motor_targets[:] = rng.uniform(-16.6, 16.6, (n, 2))
        world.comm_tx[:] = (np.arange(n) + t) % 2048
        world.step(0.1)
        t += 1
        yield


def env_steps(task: str) -> Iterator[None]:
    import pettingzoo

    import thymio_swarm_env  # noqa: F401  (registers the tasks)

    env = pettingzoo.make("parallel", f"thymio/{task}-v1")
    episode = 0
    while True:
        env.reset(seed=episode)
        for i, agent in enumerate(env.agents):
            env.action_space(agent).seed(episode * 1000 + i)
        while env.agents:
            env.step({agent: env.action_space(agent).sample() for agent in env.agents})
            yield
        episode += 1


def batched_steps() -> Iterator[None]:
    import thymio_swarm_env

    env = thymio_swarm_env.make_vec_env("distribute", BATCHED_ROWS, seed=0, n_robots=5)
    env.set_seed(0)
    td = env.reset()
    while True:
        td = env.rand_step(td)
        done = bool(td["next", "done"].any())
        td = env.reset() if done else td["next"]
        yield


def run_target(name: str, steps: int, seconds: float, warmup: int, every: int) -> dict:
    """Step one target in this process and record RSS against steps."""
    make: dict[str, Callable[[], Iterator[None]]] = {
        "world": world_steps,
        "arena": arena_steps,
        "distribute": lambda: env_steps("distribute"),
        "colour": lambda: env_steps("colour"),
        "batched": batched_steps,
    }
    stepper = make[name]()
    trace, start, done = [], time.monotonic(), 0
    after_warmup = None

    def measure() -> tuple[int, float, float]:
        before = rss_mb()
        gc.collect()
        return done, before, rss_mb()

    while done < steps and time.monotonic() - start < seconds:
        next(stepper)
        done += 1
        if done == warmup:
            after_warmup = measure()[2]
        if done % every == 0 or done == 1:
            trace.append(measure())
            print(f"{name:>10}  {done:>9,} steps  RSS {trace[-1][1]:7.1f} MB, after a collection {trace[-1][2]:7.1f} MB", flush=True)
    trace.append(measure())
    end = trace[-1][2]
    growth = None if after_warmup is None else end - after_warmup
    return {
        "target": name,
        "steps": done,
        "wall_s": time.monotonic() - start,
        "cpu_s": time.process_time(),
        "rss_after_warmup_mb": after_warmup,
        "rss_end_mb": end,
        "growth_mb": growth,
        "flat": growth is not None and growth <= FLAT_MB,
        "trace (steps, RSS MB, after a collection MB)": trace,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", nargs="+", choices=TARGETS, default=list(TARGETS))
    parser.add_argument("--steps", type=int, default=1_000_000, help="steps per target (at most)")
    parser.add_argument("--seconds", type=float, default=600.0, help="wall time per target (at most)")
    parser.add_argument("--warmup", type=int, default=50_000, help="steps before the reference RSS")
    parser.add_argument("--every", type=int, default=50_000, help="steps between RSS lines")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "soak.json")
    parser.add_argument("--child", choices=TARGETS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.steps < 1 or args.seconds <= 0 or args.warmup < 1 or args.every < 1:
        parser.error("--steps, --warmup and --every must be >= 1 and --seconds > 0")

    if args.child:
        print(json.dumps(run_target(args.child, args.steps, args.seconds, args.warmup, args.every)))
        return
    results = []
    for name in args.targets:
        command = [sys.executable, __file__, "--child", name, "--steps", str(args.steps)]
        command += ["--seconds", str(args.seconds), "--warmup", str(args.warmup), "--every", str(args.every)]
        # The child's progress lines pass through; its last line is its result.
        with subprocess.Popen(command, stdout=subprocess.PIPE, text=True) as child:
            lines = []
            for line in child.stdout:
                lines.append(line)
                if not line.startswith("{"):
                    print(line, end="", flush=True)
        if child.returncode != 0:
            raise SystemExit(f"soak: target {name} failed (exit {child.returncode})")
        results.append(json.loads(lines[-1]))
    print("\nRSS after a full collection, MB:")
    print(f"{'target':>10} {'steps':>10} {'after warm-up':>14} {'end':>8} {'growth':>8}  flat (<= {FLAT_MB:g} MB)")
    for r in results:
        warm = f"{r['rss_after_warmup_mb']:.1f}" if r["rss_after_warmup_mb"] is not None else "-"
        growth = f"{r['growth_mb']:+.1f}" if r["growth_mb"] is not None else "-"
        print(f"{r['target']:>10} {r['steps']:>10,} {warm:>14} {r['rss_end_mb']:>8.1f} {growth:>8}  {r['flat']}")
    report = {"benchmark": "soak", "config": vars(args) | {"out": str(args.out)}, "results": results}
    report["load_average_end"] = os.getloadavg()
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
