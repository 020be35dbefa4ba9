"""The batched env against VMAS on the same CPU: agent-steps per CPU second, random actions.

    python benchmarks/vs_vmas.py [--repeats 5] [--steps 20] [--sizes 5 10 50] [--rows 1 16 64 256 1024]
        [--envs 1024] [--threads 1] [--breakdown]

Ours: the batched env of task "distribute" (`thymio_swarm_env.make_vec_env`) with rows of N robots
(ends included; the N - 2 robots between the ends are the agents), random speeds and messages from
the action spec, sensor and motor noise on.
It is timed at `--envs` rows for each N in `--sizes`, and for N = 5 at each number of rows in
`--rows` (the scaling).

VMAS 1.5.2 (an optional benchmark dependency: `pip install vmas==1.5.2`), when it is installed:
`navigation` (4 agents, each with a LIDAR) and `simple_spread` (3 agents), `--envs` environments on
the CPU, random actions from `env.get_random_action`.

Each figure is the median over `--repeats` runs of `--steps` steps, in CPU time (`time.process_time`,
all threads), after a warm-up; resets happen outside the timed steps. torch runs with `--threads`
intra-op threads. Every system is timed in the same process, one after the other, so the figures
share the machine's load (printed). Results go to benchmarks/results/vs_vmas.json.

`--breakdown` then says where a step of ours goes at N = 5 and `--envs` rows: `--steps` steps with
the world's parts (the collisions, the sensing, the rest of the world's step) timed around their
calls.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from results_file import RESULTS_DIR, write_results

import thymio_swarm_env

#: Average free gap of our rows (cm).
AVG_GAP_CM = 8.0


def make_ours(n_robots: int, rows: int, seed: int = 0):
    """Our batched env and the number of agents per row."""
    env = thymio_swarm_env.make_vec_env("distribute", rows, seed=seed, n_robots=n_robots, avg_gap=AVG_GAP_CM)
    return env, n_robots - 2


def time_ours(n_robots: int, rows: int, steps: int, repeats: int) -> dict:
    env, agents = make_ours(n_robots, rows)
    env.set_seed(0)
    runs = []
    td = env.reset()
    for repeat in range(repeats + 1):  # the first run warms up
        elapsed = 0.0
        for _ in range(steps):
            start = time.process_time()
            td = env.rand_step(td)
            elapsed += time.process_time() - start
            done = bool(td["next", "done"].any())
            td = env.reset() if done else td["next"]
        if repeat:
            runs.append(steps / elapsed)
    median = statistics.median(runs)
    return {
        "system": type(env).__name__,
        "n_robots": n_robots,
        "agents_per_env": agents,
        "envs": rows,
        "env_steps_per_s": median,
        "agent_steps_per_s": median * rows * agents,
        "robot_steps_per_s": median * rows * n_robots,
        "runs_env_steps_per_s": runs,
    }


def breakdown(n_robots: int, rows: int, steps: int) -> dict:
    """CPU ms per env step of the world's parts, timed around their calls, and the separation
    passes per step."""
    from thymio_swarm_env.sim import world

    spent: dict[str, float] = {}
    passes = [0]

    def timed(owner, name: str, part: str) -> None:
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent[part] = spent.get(part, 0.0) + time.process_time() - start

        setattr(owner, name, wrapper)
        restore.append((owner, name, original))

    def counted(*args):
        passes[0] += 1
        return separation(*args)

    restore: list = []
    timed(world.World, "_separate", "collisions (separation passes, narrow phase)")
    timed(world.World, "_sense", "sensing and communication")
    timed(world.World, "step", "World.step")
    separation, world._separation = world._separation, counted
    try:
        env, _ = make_ours(n_robots, rows)
        torch.manual_seed(0)
        td = env.reset()
        for _ in range(3):
            td = env.rand_step(td)["next"]
        spent.clear()
        passes[0] = 0
        start = time.process_time()
        for _ in range(steps):
            td = env.rand_step(td)["next"]
        total = time.process_time() - start
    finally:
        world._separation = separation
        for owner, name, original in restore:
            setattr(owner, name, original)
    parts = {part: 1e3 * t / steps for part, t in spent.items()}
    parts["World.step besides those (input checks, motion kernel)"] = parts["World.step"] - sum(
        parts[p] for p in ("collisions (separation passes, narrow phase)", "sensing and communication")
    )
    parts["env step outside World.step"] = 1e3 * (total - spent["World.step"]) / steps
    return {"n_robots": n_robots, "envs": rows, "steps": steps, "ms_per_step": 1e3 * total / steps,
            "passes_per_step": passes[0] / steps, "parts_ms": parts}


def time_vmas(vmas, scenario: str, envs: int, steps: int, repeats: int) -> dict:
    env = vmas.make_env(scenario, num_envs=envs, device="cpu", continuous_actions=True, seed=0)
    env.reset()
    runs = []
    for repeat in range(repeats + 1):
        start = time.process_time()
        for _ in range(steps):
            env.step([env.get_random_action(agent) for agent in env.agents])
        if repeat:
            runs.append(steps / (time.process_time() - start))
        env.reset()
    median = statistics.median(runs)
    agents = len(env.agents)
    return {
        "system": f"VMAS {vmas.__version__} {scenario}",
        "n_robots": agents,
        "agents_per_env": agents,
        "envs": envs,
        "env_steps_per_s": median,
        "agent_steps_per_s": median * envs * agents,
        "robot_steps_per_s": median * envs * agents,
        "runs_env_steps_per_s": runs,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 50], help="robots per row (ends included)")
    parser.add_argument("--rows", type=int, nargs="+", default=[1, 16, 64, 256, 1024], help="rows for the N = 5 scaling")
    parser.add_argument("--envs", type=int, default=1024, help="environments (rows) of the main comparison")
    parser.add_argument("--steps", type=int, default=20, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure (the median is kept)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--breakdown", action="store_true", help="time the parts of our step at N = 5")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "vs_vmas.json")
    args = parser.parse_args()
    if min(args.sizes) < 3 or min(args.rows) < 1 or args.envs < 1 or args.steps < 1 or args.repeats < 1:
        parser.error("--sizes must be >= 3 and --rows, --envs, --steps, --repeats >= 1")
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()

    results = []
    try:
        import vmas
    except ImportError:
        vmas = None
        print("vmas is not installed, so VMAS is not timed: `pip install vmas==1.5.2` to time it beside ours.")
    if vmas is not None:
        for scenario in ("navigation", "simple_spread"):
            results.append(time_vmas(vmas, scenario, args.envs, args.steps, args.repeats) | {"case": "main"})
    for n in args.sizes:
        results.append(time_ours(n, args.envs, args.steps, args.repeats) | {"case": "main"})
    for rows in args.rows:
        if rows != args.envs or 5 not in args.sizes:
            results.append(time_ours(5, rows, args.steps, args.repeats) | {"case": "scaling"})

    print(f"\n{'system':<28} {'N':>4} {'agents':>6} {'envs':>6} {'env-steps/s':>12} {'agent-steps/s':>14}")
    for case in ("main", "scaling"):
        for r in sorted((r for r in results if r["case"] == case), key=lambda r: (r["system"], r["n_robots"], r["envs"])):
            print(
                f"{r['system']:<28} {r['n_robots']:>4} {r['agents_per_env']:>6} {r['envs']:>6} "
                f"{r['env_steps_per_s']:>12,.1f} {r['agent_steps_per_s']:>14,.0f}"
            )
    parts = None
    if args.breakdown:
        parts = breakdown(5, args.envs, args.steps)
        print(f"\nN = 5, {args.envs} rows: {parts['ms_per_step']:.1f} CPU ms per step, "
              f"{parts['passes_per_step']:.1f} separation passes")
        for part, ms in parts["parts_ms"].items():
            print(f"  {part:<50} {ms:7.2f} ms {100 * ms / parts['ms_per_step']:5.1f} %")
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {load_before}, after {load_after}")
    report = {
        "benchmark": "vs_vmas",
        "version": thymio_swarm_env.__version__,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "config": vars(args) | {"out": str(args.out)},
        "load_average": {"before": load_before, "after": load_after},
        "results": results,
        "breakdown": parts,
    }
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
