"""The 2-D tasks through both views: PettingZoo's own tests, torchrl's spec check, the parity of
the PettingZoo env and arena 0 of the vector env, the seeding rule, partial resets and rendering."""

from __future__ import annotations

import numpy as np
import pettingzoo
import pytest
import torch
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import thymio_swarm_env
from thymio_swarm_env import ControllerPolicy, ThymioArenaEnv, make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.tasks.arena_core import WALL_CM

TASKS = ("spread", "majority", "majority_moving", "hops")
SMALL = {"spread": {"n_robots": 4, "width": 70.0, "height": 70.0}, "majority": {"n_robots": 5},
         "majority_moving": {"n_robots": 5, "width": 90.0, "height": 90.0}, "hops": {"n_robots": 6, "width": 160.0}}
QUIET = pytest.mark.filterwarnings("ignore:Observation is not a NumPy array", "ignore:.*state space value is.*infinity",
                                   "ignore:No agents present but not all possible_agents", "ignore:.*is not within the observation space", "ignore:.*reset options",
                                   "ignore:Action space for each agent")


@QUIET
@pytest.mark.parametrize("task", TASKS)
def test_parallel_and_aec_api(task: str) -> None:
    env = pettingzoo.make("parallel", thymio_swarm_env.TASKS[task].env_name(), max_cycles=12, **SMALL[task])
    assert isinstance(env.unwrapped, ThymioArenaEnv)
    parallel_api_test(env, num_cycles=30)
    api_test(pettingzoo.make("aec", thymio_swarm_env.TASKS[task].env_name(), max_cycles=12, **SMALL[task]), num_cycles=30)


@QUIET
@pytest.mark.parametrize("task", TASKS)
def test_seed_and_render(task: str) -> None:
    parallel_seed_test(lambda: ThymioArenaEnv(task, max_cycles=8, **SMALL[task]), num_cycles=10)
    render_test(lambda render_mode=None: parallel_to_aec(ThymioArenaEnv(task, max_cycles=3, render_mode=render_mode, **SMALL[task])))


def test_frames_show_walls_leds_and_messages() -> None:
    env = ThymioArenaEnv("hops", render_mode="rgb_array", sensor_noise=False, **SMALL["hops"])
    env.reset(seed=0)
    first = env.render()
    policy = ControllerPolicy("hops", "relay")
    observations = env.step(policy(env.reset(seed=0)[0], env))[0]
    second = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3
    # The LEDs light up (red, blue, green pixels appear) and the payloads change.
    rgb = second.reshape(-1, 3).astype(int)
    assert ((rgb[:, 0] > 200) & (rgb[:, 1] < 60) & (rgb[:, 2] < 60)).any(), "a red LED"
    assert not np.array_equal(first, second)
    assert observations


@pytest.mark.parametrize(
    ("task", "n"),
    [("spread", 4), ("spread", (3, 6)), ("majority", 5), ("majority", (4, 7)), ("majority_moving", 5), ("majority_moving", (4, 7)),
     ("hops", 6), ("hops", (5, 8))],
)
@pytest.mark.parametrize("flat", [False, True])
def test_vector_env_specs(task: str, n, flat: bool) -> None:
    kwargs = {**SMALL[task], "n_robots": n}
    env = make_vec_env(task, 3, seed=0, flat_observation=flat, flat_action=flat, max_cycles=5, **kwargs)
    check_env_specs(env)
    assert ("thymio", "mask") in env.full_observation_spec.keys(True) or isinstance(n, int)


