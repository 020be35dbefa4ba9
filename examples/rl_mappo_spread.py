"""MAPPO on the 2-D task "spread", from torchrl's parts, on the batched env `make_vec_env`.

Eight robots start in a cluster in a 120 x 120 cm arena and must spread until they cover it as a
centroidal Voronoi configuration does: each within 4.2 cm of its cell's centroid, the coverage cost
within 5 % of the coverage points' (docs/spread.md). Each agent sees
only its own 29 readings (prox_values, prox_comm, per sensor the payload and intensity heard
strongest, and the payload it sent last) and sets its two wheels and the payload it sends; its
reward is the decrease of its distance to its assigned point in the step (cm). One policy is shared
by the agents (decentralised execution); the critic is centralised (it sees every agent's
observation), as in MAPPO.

This is the method of `imitation.mappo` for the 2-D tasks, written out top to bottom (the
reproduction runs that module; with the same settings both train the same weights, tested):

* Each observation field is divided by its bound (to [0, 1]); the payloads (heard per sensor, and
  its own last one) are one-hot over 0 (nothing heard), the `vocabulary` payloads 1 ... vocabulary
  it may send, and one slot for any other.
* The action: the two wheels from a tanh-squashed Gaussian over +-16.6 cm/s, and the message from a
  categorical over the vocabulary (it sends payload 1 + its choice), independent.
* Episodes run the task's 250 steps, never ended when solved: a spread must stay spread.

    python examples/rl_mappo_spread.py                      # about 2.5 CPU minutes
    python examples/rl_mappo_spread.py --iterations 200

It prints the learning curve, and ends with the learned policy (its most likely action) against the
hand-written controller ("repel") and the omniscient expert on the same `eval_arenas` starts of
`eval_seed` (never trained on), scored by `imitation.arena_evaluation.evaluate` as every 2-D figure is:
the coverage cost (mean distance from a point of the arena to its nearest robot), the share of
arenas solved at the end, and the mean final distance of a robot to its point. Results go to
``<out>/rl_mappo_spread.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import thymio_swarm_env
from imitation.arena_evaluation import controller, evaluate
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S


@dataclass
class Args:
    seed: int = 0
    """seeds the training starts, the networks and the sampling"""
    n_robots: int = 8
    num_envs: int = 64
    """arenas stepped together"""
    steps_per_batch: int = 40
    """steps of every arena collected per iteration"""
    iterations: int = 150
    epochs: int = 4
    minibatch_size: int = 640
    """arena-steps per PPO minibatch"""
    lr: float = 1e-3
    """annealed linearly to 0 over the iterations"""
    gamma: float = 0.95
    lmbda: float = 0.9
    clip_epsilon: float = 0.2
    entropy_coeff: float = 1e-4
    vocabulary: int = 4
    """the payloads an agent may send: 1 ... vocabulary"""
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
ENV_KWARGS = {"n_robots": args.n_robots, "flat_observation": True, "flat_action": True, "clip_actions": True,
              "terminate_when_solved": False}  # fmt: skip

env = thymio_swarm_env.make_vec_env("spread", args.num_envs, seed=args.seed, **ENV_KWARGS)
n_agents = env.n_agents
fields = env.task.observation_fields


class Features(nn.Module):
    """An agent's flat observation as the networks read it: each field / its bound, the payloads one-hot."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out, start = [], 0
        for f in fields:
            part = obs[..., start : start + f.width]
            start += f.width
            if f.name in ("message_payload", "sent"):
                heard = part.long().clamp(0, args.vocabulary + 1)
                out.append(nn.functional.one_hot(heard, args.vocabulary + 2).flatten(-2).float())
            else:
                out.append(part * (1.0 / f.high))
        return torch.cat(out, dim=-1)


width = sum(f.width * (args.vocabulary + 2 if f.name in ("message_payload", "sent") else 1) for f in fields)


