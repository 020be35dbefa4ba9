"""Drive kinematics, motor noise and collisions against the physics of docs/robot-model.md (drive and motor noise, collisions)."""

from __future__ import annotations

import numpy as np
import pytest

from thymio_swarm_env.sim import World
from thymio_swarm_env.sim.robot import HULL_CM, MAX_WHEEL_SPEED_CM_S, MOTOR_NOISE_FRACTION, WHEEL_DISTANCE_CM


def drive(world: World, left: float, right: float, steps: int, index: int = 0) -> None:
    for _ in range(steps):
        world.motor_targets[index] = (left, right)
        world.step(0.1)


def test_free_robot_drives_ten_cm_in_one_second_without_noise():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0)], [0.3])
    drive(world, 10.0, 10.0, 10)
    np.testing.assert_allclose(world.positions[0], 10.0 * np.array([np.cos(0.3), np.sin(0.3)]), atol=1e-9)
    assert world.angles[0] == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_free_robot_with_motor_noise_stays_within_the_noise_band(seed):
    world = World(seed=seed, sensor_noise=False, motor_noise=True)
    world.add_robots([(0.0, 0.0)])
    drive(world, 10.0, 10.0, 10)
    travelled = np.hypot(*world.positions[0])
    assert travelled != 10.0
    assert abs(travelled - 10.0) <= 10.0 * MOTOR_NOISE_FRACTION + 1e-9
    # Each wheel's speed was within 2.7 % of the target at every step.
    assert np.all(np.abs(world.wheel_speeds - 10.0) <= 10.0 * MOTOR_NOISE_FRACTION + 1e-12)


def test_different_wheel_speeds_follow_the_arc_of_the_kinematics():
    left, right, seconds = 4.0, 8.0, 3.0
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0)])
    drive(world, left, right, int(seconds / 0.1))
    v, omega = (left + right) / 2, (right - left) / WHEEL_DISTANCE_CM
    radius = v / omega
    expected = radius * np.array([np.sin(omega * seconds), 1 - np.cos(omega * seconds)])
    assert world.angles[0] == pytest.approx(omega * seconds, abs=1e-9)
    # Mid-step heading integration is exact in direction; its chord length errs by O((w dt)^2).
    np.testing.assert_allclose(world.positions[0], expected, atol=2e-3)


def test_spinning_on_the_spot_does_not_move_the_centre():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(5.0, -2.0)])
    drive(world, -3.0, 3.0, 7)
    np.testing.assert_allclose(world.positions[0], (5.0, -2.0), atol=1e-12)
    assert world.angles[0] == pytest.approx(7 * 0.1 * 6.0 / WHEEL_DISTANCE_CM)


def test_wheel_speed_is_clamped_to_the_motor_limit():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0)])
    drive(world, 100.0, 100.0, 1)
    assert world.positions[0, 0] == pytest.approx(MAX_WHEEL_SPEED_CM_S * 0.1)


def hull_in_world(world: World, i: int) -> np.ndarray:
    c, s = np.cos(world.angles[i]), np.sin(world.angles[i])
    return HULL_CM @ np.array([[c, s], [-s, c]]) + world.positions[i]


def hulls_overlap(world: World, a: int, b: int) -> float:
    """Penetration depth (cm) of two robots' hulls by the separating-axis theorem (0 if apart)."""
    pa, pb = hull_in_world(world, a), hull_in_world(world, b)
    depth = np.inf
    for poly in (pa, pb):
        edges = np.roll(poly, -1, axis=0) - poly
        for normal in np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]:
            ra, rb = pa @ normal, pb @ normal
            depth = min(depth, min(ra.max(), rb.max()) - max(ra.min(), rb.min()))
    return max(depth, 0.0)


