"""A 2-D task's controllers as GIFs: walls, obstacles, LEDs and the message links drawn.

    python examples/arena_gif.py --task hops --controller relay --out docs/hops.gif --seed 0

Runs one episode of the PettingZoo env (`ThymioArenaEnv`) with a controller of the task's table
and writes every frame, reset included, as an animated GIF (`--every` keeps every k-th frame).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from thymio_swarm_env import ControllerPolicy, ThymioArenaEnv
from thymio_swarm_env.rendering import write_animation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="hops")
    parser.add_argument("--controller", default="relay")
    parser.add_argument("--out", type=Path, default=Path("outputs/arena.gif"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=None)
    parser.add_argument("--every", type=int, default=1, help="keep every k-th frame")
    args = parser.parse_args()
    env = ThymioArenaEnv(args.task, render_mode="rgb_array", max_cycles=args.max_cycles)
    policy = ControllerPolicy(args.task, args.controller)
    observations, _ = env.reset(seed=args.seed)
    frames = [env.render()]
    while env.agents:
        observations, *_ = env.step(policy(observations, env))
        if env.num_cycles % args.every == 0 or not env.agents:
            frames.append(env.render())
    print(f"{args.task} / {args.controller}: {env.num_cycles} steps, solved {bool(env.core.solved[0])}; "
          f"wrote {write_animation(frames, args.out, fps=env.metadata['render_fps'] / args.every)}")


if __name__ == "__main__":
    main()