def _vec_action(vec, values: np.ndarray) -> TensorDict:
    fields = vec.task.action_fields
    return TensorDict(
        {f.name: torch.as_tensor(values[..., i], dtype=torch.int64 if f.discrete else torch.float32) for i, f in enumerate(fields)},
        batch_size=values.shape[:-1],
    )


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("noise", [False, True])
def test_pettingzoo_env_is_arena_0_of_the_vector_env_over_whole_episodes(task: str, noise: bool) -> None:
    kwargs = {**SMALL[task], "n_robots": (3, 6), "max_cycles": 10, "sensor_noise": noise, "motor_noise": noise}
    pz = ThymioArenaEnv(task, **kwargs)
    vec = make_vec_env(task, 1, seed=5, **kwargs)
    rng = np.random.default_rng(0)
    observations, _ = pz.reset(seed=5)
    td = vec.reset()
    low, high = vec.core.action_bounds
    episodes, sizes = 0, set()
    while episodes < 3:
        k = len(pz.agents)
        sizes.add(k)
        for key in observations[pz.agents[0]]:
            expected = np.stack([o[key] for o in observations.values()])
            np.testing.assert_array_equal(td["thymio", "observation", key][0, :k].numpy(), expected)
            assert not td["thymio", "observation", key][0, k:].any()
        np.testing.assert_array_equal(td["state"][0].numpy(), pz.state())
        values = np.zeros((1, vec.n_agents, len(low)))
        draw = rng.uniform(low, high, (k, len(low)))
        discrete = [f.discrete for f in vec.task.action_fields]
        values[0, :k] = np.where(discrete, np.rint(draw), draw)
        observations, rewards, terminations, truncations, _ = pz.step(pz.make_actions(**{f.name: values[0, :k, i] for i, f in enumerate(pz.task.action_fields)}))
        td["thymio", "action"] = _vec_action(vec, values)
        stepped, td = vec.step_and_maybe_reset(td)
        np.testing.assert_array_equal(stepped["next", "thymio", "reward"][0, :k, 0].numpy(), np.float32(list(rewards.values())))
        assert stepped["next", "truncated"].item() == any(truncations.values())
        assert stepped["next", "terminated"].item() == any(terminations.values())
        if not pz.agents:
            episodes += 1
            observations, _ = pz.reset()
    assert len(sizes) > 1, "the episodes should hold different numbers of robots"


def test_arena_b_draws_runs_b_b_plus_B_whatever_the_batch() -> None:
    kwargs = {"n_robots": (4, 8), "width": (90.0, 130.0), "height": 100.0, "sensor_noise": False, "motor_noise": False}
    pz = ThymioArenaEnv("spread", **kwargs)
    pz.reset(seed=2)
    starts = [pz.state_dict()]
    for _ in range(5):
        pz.reset()
        starts.append(pz.state_dict())
    for batch in (1, 3):
        vec = make_vec_env("spread", batch, seed=2, **kwargs)
        vec.reset()
        core = vec.core
        for b in range(batch):
            s = starts[b]
            np.testing.assert_allclose(core.positions()[b, : core.n[b]], s["positions"], atol=1e-4)
            assert tuple(core.size[b]) == s["arena"]


@pytest.mark.parametrize(
    ("task", "kwargs"), [("majority_moving", {"n_robots": (4, 6)}), ("spread", {"obstacles": 2}), ("hops", {"n_robots": (5, 8)})]
)
def test_partial_resets_leave_the_other_arenas_undisturbed(task: str, kwargs: dict) -> None:
    # A new geometry rebuilds the world (variable N); the same one moves the robots (fixed N and size).
    vec = make_vec_env(task, 3, seed=0, sensor_noise=False, motor_noise=False, max_cycles=50, **kwargs)
    policy = ArenaControllerPolicy(vec, "omniscient")
    td = policy(vec.reset())
    _, td = vec.step_and_maybe_reset(td)
    before = vec.core.positions().copy(), vec.core.run_id.copy(), vec.core.state()
    td["_reset"] = torch.tensor([False, True, False])
    td = vec.reset(td)
    after = vec.core.positions()
    assert vec.core.run_id.tolist() == [before[1][0], 4, before[1][2]]
    state = vec.core.state()
    for b in (0, 2):
        np.testing.assert_array_equal(after[b], before[0][b])
        # Everything else of theirs too: LEDs, broadcasts, the task's state (hop distances, goals).
        np.testing.assert_array_equal(state[b], before[2][b])
    assert vec.core.steps.tolist() == [1, 0, 1]
    start = vec.core.layout.draw(0, 4)
    np.testing.assert_allclose(after[1, : start.n_robots], start.positions, atol=1e-9)


