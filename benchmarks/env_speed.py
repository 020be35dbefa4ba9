"""Environment speed: env steps/s and agent-steps/s of task "distribute" with the omniscient policy.

For N = 5, 10, 50 robots, the raw PettingZoo env (policy and action checks included) and the same
env wrapped for torchrl (``env.rollout`` with the expert as a torchrl policy), with the wrapper's
batched step ("torchrl") and with torchrl's own per-agent `PettingZooWrapper._step`
("torchrl-own-step").
Episodes run the full 40 steps (``terminate_when_solved=False``) and the resets are timed with
them, as in data collection. Each figure is the median of several repetitions.

    python benchmarks/env_speed.py --repeats 5 --steps 400

Prints a table and writes ``benchmarks/results/env_speed.json``.
"""

from __future__ import annotations

import argparse
import functools
import platform
import statistics
import time
from pathlib import Path

import torch
from results_file import RESULTS_DIR, write_results

from thymio_swarm_env import DistributeEnv, OmniscientDistribute
from thymio_swarm_env.torchrl_adapter import TorchRLPolicy, make_torchrl_env

ENV_KWARGS = {"avg_gap": 8, "max_cycles": 40, "terminate_when_solved": False}


def time_raw(n_robots: int, steps: int, seed: int) -> float:
    """Seconds for `steps` steps of the raw env with the omniscient policy."""
    env = DistributeEnv(n_robots=n_robots, **ENV_KWARGS)
    policy = OmniscientDistribute()
    observations, _ = env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            observations, _ = env.reset()
        observations, *_ = env.step(policy(observations, env))
    return time.perf_counter() - start


def time_torchrl(n_robots: int, steps: int, seed: int, batched_step: bool = True) -> float:
    """Seconds for `steps` steps of the torchrl-wrapped env, resetting when an episode ends."""
    env = make_torchrl_env("distribute", batched_step=batched_step, n_robots=n_robots, **ENV_KWARGS)
    env.set_seed(seed)
    policy = TorchRLPolicy(OmniscientDistribute(), env)
    start = time.perf_counter()
    env.rollout(steps, policy=policy, break_when_any_done=False)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 50])
    parser.add_argument("--steps", type=int, default=400, help="env steps per repetition")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "env_speed.json")
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows = []
    for n in args.sizes:
        timers = {
            "raw": time_raw,
            "torchrl": time_torchrl,
            "torchrl-own-step": functools.partial(time_torchrl, batched_step=False),
        }
        for name, timer in timers.items():
            timer(n, 20, seed=0)  # warm up: imports, lookup tables, first allocations
            seconds = [timer(n, args.steps, seed=r) for r in range(args.repeats)]
            steps_per_s = args.steps / statistics.median(seconds)
            rows.append(
                {
                    "n_robots": n,
                    "env": name,
                    "env_steps_per_s": steps_per_s,
                    "agent_steps_per_s": steps_per_s * (n - 2),
                    "seconds": seconds,
                }
            )

    print(f"{'N':>3}  {'env':17} {'env steps/s':>12} {'agent-steps/s':>14}")
    for r in rows:
        print(f"{r['n_robots']:>3}  {r['env']:17} {r['env_steps_per_s']:>12.0f} {r['agent_steps_per_s']:>14.0f}")
    meta = {
        "steps": args.steps,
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