class WheelsAndMessage(torch.distributions.Distribution):
    """The wheels (a tanh-squashed Gaussian) and the message's index (a categorical), independent; a
    value is (left, right, index)."""

    arg_constraints: dict = {}  # noqa: RUF012
    has_rsample = False

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, logits: torch.Tensor) -> None:
        self.wheels = TanhNormal(loc, scale, low=-MAX_WHEEL_SPEED_CM_S, high=MAX_WHEEL_SPEED_CM_S)
        self.choice = torch.distributions.Categorical(logits=logits)
        super().__init__(self.choice.batch_shape, torch.Size([3]), validate_args=False)

    def sample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:  # noqa: B008
        with torch.no_grad():
            wheels = self.wheels.sample(sample_shape)
            return torch.cat([wheels, self.choice.sample(sample_shape).unsqueeze(-1).to(wheels.dtype)], dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return self.wheels.log_prob(value[..., :2]) + self.choice.log_prob(value[..., 2].long())

    def entropy(self) -> torch.Tensor:
        # The categorical's exactly, the squashed Gaussian's from one draw.
        return self.choice.entropy() - self.wheels.log_prob(self.wheels.rsample())

    @property
    def deterministic_sample(self) -> torch.Tensor:
        wheels = self.wheels.deterministic_sample
        return torch.cat([wheels, self.choice.probs.argmax(-1, keepdim=True).to(wheels.dtype)], dim=-1)


class Heads(nn.Module):
    """The actor MLP's outputs as the wheels' (loc, scale) and the message's logits."""

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        loc, scale = NormalParamExtractor()(out[..., :4])
        return loc, scale, out[..., 4:]


class ToAction(nn.Module):
    """The env's flat action (left, right, payload) from a sample (left, right, index): payload 1 + index."""

    def forward(self, sample: torch.Tensor) -> torch.Tensor:
        return torch.cat([sample[..., :2], 1 + sample[..., 2:]], dim=-1)


# The actor: one MLP (2 x 64, tanh) shared by the agents, each reading its own features.
mlp = {"depth": 2, "num_cells": 64, "activation_class": nn.Tanh, "share_params": True}
actor_net = nn.Sequential(Features(), MultiAgentMLP(width, 4 + args.vocabulary, n_agents, centralised=False, **mlp), Heads())
heads = [(GROUP, "loc"), (GROUP, "scale"), (GROUP, "logits")]
actor = ProbabilisticActor(TensorDictModule(actor_net, [(GROUP, "observation")], heads), in_keys=heads,
                           out_keys=[(GROUP, "wheels_choice")], distribution_class=WheelsAndMessage, return_log_prob=True)  # fmt: skip
policy = TensorDictSequential(actor, TensorDictModule(ToAction(), [(GROUP, "wheels_choice")], [(GROUP, "action")]))

# The critic sees every agent's features (MAPPO's centralised critic).
critic_net = nn.Sequential(Features(), MultiAgentMLP(width, 1, n_agents, centralised=True, **mlp))
critic = TensorDictModule(critic_net, [(GROUP, "observation")], [(GROUP, "state_value")])

# PPO's clipped objective, with the advantages from GAE; the keys are the env's, under the agent group.
loss_module = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=args.clip_epsilon,
                          entropy_coeff=args.entropy_coeff, normalize_advantage=False)  # fmt: skip
loss_module.set_keys(reward=(GROUP, "reward"), action=(GROUP, "wheels_choice"), value=(GROUP, "state_value"),
                     done=(GROUP, "done"), terminated=(GROUP, "terminated"), sample_log_prob=(GROUP, "wheels_choice_log_prob"))
loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
optimiser = torch.optim.Adam(loss_module.parameters(), lr=args.lr)

# The training loop: collect a batch with the current policy, compute the advantages, run PPO's
# epochs over the batch in minibatches drawn without replacement.
frames_per_batch = args.num_envs * args.steps_per_batch
collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * args.iterations,
                      auto_register_policy_transforms=False)  # fmt: skip
updates = -(-frames_per_batch // args.minibatch_size)
curve = []
start = time.process_time()
for iteration, batch in enumerate(collector):
    for group in optimiser.param_groups:
        group["lr"] = args.lr * (1 - iteration / args.iterations)
    with torch.no_grad():
        loss_module.value_estimator(batch, params=loss_module.critic_network_params, target_params=loss_module.target_critic_network_params)
    buffer = ReplayBuffer(storage=TensorStorage(batch.reshape(-1)), sampler=SamplerWithoutReplacement(), batch_size=args.minibatch_size)
    for _ in range(args.epochs * updates):
        losses = loss_module(buffer.sample())
        (losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]).backward()
        nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
        optimiser.step()
        optimiser.zero_grad()
    collector.update_policy_weights_()
    point = {"iteration": iteration + 1, "frames": (iteration + 1) * frames_per_batch, "cpu_seconds": time.process_time() - start,
             "train_reward": batch["next", GROUP, "reward"].mean().item()}  # fmt: skip
    curve.append(point)
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} arena-steps  {point['cpu_seconds']:6.1f} CPU s  "
          f"reward/agent/step {point['train_reward']:+.4f} cm", flush=True)  # fmt: skip
collector.shutdown()


def learned(eval_env):
    """The learned policy's most likely action on an evaluation env (Dict observations and actions)."""

    def act(td):
        obs = torch.cat([td[GROUP, "observation", f.name] for f in fields], dim=-1)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            sample = actor(TensorDict({GROUP: {"observation": obs}}, batch_size=td.batch_size))[GROUP, "wheels_choice"]
        td[GROUP, "action"] = TensorDict({"left": sample[..., 0], "right": sample[..., 1], "message": 1 + sample[..., 2].long()},
                                         batch_size=sample.shape[:-1])  # fmt: skip
        return td

    return act


results = {}
for name, factory in (("mappo", learned), ("repel", controller("repel")), ("omniscient", controller("omniscient"))):
    summary = evaluate("spread", factory, runs=args.eval_arenas, seed=args.eval_seed).summary()
    results[name] = {"coverage_cm": summary["coverage_cm"], "solved": summary["solved_at_end"], "mean_final_distance_cm": summary["final_distance_cm"]}
summary = {"args": dataclasses.asdict(args), "env_kwargs": ENV_KWARGS, "version": thymio_swarm_env.__version__, "curve": curve, "eval": results}
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
tmp = out / "rl_mappo_spread.json.tmp"
tmp.write_text(json.dumps(summary, indent=2))
tmp.replace(out / "rl_mappo_spread.json")
for name, r in results.items():
    print(f"{name:10s} coverage {r['coverage_cm']:5.1f} cm, solved {r['solved']:.0%} of {args.eval_arenas} evaluation arenas at the end, "
          f"mean final distance {r['mean_final_distance_cm']:.1f} cm")  # fmt: skip
