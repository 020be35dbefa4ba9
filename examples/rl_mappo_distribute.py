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
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import thymio_swarm_env
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S


@dataclass
class Args:
    algorithm: str = "mappo"
    """"mappo" (centralised critic) or "ippo" (each agent's critic sees its own observation)"""
    seed: int = 0
    """seeds the training rows, the networks and the sampling"""
    backend: str = "vec"
    """"vec": make_vec_env; "pettingzoo": make_torchrl_env, the per-row wrapper (num_envs of them in a SerialEnv)"""
    lr: float = 1e-3
    """Adam's learning rate, annealed linearly to 0 over the iterations"""
    num_envs: int = 64
    """rows stepped together"""
    frames_per_batch: int = 2560
    """row-steps collected per iteration"""
    iterations: int = 150
    """collect-and-train iterations"""
    gamma: float = 0.95
    """discount of future rewards"""
    lmbda: float = 0.9
    """GAE's lambda"""
    minibatch_size: int = 640
    """samples per gradient step"""
    epochs: int = 4
    """PPO epochs over each batch"""
    clip_epsilon: float = 0.2
    """PPO's clipping of the probability ratio"""
    entropy_coeff: float = 1e-4
    """weight of the entropy bonus"""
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


if args.frames_per_batch % args.num_envs:
    raise SystemExit(f"--frames-per-batch must be a multiple of --num-envs ({args.num_envs}), got {args.frames_per_batch}")
env = make_env(args.num_envs, args.seed)
n_agents = env.full_action_spec[GROUP, "action"].shape[-2]
obs_size = env.observation_spec[GROUP, "observation"].shape[-1]


class Scale(nn.Module):
    """Readings are in the thousands: bring them near 1 for the networks."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs / 1000.0


class SpeedWithSilence(nn.Module):
    """The env's flat action (speed, message) from the policy's speed: this task needs no message."""

    def forward(self, speed: torch.Tensor) -> torch.Tensor:
        return torch.cat([speed, torch.zeros_like(speed)], dim=-1)


# The actor: one MLP (2 x 64, tanh) shared by the agents, each reading its own observation, gives
# the mean and scale of a Gaussian squashed into the speed range. It is followed by the message 0.
mlp = {"depth": 2, "num_cells": 64, "activation_class": nn.Tanh, "share_params": True}
actor_mlp = MultiAgentMLP(obs_size, 2, n_agents, centralised=False, **mlp)
actor = ProbabilisticActor(
    TensorDictModule(nn.Sequential(Scale(), actor_mlp, NormalParamExtractor()),
                     in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
    in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "speed")], distribution_class=TanhNormal,
    distribution_kwargs={"low": -MAX_WHEEL_SPEED_CM_S, "high": MAX_WHEEL_SPEED_CM_S}, return_log_prob=True,
)  # fmt: skip
policy = TensorDictSequential(actor, TensorDictModule(SpeedWithSilence(), [(GROUP, "speed")], [(GROUP, "action")]))

# The critic: MAPPO's sees every agent's observation (centralised), IPPO's only the agent's own.
critic_mlp = MultiAgentMLP(obs_size, 1, n_agents, centralised=args.algorithm == "mappo", **mlp)
critic = TensorDictModule(nn.Sequential(Scale(), critic_mlp), [(GROUP, "observation")], [(GROUP, "state_value")])

# PPO's clipped objective, with the advantages from GAE; the keys are the env's, under the agent group.
loss_module = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=args.clip_epsilon,
                          entropy_coeff=args.entropy_coeff, normalize_advantage=False)  # fmt: skip
loss_module.set_keys(reward=(GROUP, "reward"), action=(GROUP, "speed"), value=(GROUP, "state_value"),
                     done=(GROUP, "done"), terminated=(GROUP, "terminated"), sample_log_prob=(GROUP, "speed_log_prob"))
loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
optimiser = torch.optim.Adam(loss_module.parameters(), lr=args.lr)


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


def report(point: dict) -> None:
    """Print the learning curve's point."""
    val = f"  validation {point['validation']:6.3f} cm" if "validation" in point else ""
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} frames  {point['seconds']:6.1f} s  "
          f"training episodes end at {point['train_final_distance']:6.3f} cm{val}", flush=True)  # fmt: skip


# The training loop: collect a batch with the current policy, compute its advantages, run PPO's
# epochs over it in minibatches. Only training is timed; the validation rows are scored every
# `eval_every` iterations, and the policy of the last iteration is the one evaluated.
collector = Collector(env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames_per_batch * args.iterations,
                      auto_register_policy_transforms=False)
curve: list[dict] = []
train_seconds = train_cpu_seconds = 0.0
tick, cpu_tick = time.perf_counter(), time.process_time()
for iteration, batch in enumerate(collector):
    for group in optimiser.param_groups:
        group["lr"] = args.lr * (1 - iteration / args.iterations)
    with torch.no_grad():
        loss_module.value_estimator(batch, params=loss_module.critic_network_params,
                                    target_params=loss_module.target_critic_network_params)  # fmt: skip
    samples = batch.reshape(-1)
    for _epoch in range(args.epochs):
        for minibatch in torch.randperm(len(samples)).split(args.minibatch_size):
            losses = loss_module(samples[minibatch])
            loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            optimiser.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
            optimiser.step()
    collector.update_policy_weights_()
    train_seconds += time.perf_counter() - tick
    train_cpu_seconds += time.process_time() - cpu_tick
    point = {"iteration": iteration, "frames": (iteration + 1) * args.frames_per_batch, "seconds": train_seconds,
             "cpu_seconds": train_cpu_seconds, "train_final_distance": episode_stats(batch)}  # fmt: skip
    if (iteration + 1) % args.eval_every == 0 or iteration + 1 == args.iterations:
        point["validation"] = float(np.median(final_distances(args.val_rows, args.val_seed)))
    curve.append(point)
    report(point)
    tick, cpu_tick = time.perf_counter(), time.process_time()
collector.shutdown()
env.close()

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
