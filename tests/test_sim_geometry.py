"""Ray casting against an independent brute-force caster, rotation invariance, and determinism
in crowded scenes."""

from __future__ import annotations

import numpy as np
import pytest

from thymio_swarm_env.sim import World
from thymio_swarm_env.sim.robot import (
    COMM_CUTOFF,
    COMM_D_OFFSET_CM,
    COMM_GAIN,
    COMM_MAX,
    COMM_RANGE_CM,
    HULL_CM,
    RAY_LENGTH_CM,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SENSOR_AXIS_RAD,
    SENSOR_POS_CM,
    SLICE_MARGIN_CM,
)


def random_scene(rng: np.random.Generator, n: int, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """n robots at random poses whose bounding circles (radius 8) may overlap but whose centres
    are at least 11.3 cm apart, so that hulls rarely interpenetrate."""
    positions: list[np.ndarray] = []
    while len(positions) < n:
        p = rng.uniform(-spread, spread, 2)
        if all(np.hypot(*(p - q)) >= 11.3 for q in positions):
            positions.append(p)
    return np.array(positions), rng.uniform(-np.pi, np.pi, n)


def world_hull(position: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return HULL_CM @ np.array([[c, s], [-s, c]]) + position


def brute_force_rays(positions: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Every ray against every edge of every other hull (segment intersection, no culling)."""
    n = len(positions)
    c, s = np.cos(angles), np.sin(angles)
    rotation = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    origins = positions[:, None] + np.einsum("nij,kj->nki", rotation, SENSOR_POS_CM)  # (n, 7, 2)
    ray_angles = angles[:, None, None] + SENSOR_AXIS_RAD[None, :, None] + RAY_OFFSETS_RAD  # (n, 7, 5)
    u = np.stack([np.cos(ray_angles), np.sin(ray_angles)], -1)
    hulls = positions[:, None] + np.einsum("nij,vj->nvi", rotation, HULL_CM)  # (n, 13, 2)
    edges = np.roll(hulls, -1, axis=1) - hulls
    out = np.full((n, 7, 5), RAY_LENGTH_CM)
    for i in range(n):
        for other in range(n):
            if other == i:
                continue
            w = hulls[other][None, None] - origins[i][:, None, None]  # (7, 1, 13, 2)
            ui = u[i][:, :, None]  # (7, 5, 1, 2)
            e = edges[other]
            den = ui[..., 0] * e[:, 1] - ui[..., 1] * e[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (w[..., 0] * e[:, 1] - w[..., 1] * e[:, 0]) / den
                along_edge = (w[..., 0] * ui[..., 1] - w[..., 1] * ui[..., 0]) / den
            hit = (np.abs(den) > 1e-15) & (t >= 0) & (along_edge >= -1e-12) & (along_edge <= 1 + 1e-12)
            out[i] = np.minimum(out[i], np.where(hit, t, np.inf).min(axis=-1))
            # A sensor inside the other hull reads 0 on all its rays.
            normals = np.stack([e[:, 1], -e[:, 0]], -1)
            inside = (np.einsum("vi,kvi->kv", normals, origins[i][:, None] - hulls[other][None]) <= 0).all(-1)
            out[i][inside] = 0.0
    return out


def test_rays_match_a_brute_force_caster():
    """Three hundred crowded random scenes: every ray of every robot, against a caster that tests
    every edge of every hull with no culling."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        positions, angles = random_scene(rng, 8, 22.0)
        world = World(seed=0, sensor_noise=False, motor_noise=False)
        world.add_robots(positions, angles)
        np.testing.assert_allclose(world.ray_distances, brute_force_rays(positions, angles), atol=1e-9)


def rotated_readings(angle: float, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Readings of a scene (a row, a robot facing it head on 20 cm away, one across) turned by
    `angle` and shifted. Head on, sensor 2 of each robot lies exactly on slice edges of the other's."""
    base = np.array([(0.0, 0.0), (20.0, 0.0), (40.0, 0.0), (76.0, 0.0), (30.0, 25.0)])
    headings = np.array([0.0, 0.0, 0.0, np.pi, -np.pi / 2])
    c, s = np.cos(angle), np.sin(angle)
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots(base @ np.array([[c, s], [-s, c]]) + offset, headings + angle)
    world.comm_enabled[:] = True
    world.sense()
    comm = np.zeros((5, 5, 7))
    comm[world.comm_receiver, world.comm_sender] = world.comm_intensities
    return world.prox_values, comm


def head_on_pair(angle: float) -> np.ndarray:
    """Intensities robot 1 receives from robot 0 facing it 20 cm away, the pair turned by `angle`.
    Each front-centre sensor lies exactly on the edge between two slices of the other's."""
    length = 20.0 + 16.0
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (length * np.cos(angle), length * np.sin(angle))], [angle, angle + np.pi])
    world.comm_enabled[:] = True
    world.sense()
    return world.comm_intensities[world.comm_receiver == 1]


@pytest.mark.parametrize("angle", [0.3, np.pi / 2, np.pi, -2.0])
def test_a_sensor_on_a_slice_edge_is_in_both_slices_at_any_heading(angle):
    np.testing.assert_allclose(head_on_pair(angle), head_on_pair(0.0), atol=1)


def _wrapped(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_head_on_intensities_are_the_model_s_sums_on_and_off_the_slice_edges():
    """The pair of `head_on_pair`, its intensities written out from the model: receiving sensor r
    sums w / (d - 0.2)^2 over the emitting sensors, w the number of the emitter's slices (edges
    included, radius the farther edge ray's hit + 0.5 cm) whose angles hold the line, 0 outside
    the receiver's half-angle. The scene has lines on a slice edge (w = 2) and lines inside one
    slice in the same call, which the simulator settles in two ways (with and without their angles)."""
    length = 20.0 + 16.0
    world = World(seed=0, sensor_noise=False, motor_noise=False)
    world.add_robots([(0.0, 0.0), (length, 0.0)], [0.0, np.pi])
    world.comm_enabled[:] = True
    world.sense()
    points, axes = world.sensor_frames()
    rays = world.ray_distances
    sums, weights = np.zeros(7), []
    for e in range(7):
        for r in range(7):
            v = points[1, r] - points[0, e]
            d = float(np.hypot(*v))
            a = _wrapped(np.arctan2(v[1], v[0]) - axes[0, e])
            b = _wrapped(np.arctan2(-v[1], -v[0]) - axes[1, r])
            w = sum(
                RAY_OFFSETS_RAD[k] - 1e-9 <= a <= RAY_OFFSETS_RAD[k + 1] + 1e-9
                and d <= max(rays[0, e, k], rays[0, e, k + 1]) + SLICE_MARGIN_CM
                for k in range(4)
            )
            w *= abs(b) <= RECEIVER_HALF_ANGLE_RAD and d <= COMM_RANGE_CM
            weights.append(w)
            sums[r] += w / (d - COMM_D_OFFSET_CM) ** 2
    assert 2 in weights and 1 in weights
    with np.errstate(divide="ignore"):
        expected = np.trunc(COMM_MAX / (1 + 1 / (sums * COMM_GAIN)))
    expected[expected < COMM_CUTOFF] = 0.0
    np.testing.assert_allclose(world.comm_intensities[world.comm_receiver == 1][0], expected, atol=1)


@pytest.mark.parametrize("angle", [0.3, np.pi / 2, np.pi, -2.0])
def test_readings_do_not_depend_on_where_the_scene_stands(angle):
    prox0, comm0 = rotated_readings(0.0, np.zeros(2))
    prox, comm = rotated_readings(angle, np.array([123.4, -56.7]))
    np.testing.assert_allclose(prox, prox0, rtol=1e-9)
    # Intensities are truncated to integers, so a rounding difference may move one by 1.
    np.testing.assert_array_equal(comm > 0, comm0 > 0)
    assert np.abs(comm - comm0).max() <= 1


def crowd(seed: int, junk: int) -> bytes:
    # Other worlds built first change pymunk's memory addresses, and with them its contact order.
    others = [World(seed=99) for _ in range(junk)]
    for other in others:
        other.add_robots([(0, 0), (30, 0)])
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(6) * 11.2, np.arange(6) * 11.2), -1).reshape(-1, 2)
    world = World(seed=seed, sensor_noise=True, motor_noise=True)
    world.add_robots(grid, rng.uniform(-0.1, 0.1, len(grid)), fixed=rng.random(len(grid)) < 0.2)
    world.comm_enabled[:] = True
    trace = []
    for _ in range(40):
        world.motor_targets[:] = rng.uniform(-16.6, 16.6, (len(grid), 2))
        world.step(0.1)
        trace += [world.positions.tobytes(), world.angles.tobytes(), world.prox_values.tobytes()]
    return b"".join(trace)


def test_crowded_scenes_are_bit_identical_under_a_seed():
    assert crowd(3, 0) == crowd(3, 7) == crowd(3, 2)
    assert crowd(3, 0) != crowd(4, 0)


def test_the_guessed_entry_edge_gives_the_clipped_distance_bit_for_bit():
    # The hull kernel first guesses the edge a ray enters by and accepts it only when the entry
    # point lies well inside the neighbouring edges; otherwise it clips against all 13 edges.
    # Against that clipping alone (Cyrus-Beck, written out here), rays aimed at points on the
    # edges and within 1e-3 ... 1e-13 cm of the vertices, from all around, agree bit for bit.
    import numba

    from thymio_swarm_env.sim import geometry

    normals, offsets = geometry._HULL_NORMALS, geometry._HULL_OFFSETS

    @numba.njit
    def clipped(lx, ly, dx, dy, limit):
        t_enter, t_exit = -np.inf, np.inf
        for e in range(len(offsets)):
            num = offsets[e] - geometry.fma(normals[e, 1], ly, normals[e, 0] * lx)
            den = geometry.fma(normals[e, 1], dy, normals[e, 0] * dx)
            if den == 0:
                if num < 0:
                    return limit
                continue
            if den < 0:
                t_enter = max(t_enter, num / den)
            else:
                t_exit = min(t_exit, num / den)
        if t_enter > t_exit or t_exit < 0 or t_enter >= limit:
            return limit
        return min(max(t_enter, 0.0), limit)

    rng = np.random.default_rng(3)
    n = 60_000
    vertex = rng.integers(0, len(HULL_CM), n)
    along = rng.uniform(0, 1, n)
    # A third at vertices (nudged by 10^-3 ... 10^-13 cm), the rest anywhere on an edge.
    along[: n // 3] = 10.0 ** rng.uniform(-13, -3, n // 3) * rng.choice([-1, 1], n // 3)
    aim = HULL_CM[vertex] + along[:, None] * (np.roll(HULL_CM, -1, axis=0)[vertex] - HULL_CM[vertex])
    bearing = rng.uniform(-np.pi, np.pi, n)
    origin = aim + rng.uniform(0.5, 40.0, n)[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
    heading = rng.uniform(-np.pi, np.pi, n)
    guessed = hits = 0
    for k in range(n):
        # The target at (cx, cy) with heading `heading`: the ray in the world frame.
        c, s = np.cos(heading[k]), np.sin(heading[k])
        cx, cy = rng.uniform(-50, 50, 2)
        d = aim[k] - origin[k]
        d /= np.hypot(*d)
        ox, oy = cx + c * origin[k, 0] - s * origin[k, 1], cy + s * origin[k, 0] + c * origin[k, 1]
        ux, uy = c * d[0] - s * d[1], s * d[0] + c * d[1]
        wx, wy = cx - ox, cy - oy
        lx, ly = -(c * wx + s * wy), s * wx - c * wy
        dx, dy = c * ux + s * uy, c * uy - s * ux
        got = geometry.ray_to_hull(ox, oy, ux, uy, cx, cy, c, s, RAY_LENGTH_CM)
        assert got == clipped(lx, ly, dx, dy, RAY_LENGTH_CM), k
        guessed += geometry._entry_guess(lx, ly, dx, dy) >= 0
        hits += got < RAY_LENGTH_CM
    # Most rays reach the guess (a first crossing of the arc's circle), and most hit.
    assert guessed > 0.9 * n and hits > 0.9 * n
