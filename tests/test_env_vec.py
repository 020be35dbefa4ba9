"""make_vec_env: the task core with B rows as a torchrl env, and its parity with the PettingZoo env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

from thymio_swarm_env import ColourEnv, DistributeEnv, make_torchrl_env, make_vec_env
from thymio_swarm_env.tasks.core import split_state
from thymio_swarm_env.tasks.distribute import omniscient_distribute_speed

ENVS = {"distribute": DistributeEnv, "colour": ColourEnv}


def _random_actions(rng: np.random.Generator, task: str, k: int) -> np.ndarray:
    """k actions (k, 2) in the task's fields: (speed, message) or (colour, message)."""
    first = rng.uniform(-16.6, 16.6, k) if task == "distribute" else rng.integers(0, 2, k)
    return np.column_stack([first, rng.integers(0, 2048, k)])


def _pz_actions(env, values: np.ndarray) -> dict:
    names = [f.name for f in env.task.action_fields]
    return env.make_actions(**{n: values[: len(env.agents), i] for i, n in enumerate(names)})


def _vec_action(env, values: np.ndarray) -> TensorDict:
    """Actions (B, A, 2) as the vec env's ("thymio", "action") entry."""
    b, a = env.batch_size[0], env.n_agents
    fields = env.task.action_fields
    action = TensorDict(
        {f.name: torch.as_tensor(values[..., i], dtype=torch.int64 if f.discrete else torch.float32) for i, f in enumerate(fields)},
        batch_size=(b, a),
    )
    return action


@pytest.mark.parametrize(
    ("task", "kwargs"),
    [
        ("distribute", {}),
        ("distribute", {"sensor_noise": False, "motor_noise": False, "reward": "distance"}),
        ("distribute", {"n_robots": (5, 8), "avg_gap": (5, 24)}),
        ("colour", {"n_robots": (5, 9), "end_message": 1}),
        ("colour", {"sensor_noise": False, "motor_noise": False}),
    ],
)
def test_pettingzoo_env_and_row_0_of_make_vec_env_are_the_same_at_every_step(task: str, kwargs: dict) -> None:
    # Same seed, same actions: three whole episodes, the later ones from unseeded resets (runs 1, 2).
    kwargs = {"max_cycles": 15, **kwargs}
    pz = ENVS[task](**kwargs)
    vec = make_vec_env(task, 1, seed=11, **kwargs)
    rng = np.random.default_rng(0)
    observations, _ = pz.reset(seed=11)
    td = vec.reset()
    lengths, steps, shorter = [], 0, []
    while len(lengths) < 3:
        k = len(pz.agents)
        shorter.append(k)
        _same_observations(td, pz, observations, k)
        values = np.zeros((1, vec.n_agents, 2))
        values[0, :k] = _random_actions(rng, task, k)
        if len(lengths) == 1:  # an episode that ends by termination
            values[0, :k, 0] = _expert(pz)
        observations, rewards, terminations, truncations, _ = pz.step(_pz_actions(pz, values[0]))
        stepped, td = _step(vec, td, values)
        nxt = stepped["next"]
        np.testing.assert_array_equal(nxt["thymio", "reward"][0, :k, 0].numpy(), np.float32(list(rewards.values())))
        assert nxt["thymio", "terminated"][0, :k, 0].tolist() == list(terminations.values())
        assert nxt["thymio", "truncated"][0, :k, 0].tolist() == list(truncations.values())
        assert nxt["terminated"].item() == any(terminations.values())
        assert nxt["truncated"].item() == any(truncations.values())
        _same_observations(nxt, pz, observations, k)
        steps += 1
        if not pz.agents:
            lengths.append((steps, any(terminations.values())))
            steps = 0
            observations, _ = pz.reset()
    assert [t for _, t in lengths] == [False, True, False] or task == "colour"
    if "n_robots" in kwargs:
        assert min(shorter) < vec.n_agents, "some episode should have a row shorter than the longest"


def _expert(pz) -> np.ndarray:
    """The omniscient first field: speed towards the goal, or the goal colour."""
    s = pz.state_dict()
    inner = pz.inner
    if isinstance(pz, DistributeEnv):
        return omniscient_distribute_speed(s["positions"][inner], s["angles"][inner], s["goals"][inner])
    return s["goal_colours"][inner]


