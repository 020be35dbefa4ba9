"""The distribute task in torchrl: the vector env's specs, a random rollout, the expert, a
Collector, and a partial reset.

    python examples/torchrl_rollout.py --num-envs 4 --n-robots 5 --avg-gap 8 --seed 0
"""

from __future__ import annotations

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from thymio_swarm_env import VecControllerPolicy, make_vec_env


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=4, help="rows stepped together")
    parser.add_argument("--n-robots", type=int, default=5)
    parser.add_argument("--avg-gap", type=float, default=8.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=200, help="frames for the Collector")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    env = make_vec_env("distribute", args.num_envs, seed=args.seed, n_robots=args.n_robots, avg_gap=args.avg_gap)
    check_env_specs(env)
    print("action spec:", env.full_action_spec["thymio", "action"])

    # A random rollout: samples from the action spec; a row that ends starts its next episode.
    random = env.rollout(40, break_when_any_done=False)
    print("random rollout:", tuple(random.batch_size), "(rows, steps); final distances of row 0",
          random["next", "thymio", "info", "distance_to_goal"][0, -1].tolist())

    # The omniscient expert of the task's controller table, over all rows at once.
    expert = VecControllerPolicy(env, "omniscient")
    rollout = env.rollout(40, policy=expert)
    print("expert rollout:", tuple(rollout.batch_size), "(rows, steps); final distances of row 0",
          rollout["next", "thymio", "info", "distance_to_goal"][0, -1].tolist())

    # A Collector, as a training loop would use it.
    collector = Collector(env, expert, frames_per_batch=50 * args.num_envs, total_frames=args.frames * args.num_envs)
    for i, batch in enumerate(collector):
        episodes = int(batch["next", "done"].sum())
        reward = batch["next", "thymio", "reward"].sum().item()
        print(f"batch {i}: {batch.numel()} frames, {episodes} episodes ended, summed reward {reward:.1f} cm")
    collector.shutdown()

    # A partial reset: row 0 starts its next episode, the others go on.
    td = env.reset()
    td["_reset"] = torch.zeros(args.num_envs, dtype=torch.bool)
    td["_reset"][0] = True
    td = env.reset(td)
    print("partial reset: row 0 starts its next run, the others keep theirs")


if __name__ == "__main__":
    main()
