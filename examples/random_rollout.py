"""Random actions in both tasks, through PettingZoo's registry: the smallest complete loop.

    python examples/random_rollout.py --task distribute --n-robots 5 --avg-gap 8 --seed 0
"""

from __future__ import annotations

import argparse

import numpy as np
import pettingzoo

import thymio_swarm_env


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=["distribute", "colour"], default="distribute")
    parser.add_argument("--n-robots", type=int, default=5, help="robots in the row, ends included")
    parser.add_argument("--avg-gap", type=float, default=8.0, help="mean free gap between robots (cm)")
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    # Importing thymio_swarm_env registered the tasks: "thymio/distribute-v1", "thymio/colour-v2".
    env_id = thymio_swarm_env.TASKS[args.task].env_name()
    env = pettingzoo.make("parallel", env_id, n_robots=args.n_robots, avg_gap=args.avg_gap)
    observations, infos = env.reset(seed=args.seed)
    for i, agent in enumerate(env.agents):
        env.action_space(agent).seed(args.seed + i)
    print(f"{args.task}: agents {env.agents}")
    print("first observation of", env.agents[0], {k: v.tolist() for k, v in observations[env.agents[0]].items()})

    returns = dict.fromkeys(env.agents, 0.0)
    step = 0
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        observations, rewards, terminations, _, infos = env.step(actions)
        step += 1
        for agent, reward in rewards.items():
            returns[agent] += reward
        distances = [info["distance_to_goal"] for info in infos.values()]
        colours = [info["colour"] for info in infos.values()]
        print(f"step {step:2d}  median |x - goal| {np.median(distances):6.2f} cm  colours {colours}")

    ended = "solved" if any(terminations.values()) else "truncated"
    print(f"episode {ended} after {step} steps; returns", {a: round(r, 2) for a, r in returns.items()})
    env.close()


if __name__ == "__main__":
    main()
