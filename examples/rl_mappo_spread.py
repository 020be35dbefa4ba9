"""MAPPO on the 2-D task "spread", from torchrl's parts, on the batched env `make_vec_env`.

Eight robots start in a cluster in a 120 x 120 cm arena and must spread until each is within
10.6 cm of a point of the arena's centroidal Voronoi partition (docs/spread.md). Each agent sees
only its own 29 readings (prox_values, prox_comm, per sensor the payload and intensity heard
strongest, and the payload it sent last) and sets its two wheels and the payload it sends; its reward is the decrease of its distance to its assigned
point in the step (cm). One policy is shared by the agents (decentralised execution); the critic
is centralised (it sees every agent's observation), as in MAPPO.

    python examples/rl_mappo_spread.py                      # about 5 minutes on 2 shared cores
    python examples/rl_mappo_spread.py --iterations 100

It prints the learning curve (the training episodes' mean return per agent), and ends with the
learned policy (its mean action) against the hand-written controller ("repel") and the omniscient
expert on the same `eval_arenas` starts of `eval_seed` (never trained on): the share of episodes
solved, and the mean final distance of a robot to its point. Results go to
``<out>/rl_mappo_spread.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from tensordict.nn.distributions import NormalParamExtractor
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import thymio_swarm_env
from thymio_swarm_env import ArenaControllerPolicy


@dataclass
class Args:
    seed: int = 0
    """seeds the training starts, the networks and the sampling"""
    n_robots: int = 8
    num_envs: int = 64
    """arenas stepped together"""
    steps_per_batch: int = 50
    """steps of every arena collected per iteration"""
    iterations: int = 40
    epochs: int = 4
    minibatch_size: int = 400
    """arena-steps per PPO minibatch"""
    lr: float = 3e-4
    gamma: float = 0.97
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 1e-3
    hidden: int = 128
    eval_arenas: int = 64
    eval_seed: int = 10_000
    out: str = "rl_runs"


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


args = parse_args()
torch.manual_seed(args.seed)
torch.set_num_threads(1)
GROUP = "thymio"
ENV_KWARGS = {"n_robots": args.n_robots, "flat_observation": True, "flat_action": True, "clip_actions": True}
#: Readings are up to 4600, payloads up to 2047: scaled to about [0, 1] for the networks.
OBSERVATION_SCALE = 1 / 4600


def make_env(num_envs: int, seed: int):
    return thymio_swarm_env.make_vec_env("spread", num_envs, seed=seed, **ENV_KWARGS)


env = make_env(args.num_envs, args.seed)
n_agents = env.n_agents
obs_width = env.full_observation_spec[GROUP, "observation"].shape[-1]
action_spec = env.full_action_spec[GROUP, "action"]
act_width = action_spec.shape[-1]


class Scaled(nn.Module):
    """A network that reads raw readings: it scales them first."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.net(observation * OBSERVATION_SCALE)


actor_net = nn.Sequential(
    Scaled(MultiAgentMLP(obs_width, 2 * act_width, n_agents, centralised=False, share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh)),
    NormalParamExtractor(),
)
policy = ProbabilisticActor(
    TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
    in_keys=[(GROUP, "loc"), (GROUP, "scale")],
    out_keys=[(GROUP, "action")],
    distribution_class=TanhNormal,
    # Per action (left, right, message): the message is a payload in 0 ... 2047, which the env rounds down.
    distribution_kwargs={"low": action_spec.space.low[0, 0], "high": action_spec.space.high[0, 0]},
    return_log_prob=True,
)
critic = TensorDictModule(
    Scaled(MultiAgentMLP(obs_width, 1, n_agents, centralised=True, share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh)),
    in_keys=[(GROUP, "observation")],
    out_keys=[(GROUP, "state_value")],
)

frames_per_batch = args.num_envs * args.steps_per_batch
collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * args.iterations,
                      auto_register_policy_transforms=False)
buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(), batch_size=args.minibatch_size)
loss = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=args.clip_epsilon, entropy_coeff=args.entropy_coeff, normalize_advantage=False)
loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "action_log_prob"),
              value=(GROUP, "state_value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))  # fmt: skip
loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
optimiser = torch.optim.Adam(loss.parameters(), args.lr)

curve = []
start = time.time()
for iteration, batch in enumerate(collector):
    with torch.no_grad():
        loss.value_estimator(batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
    buffer.extend(batch.reshape(-1))
    for _ in range(args.epochs):
        for _ in range(frames_per_batch // args.minibatch_size):
            sample = buffer.sample()
            losses = loss(sample)
            total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            optimiser.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optimiser.step()
    for group in optimiser.param_groups:
        group["lr"] = args.lr * (1 - (iteration + 1) / args.iterations)
    collector.update_policy_weights_()
    reward = batch["next", GROUP, "reward"].mean().item()
    done = batch["next", "done"].squeeze(-1)
    solved = batch["next", "terminated"].squeeze(-1)
    point = {"iteration": iteration + 1, "frames": (iteration + 1) * frames_per_batch, "seconds": time.time() - start,
             "reward_per_agent_step": reward, "episodes_ended": int(done.sum()), "episodes_solved": int(solved.sum())}  # fmt: skip
    curve.append(point)
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} arena-steps  {point['seconds']:6.1f} s  reward/agent/step "
          f"{reward:+.3f} cm  episodes ended {point['episodes_ended']:4d}, solved {point['episodes_solved']:4d}", flush=True)  # fmt: skip
collector.shutdown()


def evaluate(act) -> dict:
    """One episode of every evaluation arena under `act` (td -> td): share solved, mean final distance."""
    eval_env = make_env(args.eval_arenas, args.eval_seed)
    core = eval_env.core
    td = eval_env.reset()
    solved = np.zeros(args.eval_arenas, dtype=bool)
    final = np.full(args.eval_arenas, np.nan)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(core.max_cycles):
            td = eval_env.step(act(td))["next"]
            distance = np.hypot(*(core.positions() - core.goals).transpose(2, 0, 1)).mean(axis=1)
            # An arena's episode ends at its first success: its distance then is its final one.
            final = np.where(np.isnan(final) & core.solved, distance, final)
            solved |= core.solved
    final = np.where(np.isnan(final), distance, final)
    return {"solved": float(solved.mean()), "mean_final_distance_cm": float(final.mean())}


results = {"mappo": evaluate(policy)}
for name in ("repel", "omniscient"):
    results[name] = evaluate(ArenaControllerPolicy(make_env(args.eval_arenas, args.eval_seed), name))
summary = {"args": dataclasses.asdict(args), "env_kwargs": ENV_KWARGS, "version": thymio_swarm_env.__version__, "curve": curve, "eval": results}
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
tmp = out / "rl_mappo_spread.json.tmp"
tmp.write_text(json.dumps(summary, indent=2))
tmp.replace(out / "rl_mappo_spread.json")
for name, r in results.items():
    print(f"{name:10s} solved {r['solved']:.0%} of {args.eval_arenas} evaluation arenas, mean final distance {r['mean_final_distance_cm']:.1f} cm")
