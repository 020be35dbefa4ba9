"""MAPPO on task "colour" with torchrl: the robots learn to communicate from reward alone.

Each inner robot must light blue in the first half of the row and red in the second, and it can
only find out where it stands from the messages its neighbours broadcast. Nothing tells the robots
what to send: one policy shared by the agents picks a colour and a message every step, and PPO
trains it from the env's reward (1 per agent and step while its colour is right, else 0), with a
centralised critic that sees every agent's observation (MAPPO).

Choices of this example (docs/rl.md):

* The message is restricted to a vocabulary of `vocabulary` payloads 0 ... vocabulary - 1 (the env
  accepts 0 ... 2047); colour and message form one categorical action of 2 x vocabulary values.
* The policy sees the two received payloads one-hot (payloads outside the vocabulary, like a large
  `end_message`, fall in one extra slot) and the proximity and communication readings / 1000.
* Each agent is trained on its row's team reward, the mean of its agents' rewards (``--reward
  own``: its own). A message helps the neighbour that hears it, not the sender: with its own
  reward alone nothing teaches a robot what to say.
* The policy is memoryless (an MLP): what a robot shows and sends depends on what it receives
  now, as in the hand-written counting protocol, which needs no memory either.
* Episodes run the full 40 steps (``terminate_when_solved=False``): random colours solve a row of
  3 agents by chance one step in eight, and a row must stay right, not be right once.

    python examples/rl_mappo_colour.py                       # N = 5, about 2 minutes on 2 cores
    python examples/rl_mappo_colour.py --n-robots 7 --iterations 150

Prints the learning curve (the fraction of wrong colours at the last step on `val_rows` validation
rows), saves it as ``<out>/rl_mappo_colour.png`` (numbers in ``rl_mappo_colour.json``) and ends
with the fraction of wrong colours at the end of the episode over `eval_rows` evaluation rows
(seed `eval_seed`, never tuned on), next to the same policy with the payloads it receives blanked
(how much it owes to communication), uniformly random colours and the hand-written counting
protocol (`counting_protocol`, ends sending 1), on the same rows.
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
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import thymio_swarm_env
from thymio_swarm_env.sim.robot import MAX_PAYLOAD
from thymio_swarm_env.tasks.colour import counting_protocol


@dataclass
class Args:
    n_robots: int = 5
    """robots per row, ends included"""
    vocabulary: int = 4
    """payloads 0 ... vocabulary - 1 the agents may send"""
    reward: str = "team"
    """what each agent is trained on: "team", the mean reward of its row's agents, or "own", its own"""
    end_message: int = 0
    """payload of the two ends (the env's default, as the thesis's learned controllers had it)"""
    seed: int = 0
    """seeds the training rows, the networks and the sampling"""
    lr: float = 1e-3
    """Adam's learning rate, annealed linearly to 0 over the iterations"""
    num_envs: int = 64
    """rows stepped together"""
    frames_per_batch: int = 2560
    """row-steps collected per iteration"""
    iterations: int = 60
    """collect-and-train iterations"""
    gamma: float = 0.9
    """discount of future rewards"""
    lmbda: float = 0.9
    """GAE's lambda"""
    minibatch_size: int = 640
    """samples per gradient step"""
    epochs: int = 4
    """PPO epochs over each batch"""
    clip_epsilon: float = 0.2
    """PPO's clipping of the probability ratio"""
    entropy_coeff: float = 1e-2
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
if not 2 <= args.vocabulary <= MAX_PAYLOAD + 1:
    raise SystemExit(f"--vocabulary must be in 2 ... {MAX_PAYLOAD + 1}, got {args.vocabulary}")
if args.frames_per_batch % args.num_envs:
    raise SystemExit(f"--frames-per-batch must be a multiple of --num-envs ({args.num_envs}), got {args.frames_per_batch}")
if args.reward not in ("team", "own"):
    raise SystemExit(f"--reward must be 'team' or 'own', got {args.reward!r}")
torch.manual_seed(args.seed)
torch.set_num_threads(1)
GROUP = "thymio"
MAX_CYCLES = 40
ENV_KWARGS = {"n_robots": args.n_robots, "avg_gap": 8, "max_cycles": MAX_CYCLES, "flat_observation": True,
              "flat_action": True, "terminate_when_solved": False}  # fmt: skip


def make_env(num_envs: int, seed: int, end_message: int = args.end_message) -> EnvBase:
    """`num_envs` rows of task "colour", a batch of size (num_envs,)."""
    return thymio_swarm_env.make_vec_env("colour", num_envs, seed=seed, end_message=end_message, **ENV_KWARGS)


