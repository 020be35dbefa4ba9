"""Environment speed: row-steps/s and agent-steps/s of task "distribute" with the omniscient policy.

For N = 5, 10, 50 robots: the raw PettingZoo env (policy and action checks included), the same env
wrapped for torchrl (``env.rollout`` with the expert as a torchrl policy), with the wrapper's
batched step ("torchrl") and with torchrl's own per-agent `PettingZooWrapper._step`
("torchrl-own-step"), and `make_vec_env` with B = 1, 100, 1024 rows ("vec B=..."), its expert
`VecControllerPolicy` deciding for all rows at once. A row-step is one step of one row (an env step
of the PettingZoo env); agent-steps are row-steps times N - 2.
Episodes run the full 40 steps (``terminate_when_solved=False``) and the resets are timed with
them, as in data collection. Each figure is CPU time (one torch thread), the median of several
repetitions.

    python benchmarks/env_speed.py --repeats 5 --steps 400

Prints a table and writes ``benchmarks/results/env_speed.json``.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from results_file import RESULTS_DIR, write_results

from thymio_swarm_env import DistributeEnv, OmniscientDistribute, make_vec_env
from thymio_swarm_env.envs.torchrl import TorchRLPolicy, VecControllerPolicy, make_torchrl_env

ENV_KWARGS = {"avg_gap": 8, "max_cycles": 40, "terminate_when_solved": False}


def time_raw(n_robots: int, steps: int, seed: int) -> float:
    """Seconds for `steps` steps of the raw env with the omniscient policy."""
    env = DistributeEnv(n_robots=n_robots, **ENV_KWARGS)
    policy = OmniscientDistribute()
    observations, _ = env.reset(seed=seed)
    start = time.process_time()
    for _ in range(steps):
        if not env.agents:
            observations, _ = env.reset()
        observations, *_ = env.step(policy(observations, env))
    return time.process_time() - start


def time_torchrl(n_robots: int, steps: int, seed: int, batched_step: bool = True) -> float:
    """Seconds for `steps` steps of the torchrl-wrapped env, resetting when an episode ends."""
    env = make_torchrl_env("distribute", batched_step=batched_step, n_robots=n_robots, **ENV_KWARGS)
    env.set_seed(seed)
    policy = TorchRLPolicy(OmniscientDistribute(), env)
    start = time.process_time()
    env.rollout(steps, policy=policy, break_when_any_done=False)
    return time.process_time() - start


def time_vec(n_robots: int, steps: int, seed: int, batch: int = 1) -> float:
    """CPU seconds for `steps` steps of `batch` rows of `make_vec_env`, the first reset included."""
    env = make_vec_env("distribute", batch, seed=seed, n_robots=n_robots, **ENV_KWARGS)
    policy = VecControllerPolicy(env)
    start = time.process_time()
    env.rollout(steps, policy=policy, break_when_any_done=False)
    return time.process_time() - start


def vec_steps(batch: int, steps: int) -> int:
    """Steps per repetition for a batch: whole 40-step episodes, about `steps` row-steps, at least one."""
    return 40 * max(1, round(steps / 40 / batch))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 50])
    parser.add_argument("--steps", type=int, default=400, help="env steps per repetition")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 100, 1024], help="rows of make_vec_env")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "env_speed.json")
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows = []
    for n in args.sizes:
        timers = {
            "raw": (time_raw, 1, args.steps),
            "torchrl": (time_torchrl, 1, args.steps),
            "torchrl-own-step": (functools.partial(time_torchrl, batched_step=False), 1, args.steps),
        }
        for b in args.batches:
            timers[f"vec B={b}"] = (functools.partial(time_vec, batch=b), b, vec_steps(b, args.steps))
        for name, (timer, batch, steps) in timers.items():
            timer(n, 2, seed=0)  # warm up: imports, lookup tables, first allocations
            seconds = [timer(n, steps, seed=r) for r in range(args.repeats)]
            row_steps_per_s = batch * steps / statistics.median(seconds)
            rows.append(
                {
                    "n_robots": n,
                    "env": name,
                    "rows": batch,
                    "steps": steps,
                    "row_steps_per_s": row_steps_per_s,
                    "agent_steps_per_s": row_steps_per_s * (n - 2),
                    "cpu_seconds": seconds,
                }
            )
            print(f"{n:>3}  {name:17} {row_steps_per_s:>12.0f} {row_steps_per_s * (n - 2):>14.0f}", flush=True)

    print(f"{'N':>3}  {'env':17} {'row-steps/s':>12} {'agent-steps/s':>14}")
    for r in rows:
        print(f"{r['n_robots']:>3}  {r['env']:17} {r['row_steps_per_s']:>12.0f} {r['agent_steps_per_s']:>14.0f}")
    meta = {
        "steps": args.steps,
        "load_average_1min_at_end": os.getloadavg()[0],
        "repeats": args.repeats,
        "statistic": "median",
        "env_kwargs": ENV_KWARGS,
        "python": platform.python_version(),
        "machine": platform.processor() or platform.machine(),
        "torch_threads": 1,
    }
    print(f"wrote {write_results({'meta': meta, 'results': rows}, args.out)}")


if __name__ == "__main__":
    main()