def test_pushing_moves_both_at_half_speed_and_hulls_never_interpenetrate():
    """docs/robot-model.md#collisions: a robot at 10 cm/s pushes a robot with motors at 0 at about 5 cm/s."""
    world = World(seed=0, sensor_noise=False, motor_noise=True)
    world.add_robots([(0.0, 0.0), (11.0, 0.0)])
    start = world.positions.copy()
    for _ in range(20):
        before = world.positions.copy()
        drive(world, 10.0, 10.0, 1)
        step = world.positions[:, 0] - before[:, 0]
        # Both advance about 0.5 cm per 0.1 s step (the pusher's noise is 2.7 %).
        np.testing.assert_allclose(step, 0.5, atol=0.5 * MOTOR_NOISE_FRACTION + 1e-6)
        assert hulls_overlap(world, 0, 1) < 1e-6
    pushed = (world.positions[1, 0] - start[1, 0]) / 2.0
    assert pushed == pytest.approx(5.0, rel=MOTOR_NOISE_FRACTION)


def test_head_on_robots_stop_each_other():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (17.0, 0.0)], [0.0, np.pi])
    world.motor_targets[:] = 10.0
    for _ in range(20):
        world.step(0.1)
        assert hulls_overlap(world, 0, 1) < 1e-6
    # They meet nose to nose in the middle and block each other; the faceted noses let them slide
    # sideways a little, as polygons do.
    assert 0.0 < world.positions[0, 0] < 1.5
    assert 15.5 < world.positions[1, 0] < 17.0
    # Then they slide past each other (docs/robot-model.md#collisions): never through each other,
    # and as mirror images, since the scene is symmetric about the point (8.5, 0).
    for _ in range(30):
        world.step(0.1)
        assert hulls_overlap(world, 0, 1) < 1e-6
        np.testing.assert_allclose(world.positions[0] + world.positions[1], [17.0, 0.0], atol=1e-9)
    assert world.positions[0, 0] > world.positions[1, 0] and abs(world.positions[0, 1]) >= 5.5 - 1e-6


def test_chain_of_robots_is_pushed_without_interpenetration():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(11.0 * i, 0.0) for i in range(4)])
    for _ in range(30):
        world.motor_targets[0] = (12.0, 12.0)
        world.step(0.1)
    gaps = np.diff(world.positions[:, 0])
    assert np.all(gaps >= 11.0 - 0.01)
    assert world.positions[3, 0] > 33.0 + 5.0


def test_robots_collide_at_any_angle():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (12.0, 3.0)], [0.4, 2.0])
    for _ in range(30):
        world.motor_targets[0] = (8.0, 9.0)
        world.step(0.1)
        assert hulls_overlap(world, 0, 1) < 1e-3


def test_a_fixed_robot_is_a_wall():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (11.5, 0.0)], fixed=[False, True])
    world.motor_targets[:] = 10.0  # the fixed robot's own wheels are ignored too
    for _ in range(10):
        world.step(0.1)
        assert hulls_overlap(world, 0, 1) < 1e-6
    np.testing.assert_allclose(world.positions, [(0.5, 0.0), (11.5, 0.0)], atol=1e-6)
    assert np.all(world.wheel_speeds[1] == 0)


def test_sense_updates_readings_without_moving():
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (20.0, 0.0)])
    world.comm_enabled[:] = True
    world.comm_tx[:] = [3, 4]
    assert len(world.comm_receiver) == 0
    world.motor_targets[:] = 5.0
    world.sense()
    assert sorted(world.comm_payload.tolist()) == [3, 4]
    np.testing.assert_array_equal(world.positions, [(0.0, 0.0), (20.0, 0.0)])


def test_a_row_squeezed_between_fixed_ends_does_not_interpenetrate():
    world = World(seed=0, sensor_noise=False, motor_noise=True)
    n = 7
    world.add_robots(
        np.column_stack([np.arange(n) * 12.0, np.zeros(n)]), fixed=[True] + [False] * (n - 2) + [True]
    )
    for _ in range(30):
        world.motor_targets[:] = 16.6
        world.step(0.1)
        assert max(hulls_overlap(world, i, i + 1) for i in range(n - 1)) < 2e-3
    assert world.positions[-1, 0] == 12.0 * (n - 1)
