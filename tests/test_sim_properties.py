"""Property-based tests: random scenes, overlapping starts included, stay physical after a step."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from thymio_swarm_env.sim import World
from thymio_swarm_env.sim.robot import (
    COMM_CUTOFF,
    COMM_MAX,
    HULL_CM,
    MAX_PAYLOAD,
    PROX_CUTOFF,
    PROX_MAX,
    RAY_LENGTH_CM,
)

#: Largest interpenetration (cm) of two hulls, not both fixed, left after a step.
PENETRATION_TOLERANCE_CM = 1e-3
#: Closest centres of two fixed robots in a scene (two bounding diameters and a robot between).
WALL_SPACING_CM = 48.0

coordinate = st.floats(-30.0, 30.0, allow_nan=False)
# Whole-centimetre positions make coincident and exactly touching robots common.
grid = st.integers(-20, 20).map(float)


@st.composite
def scenes(draw: st.DrawFn) -> dict:
    n = draw(st.integers(1, 10))
    point = st.tuples(coordinate, coordinate) | st.tuples(grid, grid)
    positions = draw(st.lists(point, min_size=n, max_size=n))
    # Some starts repeat another robot's position exactly.
    for i in range(1, n):
        if draw(st.booleans()) and draw(st.booleans()):
            positions[i] = positions[draw(st.integers(0, i - 1))]
    fixed = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    # Fixed robots are walls: no two stand closer than a free robot can pass between.
    walls = np.array(positions)[fixed]
    assume(all(np.hypot(*(p - q)) >= WALL_SPACING_CM for k, p in enumerate(walls) for q in walls[:k]))
    return {
        "positions": np.array(positions),
        "angles": np.array(draw(st.lists(st.floats(-np.pi, np.pi) | st.just(0.0), min_size=n, max_size=n))),
        "fixed": fixed,
        "targets": np.array(draw(st.lists(st.tuples(*[st.floats(-20.0, 20.0)] * 2), min_size=n, max_size=n))),
        "comm": np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))),
        "seed": draw(st.integers(0, 2**32 - 1)),
    }


def hull(position: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return HULL_CM @ np.array([[c, s], [-s, c]]) + position


def penetration(a: np.ndarray, b: np.ndarray) -> float:
    """Penetration depth (cm) of two convex polygons by the separating-axis theorem (0 if apart)."""
    depth = np.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for normal in np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]:
            ra, rb = a @ normal, b @ normal
            depth = min(depth, min(ra.max(), rb.max()) - max(ra.min(), rb.min()))
    return max(depth, 0.0)


def in_range(values: np.ndarray, cutoff: float, top: float) -> bool:
    return bool(np.all((values == 0) | ((values >= cutoff) & (values <= top))))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_a_step_leaves_random_scenes_physical(scene):
    world = World(seed=scene["seed"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or invalid-value warnings from the kernels
        world.add_robots(scene["positions"], scene["angles"], fixed=scene["fixed"])
        world.comm_enabled[:] = scene["comm"]
        world.comm_tx[:] = np.arange(world.n_robots) % (MAX_PAYLOAD + 1)
        for _ in range(3):
            world.motor_targets[:] = scene["targets"]
            world.step(0.1)
    for values in (world.positions, world.angles, world.prox_values, world.comm_intensities, world.ray_distances):
        assert np.all(np.isfinite(values))
    assert np.all(world.positions[scene["fixed"]] == scene["positions"][scene["fixed"]])
    assert np.all((world.ray_distances >= 0) & (world.ray_distances <= RAY_LENGTH_CM))
    assert in_range(world.prox_values, PROX_CUTOFF, PROX_MAX)
    assert in_range(world.comm_intensities, COMM_CUTOFF, COMM_MAX)
    assert np.all(world.comm_intensities == np.trunc(world.comm_intensities))
    assert np.all(world.comm_receiver != world.comm_sender)
    hulls = [hull(p, a) for p, a in zip(world.positions, world.angles)]
    for i in range(world.n_robots):
        for j in range(i + 1, world.n_robots):
            if not (scene["fixed"][i] and scene["fixed"][j]):
                assert penetration(hulls[i], hulls[j]) < PENETRATION_TOLERANCE_CM, (i, j)


def test_coincident_robots_are_separated_along_the_x_axis_by_index():
    """The separation itself used to park robot 3 exactly on robot 2, where no contact normal
    exists; they stayed fully overlapped for good."""
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([[1, 0], [3, 0], [-14, 0], [0, 0]], fixed=[True, False, False, False])
    world.step(0.1)
    x = world.positions[:, 0]
    assert np.all(world.positions[:, 1] == 0)
    # Robot 2 (the lower index) ends behind robot 3, a robot length apart, and robot 3 against
    # the fixed robot 0.
    assert x[2] < x[3] < x[0] < x[1]
    np.testing.assert_allclose(np.diff(x[[2, 3, 0]]), 11.0, atol=1e-3)
    before = world.positions.copy()
    world.step(0.1)
    assert np.array_equal(world.positions, before)


def test_robots_started_on_one_spot_come_apart_the_same_way_every_time():
    def run() -> np.ndarray:
        world = World(seed=3, sensor_noise=False, motor_noise=False)
        world.add_robots([[5.0, 5.0]] * 3, [0.0, 0.0, 0.0])
        world.step(0.1)
        return world.positions

    first = run()
    assert np.array_equal(first, run())
    order = np.argsort(first[:, 0])
    assert order.tolist() == [0, 1, 2]
    assert np.all(np.diff(first[order, 0]) >= 11.0 - 1e-3)