def _same_observations(td: TensorDict, pz, observations: dict, k: int) -> None:
    for key in ("prox_values", "prox_comm", "messages"):
        expected = np.stack([o[key] for o in observations.values()])
        assert len(expected) == k
        np.testing.assert_array_equal(td["thymio", "observation", key][0, :k].numpy(), expected)
        # The slots of a shorter row's absent agents read nothing (slot k is the row's end robot).
        assert not td["thymio", "observation", key][0, k:].any(), key
    assert not td["thymio", "info", "goal"][0, k:].any()
    np.testing.assert_array_equal(td["state"][0].numpy(), pz.state())


def _step(vec, td: TensorDict, values: np.ndarray) -> tuple[TensorDict, TensorDict]:
    td["thymio", "action"] = _vec_action(vec, values)
    return vec.step_and_maybe_reset(td)


@pytest.mark.parametrize("batch", [1, 3, 7])
def test_row_b_draws_the_runs_b_b_plus_B_of_the_pettingzoo_env(batch: int) -> None:
    kwargs = {"n_robots": (5, 9), "avg_gap": (5, 24)}
    pz = DistributeEnv(**kwargs)
    pz.reset(seed=5)
    runs = [pz.state()]
    for _ in range(2 * batch - 1):
        pz.reset()
        runs.append(pz.state())
    vec = make_vec_env("distribute", batch, seed=5, **kwargs)
    for k in range(2):  # two full resets: runs 0 ... B-1, then B ... 2B-1
        state = vec.reset()["state"].numpy()
        for b in range(batch):
            np.testing.assert_array_equal(state[b], runs[k * batch + b])


def test_without_noise_a_row_in_a_batch_moves_as_the_pettingzoo_env_alone() -> None:
    # Rows of one world cannot see or hear each other: with noise off, row 2 of 3 is run 2 alone.
    kwargs = {"n_robots": (5, 8), "avg_gap": 8, "sensor_noise": False, "motor_noise": False}
    pz = DistributeEnv(**kwargs)
    pz.reset(seed=3)
    pz.reset()
    pz.reset()
    vec = make_vec_env("distribute", 3, seed=3, **kwargs)
    td = vec.reset()
    rng = np.random.default_rng(1)
    for _ in range(12):
        values = np.zeros((3, vec.n_agents, 2))
        values[..., 0] = rng.uniform(-16.6, 16.6, values.shape[:2])
        k = len(pz.agents)
        observations, rewards, *_ = pz.step(_pz_actions(pz, values[2]))
        td = vec.step(td.set(("thymio", "action"), _vec_action(vec, values)))["next"]
        _same_observations(td[2:], pz, observations, k)
        np.testing.assert_array_equal(td["thymio", "reward"][2, :k, 0].numpy(), np.float32(list(rewards.values())))


