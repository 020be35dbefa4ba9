"""The tasks do what docs/robot-model.md#one-simulation-step and docs/tasks.md say: the row at reset, what robots observe, motion, rewards and episode end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thymio_swarm_env import ColourEnv, DistributeEnv
from thymio_swarm_env.tasks.rows import draw_gaps, goal_colours, row_from_gaps

NOISELESS = {"sensor_noise": False, "motor_noise": False}


def zero_actions(env: DistributeEnv, speed: float = 0.0) -> dict:
    return env.make_actions(speed=np.full(len(env.agents), speed), message=np.zeros(len(env.agents), dtype=int))


# ---------------------------------------------------------------------------------------- the row
@pytest.mark.parametrize(("n", "avg_gap"), [(5, 8), (8, 24), (50, 5), (3, 13)])
def test_random_row_follows_spec_3_1(n: int, avg_gap: float) -> None:
    env = DistributeEnv(n_robots=n, avg_gap=avg_gap)
    _, infos = env.reset(seed=1)
    s = env.state_dict()
    x = s["positions"][:, 0]
    gaps = np.diff(x) - 11.0
    assert x[0] == 0.0 and np.all(s["positions"][:, 1] == 0) and np.all(s["angles"] == 0)
    assert np.all(gaps >= 0) and gaps.mean() == pytest.approx(avg_gap)
    # Rescaled U(0, 2 avg_gap) draws: the total length is fixed by N and avg_gap.
    assert x[-1] == pytest.approx((n - 1) * (11.0 + avg_gap))
    np.testing.assert_allclose(s["goals"], np.arange(n) * x[-1] / (n - 1), atol=1e-9)
    assert env.agents == [f"thymio_{i}" for i in range(1, n - 1)]
    assert [infos[a]["index"] for a in env.agents] == list(range(1, n - 1))


def test_goal_colours_first_half_blue() -> None:
    assert goal_colours(5).tolist() == [1, 1, 1, 0, 0]
    assert goal_colours(6).tolist() == [1, 1, 1, 0, 0, 0]
    assert goal_colours(3).tolist() == [1, 1, 0]


def test_gaps_are_uniform_before_rescaling() -> None:
    # Over many rows the rescaled gaps still spread over (0, 2 avg_gap) like a uniform draw.
    gaps = np.concatenate([draw_gaps(np.random.default_rng(s), 10, 8.0) for s in range(300)])
    assert gaps.min() >= 0 and gaps.mean() == pytest.approx(8.0)
    assert np.std(gaps) == pytest.approx(16 / math.sqrt(12), rel=0.1)


def test_variable_n_and_avg_gap_are_drawn_per_episode() -> None:
    env = DistributeEnv(n_robots=(5, 10), avg_gap=(5, 24))
    assert env.possible_agents == [f"thymio_{i}" for i in range(1, 9)]
    env.reset(seed=0)
    ns, gaps = set(), set()
    for _ in range(60):
        env.reset()
        x = env.state_dict()["positions"][:, 0]
        ns.add(len(x))
        gaps.add(round((x[-1] / (len(x) - 1)) - 11.0, 9))
        assert env.state().shape == env.state_space.shape
    assert ns == set(range(5, 11))
    assert gaps <= {float(g) for g in range(5, 25)} and len(gaps) > 10


@pytest.mark.parametrize("key", ["positions", "gaps"])
def test_reset_options_give_the_row(key: str) -> None:
    gaps = np.array([0.0, 3.5, 20.0, 7.25])
    x = row_from_gaps(gaps, x0=5.0)
    env = DistributeEnv()
    option = x if key == "positions" else gaps
    env.reset(seed=3, options={key: option.tolist()})
    got = env.state_dict()["positions"][:, 0]
    np.testing.assert_allclose(got, x if key == "positions" else x - 5.0, atol=1e-12)
    np.testing.assert_allclose(env.state_dict()["goals"], np.linspace(got[0], got[-1], 5))


def test_options_set_n_within_the_range() -> None:
    env = DistributeEnv(n_robots=(5, 10))
    env.reset(options={"gaps": [4.0] * 7})
    assert env.n_robots == 8 and len(env.agents) == 6


# ---------------------------------------------------------------------------------------- observing
def test_observations_and_infos_describe_the_row() -> None:
    # Free gaps of 30 cm everywhere but 5 cm between robots 1 and 2: proximity sees only that pair.
    env = DistributeEnv(end_message=7, **NOISELESS)
    obs, infos = env.reset(options={"gaps": [30.0, 5.0, 30.0, 30.0]})
    # Robot 1 has a robot 5 cm in front (front sensor sees it) and nothing within 11 cm behind.
    assert obs["thymio_1"]["prox_values"][2] > 1000 and np.all(obs["thymio_1"]["prox_values"][5:] == 0)
    # Robot 2 sees robot 1 behind at 5 cm with both rear sensors, nothing in front.
    assert np.all(obs["thymio_2"]["prox_values"][5:] > 1000) and obs["thymio_2"]["prox_values"][2] == 0
    # Everyone broadcast once at reset: the ends their end_message, the inner robots 0.
    assert obs["thymio_1"]["messages"].tolist() == [7, 0]
    assert obs["thymio_3"]["messages"].tolist() == [0, 7]
    assert np.all(obs["thymio_1"]["prox_comm"][5:] >= 1400)
    info = infos["thymio_2"]
    assert info["position"] == pytest.approx(41.0 + 11.0 + 5.0)
    assert info["goal"] == pytest.approx(2 * (4 * 11.0 + 95.0) / 4)
    assert info["distance_to_goal"] == pytest.approx(abs(info["position"] - info["goal"]))
    assert info["goal_colour"] == 1 and info["colour"] == -1 and info["messages_raw"] == (0, 0)


def test_messages_arrive_after_the_step_they_are_sent_in() -> None:
    # docs/robot-model.md#one-simulation-step: the observation after step t carries the payloads set for step t.
    env = DistributeEnv(n_robots=6, end_message=9, **NOISELESS)
    env.reset(options={"gaps": [10.0] * 5})
    sent = {a: 100 + i for i, a in enumerate(env.agents, start=1)}
    actions = {a: {"speed": np.zeros(1, np.float32), "message": m} for a, m in sent.items()}
    obs, *_, infos = env.step(actions)
    for i, a in enumerate(env.agents, start=1):
        behind = 9 if i == 1 else 100 + i - 1
        front = 9 if i == 4 else 100 + i + 1
        assert obs[a]["messages"].tolist() == [behind, front]
        assert infos[a]["messages_raw"] == (behind, front)
    assert env.state_dict()["messages"].tolist() == [9, 101, 102, 103, 104, 9]


def test_flat_observation_is_prox_values_prox_comm_messages() -> None:
    dict_env, flat_env = DistributeEnv(), DistributeEnv(flat_observation=True)
    d, _ = dict_env.reset(seed=5)
    f, _ = flat_env.reset(seed=5)
    for a in dict_env.agents:
        np.testing.assert_array_equal(f[a], np.concatenate([d[a]["prox_values"], d[a]["prox_comm"], d[a]["messages"]]))
        assert f[a].shape == (16,) and f[a].dtype == np.float32


# ---------------------------------------------------------------------------------------- acting
def test_speed_moves_the_robot_by_speed_times_dt() -> None:
    env = DistributeEnv(**NOISELESS)
    env.reset(options={"gaps": [20.0] * 4})
    x0 = env.state_dict()["positions"][:, 0]
    speeds = np.array([5.0, -16.6, 12.5])
    env.step(env.make_actions(speed=speeds, message=np.zeros(3, dtype=int)))
    x1 = env.state_dict()["positions"][:, 0]
    np.testing.assert_allclose(x1 - x0, np.concatenate([[0.0], speeds * 0.1, [0.0]]), atol=1e-9)


def test_flat_action_is_speed_then_message() -> None:
    envs = DistributeEnv(**NOISELESS), DistributeEnv(flat_action=True, **NOISELESS)
    for env in envs:
        env.reset(options={"gaps": [20.0] * 4})
    envs[0].step({a: {"speed": np.array([3.0], np.float32), "message": 12} for a in envs[0].agents})
    envs[1].step({a: np.array([3.0, 11.6], np.float32) for a in envs[1].agents})
    for key in ("positions", "messages"):
        np.testing.assert_array_equal(envs[0].state_dict()[key], envs[1].state_dict()[key])


def test_progress_reward_is_the_decrease_of_the_distance() -> None:
    env = DistributeEnv(**NOISELESS)
    _, before = env.reset(seed=2)
    _, rewards, *_, after = env.step(zero_actions(env, 4.0))
    for a in env.agents:
        g = before[a]["goal"]
        expected = abs(before[a]["position"] - g) - abs(after[a]["position"] - g)
        assert rewards[a] == pytest.approx(expected)
    env = DistributeEnv(reward="distance", **NOISELESS)
    env.reset(seed=2)
    _, rewards, *_, after = env.step(zero_actions(env, 4.0))
    assert all(rewards[a] == pytest.approx(-after[a]["distance_to_goal"]) for a in env.agents)


def test_distribute_terminates_when_every_robot_is_within_0_1_cm() -> None:
    env = DistributeEnv(**NOISELESS)
    env.reset(options={"positions": [0.0, 20.05, 40.0, 60.0, 80.0]})
    _, _, terminations, truncations, _ = env.step(zero_actions(env))
    assert all(terminations.values()) and not any(truncations.values()) and env.agents == []
    env.reset(options={"positions": [0.0, 20.15, 40.0, 60.0, 80.0]})
    _, _, terminations, _, _ = env.step(zero_actions(env))
    assert not any(terminations.values()) and len(env.agents) == 3


def test_truncation_at_max_cycles() -> None:
    env = DistributeEnv(max_cycles=3)
    env.reset(seed=0)
    for step in range(1, 4):
        _, _, terminations, truncations, _ = env.step(zero_actions(env))
        assert all(truncations.values()) == (step == 3) and not any(terminations.values())
    assert env.agents == []


def test_colour_robots_stay_put_and_score_their_colours() -> None:
    env = ColourEnv(n_robots=6, terminate_when_solved=False)
    env.reset(seed=4)
    x0 = env.state_dict()["positions"].copy()
    # The ends show their goal colours from the start; LED blue = (0, 0, 1), red = (1, 0, 0).
    np.testing.assert_array_equal(env.world.led_top[[0, -1]], [[0, 0, 1], [1, 0, 0]])
    colours = np.array([1, 0, 0, 1])  # goal colours of the inner robots are [1, 1, 0, 0]
    _, rewards, _, _, infos = env.step(env.make_actions(colour=colours, message=np.zeros(4, dtype=int)))
    assert [rewards[a] for a in env.agents] == [1.0, 0.0, 1.0, 0.0]
    assert [infos[a]["colour"] for a in env.agents] == colours.tolist()
    np.testing.assert_array_equal(env.world.led_top[1:-1], [[0, 0, 1], [1, 0, 0], [1, 0, 0], [0, 0, 1]])
    for _ in range(5):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    np.testing.assert_array_equal(env.state_dict()["positions"], x0)


def test_colour_terminates_when_all_show_their_goal_colour_if_asked() -> None:
    env = ColourEnv(n_robots=7, terminate_when_solved=True)
    env.reset(seed=0)
    goal = env.state_dict()["goal_colours"][1:-1]
    _, rewards, terminations, _, _ = env.step(env.make_actions(colour=goal, message=np.zeros(5, dtype=int)))
    assert all(terminations.values()) and sum(rewards.values()) == 5


def test_colour_episodes_run_to_max_cycles_by_default_and_keep_paying() -> None:
    # Colour v2: a solved row goes on earning its reward; v1 ended the episode at the first step
    # at which every colour was right, by luck for random colours.
    env = ColourEnv(n_robots=7, max_cycles=6)
    assert env.terminate_when_solved is False
    env.reset(seed=0)
    goal = env.state_dict()["goal_colours"][1:-1]
    total = 0.0
    for step in range(1, 7):
        _, rewards, terminations, truncations, _ = env.step(env.make_actions(colour=goal, message=np.zeros(5, dtype=int)))
        total += sum(rewards.values())
        assert not any(terminations.values()) and all(truncations.values()) == (step == 6)
    assert total == 6 * 5
    assert DistributeEnv().terminate_when_solved is True


def test_state_vector_holds_every_robot_padded_to_the_largest_row() -> None:
    env = ColourEnv(n_robots=(4, 6))
    env.reset(options={"gaps": [1.0, 2.0, 3.0]})
    s = env.state().reshape(8, 6)  # fields x, y, angle, goal, goal colour, colour, message, present
    # The first field is positions (robots, 2) flattened: x and y interleaved.
    xy = s[:2].reshape(-1)[:8].reshape(4, 2)
    np.testing.assert_allclose(xy[:, 0], [0.0, 12.0, 25.0, 39.0])
    np.testing.assert_array_equal(s[3 + 1], [1, 1, 0, 0, 0, 0])  # goal colours, padded with 0
    np.testing.assert_array_equal(s[7], [1, 1, 1, 1, 0, 0])  # present
    np.testing.assert_array_equal(s[5][:4], [1, -1, -1, 0])  # ends show goal colours, inner none
    assert env.state_space.contains(env.state())


# ---------------------------------------------------------------------------------------- determinism
def _episode(env, seed: int) -> list:
    obs, infos = env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    record = [(obs, infos, env.state())]
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        record.append((obs, rewards, terminations, truncations, infos, env.state()))
    return record


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b)


@pytest.mark.parametrize("cls", [DistributeEnv, ColourEnv])
def test_whole_episodes_are_deterministic(cls) -> None:
    kwargs = {"n_robots": (5, 10), "avg_gap": (5, 24), "terminate_when_solved": False}
    first, second = cls(**kwargs), cls(**kwargs)
    a, b = _episode(first, 11), _episode(second, 11)
    assert len(a) == 41 and _equal(a, b)
    assert not _equal(a, _episode(second, 12))
    # Without a seed the generator goes on: the next episode has another row.
    first.reset(seed=11)
    x = first.state_dict()["positions"]
    first.reset()
    assert not np.array_equal(x, first.state_dict()["positions"])


def test_the_ends_are_walls_that_inner_robots_cannot_push() -> None:
    env = DistributeEnv(n_robots=3, avg_gap=2, max_cycles=20, **NOISELESS)
    env.reset(seed=0, options={"positions": [0.0, 12.0, 26.0]})
    for speed in (-16.6, 16.6):
        for _ in range(5):
            env.step(zero_actions(env, speed))
        x = env.state_dict()["positions"][:, 0]
        assert x[0] == 0.0 and x[2] == 26.0
        assert 11.0 - 1e-6 <= x[1] - x[0] and 11.0 - 1e-6 <= x[2] - x[1]
