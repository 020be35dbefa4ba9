"""MAPPO (or IPPO) on task "distribute" with torchrl, on the batched env `make_vec_env`.

Imitation is what the thesis did, but the tasks are also ordinary multi-agent RL environments. This
script trains one policy shared by the inner robots with PPO from each agent's own reward
("progress", the default: the decrease of its distance to its goal in the step, in cm, so an
episode's sum is the initial minus the final distance), with a centralised critic that sees every
agent's observation (MAPPO) or a decentralised one (IPPO, ``--algorithm ippo``).

Each agent observes its 16 readings (prox_values, prox_comm, the two received messages) and sets
its speed; its message stays 0 (this task needs none: the robots sense each other). N = 5 robots,
avg_gap 8, `num_envs` rows stepped together.

    python examples/rl_mappo_distribute.py                        # about 2 minutes on 2 cores
    python examples/rl_mappo_distribute.py --algorithm ippo
    python examples/rl_mappo_distribute.py --backend pettingzoo --num-envs 1   # per-row wrapper, 20x slower

Prints the learning curve (the median final distance on `val_rows` validation rows after each
`eval_every` iterations), saves it as ``<out>/rl_mappo_distribute.png`` with the numbers in
``rl_mappo_distribute.json``, and ends with the median final distance over `eval_rows` evaluation
rows drawn from `eval_seed` (apart from the training and validation seeds; nothing is tuned on them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

import thymio_swarm_env
from imitation.experiments.rl_baseline import PPOConfig, make_mappo, train_mappo


@dataclass
class Args:
    algorithm: str = "mappo"
    """"mappo" (centralised critic) or "ippo" (each agent's critic sees its own observation)"""
    seed: int = 0
    """seeds the training rows, the networks and the sampling"""
    backend: str = "vec"
    """"vec": make_vec_env; "pettingzoo": make_torchrl_env, the per-row wrapper (num_envs of them in a SerialEnv)"""
    num_envs: int = PPOConfig.num_envs
    """rows stepped together"""
    frames_per_batch: int = PPOConfig.frames_per_batch
    """row-steps collected per iteration"""
    iterations: int = 150
    """collect-and-train iterations"""
    epochs: int = PPOConfig.epochs
    """PPO epochs over each batch"""
    minibatch_size: int = PPOConfig.minibatch_size
    lr: float = PPOConfig.lr
    """Adam's learning rate, annealed linearly to 0 over the iterations"""
    gamma: float = PPOConfig.gamma
    lmbda: float = PPOConfig.lmbda
    entropy_coeff: float = PPOConfig.entropy_coeff
    eval_every: int = 5
    """iterations between two points of the learning curve"""
    val_rows: int = 100
    val_seed: int = 20_000
    """seed of the validation rows, the ones to tune on"""
    eval_rows: int = 200
    eval_seed: int = 10_000
    """seed of the final evaluation rows, never tuned on"""
    out: str = "rl_runs"
    """folder for the plot and the JSON of the learning curve"""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


args = parse_args()
if args.algorithm not in ("mappo", "ippo"):
    raise SystemExit(f"--algorithm must be 'mappo' or 'ippo', got {args.algorithm!r}")
if args.backend not in ("vec", "pettingzoo"):
    raise SystemExit(f"--backend must be 'vec' or 'pettingzoo', got {args.backend!r}")
torch.manual_seed(args.seed)
torch.set_num_threads(1)
GROUP = "thymio"
ENV_KWARGS = {"n_robots": 5, "avg_gap": 8, "max_cycles": 40, "flat_observation": True, "flat_action": True}


def make_env(num_envs: int, seed: int) -> EnvBase:
    """`num_envs` rows of task "distribute", a batch of size (num_envs,)."""
    if args.backend == "vec":
        return thymio_swarm_env.make_vec_env("distribute", num_envs, seed=seed, **ENV_KWARGS)
    if num_envs == 1:
        env = thymio_swarm_env.make_torchrl_env("distribute", **ENV_KWARGS)
    else:
        env = SerialEnv(num_envs, lambda: thymio_swarm_env.make_torchrl_env("distribute", **ENV_KWARGS))
    env.set_seed(seed)
    return env


# The networks, PPO's loss and its training loop are the package's (imitation.experiments.rl_baseline),
# the ones of the MAPPO baselines in the reproduction's report.
try:
    config = PPOConfig.for_task(
        "distribute", args.iterations, num_envs=args.num_envs, frames_per_batch=args.frames_per_batch, epochs=args.epochs,
        minibatch_size=args.minibatch_size, lr=args.lr, gamma=args.gamma, lmbda=args.lmbda,
        entropy_coeff=args.entropy_coeff, centralised_critic=args.algorithm == "mappo", validate_every=args.eval_every,
    )  # fmt: skip
except ValueError as err:
    raise SystemExit(f"rl_mappo_distribute.py: {err}") from None
env = make_env(args.num_envs, args.seed)
n_agents = env.full_action_spec[GROUP, "action"].shape[-2]


mappo = make_mappo(config, n_agents)
policy = mappo.policy


def final_distances(rows: int, seed: int) -> np.ndarray:
    """(rows,) each row's median distance to goal over its agents at the end of its first episode,
    with the policy's mean action."""
    eval_env = make_env(rows, seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = eval_env.rollout(ENV_KWARGS["max_cycles"], policy, break_when_any_done=False)
    eval_env.close()
    done = td["next", "done"].reshape(rows, -1)  # (rows, steps)
    first = done.float().argmax(1)
    distance = td["next", GROUP, "info", "distance_to_goal"].reshape(rows, done.shape[1], -1)
    return distance[torch.arange(rows), first].median(-1).values.numpy()


def episode_stats(batch: TensorDictBase) -> float:
    """Median final distance (cm) of the training episodes that ended in this batch (NaN if none)."""
    done = batch["next", "done"].squeeze(-1)
    distance = batch["next", GROUP, "info", "distance_to_goal"].median(-1).values
    return float(distance[done].median()) if done.any() else float("nan")


def report(point: dict, batch: TensorDictBase) -> None:
    """Add the training episodes' final distance to the learning curve's point and print it."""
    point["train_final_distance"] = episode_stats(batch)
    val = f"  validation {point['validation']:6.3f} cm" if "validation" in point else ""
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} frames  {point['seconds']:6.1f} s  "
          f"training episodes end at {point['train_final_distance']:6.3f} cm{val}", flush=True)  # fmt: skip


