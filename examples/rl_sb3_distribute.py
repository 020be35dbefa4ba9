"""The classic PettingZoo recipe: SuperSuit + Stable-Baselines3 PPO with one policy shared by all agents.

Task "distribute" (N = 5, avg_gap 8). SuperSuit turns the parallel env into a vector env with one
slot per agent (``pettingzoo_env_to_vec_env_v1``) and stacks copies of it (``concat_vec_envs_v1``);
SB3's PPO then trains a single MLP on every agent's experience (parameter sharing), from each
agent's own reward ("progress": the decrease of its distance to its goal in the step, in cm).

What it needs, and why (see docs/rl.md):

* ``flat_observation=True`` and ``flat_action=True``: SB3's ``MlpPolicy`` takes a Box observation
  and a Box action. The action is (speed in cm/s, message); SB3 clips the Gaussian sample to the
  Box before stepping. The message does nothing in this task (the robots sense each other).
* No ``PPO(seed=...)``: SuperSuit's ``ConcatVecEnv`` has no ``seed()``, which SB3 calls. Seed the
  vector env through its own ``reset(seed=...)`` (copy i draws from seed + i) and torch, numpy and
  the action space through ``set_random_seed``, as below: two runs with the same seed then train
  the same weights.
* ``VecNormalize`` scales the observations (readings in the thousands) for the network; the
  evaluation reuses its statistics.

    python examples/rl_sb3_distribute.py                     # about 2 to 3 minutes on 2 cores
    python examples/rl_sb3_distribute.py --total-timesteps 20000 --eval-rows 20

Prints the training progress and the median final distance over the evaluation rows (drawn from
`eval_seed`, never trained on).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import pettingzoo
import supersuit as ss
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import thymio_swarm_env  # noqa: F401 (registers the tasks with PettingZoo)


@dataclass
class Args:
    seed: int = 0
    """seeds the rows, the network and PPO's sampling"""
    total_timesteps: int = 300_000
    """agent-steps of training (3 agents per row: a third as many env steps)"""
    copies: int = 8
    """copies of the env in SuperSuit's ConcatVecEnv (8 rows x 3 agents = 24 vector slots)"""
    n_steps: int = 128
    """steps per slot and PPO update"""
    eval_rows: int = 200
    """rows of the evaluation"""
    eval_seed: int = 10_000
    """seed of the evaluation rows, apart from every training seed"""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


args = parse_args()
torch.set_num_threads(1)
ENV_KWARGS = {"n_robots": 5, "avg_gap": 8, "flat_observation": True, "flat_action": True}

# The vector env: one slot per agent, `copies` rows side by side, in this process (num_cpus=0).
env = pettingzoo.make("parallel", "thymio/distribute-v1", **ENV_KWARGS)
vec = ss.pettingzoo_env_to_vec_env_v1(env)
vec = ss.concat_vec_envs_v1(vec, args.copies, num_cpus=0, base_class="stable_baselines3")
# The seeding workaround: reset the ConcatVecEnv (wrapped in SuperSuit's SB3 adapter) with the seed;
# SB3's own unseeded reset at the start of learn() then goes on from those generators.
vec.venv.reset(seed=args.seed)
set_random_seed(args.seed)
vec.action_space.seed(args.seed)
vec = VecNormalize(VecMonitor(vec), norm_obs=True, norm_reward=False)

model = PPO(
    "MlpPolicy",
    vec,
    n_steps=args.n_steps,
    batch_size=256,
    n_epochs=10,
    learning_rate=3e-4,
    gamma=0.95,
    gae_lambda=0.9,
    policy_kwargs={"log_std_init": 1.5, "net_arch": [64, 64]},
    verbose=0,
)
start = time.perf_counter()
rollout_steps = args.n_steps * vec.num_envs
for done_steps in range(0, args.total_timesteps, 10 * rollout_steps):
    model.learn(min(10 * rollout_steps, args.total_timesteps - done_steps), reset_num_timesteps=False)
    returns = [e["r"] for e in model.ep_info_buffer] if model.ep_info_buffer else [float("nan")]
    print(f"{model.num_timesteps:8d} agent-steps  {time.perf_counter() - start:6.1f} s  "
          f"episode reward {np.mean(returns):6.2f}")  # fmt: skip
train_seconds = time.perf_counter() - start

# Evaluation: `eval_rows` rows of a fresh env seeded `eval_seed`, the policy's mean action.
vec.training = False
env = pettingzoo.make("parallel", "thymio/distribute-v1", **ENV_KWARGS)
final = []
for row in range(args.eval_rows):
    observations, infos = env.reset(seed=args.eval_seed if row == 0 else None)
    while env.agents:
        agents = env.agents
        obs = vec.normalize_obs(np.stack([observations[a] for a in agents]))
        actions, _ = model.predict(obs, deterministic=True)
        low, high = env.action_space(agents[0]).low, env.action_space(agents[0]).high
        observations, _, _, _, infos = env.step(dict(zip(agents, np.clip(actions, low, high))))
    final.append(np.median([info["distance_to_goal"] for info in infos.values()]))
print(f"trained {args.total_timesteps} agent-steps in {train_seconds:.0f} s; over {args.eval_rows} evaluation rows "
      f"the median final distance is {np.median(final):.3f} cm (mean {np.mean(final):.3f} cm)")  # fmt: skip
