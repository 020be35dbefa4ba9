"""The pyenki-compatible face, determinism, the array interface and bad input."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

from thymio_swarm_env.sim import ProxCommEvent, Thymio2, World
from thymio_swarm_env.sim.geometry import neighbour_pairs


def noisy_row(seed: int, n: int = 8) -> World:
    world = World(seed=seed, sensor_noise=True, motor_noise=True)
    world.add_robots(np.column_stack([np.arange(n) * 16.0, np.zeros(n)]))
    world.comm_enabled[:] = True
    world.comm_tx[:] = np.arange(n) + 1
    return world


def run(world: World, steps: int = 40) -> list[np.ndarray]:
    trace = []
    for t in range(steps):
        world.motor_targets[:] = np.sin(t + np.arange(world.n_robots))[:, None] * 12.0
        world.step(0.1)
        trace += [
            world.positions.copy(),
            world.angles.copy(),
            world.prox_values.copy(),
            world.prox_comm.copy(),
        ]
    return trace


def test_same_seed_gives_bit_identical_trajectories():
    a, b = run(noisy_row(7)), run(noisy_row(7))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_different_seeds_differ():
    a, b = run(noisy_row(7)), run(noisy_row(8))
    assert not all(np.array_equal(x, y) for x, y in zip(a, b))


def test_pyenki_face_reads_and_writes_the_world():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    a, b = Thymio2(position=(0, 0), angle=0), Thymio2()
    b.position = (15.0, 0.0)
    for robot in (a, b):
        robot.prox_comm_enable = True
        world.add_object(robot)
    a.prox_comm_tx, b.prox_comm_tx = 111, 222
    a.set_led_top(red=1.0)
    a.motor_left_target = a.motor_right_target = 5.0
    world.step(0.1)
    assert a.position == pytest.approx((0.5, 0.0))
    assert isinstance(a.angle, float)
    assert a.led_top == (1.0, 0.0, 0.0)
    assert len(a.prox_values) == 7 and a.prox_values[2] > 1000  # b is 3.5 cm ahead
    (event,) = a.prox_comm_events
    assert isinstance(event, ProxCommEvent)
    assert event.rx == 222 and len(event.payloads) == 7 and len(event.intensities) == 7
    assert all(p == (222 if i > 0 else 0) for p, i in zip(event.payloads, event.intensities))
    assert b.prox_comm_events[0].rx == 111
    assert world.robots == [a, b]


def test_control_step_is_called_each_step_like_pyenki():
    class Forward(Thymio2):
        def controlStep(self, dt: float) -> None:
            self.motor_left_target = self.motor_right_target = 10.0

    world = World(seed=0, sensor_noise=False, motor_noise=False)
    robot = Forward()
    world.add_object(robot)
    for _ in range(3):
        world.step(0.1)
    assert robot.position[0] == pytest.approx(3.0)


def test_array_added_robots_have_thymio_views():
    world = World(seed=0)
    world.add_robots([(0, 0), (20, 0)])
    robots = world.robots
    robots[1].motor_left_target = 3.0
    assert world.motor_targets[1, 0] == 3.0
    robots[0].position = (1.0, 2.0)
    np.testing.assert_array_equal(world.positions[0], (1.0, 2.0))


def test_received_messages_split_behind_and_front():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0, 0), (20, 0), (40, 0)])
    world.comm_enabled[:] = True
    world.comm_tx[:] = [5, 6, 7]
    world.step(0.1)
    behind, front = world.received_messages()
    assert behind[1] == 5 and front[1] == 7
    assert behind[0] == 0 and front[0] == 6
    assert behind[2] == 6 and front[2] == 0


def test_a_robot_receives_with_its_own_communication_off_and_never_hears_itself():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0, 0), (20, 0)])
    world.comm_enabled[:] = [False, True]
    world.comm_tx[:] = [9, 4]
    world.step(0.1)
    assert world.comm_receiver.tolist() == [0] and world.comm_sender.tolist() == [1]


def test_neighbour_search_is_linear_in_a_long_row():
    for n in (40, 400):  # both sides of the dense / k-d tree switch
        positions = np.column_stack([np.arange(n) * 20.0, np.zeros(n)])
        i, j = neighbour_pairs(positions, 64.0)
        assert len(i) == 6 * n - 12  # three neighbours on each side, fewer at the ends
        assert np.all(np.abs(positions[i, 0] - positions[j, 0]) <= 64.0) and np.all(i != j)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_motor_target_is_rejected(bad):
    world = World(seed=0)
    (robot,) = [Thymio2()]
    world.add_object(robot)
    with pytest.raises(ValueError, match="motor_left_target"):
        robot.motor_left_target = bad
    world.motor_targets[0, 1] = bad
    with pytest.raises(ValueError, match="motor target"):
        world.step(0.1)


def test_received_messages_when_only_one_side_talks():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0, 0), (20, 0)])
    world.comm_enabled[:] = [False, True]
    world.comm_tx[:] = [0, 9]
    world.step(0.1)
    behind, front = world.received_messages()
    assert behind.tolist() == [0, 0] and front.tolist() == [9, 0]


@pytest.mark.parametrize("payload", [-1, 2048, 3.5, True, None, "5"])
def test_payload_outside_eleven_bits_is_rejected(payload):
    world = World(seed=0)
    robot = Thymio2()
    world.add_object(robot)
    with pytest.raises(ValueError, match="0 ... 2047"):
        robot.prox_comm_tx = payload
    if isinstance(payload, int) and not isinstance(payload, bool):
        world.comm_tx[0] = payload
        with pytest.raises(ValueError, match="prox_comm_tx"):
            world.step(0.1)


@pytest.mark.parametrize("pose", [(math.nan, 0.0), (0.0, math.inf)])
def test_non_finite_pose_is_rejected(pose):
    world = World(seed=0)
    with pytest.raises(ValueError, match="position"):
        world.add_robots([pose])
    robot = Thymio2()
    world.add_object(robot)
    with pytest.raises(ValueError, match="position"):
        robot.position = pose
    with pytest.raises(ValueError, match="angle"):
        robot.angle = math.nan
    with pytest.raises(ValueError, match="position must be finite"):
        Thymio2(position=pose)  # refused when made, as when set


def test_a_robot_is_made_with_a_checked_pose():
    with pytest.raises(ValueError, match=r"position must be \(x, y\), got shape \(3,\)"):
        Thymio2(position=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="angle"):
        Thymio2(angle=math.inf)
    robot = Thymio2(position=(1, 2), angle=0.5)
    assert (robot.position, robot.angle) == ((1.0, 2.0), 0.5)


@pytest.mark.parametrize("dt", [-0.1, 0.0, math.nan, 0.6, "a", "0.1", True, None])
def test_bad_dt_is_rejected(dt):
    world = World(seed=0)
    world.add_robots([(0, 0)])
    with pytest.raises(ValueError, match="dt") as error:
        world.step(dt)
    # Only a step that is too long is worth splitting.
    assert ("split them" in str(error.value)) == (dt == 0.6)


def test_bad_led_and_shapes_are_rejected():
    world = World(seed=0)
    robot = Thymio2()
    world.add_object(robot)
    with pytest.raises(ValueError, match="set_led_top"):
        robot.set_led_top(red=1.5)
    world.led_top[0] = (0.0, math.nan, 0.0)
    with pytest.raises(ValueError, match="led_top"):
        world.step(0.1)
    with pytest.raises(ValueError, match=r"shape \(K, 2\)"):
        world.add_robots([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="already in a world"):
        world.add_object(robot)


def test_standing_still_redraws_noise_and_follows_changes_in_who_transmits():
    world = World(seed=1, sensor_noise=True, motor_noise=True)
    world.add_robots([(0, 0), (18, 0)])
    world.step(0.1)
    assert len(world.comm_receiver) == 0
    first = world.prox_values.copy()
    world.comm_enabled[:] = [True, False]
    world.step(0.1)
    assert world.comm_receiver.tolist() == [1] and world.comm_sender.tolist() == [0]
    # Nothing moved, but every non-zero reading got fresh noise.
    seen = first > 0
    assert seen.any() and np.all(world.prox_values[seen] != first[seen])
    np.testing.assert_array_equal(world.prox_values == 0, first == 0)
    world.comm_enabled[:] = False
    world.step(0.1)
    assert len(world.comm_receiver) == 0 and not world.prox_comm.any()
    # The centre ray of the front sensor (x = 7.95) meets the back of the robot ahead (x = 15).
    assert world.ray_distances[0, 2, 2] == pytest.approx(18.0 - 3.0 - 7.95)


def test_bad_poses_and_rebound_arrays_are_rejected_with_their_names():
    world = World(seed=0)
    world.add_robots([(0, 0), (20, 0)])
    with pytest.raises(ValueError, match="positions"):
        world.set_poses([0, 1], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="angles"):
        world.set_poses([0, 1], [(0, 0), (20, 0)], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="indices"):
        world.set_poses([True, False], [(1, 1)])
    with pytest.raises(ValueError, match="positions"):
        world.add_robots([(0, 0), (1,)])
    with pytest.raises(ValueError, match="read-only"):
        world.positions[0] = (5.0, 5.0)
    world.motor_targets = np.zeros((3, 2))
    with pytest.raises(ValueError, match="motor_targets"):
        world.step(0.1)
    world.motor_targets = np.zeros((2, 2))
    world.comm_tx = np.array([1.5, 3.0])
    with pytest.raises(ValueError, match="prox_comm_tx"):
        world.step(0.1)


@pytest.mark.parametrize("spread", [(1.0, 0.3), (300.0, 0.3)])
def test_neighbour_search_finds_exactly_the_close_pairs_of_a_crowd(spread):
    """Above the dense limit the pairs come from a grid of cells (a crowd) or a sweep (robots
    spread far apart: 150 robots over 900 m); either must find every pair within the radius and
    nothing else, as testing all pairs does."""
    rng = np.random.default_rng(4)
    positions = rng.uniform(-150.0, 150.0, (150, 2)) * spread
    positions[1::3] = positions[::3][: len(positions[1::3])] + rng.uniform(-30, 30, (len(positions[1::3]), 2))
    i, j = neighbour_pairs(positions, 40.0)
    d = np.hypot(*(positions[:, None] - positions[None]).transpose(2, 0, 1))
    expected = {(a, b) for a, b in zip(*np.nonzero(d <= 40.0)) if a != b}
    assert set(zip(i.tolist(), j.tolist())) == expected and len(i) == len(expected)
    half = len(i) // 2
    assert np.all(i[:half] < j[:half]) and np.array_equal(i[half:], j[:half])


def test_a_copied_or_pickled_world_steps_as_the_original_bit_for_bit():
    world = World(seed=1)
    world.add_robots([(0, 0), (11.5, 0.3), (23, -0.2)], [0.0, 3.0, 0.1])
    world.comm_enabled[:] = True
    world.motor_targets[:] = [[5, 6], [-3, 2], [12, 12]]
    for _ in range(3):
        world.step(0.1)
    copies = [copy.deepcopy(world), pickle.loads(pickle.dumps(world))]
    for _ in range(40):
        for w in (world, *copies):
            w.step(0.1)
    for other in copies:
        assert other.positions.tobytes() == world.positions.tobytes()
        assert other.prox_values.tobytes() == world.prox_values.tobytes()
        assert other.prox_comm.tobytes() == world.prox_comm.tobytes()


@pytest.mark.parametrize("seed", [-1, 1.5, "7", True])
def test_bad_seed_is_refused_with_our_message(seed):
    with pytest.raises(ValueError, match=r"seed must be None or an integer >= 0, got "):
        World(seed=seed)


def test_step_stats_are_a_public_record():
    """`World.stats` says how many separation passes the last step took, and, with `profile`,
    where its CPU time went."""
    world = World(seed=0, sensor_noise=False, motor_noise=False, profile=True)
    world.add_robots([(0.0, 0.0), (11.5, 0.0)])
    world.motor_targets[0] = 10.0
    world.step(0.1)
    # One pass separates the two, the next finds them apart.
    assert world.stats.collision_passes == 2
    assert world.stats.sensing_s > 0 and world.stats.collisions_s > 0
    world.set_poses([1], [(30.0, 0.0)])
    world.profile = False
    world.step(0.1)
    assert world.stats == (0, 0.0, 0.0, 0.0)
