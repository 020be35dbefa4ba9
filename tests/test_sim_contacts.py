"""The compiled narrow phase against pymunk's own: the same contacts, bit for bit."""

import numpy as np
import pymunk
from pymunk._chipmunk import lib

from thymio_swarm_env.sim import contacts
from thymio_swarm_env.sim.robot import HULL_CM


def pymunk_contacts(positions: np.ndarray, angles: np.ndarray, i: int, j: int) -> tuple[int, list[float]]:
    """Robots i and j as pymunk bodies posed through pymunk's API, and their contacts as the
    kernel reports them (pymunk's arbiter arithmetic: depth = ((b - pj) - (a - pi) + (pj - pi)) . n)."""
    shapes = []
    for k in (i, j):
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.angle = float(angles[k])
        body.position = tuple(positions[k])
        shapes.append(pymunk.Poly(body, [tuple(v) for v in HULL_CM]))
        shapes[-1].cache_bb()
    # pymunk's C function itself: `Shape.shapes_collide` refuses pairs that do not touch.
    found = lib.cpShapesCollide(shapes[0]._shape, shapes[1]._shape)
    if found.count == 0:
        return 0, [0.0] * 4
    n = found.normal
    row = [n.x, n.y, 0.0, 0.0]
    (xi, yi), (xj, yj) = positions[i], positions[j]
    for c in range(found.count):
        (ax, ay), (bx, by) = (found.points[c].pointA.x, found.points[c].pointA.y), (found.points[c].pointB.x, found.points[c].pointB.y)
        row[2 + c] = (((bx - xj) - (ax - xi)) + (xj - xi)) * n.x + (((by - yj) - (ay - yi)) + (yj - yi)) * n.y
    return found.count, row


def crowd(seed: int, n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-25, 25, (n, 2)) + rng.uniform(-1e3, 1e3, 2), rng.uniform(-10, 10, n)


def test_contacts_are_pymunks_bit_for_bit():
    hulls = contacts.Hulls()
    seen = {1: 0, 2: 0}
    for seed in range(6):
        positions, angles = crowd(seed)
        first, second = np.triu_indices(len(angles), 1)
        pairs, counts, floats = contacts.pair_contacts(
            first, second, np.empty(0, dtype=bool), positions, angles, hulls.handles
        )
        assert len(pairs) > 50
        for (i, j), count, row in zip(pairs, counts, floats):
            expected_count, expected = pymunk_contacts(positions, angles, i, j)
            assert count == expected_count and row.tolist() == expected, (seed, i, j)
            seen[int(count)] += 1
    # Both kinds of contact (a vertex in an edge, two edges overlapping) occurred.
    assert min(seen.values()) > 20, seen


def test_pairs_apart_are_dropped_and_only_involved_robots_are_tested():
    hulls = contacts.Hulls()
    positions, angles = crowd(7)
    first, second = np.triu_indices(len(angles), 1)
    everyone = np.empty(0, dtype=bool)
    pairs, _, _ = contacts.pair_contacts(first, second, everyone, positions, angles, hulls.handles)
    kept = {tuple(p) for p in pairs.tolist()}
    for i, j in zip(first.tolist(), second.tolist()):
        if (i, j) not in kept:
            assert pymunk_contacts(positions, angles, i, j)[0] == 0, (i, j)
    involved = np.zeros(len(angles), dtype=bool)
    involved[[3, 11]] = True
    some, _, _ = contacts.pair_contacts(first, second, involved, positions, angles, hulls.handles)
    assert len(some) and all(i in (3, 11) or j in (3, 11) for i, j in some.tolist())
    assert {tuple(p) for p in some.tolist()} == {p for p in kept if 3 in p or 11 in p}


def test_coincident_robots_are_kept_without_contacts():
    hulls = contacts.Hulls()
    positions = np.array([[5.0, 5.0], [5.0, 5.0 + 1e-7], [40.0, 0.0]])
    pairs, counts, floats = contacts.pair_contacts(
        np.array([0, 0, 1]), np.array([1, 2, 2]), np.empty(0, dtype=bool), positions, np.zeros(3), hulls.handles
    )
    assert pairs.tolist() == [[0, 1]] and counts.tolist() == [0] and floats.tolist() == [[0.0] * 4]
