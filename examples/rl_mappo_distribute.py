"""Reinforcement learning on the same environments: MAPPO (or IPPO) on task "distribute" with torchrl.

Imitation is what the thesis did, but the tasks are ordinary torchrl multi-agent environments: this
script trains a shared policy with PPO from the env's reward (minus each agent's distance to its
goal), with a centralised critic (MAPPO) or a decentralised one (IPPO, ``--ippo``), for a few minutes
on 2 cores. Each agent observes its 16 readings (prox_values, prox_comm, the two messages) and sets
[speed, message].

    python examples/rl_mappo_distribute.py                  # about 3 minutes
    python examples/rl_mappo_distribute.py --ippo --iterations 40
"""

import argparse
import time

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from thymio_swarm_env.torchrl_adapter import make_torchrl_env

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--iterations", type=int, default=20, help="collect-and-train iterations")
parser.add_argument("--frames", type=int, default=2000, help="environment steps per iteration")
parser.add_argument("--ippo", action="store_true", help="decentralised critic (IPPO) instead of MAPPO's")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
torch.manual_seed(args.seed)
torch.set_num_threads(1)

# The environment: 5 robots (3 agents), avg_gap 8, one flat Box observation and action per agent.
env = make_torchrl_env(
    "distribute", n_robots=5, avg_gap=8, max_cycles=40, flat_observation=True, flat_action=True
)
group = "thymio"
env = TransformedEnv(env, RewardSum(in_keys=[(group, "reward")], out_keys=[(group, "episode_reward")]))
env.set_seed(args.seed)
n_agents = env.full_action_spec[group, "action"].shape[0]
obs_size = env.observation_spec[group, "observation"].shape[-1]
act_spec = env.full_action_spec[group, "action"]


class Scale(nn.Module):
    """Readings are in the thousands, payloads up to 2047: bring them near 1 for the networks."""

    def forward(self, x):
        return x / 1000.0


# The policy: one MLP shared by all agents, a tanh-squashed Gaussian scaled to the action bounds.
actor_net = nn.Sequential(
    Scale(),
    MultiAgentMLP(obs_size, 2 * act_spec.shape[-1], n_agents, centralised=False, share_params=True, depth=2, num_cells=64,
                  activation_class=nn.Tanh),
    NormalParamExtractor(),
)  # fmt: skip
policy = ProbabilisticActor(
    TensorDictModule(
        actor_net, in_keys=[(group, "observation")], out_keys=[(group, "loc"), (group, "scale")]
    ),
    spec=act_spec,
    in_keys=[(group, "loc"), (group, "scale")],
    out_keys=[(group, "action")],
    distribution_class=TanhNormal,
    distribution_kwargs={"low": act_spec.space.low, "high": act_spec.space.high},
    return_log_prob=True,
)

# The critic: MAPPO's sees every agent's observation, IPPO's only its own.
critic_net = nn.Sequential(
    Scale(),
    MultiAgentMLP(obs_size, 1, n_agents, centralised=not args.ippo, share_params=True, depth=2, num_cells=64,
                  activation_class=nn.Tanh),
)  # fmt: skip
critic = TensorDictModule(critic_net, in_keys=[(group, "observation")], out_keys=[(group, "state_value")])

collector = Collector(
    env,
    policy,
    frames_per_batch=args.frames,
    total_frames=args.frames * args.iterations,
    auto_register_policy_transforms=False,
)
buffer = ReplayBuffer(
    storage=LazyTensorStorage(args.frames), sampler=SamplerWithoutReplacement(), batch_size=400
)
loss = ClipPPOLoss(
    actor_network=policy,
    critic_network=critic,
    clip_epsilon=0.2,
    entropy_coeff=1e-3,
    normalize_advantage=False,
)
loss.set_keys(reward=(group, "reward"), action=(group, "action"), value=(group, "state_value"),
              done=(group, "done"), terminated=(group, "terminated"))  # fmt: skip
loss.make_value_estimator(ValueEstimators.GAE, gamma=0.95, lmbda=0.9)
optimiser = torch.optim.Adam(loss.parameters(), lr=3e-4)

start = time.perf_counter()
for i, batch in enumerate(collector):
    with torch.no_grad():
        loss.value_estimator(
            batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params
        )
    buffer.extend(batch.reshape(-1))
    for _ in range(4):  # PPO epochs over the batch
        for _ in range(args.frames // 400):
            sample = buffer.sample()
            terms = loss(sample)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            optimiser.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optimiser.step()
    collector.update_policy_weights_()
    done = batch["next", group, "done"].squeeze(-1).all(-1)
    episode_reward = batch["next", group, "episode_reward"].mean(-2).squeeze(-1)[done]
    distance = batch["next", group, "info", "distance_to_goal"].mean(-1)[done]
    if len(episode_reward):
        print(f"iteration {i:3d}  {time.perf_counter() - start:6.1f} s  episode reward {episode_reward.mean():8.2f}  "
              f"final distance {distance.mean():6.2f} cm")  # fmt: skip
collector.shutdown()
