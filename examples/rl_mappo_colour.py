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
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

import thymio_swarm_env
from imitation.experiments.rl_baseline import PPOConfig, make_mappo, train_mappo
from thymio_swarm_env.tasks.colour import counting_protocol


@dataclass
class Args:
    n_robots: int = 5
    """robots per row, ends included"""
    vocabulary: int = PPOConfig.vocabulary
    """payloads 0 ... vocabulary - 1 the agents may send"""
    reward: str = "team"
    """what each agent is trained on: "team", the mean reward of its row's agents, or "own", its own"""
    end_message: int = 0
    """payload of the two ends (the env's default, as the thesis's learned controllers had it)"""
    seed: int = 0
    """seeds the training rows, the networks and the sampling"""
    num_envs: int = PPOConfig.num_envs
    """rows stepped together"""
    frames_per_batch: int = PPOConfig.frames_per_batch
    """row-steps collected per iteration"""
    iterations: int = 60
    """collect-and-train iterations"""
    epochs: int = PPOConfig.epochs
    """PPO epochs over each batch"""
    minibatch_size: int = PPOConfig.minibatch_size
    lr: float = PPOConfig.lr
    """Adam's learning rate, annealed linearly to 0 over the iterations"""
    gamma: float = 0.9
    lmbda: float = PPOConfig.lmbda
    entropy_coeff: float = 1e-2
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
if not 2 <= args.vocabulary <= 2048:
    raise SystemExit(f"--vocabulary must be in 2 ... 2048, got {args.vocabulary}")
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


# The networks, PPO's loss and its training loop are the package's (imitation.experiments.rl_baseline),
# the ones of the MAPPO baselines in the reproduction's report.
try:
    config = PPOConfig.for_task(
        "colour", args.iterations, num_envs=args.num_envs, frames_per_batch=args.frames_per_batch, epochs=args.epochs,
        minibatch_size=args.minibatch_size, lr=args.lr, gamma=args.gamma, lmbda=args.lmbda,
        entropy_coeff=args.entropy_coeff, vocabulary=args.vocabulary, team_reward=args.reward == "team",
        validate_every=args.eval_every,
    )  # fmt: skip
except ValueError as err:
    raise SystemExit(f"rl_mappo_colour.py: {err}") from None
env = make_env(args.num_envs, args.seed)
n_agents = env.full_action_spec[GROUP, "action"].shape[-2]
obs_size = env.observation_spec[GROUP, "observation"].shape[-1]
n_sensors = obs_size - 2  # the flat observation ends with the payloads from behind and from the front

mappo = make_mappo(config, n_agents)
policy = mappo.policy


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


def report(point: dict, batch: TensorDictBase) -> None:
    """Print the learning curve's point."""
    val = f"  validation: {point['validation']:6.1%} wrong at the end" if "validation" in point else ""
    print(f"iteration {point['iteration']:3d}  {point['frames']:7d} frames  {point['seconds']:6.1f} s  "
          f"reward per agent-step {point['train_reward']:5.3f}{val}", flush=True)  # fmt: skip


# The policy of the last iteration is evaluated, whatever its validation (keep_best=False).
curve = train_mappo(env, mappo, config, validate=lambda: float(evaluate(policy, args.val_rows, args.val_seed).mean()),
                    keep_best=False, on_iteration=report)  # fmt: skip
env.close()
train_seconds, train_cpu_seconds = (curve[-1]["seconds"], curve[-1]["cpu_seconds"]) if curve else (0.0, 0.0)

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
