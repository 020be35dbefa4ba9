"""The batched 2-D env's rate on the arena scene of benchmarks/arena_speed.py (Enki's
../walls/speed.md scene: N robots turning on the spot among walls and 8 obstacles), beside
`World.step` on the same scene in the same run.

    python benchmarks/arena_env_speed.py [--sizes 10 50 200] [--batches 1 16 64] [--repeats 3] [--seconds 0.5]

A scene task (`Turn`, below: wheels only, no reward) starts every arena as the scene: its
layout is `arena_speed.make_scene`'s (robot i at (30 + 20 (i mod c), 30 + 20 floor(i / c)), 4 boxes
and 4 discs), and every robot turns at (+5, -5) or (-5, +5) cm/s. Three rates, CPU time, noise on:

* ``world``: `World.step(0.1)` on the scene (the figure of arena_speed.py);
* ``core``: `ArenaCore.step` over B arenas of the scene (the simulator, sensing of the messages
  per sensor, rewards, state) in arena-steps per second (B x steps/s);
* ``env``: `make_vec_env`'s torchrl ``step`` (the tensordicts too), in arena-steps per second.

Each figure is the median of `--repeats` runs of at least `--seconds` CPU seconds. Results go to
benchmarks/results/arena_env_speed.json.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import platform
import statistics
import time
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from arena_speed import ENKI_STEPS_PER_S, TURN_SPEED_CM_S, make_scene, steps_per_second
from results_file import RESULTS_DIR, write_results
from tensordict import TensorDict

import thymio_swarm_env
from thymio_swarm_env.tasks.arena_core import ARENA_SENSING, LEFT_FIELD, RIGHT_FIELD, ArenaConfig, ArenaTask
from thymio_swarm_env.tasks.layouts import ArenaSpec, Layout
from thymio_swarm_env.tasks.task import Controller


class SceneSpec(ArenaSpec):
    """The arena_speed scene as a layout: the same start for every run."""

    def draw(self, seed: int, run: int) -> Layout:
        world = make_scene(self.n_max)
        side = world.arena.width
        return Layout(side, side, world.arena.obstacles, np.array(world.positions), np.zeros(self.n_max))


def _turn(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    k = len(inputs["prox_values"])
    turn = np.where(np.arange(k) % 2 == 0, 1.0, -1.0) * TURN_SPEED_CM_S
    return {"left": turn, "right": -turn}


class Turn(ArenaTask):
    """Robots turning on the spot (the benchmark's scene); no reward, never solved."""

    name = "bench_turn"
    action_fields = (LEFT_FIELD, RIGHT_FIELD)
    observation_fields = ARENA_SENSING
    controllers: ClassVar[Mapping[str, Controller]] = {"turn": Controller(_turn, ("prox_values",))}
    terminate_when_solved = False
    max_cycles = 10**9

    def rewards(self, core, before):
        return np.zeros(core.mask.shape)

    def solved(self, core):
        return np.zeros(core.num_envs, dtype=bool)


def scene_config(n: int) -> ArenaConfig:
    columns = math.ceil(math.sqrt(n))
    side = 20.0 * (columns + 1) + 40.0
    return ArenaConfig(layout=SceneSpec(n_robots=n, width=side, height=side))


def rate(step, seconds: float) -> float:
    steps, start = 0, time.process_time()
    while (elapsed := time.process_time() - start) < seconds:
        for _ in range(5):
            step()
        steps += 5
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 200])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=0.5)
    parser.add_argument("--max-robots", type=int, default=3200, help="skip B x N above this (memory and time)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "arena_env_speed.json")
    args = parser.parse_args()
    thymio_swarm_env.register(Turn)
    load_before = os.getloadavg()
    rows = []
    print(f"{'N':>4} {'B':>4} {'world steps/s':>14} {'core arena-steps/s':>19} {'env arena-steps/s':>18} {'env/world':>10} {'Enki':>7}")
    for n in args.sizes:
        world = make_scene(n)
        steps_per_second(world, 0.2)
        world_rate = statistics.median(steps_per_second(world, args.seconds) for _ in range(args.repeats))
        for b in args.batches:
            if b * n > args.max_robots:
                continue
            env = thymio_swarm_env.make_vec_env("bench_turn", b, seed=0, config=scene_config(n))
            td = env.reset()
            core = env.core
            values = np.zeros((b, n, 2))
            turn = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * TURN_SPEED_CM_S
            values[..., 0], values[..., 1] = turn, -turn
            action = TensorDict({"left": torch.as_tensor(values[..., 0], dtype=torch.float32),
                                 "right": torch.as_tensor(values[..., 1], dtype=torch.float32)}, batch_size=(b, n))
            td["thymio", "action"] = action
            core_step = functools.partial(core.step, values)
            env_step = functools.partial(env.step, td)
            core_rate = b * statistics.median(rate(core_step, args.seconds) for _ in range(args.repeats))
            env_rate = b * statistics.median(rate(env_step, args.seconds) for _ in range(args.repeats))
            row = {"n_robots": n, "num_envs": b, "world_steps_per_s": world_rate, "core_arena_steps_per_s": core_rate,
                   "env_arena_steps_per_s": env_rate, "env_over_world": env_rate / world_rate, "enki_steps_per_s": ENKI_STEPS_PER_S.get(n)}
            rows.append(row)
            print(f"{n:>4} {b:>4} {world_rate:>14,.1f} {core_rate:>19,.1f} {env_rate:>18,.1f} {env_rate / world_rate:>10.2f} {ENKI_STEPS_PER_S.get(n, '-'):>7}")
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {load_before}, after {load_after}")
    report = {"benchmark": "arena_env_speed", "version": thymio_swarm_env.__version__, "python": platform.python_version(),
              "machine": platform.machine(), "cpus": os.cpu_count(), "repeats": args.repeats, "seconds_per_run": args.seconds,
              "results": rows, "load_average": {"before": load_before, "after": load_after}}
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