def test_arenas_in_one_world_cannot_see_or_hear_each_other() -> None:
    vec = make_vec_env("hops", 4, seed=0, sensor_noise=False, motor_noise=False)
    vec.reset()
    core = vec.core
    w = core.world
    arena = np.repeat(np.arange(4), core.n)
    assert len(w.comm_sender) and (arena[w.comm_sender] == arena[w.comm_receiver]).all()
    assert core.stride > core.layout.max_width + 2 * WALL_CM


def test_bad_settings_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="width"):
        ThymioArenaEnv("spread", width=0.0)
    with pytest.raises(ValueError, match="n_robots"):
        ThymioArenaEnv("spread", n_robots=80, width=60.0, height=60.0).reset(seed=0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        ThymioArenaEnv("spread", avg_gap=3)


@pytest.mark.parametrize("task", ["majority", "hops"])
def test_the_per_robot_record_feeds_the_imitation_experts(task: str) -> None:
    # imitation's expert modules read the record by the controllers' key names: they give the
    # actions of the env's own controller policy.
    from imitation.experts import expert_policy
    from imitation.rollouts import robot_view

    env = make_vec_env(task, 3, seed=0, n_robots=(4, 6), record_robots=True, max_cycles=5)
    check_env_specs(env)
    td = env.reset()
    for name in env.task.controllers:
        view = expert_policy(task, name)(robot_view(td))
        expected = ArenaControllerPolicy(env, name).actions(td)
        for i, f in enumerate(env.task.action_fields):
            np.testing.assert_array_equal(view[f.name].numpy(), expected[..., i])


@QUIET
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL")
@pytest.mark.parametrize("n", [6, (4, 6)])
def test_the_pettingzoo_env_in_torchrls_wrapper(n) -> None:
    from thymio_swarm_env import make_torchrl_env

    env = make_torchrl_env("hops", max_cycles=4, n_robots=n, width=160.0)
    check_env_specs(env)
    rollout = env.rollout(4)
    assert rollout["next", "thymio", "reward"].shape == (4, 6, 1) and rollout["next", "truncated"][-1].all()


def test_the_record_names_who_was_heard() -> None:
    # message_sender is what imitation unrolls learned messages through: at every sensor that heard
    # something, the payload heard is the one its named sender broadcast, from the same arena.
    env = make_vec_env("majority", 4, seed=3, record_robots=True, max_cycles=5)
    td = env.reset()
    policy = ArenaControllerPolicy(env, "gossip")
    for _ in range(3):
        td = env.step(policy(td))["next"]
    robots = td["robots"]
    sender, payload, sent = robots["message_sender"], robots["message_payload"].long(), robots["sent"].long()[..., 0]
    heard = sender >= 0
    assert heard.float().mean() > 0.3
    assert ((robots["message_intensity"] > 0) == heard).all()
    expected = torch.gather(sent, 1, sender.clamp_min(0).flatten(1)).view_as(sender)
    assert (payload[heard] == expected[heard]).all() and (payload[heard] > 0).all()
    assert (sender[heard] != torch.arange(sender.shape[1])[None, :, None].expand_as(sender)[heard]).all()


def test_a_chain_start_that_walks_into_a_dead_end_is_drawn_anew() -> None:
    # Run 694 of seed 7 is the one start in 3000 of hops' layout whose first chain walks too near
    # the far wall to place its last robots.
    from thymio_swarm_env.tasks.hops import Hops
    from thymio_swarm_env.tasks.layouts import ROBOT_CLEARANCE_CM

    spec = Hops.default_layout
    start = spec.draw(7, 694)
    positions = np.asarray(start.positions)
    assert positions.shape == (12, 2)
    half = ROBOT_CLEARANCE_CM / 2
    assert np.all((positions >= half) & (positions <= np.array([spec.width, spec.height]) - half))
    gaps = np.hypot(*(positions[:, None] - positions[None]).transpose(2, 0, 1))[np.triu_indices(12, 1)]
    assert gaps.min() >= ROBOT_CLEARANCE_CM
    np.testing.assert_array_equal(np.asarray(spec.draw(7, 694).positions), positions)