# The policy of the last iteration is evaluated, whatever its validation (keep_best=False).
curve = train_mappo(env, mappo, config, validate=lambda: float(np.median(final_distances(args.val_rows, args.val_seed))),
                    keep_best=False, on_iteration=report)  # fmt: skip
env.close()
train_seconds, train_cpu_seconds = (curve[-1]["seconds"], curve[-1]["cpu_seconds"]) if curve else (0.0, 0.0)

final = final_distances(args.eval_rows, args.eval_seed)
frames = args.frames_per_batch * args.iterations
summary = {
    "args": dataclasses.asdict(args),
    "env_kwargs": ENV_KWARGS,
    "version": thymio_swarm_env.__version__,
    "train_seconds": train_seconds,
    "train_cpu_seconds": train_cpu_seconds,
    "frames_per_s": frames / train_seconds,
    "eval_median_final_distance_cm": float(np.median(final)),
    "eval_mean_final_distance_cm": float(np.mean(final)),
    "eval_solved_fraction": float(np.mean(final < 0.1)),
    "curve": curve,
}
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
tmp = out / "rl_mappo_distribute.json.tmp"
tmp.write_text(json.dumps(summary, indent=2))
tmp.replace(out / "rl_mappo_distribute.json")

fig, ax = plt.subplots(figsize=(6, 3.5))
val_points = [p for p in curve if "validation" in p]
ax.plot([p["frames"] for p in curve], [p["train_final_distance"] for p in curve], label="training episodes")
ax.plot([p["frames"] for p in val_points], [p["validation"] for p in val_points], "o-",
        label=f"validation ({args.val_rows} rows)")  # fmt: skip
ax.axhline(0.1, color="grey", ls="--", lw=0.8, label="0.1 cm (goal tolerance)")
ax.set(yscale="log", xlabel="frames (row-steps) of training", ylabel="median final distance (cm)",
       title=f"{args.algorithm.upper()} on distribute, N = 5, gap 8")  # fmt: skip
ax.legend()
fig.tight_layout()
fig.savefig(out / "rl_mappo_distribute.png", dpi=120)
print(f"{frames} frames in {train_seconds:.0f} s ({frames / train_seconds:.0f} frames/s); over {args.eval_rows} "
      f"evaluation rows the median final distance is {np.median(final):.3f} cm, {np.mean(final < 0.1):.0%} "
      f"of them within 0.1 cm; wrote {out / 'rl_mappo_distribute.png'}")  # fmt: skip
