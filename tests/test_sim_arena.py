"""Proximity sensing and communication in arenas and among obstacles, against Enki's ground truth
(tests/data/enki/walls/, from a noise-free build), rebuilt case by case as Enki's were: a fresh
world, the objects, then the robot(s), motors at 0, one step of 0.1 s, then the readings."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from thymio_swarm_env.sim import CircularObject, RectangularObject, World
from thymio_swarm_env.sim.robot import (
    COMM_D_OFFSET_CM,
    COMM_GAIN,
    COMM_MAX,
    PROX_C_CM,
    PROX_M,
    PROX_MAX,
    RAY_LENGTH_CM,
    RAY_OFFSETS_RAD,
    SENSOR_POS_CM,
)

WALLS = Path(__file__).resolve().parent / "data" / "enki" / "walls"
#: The tolerances of the robot-robot fidelity tests (tests/test_sim_fidelity.py).
PROX_RTOL, COMM_ATOL = 5e-3, 2
#: Farthest sensor-to-surface distance at which a flat surface at right angles reads above the
#: cut-off of 1000: 4505 / (1 + 2 (d - c)^2 / m) = 1000.
MAX_SEEN_CM = PROX_C_CM + float(np.sqrt(PROX_M * (PROX_MAX / 1000 - 1) / 2))


@cache
def reference(name: str) -> dict:
    return json.loads((WALLS / name).read_text())


def cases(name: str, *subsets: str) -> list[dict]:
    return [c for c in reference(name)["cases"] if c["subset"] in subsets]


def quiet_world(*size: float) -> World:
    return World(*size, seed=0, sensor_noise=False, motor_noise=False)


def pyenki_object(spec: dict) -> RectangularObject | CircularObject:
    """The object of a reference case, static (in Enki too the readings do not depend on mass)."""
    if spec["type"] == "rect":
        thing = RectangularObject(spec["l1"], spec["l2"], spec["height"], -1.0, spec["color"])
        thing.angle = spec["angle"]
    else:
        thing = CircularObject(spec["radius"], spec["height"], -1.0, spec["color"])
    thing.position = (spec["x"], spec["y"])
    return thing


def readings(world: World, case: dict) -> np.ndarray:
    world.add_robots([(case["x"], case["y"])], [case["angle"]])
    world.step(0.1)
    return world.prox_values[0]


def assert_matches(ours: np.ndarray, enki: np.ndarray, where: object) -> float:
    """The fidelity tests' rule: 0 exactly where Enki reads 0, within 0.5 % elsewhere; returns the
    largest relative error."""
    assert np.array_equal(ours == 0, enki == 0), (where, ours, enki)
    np.testing.assert_allclose(ours, enki, rtol=PROX_RTOL, err_msg=str(where))
    return float(np.max(np.abs(ours - enki) / np.maximum(enki, 1)))


@pytest.mark.parametrize("subset", ["front", "back", "corner", "corner_other", "wall_colour"])
def test_square_arena_walls_match_enki(subset):
    """Head-on and oblique sweeps to the wall x = 100 (front and back sensors), 45° into every
    corner, and walls of every colour (which no sensor sees)."""
    found = cases("walls_sweep.json", subset)
    assert len(found) == {"front": 330, "back": 90, "corner": 21, "corner_other": 63, "wall_colour": 8}[subset]
    worst = max(assert_matches(readings(quiet_world(100.0, 100.0), c), np.array(c["prox_values"]), c["id"]) for c in found)
    assert worst < 1e-9


def sensor_rays(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Each ray's origin (7, 5, 2) and unit direction (7, 5, 2), for robot 0."""
    points, axes = world.sensor_frames()
    angles = axes[0][:, None] + RAY_OFFSETS_RAD[None, :]
    origins = np.broadcast_to(points[0][:, None, :], (7, 5, 2))
    return origins, np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def test_circular_arena_matches_enki_where_enki_is_right_and_geometry_everywhere():
    """World(50): Enki's inward rays get negative distances and saturate their sensor at 4505
    (docs/simulator.md#where-the-simulator-departs-from-enki); the simulator intersects each ray with the circle. Every reading that Enki
    did not saturate must match it; every ray must end on the circle (or miss it within 48 cm);
    and a sensor farther from the wall than any sensor can see reads 0."""
    found = cases(
        "walls_sweep.json", "circular_front", "circular_back", "circular_tangent", "circular_front_rotated", "circular_centre"
    )
    assert len(found) == 199
    radius = 50.0
    matched = spurious = 0
    for c in found:
        world = quiet_world(radius)
        ours, enki = readings(world, c), np.array(c["prox_values"])
        enki_saturated = enki >= PROX_MAX - 1e-3
        right = ~enki_saturated | (ours >= PROX_MAX - 1e-3)
        assert_matches(ours[right], enki[right], c["id"])
        matched += right.sum()
        spurious += (~right).sum()
        origins, directions = sensor_rays(world)
        d = world.ray_distances[0]
        ends = origins + d[..., None] * directions
        hit = d < RAY_LENGTH_CM
        np.testing.assert_allclose(np.hypot(*ends[hit].T), radius, atol=1e-9)
        assert np.all(np.hypot(*ends[~hit].T) < radius)
        far = radius - np.hypot(*origins[:, 0].T) > MAX_SEEN_CM
        assert np.all(ours[far] == 0), (c["id"], ours)
    # Enki's spurious 4505s, which the simulator does not reproduce, and the rest, which it does.
    assert (matched, spurious) == (199 * 7 - 397, 397)