env = make_env(args.num_envs, args.seed)
n_agents = env.full_action_spec[GROUP, "action"].shape[-2]
obs_size = env.observation_spec[GROUP, "observation"].shape[-1]
n_sensors = obs_size - 2  # the flat observation ends with the payloads from behind and from the front


class Features(nn.Module):
    """Readings / 1000, and the two received payloads one-hot (the last slot: outside the vocabulary)."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        payloads = obs[..., n_sensors:].long().clamp(max=args.vocabulary)
        one_hot = nn.functional.one_hot(payloads, args.vocabulary + 1).flatten(-2).float()
        return torch.cat([obs[..., :n_sensors] / 1000.0, one_hot], dim=-1)


class ChoiceToAction(nn.Module):
    """The env's flat action (colour, message) from the index of one choice, colour * vocabulary + message."""

    def forward(self, choice: torch.Tensor) -> torch.Tensor:
        return torch.stack([choice // args.vocabulary, choice % args.vocabulary], dim=-1).float()


# The actor: one MLP (2 x 64, tanh) shared by the agents, each reading its own features, gives the
# logits of a categorical over the 2 x vocabulary (colour, message) choices.
width = n_sensors + 2 * (args.vocabulary + 1)
mlp = {"depth": 2, "num_cells": 64, "activation_class": nn.Tanh, "share_params": True}
actor_mlp = MultiAgentMLP(width, 2 * args.vocabulary, n_agents, centralised=False, **mlp)
logits = TensorDictModule(nn.Sequential(Features(), actor_mlp), [(GROUP, "observation")], [(GROUP, "logits")])
actor = ProbabilisticActor(logits, in_keys=[(GROUP, "logits")], out_keys=[(GROUP, "choice")],
                           distribution_class=torch.distributions.Categorical, return_log_prob=True)  # fmt: skip
policy = TensorDictSequential(actor, TensorDictModule(ChoiceToAction(), [(GROUP, "choice")], [(GROUP, "action")]))

# The critic sees every agent's features (MAPPO's centralised critic).
critic_mlp = MultiAgentMLP(width, 1, n_agents, centralised=True, **mlp)
critic = TensorDictModule(nn.Sequential(Features(), critic_mlp), [(GROUP, "observation")], [(GROUP, "state_value")])

# PPO's clipped objective, with the advantages from GAE; the keys are the env's, under the agent group.
loss_module = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=args.clip_epsilon,
                          entropy_coeff=args.entropy_coeff, normalize_advantage=False)  # fmt: skip
loss_module.set_keys(reward=(GROUP, "reward"), action=(GROUP, "choice"), value=(GROUP, "state_value"),
                     done=(GROUP, "done"), terminated=(GROUP, "terminated"), sample_log_prob=(GROUP, "choice_log_prob"))
loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
optimiser = torch.optim.Adam(loss_module.parameters(), lr=args.lr)


def evaluate(actor_policy, rows: int, seed: int, end_message: int = args.end_message) -> np.ndarray:
    """(agents,) per agent slot, the fraction of `rows` rows in which it shows the wrong colour at the
    end of a whole episode, with the policy's most likely action."""
    eval_env = make_env(rows, seed, end_message)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = eval_env.rollout(MAX_CYCLES, actor_policy, break_when_any_done=False)
    info = td["next", GROUP, "info"][:, -1]
    return (info["colour"] != info["goal_colour"]).float().mean(0).numpy()


def random_colours(td: TensorDictBase) -> TensorDictBase:
    """Uniformly random colours, message 0."""
    shape = td[GROUP, "observation"].shape[:-1]
    td[GROUP, "action"] = torch.stack([torch.randint(0, 2, shape), torch.zeros(shape, dtype=torch.long)], -1).float()
    return td


def blanked(td: TensorDictBase) -> TensorDictBase:
    """The learned policy with the received payloads blanked to 0: what it does without communication."""
    observation = td[GROUP, "observation"]
    td[GROUP, "observation"] = torch.cat([observation[..., :n_sensors], torch.zeros_like(observation[..., n_sensors:])], -1)
    policy(td)
    td[GROUP, "observation"] = observation
    return td


def counting(td: TensorDictBase) -> TensorDictBase:
    """The hand-written counting protocol (tasks/colour.py) on every agent of every row."""
    messages = td[GROUP, "observation"][..., n_sensors:].numpy()
    colours, sent = counting_protocol(messages[..., 0].ravel(), messages[..., 1].ravel(), args.n_robots)
    action = np.stack([colours, sent], -1).reshape(*messages.shape[:-1], 2)
    td[GROUP, "action"] = torch.as_tensor(action, dtype=torch.float32)
    return td


def report(point: dict) -> None:
    """Print the learning curve's point."""
    val = f"  validation: {point['validation']:6.1%} wrong at the end" if "validation" in point else ""
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} frames  {point['seconds']:6.1f} s  "
          f"reward per agent-step {point['train_reward']:5.3f}{val}", flush=True)  # fmt: skip


