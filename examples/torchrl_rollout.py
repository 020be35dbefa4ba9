"""The distribute task in torchrl: the wrapped env's specs, a rollout with the expert, and a Collector.

    python examples/torchrl_rollout.py --n-robots 5 --avg-gap 8 --seed 0
"""

from __future__ import annotations

import argparse

from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from thymio_swarm_env import OmniscientDistribute
from thymio_swarm_env.torchrl_adapter import TorchRLPolicy, make_torchrl_env


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-robots", type=int, default=5)
    parser.add_argument("--avg-gap", type=float, default=8.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=200, help="frames for the Collector")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    env = make_torchrl_env("distribute", n_robots=args.n_robots, avg_gap=args.avg_gap)
    env.set_seed(args.seed)
    check_env_specs(env)
    print("action spec:", env.full_action_spec["thymio", "action"])

    # A random rollout: the wrapper samples from the action spec.
    random = env.rollout(40)
    print("random rollout:", random.batch_size, "steps; final distances",
          random["next", "thymio", "info", "distance_to_goal"][-1].tolist())

    # The omniscient expert as a torchrl policy.
    expert = TorchRLPolicy(OmniscientDistribute(), env)
    rollout = env.rollout(40, policy=expert)
    print("expert rollout:", rollout.batch_size, "steps; final distances",
          rollout["next", "thymio", "info", "distance_to_goal"][-1].tolist())

    # A Collector, as a training loop would use it (single env: the expert reads its state).
    collector = Collector(env, expert, frames_per_batch=50, total_frames=args.frames)
    for i, batch in enumerate(collector):
        episodes = int(batch["next", "done"].sum())
        reward = batch["next", "thymio", "reward"].sum().item()
        print(f"batch {i}: {batch.batch_size[0]} frames, {episodes} episodes ended, summed reward {reward:.1f} cm")
    collector.shutdown()


if __name__ == "__main__":
    main()