def test_a_large_circular_arena_reads_as_a_flat_wall():
    """Geometry: over a sensor's reach (about 11 cm) a wall of radius 1 km bends away from a
    straight one by about a micrometre, which changes no reading by 0.1 %."""
    for heading in (0.0, 30.0, 60.0):
        for clearance in (0.5, 2.0, 5.0, 9.0):
            flat = next(
                c
                for c in cases("walls_sweep.json", "front")
                if c["heading_rel_wall_normal_deg"] == heading and c["clearance_cm"] == clearance
            )
            radius = 1e5
            curved = dict(flat, x=flat["x"] - 100 + radius, y=flat["y"] - 50)
            ours = readings(quiet_world(radius), curved)
            enki = np.array(flat["prox_values"])
            assert np.array_equal(ours == 0, enki == 0)
            np.testing.assert_allclose(ours, enki, rtol=1e-3)


@pytest.mark.parametrize(
    "subset",
    ["rect20x20", "circle_r10", "rect20x20_rot45_corner", "none", "height", "colour", "movable_object_static_reading"],
)
def test_obstacles_match_enki(subset):
    """A 20 x 20 box and an r = 10 circle at 5 headings x 30 clearances, a box turned by 45°, no
    object, objects lower than the sensors (invisible below 3.4 cm), colours, and the readings
    of a movable object (which do not depend on its mass)."""
    found = cases("obstacles_sweep.json", subset)
    assert len(found) == {"rect20x20": 150, "circle_r10": 150, "rect20x20_rot45_corner": 30, "none": 1, "height": 12,
                          "colour": 8, "movable_object_static_reading": 4}[subset]
    worst = 0.0
    for c in found:
        world = quiet_world()
        if c["object"] is not None:
            world.add_object(pyenki_object(c["object"]))
        worst = max(worst, assert_matches(readings(world, c), np.array(c["prox_values"]), c["id"]))
    assert worst < 1e-9
    if subset == "height":
        low = [c for c in found if c["object"]["height"] < 3.4]
        assert low and all(not any(c["prox_values"]) for c in low)


def comm_world(case: dict) -> World:
    world = quiet_world(100.0, 100.0) if case["subset"] == "gap20_along_wall_y0" else quiet_world()
    if case["obstacle"] is not None:
        world.add_object(pyenki_object(case["obstacle"]))
    a, b = case["A_start"], case["B_start"]
    world.add_robots([(a["x"], a["y"]), (b["x"], b["y"])], [a["angle"], b["angle"]])
    world.comm_enabled[:] = True
    world.comm_tx[:] = [0, 123]
    world.step(0.1)
    return world


