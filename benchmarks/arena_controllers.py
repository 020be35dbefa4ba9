"""The controllers' figures of the 2-D tasks: every controller of each task's table on the same
starts (seed 0, runs 0 ... B-1), noise on, through `make_vec_env` and `ArenaControllerPolicy`.

    python benchmarks/arena_controllers.py [--episodes 64] [--tasks spread majority majority_moving hops]

Per task and controller: the share of episodes solved at their last step (and, for "spread",
which terminates when solved, the share solved at all and the median steps to it), and the mean
reward per agent and step. Every arena is stepped for the whole max_cycles, past its termination.
"spread" also reports the coverage cost (`coverage_cost`, cm) at the start, at the episode's end
(its termination, or truncation) and after max_cycles, with that of the coverage points themselves,
and the robots' mean distance to their assigned points (which the rewards follow) and to their own
Voronoi cells' centroids (which the success test asks to be within its tolerance). "hops" also
reports the hop distances of its starts. Results go to benchmarks/results/arena_controllers.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from results_file import RESULTS_DIR, write_results

import thymio_swarm_env
from imitation.arena_evaluation import coverage_cm
from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.tasks.spread import points_cost


def evaluate(task: str, controller: str, episodes: int, seed: int = 0) -> dict:
    env = make_vec_env(task, episodes, seed=seed)
    policy = ArenaControllerPolicy(env, controller)
    core = env.core
    td = env.reset()
    start = core.positions().copy() if task == "spread" else None
    solved_at = np.full(episodes, -1)
    reward = np.zeros(episodes)
    hops = core.hops[core.mask].copy() if task == "hops" else None
    source = core.source[core.mask][:, 0].copy() if task == "hops" else None
    live = np.ones(episodes, dtype=bool)
    at_end = start.copy() if task == "spread" else None
    with torch.no_grad():
        for t in range(core.max_cycles):
            td = env.step(policy(td))["next"]
            reward += np.where(live, core.rewards.sum(axis=1) / core.n, 0.0)
            solved_at[(solved_at < 0) & core.solved] = t + 1
            ending = live & (core.terminated | core.truncated)
            if at_end is not None:
                at_end[ending] = core.positions()[ending]
            # A terminated episode is over: its arena is not counted after it.
            live &= ~core.terminated
    out = {
        "solved_at_end": float(core.solved.mean()),
        "solved_ever": float((solved_at > 0).mean()),
        "median_steps_to_solve": float(np.median(solved_at[solved_at > 0])) if (solved_at > 0).any() else None,
        "reward_per_agent_step": float((reward / core.max_cycles).mean()),
    }
    if task == "spread":
        d = np.hypot(*(core.positions() - core.goals).transpose(2, 0, 1))[core.mask]
        out["final_mean_distance_cm"] = float(d.mean())
        out["tolerance_cm"] = float(core.tolerance.mean())
        goals = core.task._assign(core, start)
        out["start_mean_distance_cm"] = float(np.hypot(*(start - goals).transpose(2, 0, 1))[core.mask].mean())
        obstacles = [lay.obstacles for lay in core.layouts]
        out["start_coverage_cm"] = float(coverage_cm(start, core.mask, core.size, obstacles).mean())
        out["coverage_at_episode_end_cm"] = float(coverage_cm(at_end, core.mask, core.size, obstacles).mean())
        out["coverage_after_max_cycles_cm"] = float(core.coverage.mean())
        out["coverage_of_the_points_cm"] = float(np.mean([points_cost(lay.n_robots, lay.width, lay.height, lay.obstacles) for lay in core.layouts]))
        out["final_distance_to_centroid_cm"] = float(np.hypot(*(core.positions() - core.centroids).transpose(2, 0, 1))[core.mask].mean())
    if hops is not None:
        reached = hops[hops >= 0]
        others = hops[(hops >= 0) & (source == 0)] % 3
        shares = np.bincount(others, minlength=3) / len(hops)
        out["hops_at_start"] = {
            "max": int(reached.max()), "share_3_or_more": float((reached >= 3).mean()), "unreached": float((hops < 0).mean()),
            # Without messages a robot knows only whether it is marked: the best it can do is one colour
            # for all the others, which scores the marked, the unreached and that colour's share.
            "colour_shares_of_the_others": shares.round(4).tolist(),
            "best_silent_score": float((source.sum() + (hops < 0).sum()) / len(hops) + shares.max()),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--tasks", nargs="+", default=["spread", "majority", "majority_moving", "hops"])
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "arena_controllers.json")
    args = parser.parse_args()
    results = {}
    for task in args.tasks:
        results[task] = {}
        for controller in thymio_swarm_env.TASKS[task].controllers:
            t0 = time.process_time()
            r = results[task][controller] = evaluate(task, controller, args.episodes)
            print(f"{task:16s} {controller:11s} solved at end {r['solved_at_end']:.3f}  ever {r['solved_ever']:.3f}  "
                  f"reward/agent/step {r['reward_per_agent_step']:.3f}  "
                  + " ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()
                             if k.endswith("cm") or k == "hops_at_start")
                  + f"  ({time.process_time() - t0:.1f} s CPU)")
    write_results({"episodes": args.episodes, "seed": 0, "version": thymio_swarm_env.__version__, "results": results}, args.out)


if __name__ == "__main__":
    main()