# The training loop: collect a batch with the current policy, give each agent its row's team reward
# (or keep its own), compute the advantages, run PPO's epochs over the batch in minibatches. Only
# training is timed; the validation rows are scored every `eval_every` iterations, and the policy
# of the last iteration is the one evaluated.
collector = Collector(env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames_per_batch * args.iterations,
                      auto_register_policy_transforms=False)  # fmt: skip
curve: list[dict] = []
train_seconds = train_cpu_seconds = 0.0
tick, cpu_tick = time.perf_counter(), time.process_time()
for iteration, batch in enumerate(collector):
    for group in optimiser.param_groups:
        group["lr"] = args.lr * (1 - iteration / args.iterations)
    if args.reward == "team":
        reward = batch["next", GROUP, "reward"]
        batch["next", GROUP, "reward"] = reward.mean(-2, keepdim=True).expand_as(reward).clone()
    with torch.no_grad():
        loss_module.value_estimator(batch, params=loss_module.critic_network_params,
                                    target_params=loss_module.target_critic_network_params)  # fmt: skip
    samples = batch.reshape(-1)
    for _epoch in range(args.epochs):
        for minibatch in samples[torch.randperm(len(samples))].split(args.minibatch_size):
            losses = loss_module(minibatch)
            (losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]).backward()
            nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
            optimiser.step()
            optimiser.zero_grad()
    collector.update_policy_weights_()
    train_seconds += time.perf_counter() - tick
    train_cpu_seconds += time.process_time() - cpu_tick
    point = {"iteration": iteration, "frames": (iteration + 1) * args.frames_per_batch, "seconds": train_seconds,
             "cpu_seconds": train_cpu_seconds, "train_reward": float(batch["next", GROUP, "reward"].mean())}  # fmt: skip
    if (iteration + 1) % args.eval_every == 0 or iteration + 1 == args.iterations:
        point["validation"] = float(evaluate(policy, args.val_rows, args.val_seed).mean())
    curve.append(point)
    report(point)
    tick, cpu_tick = time.perf_counter(), time.process_time()
collector.shutdown()
env.close()

per_slot = {
    "learned": evaluate(policy, args.eval_rows, args.eval_seed),
    "learned, payloads received blanked": evaluate(blanked, args.eval_rows, args.eval_seed),
    "random colours": evaluate(random_colours, args.eval_rows, args.eval_seed),
    "counting protocol (ends send 1)": evaluate(counting, args.eval_rows, args.eval_seed, end_message=1),
}
results = {k: float(v.mean()) for k, v in per_slot.items()}
frames = args.frames_per_batch * args.iterations
summary = {
    "args": dataclasses.asdict(args),
    "env_kwargs": ENV_KWARGS,
    "version": thymio_swarm_env.__version__,
    "train_seconds": train_seconds,
    "train_cpu_seconds": train_cpu_seconds,
    "frames_per_s": frames / train_seconds,
    "eval_wrong_fraction": results,
    "eval_wrong_fraction_per_agent": {k: v.tolist() for k, v in per_slot.items()},
    "curve": curve,
}
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
tmp = out / "rl_mappo_colour.json.tmp"
tmp.write_text(json.dumps(summary, indent=2))
tmp.replace(out / "rl_mappo_colour.json")

fig, ax = plt.subplots(figsize=(6, 3.5))
val_points = [p for p in curve if "validation" in p]
ax.plot([p["frames"] for p in val_points], [100 * p["validation"] for p in val_points], "o-",
        label=f"learned, validation ({args.val_rows} rows)")  # fmt: skip
ax.axhline(100 * results["random colours"], color="grey", ls="--", lw=0.8, label="random colours")
ax.axhline(100 * results["counting protocol (ends send 1)"], color="k", ls=":", lw=0.8, label="counting protocol")
ax.set(xlabel="frames (row-steps) of training", ylabel="wrong colours at the end (%)", ylim=(-2, 60),
       title=f"MAPPO on colour, N = {args.n_robots}, vocabulary {args.vocabulary}")  # fmt: skip
ax.legend()
fig.tight_layout()
fig.savefig(out / "rl_mappo_colour.png", dpi=120)
print(f"{frames} frames in {train_seconds:.0f} s; wrong colours at the end of the episode over {args.eval_rows} "
      "evaluation rows: " + ", ".join(f"{k} {v:.1%}" for k, v in results.items()))  # fmt: skip
print("learned, wrong per agent (thymio_1 ...): " + " ".join(f"{v:.1%}" for v in per_slot["learned"])
      + f"; wrote {out / 'rl_mappo_colour.png'}")  # fmt: skip