@pytest.mark.parametrize(
    ("task", "kwargs"),
    [
        ("distribute", {}),
        ("distribute", {"n_robots": (5, 8), "avg_gap": (5, 24)}),
        ("distribute", {"flat_observation": True, "flat_action": True}),
        ("colour", {"n_robots": (5, 10), "end_message": 1}),
        ("colour", {"flat_observation": True, "flat_action": True}),
    ],
)
def test_specs_are_those_of_make_torchrl_env_with_a_batch_dimension(task: str, kwargs: dict) -> None:
    vec = make_vec_env(task, 4, **kwargs)
    check_env_specs(vec)
    one = make_torchrl_env(task, **kwargs)
    for name in ("full_observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        mine, theirs = getattr(vec, name), getattr(one, name)
        assert set(mine.keys(True, True)) == set(theirs.keys(True, True)), name
        for key in theirs.keys(True, True):
            # Every action field of the vector env is one value per agent (B, A): the wrapper keeps
            # PettingZoo's Box (1,) for speed (docs/vec_env.md, version history, v2).
            expected = (4, *theirs[key].shape[:-1]) if key == ("thymio", "action", "speed") else (4, *theirs[key].shape)
            assert mine[key].shape == expected, (name, key)
            assert mine[key].dtype == theirs[key].dtype, (name, key)
    if not kwargs.get("flat_action"):
        fields = vec.full_action_spec["thymio", "action"]
        assert {fields[f.name].shape for f in vec.task.action_fields} == {torch.Size([4, vec.n_agents])}
    # Privileged quantities stay out of what the agents observe.
    observed = vec.full_observation_spec["thymio", "observation"]
    if kwargs.get("flat_observation"):
        assert observed.shape == (4, vec.n_agents, 16)
    else:
        assert set(observed.keys()) == {"prox_values", "prox_comm", "messages"}


@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("task", ["distribute", "colour"])
def test_random_actions_are_torchrls_draws_from_the_action_spec(task: str, flat: bool) -> None:
    vec = make_vec_env(task, 8, flat_action=flat)
    td = vec.reset()
    torch.manual_seed(11)
    theirs = EnvBase.rand_action(vec, td.clone())
    torch.manual_seed(11)
    mine = vec.rand_action(td.clone())
    assert set(mine.keys(True, True)) == set(theirs.keys(True, True))
    for key in theirs.keys(True, True):
        assert torch.equal(mine[key], theirs[key]), key
    action = mine["thymio", "action"]
    assert vec.full_action_spec["thymio", "action"].is_in(action)
    assert action.shape[:2] == (8, vec.n_agents) and vec.rand_action()["thymio", "action"].shape[:2] == (8, vec.n_agents)


def test_partial_resets_start_the_next_run_of_each_row_that_is_done() -> None:
    # The expert solves rows at different steps; each solved row starts its next run at once.
    vec = make_vec_env("distribute", 4, seed=2, avg_gap=(5, 24), max_cycles=40)
    n_max = vec.core.n_max

    def expert(td: TensorDict) -> TensorDict:
        s = split_state(td["state"].numpy().astype(float), n_max)
        speed = omniscient_distribute_speed(s["positions"][:, 1:-1], s["angles"][:, 1:-1], s["goals"][:, 1:-1])
        values = np.zeros((4, vec.n_agents, 2))
        values[..., 0] = speed
        return td.set(("thymio", "action"), _vec_action(vec, values))

    rollout = vec.rollout(30, expert, break_when_any_done=False)
    done = rollout["next", "done"][..., 0]
    ends = [np.flatnonzero(done[b].numpy()) for b in range(4)]
    assert len({int(e[0]) for e in ends}) > 1, "the rows should end at different steps"
    assert all(rollout["next", "terminated"][b, e].all() for b, e in enumerate(ends))
    # After its first episode, row b starts run b + 4: the row of the PettingZoo env's run b + 4.
    pz = DistributeEnv(avg_gap=(5, 24))
    pz.reset(seed=2)
    for b in range(4):
        while pz.run < b + 4:
            pz.reset()
        first_step = int(ends[b][0]) + 1
        np.testing.assert_array_equal(rollout["state"][b, first_step].numpy(), pz.state())


def test_rollout_until_every_row_is_done_keeps_each_finished_row_still() -> None:
    # break_when_all_done: the rollout runs until the last row's episode ends, and repeats each
    # finished row's last step after its end (torchrl's "_step" protocol).
    from thymio_swarm_env.envs.torchrl import VecControllerPolicy

    vec = make_vec_env("distribute", 6, seed=0, avg_gap=(5, 24))
    rollout = vec.rollout(40, VecControllerPolicy(vec), break_when_all_done=True, break_when_any_done=False)
    done = rollout["next", "done"][..., 0].numpy()
    first = [int(np.flatnonzero(d)[0]) for d in done]
    assert len(set(first)) > 1, "the rows should end at different steps"
    assert rollout.shape[1] == max(first) + 1 < 40
    position = rollout["next", "thymio", "info", "position"]
    for b, t in enumerate(first):
        assert done[b, t:].all()
        assert torch.equal(position[b, t:], position[b, t : t + 1].expand_as(position[b, t:]))


def test_reset_with_a_seed_gives_the_rows_of_that_seed() -> None:
    kwargs = {"n_robots": (5, 8), "avg_gap": (5, 24)}
    vec = make_vec_env("distribute", 4, seed=0, **kwargs)
    vec.rollout(5, break_when_any_done=False)
    seeded = vec.reset(seed=7)
    fresh = make_vec_env("distribute", 4, seed=7, **kwargs).reset()
    assert torch.equal(seeded["state"], fresh["state"])
    assert not torch.equal(seeded["state"], make_vec_env("distribute", 4, seed=0, **kwargs).reset()["state"])
    with pytest.raises(ValueError, match="seed must be an int >= 0, got -1"):
        vec.reset(seed=-1)
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['options'\]"):
        vec.reset(options={})


def test_out_of_range_speed_is_an_error_unless_clipped() -> None:
    values = np.zeros((2, 3, 2))
    values[1, 2, 0] = 16.7
    strict = make_vec_env("distribute", 2, seed=0)
    td = strict.reset()
    with pytest.raises(ValueError, match=r"row 1, agent 'thymio_3' \(speed\) must be a finite number in -16.6 \.\.\. 16.6 cm/s.*clip_actions=True"):
        strict.step(td.set(("thymio", "action"), _vec_action(strict, values)))
    clipped = make_vec_env("distribute", 2, seed=0, clip_actions=True, motor_noise=False)
    td = clipped.reset()
    before = td["thymio", "info", "position"][1, 2].item()
    after = clipped.step(td.set(("thymio", "action"), _vec_action(clipped, values)))["next", "thymio", "info", "position"][1, 2].item()
    assert after - before == pytest.approx(1.66, abs=1e-4)
    values[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="must be a finite number"):
        clipped.step(td.set(("thymio", "action"), _vec_action(clipped, values)))


def test_a_device_that_cannot_hold_the_outputs_is_an_error() -> None:
    with pytest.raises(ValueError, match="device 'meta' is not available here"):
        make_vec_env("distribute", 2, device="meta")
    with pytest.raises(ValueError, match="device 'gpu0' is not available here"):
        make_vec_env("distribute", 2, device="gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device 'cuda' is not available here"):
            make_vec_env("distribute", 2, device="cuda")


def test_a_missing_action_field_is_an_error_that_names_it() -> None:
    vec = make_vec_env("distribute", 2, seed=0)
    td = vec.reset()
    action = _vec_action(vec, np.zeros((2, 3, 2)))
    del action["message"]
    with pytest.raises(ValueError, match=r"holds no \('thymio', 'action', 'message'\).*\['speed', 'message'\]"):
        vec.step(td.set(("thymio", "action"), action))
    with pytest.raises(ValueError, match=r"holds no \('thymio', 'action'\)"):
        vec.step(vec.reset())


def test_partial_resets_with_variable_n_leave_the_other_rows_undisturbed() -> None:
    # Noise off: each row's states, across its resets, are those of the PettingZoo env running the
    # same runs alone, although a row whose N changes makes the world rebuild every row's robots.
    from thymio_swarm_env import OmniscientDistribute
    from thymio_swarm_env.envs.torchrl import VecControllerPolicy

    kwargs = {"n_robots": (5, 8), "avg_gap": (5, 24), "sensor_noise": False, "motor_noise": False}
    batch, steps = 3, 40
    vec = make_vec_env("distribute", batch, seed=8, **kwargs)
    rollout = vec.rollout(steps, VecControllerPolicy(vec), break_when_any_done=False)
    assert rollout["next", "done"].sum(1).min() >= 2, "every row should go through several episodes"
    expert = OmniscientDistribute()
    for b in range(batch):
        expected, run = [], b
        pz = DistributeEnv(**kwargs)
        pz.reset(seed=8)
        while len(expected) < steps:
            while pz.run < run:
                pz.reset()
            observations = None
            expected.append(pz.state())
            while pz.agents:
                observations, *_ = pz.step(expert(observations, pz))
                if pz.agents:
                    expected.append(pz.state())
            run += batch
        np.testing.assert_array_equal(rollout["state"][b].numpy(), np.stack(expected[:steps]))


def test_the_counting_protocol_colours_every_row_in_floor_n_minus_1_over_2_steps() -> None:
    # The hand-written colour controller over all rows at once (docs/controllers.md: exactly
    # floor((N - 1) / 2) steps with every robot hearing both neighbours).
    from thymio_swarm_env.envs.torchrl import VecControllerPolicy

    vec = make_vec_env("colour", 12, seed=1, n_robots=(5, 10), end_message=1, terminate_when_solved=True)
    rollout = vec.rollout(6, VecControllerPolicy(vec, "manual"), break_when_any_done=False)
    n = rollout["state"][:, 0].numpy()[:, -vec.core.n_max :].sum(1)
    first_end = rollout["next", "terminated"][..., 0].float().argmax(1).numpy() + 1
    assert rollout["next", "terminated"][..., 0].any(1).all()
    np.testing.assert_array_equal(first_end, (n - 1) // 2)