def intensity_with_one_more_slice(enki: float, distance: float) -> float:
    """Enki's intensity with one more slice counted at this sensor-to-sensor distance."""
    s = 0.0 if enki == 0 else 1 / (COMM_GAIN * (COMM_MAX / enki - 1))
    s += 1 / (distance - COMM_D_OFFSET_CM) ** 2
    value = COMM_MAX / (1 + 1 / (s * COMM_GAIN))
    return float(np.trunc(value))


def test_communication_is_blocked_as_in_enki():
    """125 two-robot cases: nothing between them, a thin wall and a small circle at offsets and
    shifts, low obstacles, gap sweeps, a wall parallel to the line of sight. Who hears whom, on
    which sensors and how loud, both ways, and both robots' proximity readings.

    One difference, not about occlusion: on the line between the two centre sensors, which lies
    on the edge between two emitter slices, the simulator counts both slices both ways (edges
    are inclusive), while Enki counts one of them in robot B's reception, a rounding of
    sin(pi) in its angles. B's centre sensor then reads what Enki reads with that one slice
    added."""
    found = reference("comm_occlusion.json")["cases"]
    assert len(found) == 125
    for c in found:
        world = comm_world(c)
        step = c["steps"][0]
        for robot, key, payload in ((0, "A", 123), (1, "B", 0)):
            enki_events = step[key]["events"]
            events = world.events_of(robot)
            where = (c["subset"], c["id"], key)
            assert len(events) == len(enki_events), where
            assert_matches(world.prox_values[robot], np.array(step[key]["prox_values"]), where)
            if not events:
                continue
            ours, enki = np.array(events[0].intensities), np.array(enki_events[0]["intensities"])
            assert events[0].rx == payload
            if key == "B":
                # The sensor-to-sensor distance of the two centre sensors.
                distance = c["centre_distance_cm"] - 2 * SENSOR_POS_CM[2, 0]
                if abs(ours[2] - enki[2]) > COMM_ATOL:
                    assert abs(ours[2] - intensity_with_one_more_slice(enki[2], distance)) <= COMM_ATOL, where
                    ours[2] = enki[2]
            assert np.array_equal(ours > 0, enki > 0), (where, ours, enki)
            assert np.abs(ours - enki).max() <= COMM_ATOL, (where, ours, enki)
    # What the notes single out: a thin wall on the line blocks both ways, a circle on the line
    # does not, and occlusion is decided by the emitter's rays (asymmetric near one robot).
    by_id = {c["id"]: c for c in found}
    assert not comm_world(by_id[1]).events_of(0) and not comm_world(by_id[1]).events_of(1)
    near_a = comm_world(by_id[25])
    assert near_a.events_of(0) and not near_a.events_of(1)


def test_noise_on_wall_readings_is_the_model_s():
    """With sensor noise, readings of a wall scatter around the noise-free value with the sd of
    2.87 that Enki's noisy build shows, and zeros stay 0."""
    case = next(c for c in cases("walls_sweep.json", "front") if c["heading_rel_wall_normal_deg"] == 15 and c["clearance_cm"] == 3.0)
    world = World(100.0, 100.0, seed=4, sensor_noise=True, motor_noise=False)
    world.add_robots([(case["x"], case["y"])], [case["angle"]])
    samples = []
    for _ in range(400):
        world.step(0.1)
        samples.append(world.prox_values[0].copy())
    samples, exact = np.array(samples), np.array(case["prox_values"])
    assert np.all(samples[:, exact == 0] == 0)
    seen = (exact > 0) & (exact < PROX_MAX - 10)
    assert seen.sum() >= 3
    np.testing.assert_allclose(samples[:, seen].mean(axis=0), exact[seen], atol=0.5)
    np.testing.assert_allclose(samples[:, seen].std(axis=0), 2.87, atol=0.4)
