"""The tasks work with torchrl (PettingZooWrapper, check_env_specs, Collector) and SuperSuit's vector envs."""

from __future__ import annotations

import numpy as np
import pytest
import supersuit as ss
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from thymio_swarm_env import ColourEnv, DistributeEnv, ManualColour, OmniscientDistribute
from thymio_swarm_env.envs.torchrl import TorchRLPolicy, make_torchrl_env


@pytest.mark.parametrize(
    ("task", "kwargs"),
    [
        ("distribute", {}),
        ("distribute", {"n_robots": (5, 8), "avg_gap": (5, 24)}),
        ("distribute", {"flat_observation": True, "flat_action": True}),
        ("colour", {"n_robots": (5, 10), "end_message": 1}),
    ],
)
def test_torchrl_specs(task: str, kwargs: dict) -> None:
    env = make_torchrl_env(task, **kwargs)
    env.set_seed(0)
    check_env_specs(env)
    assert env.group_map == {"thymio": env._env.possible_agents}


@pytest.mark.parametrize(
    ("task", "kwargs"),
    [
        ("distribute", {"n_robots": (5, 8), "avg_gap": (5, 24)}),
        ("distribute", {"flat_observation": True, "flat_action": True}),
        ("colour", {"n_robots": (5, 10), "end_message": 1, "terminate_when_solved": True}),
    ],
)
def test_batched_step_gives_what_torchrls_own_step_gives(task: str, kwargs: dict) -> None:
    fast = make_torchrl_env(task, **kwargs)
    # The reference steps with torchrl's PettingZooWrapper._step, one agent at a time.
    reference = make_torchrl_env(task, batched_step=False, **kwargs)
    policy = OmniscientDistribute() if task == "distribute" else ManualColour()
    out = []
    for env in (fast, reference):
        env.set_seed(5)
        out.append(env.rollout(60, policy=TorchRLPolicy(policy, env), break_when_any_done=False))
    assert out[0]["next", "done"].sum() >= 2
    assert (out[0] == out[1]).all()


def test_torchrl_rollout_with_the_omniscient_policy_reaches_the_goals() -> None:
    env = make_torchrl_env("distribute", n_robots=6, avg_gap=13)
    env.set_seed(3)
    rollout = env.rollout(40, policy=TorchRLPolicy(OmniscientDistribute(), env))
    assert rollout["next", "done"][-1].item()
    assert rollout["next", "thymio", "info", "distance_to_goal"][-1].max() <= 0.1
    assert rollout["next", "state"].shape[-1] == env._env.state_space.shape[0]


def test_torchrl_masks_absent_agents_of_a_short_row() -> None:
    env = make_torchrl_env("colour", n_robots=(5, 8), end_message=1)
    policy = TorchRLPolicy(ManualColour(), env)
    for seed in range(4):
        env.set_seed(seed)
        rollout = env.rollout(40, policy=policy)
        n_agents = env._env.n_robots - 2
        mask = rollout["thymio", "mask"][0]
        assert mask.sum().item() == n_agents and mask[:n_agents].all()
        assert rollout["next", "done"][-1].item()
        # All right colours at the end, one reward per present agent.
        assert rollout["next", "thymio", "reward"][-1].sum().item() == n_agents


def test_torchrl_collector_with_the_omniscient_policy() -> None:
    env = make_torchrl_env("distribute", n_robots=5, avg_gap=8)
    env.set_seed(1)
    collector = Collector(env, TorchRLPolicy(OmniscientDistribute(), env), frames_per_batch=30, total_frames=60)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and all(b.shape == torch.Size([30]) for b in batches)
    data = torch.cat(batches)
    done = data["next", "done"].squeeze(-1)
    # Each episode ends solved: every robot within 0.1 cm at its last step, never by truncation.
    assert done.sum() >= 2 and not data["next", "truncated"].any()
    assert data["next", "thymio", "info", "distance_to_goal"][done].max() <= 0.1


@pytest.mark.parametrize("flat", [False, True])
def test_supersuit_vector_env(flat: bool) -> None:
    env = DistributeEnv(flat_observation=flat, flat_action=flat, max_cycles=10)
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    assert vec.num_envs == 6
    if flat:
        assert obs.shape == (6, 16)
        actions = np.tile(np.array([1.0, 0.0], np.float32), (6, 1))
    else:
        assert obs["prox_values"].shape == (6, 7) and obs["messages"].shape == (6, 2)
        actions = {"speed": np.ones((6, 1), np.float32), "message": np.zeros(6, dtype=np.int64)}
    truncated = 0
    for _ in range(10):
        obs, rewards, _, truncations, infos = vec.step(actions)
        truncated += truncations.sum()
    assert rewards.shape == (6,) and truncated == 6
    assert {"position", "goal", "distance_to_goal"} <= set(infos[0])
    vec.close()


def test_supersuit_colour_env() -> None:
    env = ColourEnv(flat_observation=True, flat_action=True)
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="gymnasium")
    vec.reset(seed=0)
    _, rewards, *_ = vec.step(np.array([[1, 0], [1, 0], [0, 0]], np.float32))
    # Goal colours of the inner robots of 5 are blue, blue, red: all right.
    assert rewards.tolist() == [1.0, 1.0, 1.0]
    vec.close()
