"""The expert and the hand-written controllers of both tasks on the same rows, as GIFs and trajectory plots.

    python examples/expert_gif.py --out outputs/expert_gif --seed 0

Writes, per task and controller, ``<task>_<controller>.gif`` and, for "distribute",
``distribute_<controller>_trajectories.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from thymio_swarm_env import TASKS, ControllerPolicy, ThymioRowEnv
from thymio_swarm_env.rendering import plot_trajectories, write_animation
from thymio_swarm_env.rollout import run_episode


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/expert_gif"))
    parser.add_argument("--n-robots", type=int, default=7)
    parser.add_argument("--avg-gap", type=float, default=13.0)
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    for task in ("distribute", "colour"):
        # Each task's controllers come from its table; the counting protocol needs ends that send
        # 1 (docs/controllers.md#counting-protocol), and the omniscient one ignores messages.
        controllers = {name: ControllerPolicy(task, name) for name in TASKS[task].controllers}
        end_message = max(c.controller.end_message or 0 for c in controllers.values())
        env = ThymioRowEnv(task, n_robots=args.n_robots, avg_gap=args.avg_gap, end_message=end_message,
                           terminate_when_solved=True, render_mode="rgb_array", render_rays=True)  # fmt: skip
        # Draw one row and give it to every controller, so that they are compared on the same start.
        env.reset(seed=args.seed)
        row = {"positions": env.state_dict()["positions"][:, 0].tolist()}
        for name, policy in controllers.items():
            episode = run_episode(env, policy, seed=args.seed, options=row, render=True)
            gif = write_animation(episode.frames, args.out / f"{task}_{name}.gif", fps=env.metadata["render_fps"])
            if task == "colour":
                inner_right = (episode.colours[-1] == episode.goal_colours)[1:-1]
                result = f"right colours {int(inner_right.sum())}/{len(inner_right)}"
            else:
                result = f"median |x - goal| {np.median(episode.inner_distances()[-1]):.2f} cm"
            print(f"{task:10s} {name:10s} {episode.steps:2d} steps  {result}  -> {gif}")
            if task == "distribute":
                plot_trajectories(episode.positions, episode.goals, title=f"{task}, {name}",
                                  path=args.out / f"{task}_{name}_trajectories.png")
        env.close()


if __name__ == "__main__":
    main()
