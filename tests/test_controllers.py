"""The controllers of docs/controllers.md reach the targets of issue 3, and their vectorised cores obey its rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thymio_swarm_env import (
    ColourEnv,
    DistributeEnv,
    ManualColour,
    ManualDistribute,
    OmniscientColour,
    OmniscientDistribute,
)
from thymio_swarm_env.rollout import run_episode
from thymio_swarm_env.tasks.colour import counting_protocol
from thymio_swarm_env.tasks.distribute import (
    manual_distribute_speed,
    omniscient_distribute_speed,
    response_tables,
)
from thymio_swarm_env.tasks.rows import goal_colours


# ---------------------------------------------------------------------------------------- distribute, omniscient
def test_omniscient_speed_is_ten_times_the_signed_distance_clipped() -> None:
    positions = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [5.0, 0.0]])
    angles = np.array([0.0, 0.0, np.pi, 0.0])
    goals = np.array([1.0, 9.5, 0.0, 5.0])
    # Ahead by 1 cm: 10 cm/s. Behind by 0.5 cm: -5. Facing -x with the goal 10 cm in -x: ahead, full speed.
    np.testing.assert_allclose(omniscient_distribute_speed(positions, angles, goals), [10.0, -5.0, 16.6, 0.0])


@pytest.mark.parametrize("n", range(5, 11))
def test_omniscient_distribute_reaches_every_goal_within_40_steps(n: int) -> None:
    env = DistributeEnv(n_robots=n)
    policy = OmniscientDistribute()
    for avg_gap in (5, 8, 13, 20, 24):
        env.avg_gap_low = env.avg_gap_high = float(avg_gap)
        for seed in range(2):
            episode = run_episode(env, policy, seed=seed)
            assert episode.terminated and episode.steps <= 40
            assert np.all(episode.inner_distances()[-1] <= 0.1)
            # Full speed is 1.66 cm per step, up to the 2.7 % motor noise: no robot can be faster.
            assert episode.steps >= math.floor(episode.inner_distances()[0].max() / (16.6 * 1.027 * 0.1))


# ---------------------------------------------------------------------------------------- distribute, manual
def test_response_tables_are_the_spec_response_curve() -> None:
    t = response_tables()
    # A flat back at right angles (incidence 1): v = 4505 / (1 + 2 (d - 0.03)^2 / 72.9991), 0 below 1000.
    d = t.front_distance
    v = 4505 / (1 + 2 * (d - 0.03) ** 2 / 72.9991)
    np.testing.assert_allclose(t.prox_front, np.where(v < 1000, 0, v), rtol=1e-9)
    assert t.front_distance[np.flatnonzero(t.prox_front)[-1]] < 11.34 < t.front_distance[np.flatnonzero(t.prox_front)[-1] + 1]
    # The rear sensors see the robot behind up to a gap of about 10.5 cm (docs/robot-model.md#proximity-sensors).
    assert np.flatnonzero(t.prox_back)[-1] == 10
    # Communication reaches much farther (docs/robot-model.md#communication): 46 cm at least.
    assert np.all(t.comm_back[:46] >= 1400)


def test_comm_intensities_are_inverted_with_their_own_table() -> None:
    t = response_tables()
    # At a 20 cm gap proximity reads 0; the comm table gives the distance back (docs/thesis-results.md#faults-of-the-original-code).
    assert t.prox_front[20] == 0
    est = t.invert(np.array([t.comm_front[20], t.comm_back[20]]), t.comm_front, t.front_distance)
    assert est[0] == pytest.approx(t.front_distance[20])
    est_back = t.invert(np.array([t.comm_back[20]]), t.comm_back, t.back_distance)
    assert est_back[0] == pytest.approx(t.back_distance[20])


def test_manual_speed_follows_the_gap_difference() -> None:
    t = response_tables()
    prox = np.zeros((4, 7))
    comm = np.zeros((4, 7))
    # Robot 0: a robot 4 cm in front, nothing sensed behind -> drives back, at full speed.
    prox[0, 2] = t.prox_front[4]
    # Robot 1: a robot 5 cm behind and 4 cm in front -> drives back at 5 * (4 - 5), roughly.
    prox[1, 2], prox[1, 5:] = t.prox_front[4], t.prox_back[5]
    # Robot 2: equal gaps of 5 cm -> (almost) stays.
    prox[2, 2], prox[2, 5:] = t.prox_front[5], t.prox_back[5]
    # Robot 3 senses nothing at all.
    speed = manual_distribute_speed(prox, comm, "prox_values")
    assert speed[0] == pytest.approx(-16.6)
    # The sensor-to-hull distances are gap + 0.05 (front) and gap + 0.6385 (rear sensors).
    assert speed[1] == pytest.approx(5 * ((4 + 0.05) - (5 + 0.6385 - 0.5385)), abs=1e-3)
    assert abs(speed[2]) < 0.5 and speed[3] == 0.0


def test_manual_comm_reads_a_silent_centre_sensor_as_a_close_robot() -> None:
    # A robot 3 cm in front: sensors 1 and 3 hear it, sensor 2 does not (docs/robot-model.md#communication).
    env = DistributeEnv(n_robots=3, sensor_noise=False, motor_noise=False)
    obs, _ = env.reset(options={"gaps": [20.0, 3.0]})
    comm = obs["thymio_1"]["prox_comm"]
    assert comm[2] == 0 and comm[1] > 0 and comm[3] > 0 and comm[5] > 0
    # 3 cm in front and 20 cm behind: it must back off, not drive into the robot in front.
    speed = manual_distribute_speed(obs["thymio_1"]["prox_values"][None], comm[None], "prox_comm")
    assert speed[0] == pytest.approx(-16.6)


@pytest.mark.parametrize("sensing", ["prox_values", "prox_comm", "all_sensors"])
def test_manual_distribute_ends_within_2_cm_for_5_robots_gap_8(sensing: str) -> None:
    # docs/evaluation.md#closed-loop-distance-from-goal: per run the median |x - goal| over the inner robots at the end, then the median over runs.
    env = DistributeEnv(n_robots=5, avg_gap=8, terminate_when_solved=False)
    finals = [np.median(run_episode(env, ManualDistribute(sensing), seed=s).inner_distances()[-1]) for s in range(20)]
    assert np.median(finals) <= 2.0


def test_manual_distribute_uses_only_the_observations() -> None:
    # The same observations give the same actions whatever the true state of the env.
    env = DistributeEnv(sensor_noise=False, motor_noise=False)
    obs, _ = env.reset(options={"gaps": [3.0, 5.0, 9.0, 15.0]})
    first = ManualDistribute()(obs, env)
    env.reset(options={"gaps": [30.0, 5.0, 9.0, 15.0]})
    second = ManualDistribute()(obs, env)
    assert all(np.array_equal(first[a]["speed"], second[a]["speed"]) for a in env.agents)


# ---------------------------------------------------------------------------------------- colour
@pytest.mark.parametrize("n", range(5, 11))
def test_omniscient_colour_is_right_at_the_first_step(n: int) -> None:
    env = ColourEnv(n_robots=n, avg_gap=(5, 24), terminate_when_solved=True)
    for seed in range(3):
        episode = run_episode(env, OmniscientColour(), seed=seed)
        assert episode.steps == 1 and episode.terminated
        np.testing.assert_array_equal(episode.colours[1], goal_colours(n))


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8, 11, 24, 50])
def test_counting_protocol_steady_state_is_a_fixed_point(n: int) -> None:
    # docs/controllers.md#counting-protocol: every robot sends its hop count from the nearer end plus one (the ends send 1).
    index = np.arange(n)
    sent = np.minimum(index, n - 1 - index) + 1
    inner = index[1:-1]
    colours, messages = counting_protocol(sent[inner - 1], sent[inner + 1], n)
    np.testing.assert_array_equal(colours, goal_colours(n)[1:-1])
    np.testing.assert_array_equal(messages, sent[inner])
    # Nothing received: red (no "off" in the action space) and "not informed".
    colours, messages = counting_protocol(np.zeros(3), np.zeros(3), n)
    assert messages.tolist() == [0, 0, 0]


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10, 15, 20, 31, 50])
def test_counting_protocol_reaches_the_goal_colours_within_n_over_2_plus_1_steps(n: int) -> None:
    env = ColourEnv(n_robots=n, avg_gap=8, end_message=1, terminate_when_solved=True)
    runs = [run_episode(env, ManualColour(), seed=s) for s in range(6)]
    for episode in runs:
        assert episode.terminated and episode.steps <= n / 2 + 1
        np.testing.assert_array_equal(episode.colours[-1], goal_colours(n))
        # The information travels one robot per step from each end: it cannot be faster.
        assert episode.steps >= (n - 1) // 2


def test_manual_colour_needs_ends_that_send_1() -> None:
    env = ColourEnv(end_message=0)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="end_message=1"):
        ManualColour()(obs, env)


@pytest.mark.parametrize(
    ("cls", "policy", "kwargs"),
    [
        (DistributeEnv, OmniscientDistribute(), {}),
        (DistributeEnv, ManualDistribute(), {}),
        (ColourEnv, OmniscientColour(), {}),
        (ColourEnv, ManualColour(), {"end_message": 1}),
    ],
)
def test_controllers_act_the_same_with_flat_spaces(cls, policy, kwargs: dict) -> None:
    plain = run_episode(cls(**kwargs), policy, seed=7)
    flat = run_episode(cls(flat_observation=True, flat_action=True, **kwargs), policy, seed=7)
    np.testing.assert_array_equal(plain.positions, flat.positions)
    np.testing.assert_array_equal(plain.colours, flat.colours)
    np.testing.assert_array_equal(plain.messages, flat.messages)


def test_controllers_compare_on_the_same_rows() -> None:
    env = DistributeEnv(n_robots=6, avg_gap=13)
    env.reset(seed=21)
    row = env.state_dict()["positions"][:, 0].tolist()
    expert = run_episode(env, OmniscientDistribute(), seed=0, options={"positions": row})
    manual = run_episode(env, ManualDistribute(), seed=0, options={"positions": row})
    np.testing.assert_array_equal(expert.positions[0], manual.positions[0])
    assert expert.inner_distances()[-1].max() <= 0.1


@pytest.mark.parametrize(
    ("task", "name", "kwargs", "exact"),
    [
        ("distribute", "manual", {}, True),
        ("colour", "manual", {"end_message": 1}, True),
        ("colour", "omniscient", {}, True),
        # The vector policy reads the poses from the float32 "state", the PettingZoo one from the world.
        ("distribute", "omniscient", {}, False),
    ],
)
def test_one_controller_table_drives_the_pettingzoo_and_the_vector_env_alike(task: str, name: str, kwargs: dict, exact: bool) -> None:
    from thymio_swarm_env import ControllerPolicy, ThymioRowEnv, VecControllerPolicy, make_vec_env

    settings = {"n_robots": 7, "avg_gap": 13, "max_cycles": 12, "terminate_when_solved": False, **kwargs}
    pz = ThymioRowEnv(task, **settings)
    observations, _ = pz.reset(seed=3)
    policy = ControllerPolicy(task, name)
    states = [pz.state()]
    while pz.agents:
        observations, *_ = pz.step(policy(observations, pz))
        states.append(pz.state())
    vec = make_vec_env(task, 1, seed=3, **settings)
    rollout = vec.rollout(12, VecControllerPolicy(vec, name), break_when_any_done=False)
    vec_states = np.concatenate([rollout["state"][0, :1].numpy(), rollout["next", "state"][0].numpy()])
    if exact:
        np.testing.assert_array_equal(vec_states, np.stack(states))
    else:
        np.testing.assert_allclose(vec_states, np.stack(states), atol=1e-3)
