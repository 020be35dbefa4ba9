"""A third task written in this one file, as docs/tasks.md ("Writing a task") shows: with no edit
anywhere else, registering it gives a PettingZoo env, a vector env, its controller on both, and
rendering.

Task "count": the robots stand still; each inner robot must broadcast its own index in the row,
which it can only learn from the message of the robot behind it (the end at index 0 sends 0).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pettingzoo
import pytest
import torch
from pettingzoo.test import parallel_api_test
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import thymio_swarm_env
from thymio_swarm_env import ControllerPolicy, Task, ThymioRowEnv, VecControllerPolicy, make_vec_env
from thymio_swarm_env.rollout import run_episode
from thymio_swarm_env.sim.robot import MAX_PAYLOAD
from thymio_swarm_env.tasks.core import MESSAGE_FIELD, ROW_OBSERVATION, RowsCore
from thymio_swarm_env.tasks.task import Controller


def _relay(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Send what the robot behind sent, plus one."""
    return {"message": np.minimum(inputs["messages"][:, 0].astype(np.int64) + 1, MAX_PAYLOAD)}


class Count(Task):
    """Each inner robot broadcasts its index in the row.

    | key       | space            | meaning                                |
    |-----------|------------------|----------------------------------------|
    | `message` | `Discrete(2048)` | the payload broadcast in this step     |

    Observation: `messages` (2,), the payloads from behind and from the front. Reward: 1 per agent
    and step whose broadcast is its index. Solved when every agent's is.
    """

    name = "count"
    version = 0
    action_fields = (MESSAGE_FIELD,)
    observation_fields = (ROW_OBSERVATION[2],)
    controllers: Mapping[str, Controller] = {"relay": Controller(_relay, ("messages",), end_message=0, doc="the message from behind plus one")}
    reward_range = (0.0, 1.0)

    def apply(self, core: RowsCore, values: np.ndarray) -> None:
        core.world.motor_targets[core.agent_robots] = 0.0
        core.world.comm_tx[core.agent_robots] = values[:, 0].astype(np.int64)

    def _right(self, core: RowsCore) -> np.ndarray:
        return core.inner & (core.world.comm_tx[core.flat] == np.arange(core.n_max))

    def rewards(self, core: RowsCore, before: np.ndarray) -> np.ndarray:
        return self._right(core).astype(np.float64)

    def solved(self, core: RowsCore) -> np.ndarray:
        return ~np.any(core.inner & ~self._right(core), axis=1)


thymio_swarm_env.register(Count)


# ---------------------------------------------------------------------------------------- the proof
@pytest.mark.filterwarnings("ignore:Observation is not a NumPy array", "ignore:.*state space value is.*infinity",
                            "ignore:No agents present but not all possible_agents")  # fmt: skip
@pytest.mark.parametrize("kwargs", [{}, {"n_robots": (4, 7), "flat_observation": True, "flat_action": True}])
def test_the_registered_task_is_a_pettingzoo_env(kwargs: dict) -> None:
    env = pettingzoo.make("parallel", "thymio/count-v0", **kwargs)
    assert isinstance(env.unwrapped, ThymioRowEnv) and env.unwrapped.metadata["name"] == "thymio_count_v0"
    parallel_api_test(env, num_cycles=50)
    space = env.observation_space(env.possible_agents[0])
    assert space.shape == (2,) if kwargs else set(space.keys()) == {"messages"}


@pytest.mark.parametrize("kwargs", [{}, {"n_robots": (4, 7)}, {"flat_observation": True, "flat_action": True}])
def test_the_registered_task_is_a_vector_env(kwargs: dict) -> None:
    env = make_vec_env("count", 3, seed=0, **kwargs)
    check_env_specs(env)
    action = env.full_action_spec["thymio", "action"]
    if kwargs.get("flat_action"):
        assert action.shape == (3, env.n_agents, 1)
    else:
        assert set(action.keys()) == {"message"} and action["message"].shape == (3, env.n_agents)


def test_row_0_of_the_vector_env_is_the_pettingzoo_env_at_every_step() -> None:
    pz = ThymioRowEnv("count", n_robots=(4, 7), max_cycles=6)
    vec = make_vec_env("count", 1, seed=3, n_robots=(4, 7), max_cycles=6)
    rng = np.random.default_rng(0)
    observations, _ = pz.reset(seed=3)
    td = vec.reset()
    for _ in range(20):
        k = len(pz.agents)
        messages = rng.integers(0, 5, vec.n_agents)
        td["thymio", "action"] = TensorDict({"message": torch.as_tensor(messages[None])}, batch_size=(1, vec.n_agents))
        observations, rewards, *_ = pz.step(pz.make_actions(message=messages[:k]))
        stepped, td = vec.step_and_maybe_reset(td)
        nxt = stepped["next"]
        np.testing.assert_array_equal(nxt["thymio", "reward"][0, :k, 0].numpy(), np.float32(list(rewards.values())))
        expected = np.stack([o["messages"] for o in observations.values()])
        np.testing.assert_array_equal(nxt["thymio", "observation", "messages"][0, :k].numpy(), expected)
        np.testing.assert_array_equal(nxt["state"][0].numpy(), pz.state())
        if not pz.agents:
            observations, _ = pz.reset()


@pytest.mark.parametrize("n", [4, 6, 9])
def test_its_controller_solves_it_in_both_views(n: int) -> None:
    # The count travels one robot per step from the end at index 0: N - 2 steps.
    episode = run_episode(ThymioRowEnv("count", n_robots=n, terminate_when_solved=True), ControllerPolicy("count", "relay"), seed=0)
    assert episode.terminated and episode.steps == n - 2
    np.testing.assert_array_equal(episode.messages[-1][1:-1], np.arange(1, n - 1))
    vec = make_vec_env("count", 4, seed=0, n_robots=n, terminate_when_solved=True)
    rollout = vec.rollout(n - 2, VecControllerPolicy(vec, "relay"))
    assert rollout["next", "terminated"][:, -1].all() and not rollout["next", "terminated"][:, :-1].any()
    with pytest.raises(ValueError, match="needs an env with end_message=0"):
        VecControllerPolicy(make_vec_env("count", 1, end_message=3), "relay")


def test_it_renders() -> None:
    env = ThymioRowEnv("count", render_mode="rgb_array", render_messages=True)
    env.reset(seed=0)
    frames = [env.render()]
    env.step(env.make_actions(message=np.arange(1, 4)))
    frames.append(env.render())
    assert all(f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    assert not np.array_equal(frames[0], frames[1]), "the broadcast payloads are written above the robots"


def test_registration_checks_the_tables() -> None:
    class Typo(Count):
        name = "typo"
        controllers: Mapping[str, Controller] = {"relay": Controller(_relay, ("message",))}

    with pytest.raises(ValueError, match=r"controller 'relay' of task 'typo' reads \['message'\], which are neither"):
        thymio_swarm_env.register(Typo)
    with pytest.raises(ValueError, match="a task named 'count' is registered already"):
        thymio_swarm_env.register(type("Count", (Count,), {}))
    assert "typo" not in thymio_swarm_env.TASKS
