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
all threads), after a warm-up round; resets happen outside the timed steps. torch runs with
`--threads` intra-op threads. Every system is timed in the same process, repeat by repeat (each
system one run, then the next repeat), so that the runs of a repeat share the machine's load
(printed); the ratio of ours to VMAS `navigation` (agent-steps/s) is taken in each repeat, and its
median printed. Results go to benchmarks/results/vs_vmas.json.

`--breakdown` then says where a step of ours goes at N = 5 and `--envs` rows: `--steps` steps with
the world's parts (motion, collisions, sensing and communication) as its per-step record
`World.stats` times them, and the rest of the env's step.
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


class Ours:
    """Our batched env at N robots per row and `rows` rows, timed a run at a time."""

    def __init__(self, n_robots: int, rows: int) -> None:
        self.env, self.agents = make_ours(n_robots, rows)
        self.env.set_seed(0)
        self.td = self.env.reset()
        self.n_robots, self.rows = n_robots, rows
        self.runs: list[float] = []

    def run(self, steps: int) -> float:
        """Env-steps per CPU second over `steps` steps, resets excluded."""
        elapsed = 0.0
        for _ in range(steps):
            start = time.process_time()
            td = self.env.rand_step(self.td)
            elapsed += time.process_time() - start
            self.td = self.env.reset() if bool(td["next", "done"].any()) else td["next"]
        return steps / elapsed

    def result(self) -> dict:
        median = statistics.median(self.runs)
        return {
            "system": type(self.env).__name__,
            "n_robots": self.n_robots,
            "agents_per_env": self.agents,
            "envs": self.rows,
            "env_steps_per_s": median,
            "agent_steps_per_s": median * self.rows * self.agents,
            "robot_steps_per_s": median * self.rows * self.n_robots,
            "runs_env_steps_per_s": self.runs,
        }


class Vmas:
    """A VMAS scenario with `envs` environments on the CPU, timed a run at a time."""

    def __init__(self, vmas, scenario: str, envs: int) -> None:
        self.env = vmas.make_env(scenario, num_envs=envs, device="cpu", continuous_actions=True, seed=0)
        self.env.reset()
        self.name, self.envs = f"VMAS {vmas.__version__} {scenario}", envs
        self.runs: list[float] = []

    def run(self, steps: int) -> float:
        """Env-steps per CPU second over `steps` steps; the reset after them is not timed."""
        env = self.env
        start = time.process_time()
        for _ in range(steps):
            env.step([env.get_random_action(agent) for agent in env.agents])
        rate = steps / (time.process_time() - start)
        env.reset()
        return rate

    def result(self) -> dict:
        median = statistics.median(self.runs)
        agents = len(self.env.agents)
        return {
            "system": self.name,
            "n_robots": agents,
            "agents_per_env": agents,
            "envs": self.envs,
            "env_steps_per_s": median,
            "agent_steps_per_s": median * self.envs * agents,
            "robot_steps_per_s": median * self.envs * agents,
            "runs_env_steps_per_s": self.runs,
        }


def breakdown(n_robots: int, rows: int, steps: int) -> dict:
    """CPU ms per env step of the world's parts and its separation passes per step, from the
    world's public per-step record (`World.stats`, with `profile` on)."""
    env, _ = make_ours(n_robots, rows)
    torch.manual_seed(0)
    td = env.reset()
    for _ in range(3):
        td = env.rand_step(td)["next"]
    world = env.core.world
    world.profile = True
    names = {
        "motion_s": "motion kernel",
        "collisions_s": "collisions (separation passes, narrow phase)",
        "sensing_s": "sensing and communication",
    }
    spent = dict.fromkeys(names, 0.0)
    passes = 0
    start = time.process_time()
    for _ in range(steps):
        td = env.rand_step(td)["next"]
        stats = world.stats
        passes += stats.collision_passes
        for field in names:
            spent[field] += getattr(stats, field)
    total = time.process_time() - start
    world.profile = False
    parts = {names[field]: 1e3 * t / steps for field, t in spent.items()}
    parts["env step besides those (input checks, actions, observations)"] = 1e3 * (total - sum(spent.values())) / steps
    return {"n_robots": n_robots, "envs": rows, "steps": steps, "ms_per_step": 1e3 * total / steps,
            "passes_per_step": passes / steps, "parts_ms": parts}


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

    try:
        import vmas
    except ImportError:
        vmas = None
        print("vmas is not installed, so VMAS is not timed: `pip install vmas==1.5.2` to time it beside ours.")
    systems: list[tuple[str, Ours | Vmas]] = []
    if vmas is not None:
        systems += [("main", Vmas(vmas, scenario, args.envs)) for scenario in ("navigation", "simple_spread")]
    systems += [("main", Ours(n, args.envs)) for n in args.sizes]
    systems += [("scaling", Ours(5, rows)) for rows in args.rows if rows != args.envs or 5 not in args.sizes]
    # Repeat by repeat, every system one run after the other: the figures of one repeat share the
    # machine's load, and the ratios to VMAS are taken repeat by repeat.
    for repeat in range(args.repeats + 1):  # the first round warms up
        for _, system in systems:
            rate = system.run(args.steps)
            if repeat:
                system.runs.append(rate)
    results = [system.result() | {"case": case} for case, system in systems]
    navigation = next((s for _, s in systems if isinstance(s, Vmas) and s.name.endswith("navigation")), None)
    if navigation is not None:
        for (case, system), r in zip(systems, results):
            if case == "main" and isinstance(system, Ours):
                # Agent-steps per second, ours over VMAS navigation's (both at `--envs`), in each repeat.
                ratios = [
                    (o * system.rows * system.agents) / (v * navigation.envs * len(navigation.env.agents))
                    for o, v in zip(system.runs, navigation.runs)
                ]
                r["ratios_to_navigation"] = ratios
                r["median_ratio_to_navigation"] = statistics.median(ratios)

    print(f"\n{'system':<28} {'N':>4} {'agents':>6} {'envs':>6} {'env-steps/s':>12} {'agent-steps/s':>14} {'/ navigation':>13}")
    for case in ("main", "scaling"):
        for r in sorted((r for r in results if r["case"] == case), key=lambda r: (r["system"], r["n_robots"], r["envs"])):
            ratio = f"{r['median_ratio_to_navigation']:.2f}" if "median_ratio_to_navigation" in r else "–"
            print(
                f"{r['system']:<28} {r['n_robots']:>4} {r['agents_per_env']:>6} {r['envs']:>6} "
                f"{r['env_steps_per_s']:>12,.1f} {r['agent_steps_per_s']:>14,.0f} {ratio:>13}"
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
