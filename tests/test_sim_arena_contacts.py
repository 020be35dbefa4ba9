"""Robots against walls and static obstacles: Enki's trajectories (tests/data/enki/walls/), the
physics where Enki is unphysical (docs/simulator.md#where-the-simulator-departs-from-enki), no
interpenetration, and bad geometry.

Enki applies a wheel target one step late; here a target set before a step moves the robot in that
step (docs/simulator.md#timing-one-difference-from-enki). So our state after step k is compared
with Enki's after step k + 1.
"""

from __future__ import annotations

import ast
import json
import pickle
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import thymio_swarm_env.sim.world as world_module
from thymio_swarm_env.sim import Circle, CircularObject, ConvexPolygon, Rectangle, RectangularObject, World
from thymio_swarm_env.sim.robot import HULL_CM, WHEEL_DISTANCE_CM

WALLS = Path(__file__).resolve().parent / "data" / "enki" / "walls"
DT = 0.1
#: Depth (cm) within which hulls count as touching (contacts.CONTACT_TOLERANCE_CM), with rounding.
TOUCH_CM = 1.1e-4


@cache
def reference(name: str) -> dict:
    return json.loads((WALLS / name).read_text())


def quiet_world(*size: float) -> World:
    return World(*size, seed=0, sensor_noise=False, motor_noise=False)


def hull(position: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return position + HULL_CM @ np.array([[c, s], [-s, c]])


def overlap_depth(a: np.ndarray, b: np.ndarray) -> float:
    """Separating axes, by brute force: how deep two convex polygons (K, 2) overlap (<= 0: apart)."""
    depth = np.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for n in np.column_stack([edges[:, 1], -edges[:, 0]]) / np.hypot(*edges.T)[:, None]:
            pa, pb = a @ n, b @ n
            depth = min(depth, min(pa.max() - pb.min(), pb.max() - pa.min()))
    return depth


def circle_depth(polygon: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """How deep a disc overlaps a convex polygon (<= 0: apart), from the nearest boundary point."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    t = np.clip(np.einsum("ij,ij->i", centre - polygon, edges) / np.einsum("ij,ij->i", edges, edges), 0, 1)
    nearest = np.hypot(*(polygon + t[:, None] * edges - centre).T).min()
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    inside = np.all(np.einsum("ij,ij->i", centre - polygon, normals) <= 0)
    return radius + nearest if inside else radius - nearest


# ---------------------------------------------------------------------------------- walls
def wall_run(label: str) -> tuple[dict, list[tuple[np.ndarray, float, np.ndarray]]]:
    run = next(r for r in reference("walls_dynamics.json")["runs"] if r["label"] == label)
    world = quiet_world(100.0, 100.0)
    start = run["start"]
    world.add_robots([(start["x"], start["y"])], [start["angle"]])
    world.motor_targets[:] = run["motor_targets_cm_s"]
    states = []
    for _ in range(run["n_steps"] - 1):
        world.step(DT)
        states.append((world.positions[0].copy(), float(world.angles[0]), world.prox_values[0].copy()))
    return run, states


def enki_after(run: dict, k: int) -> dict:
    """Enki's state one step later than ours after step k (its one-step motor latency)."""
    return run["trajectory"][k + 2]


@pytest.mark.parametrize("label", ["into_wall_0deg", "along_wall_straight_5"])
def test_head_on_and_straight_along_a_wall_are_enki_s_trajectories(label):
    """Head-on into x = 100 the robot stops with its tip on the wall, at x = 92.0, y = 30.0;
    driving along it at a 2 cm gap it never touches. Pose and readings at every step."""
    run, states = wall_run(label)
    for k, (position, angle, prox) in enumerate(states):
        enki = enki_after(run, k)
        np.testing.assert_allclose(position, (enki["x"], enki["y"]), atol=1e-9)
        assert angle == pytest.approx(enki["angle"], abs=1e-12)
        assert np.array_equal(prox == 0, np.array(enki["prox_values"]) == 0), k
        np.testing.assert_allclose(prox, enki["prox_values"], rtol=5e-3)
    assert tuple(states[-1][0]) == pytest.approx((92.0, 30.0) if label == "into_wall_0deg" else (92.5, 44.5), abs=1e-9)


@pytest.mark.parametrize("label,heading_deg", [("into_wall_30deg", 30), ("into_wall_60deg", 60)])
def test_into_a_wall_at_an_angle_the_robot_slides_at_the_tangential_speed(label, heading_deg):
    """Into the wall at 30° and 60°: first contact at Enki's step (11, 13 and 21 with its
    latency), then x stays at Enki's 92.019 / 92.332 (the hull on the wall) and the heading does
    not change. The robot then slides at the tangential part of its speed, 10 sin(θ) cm/s (5.000,
    8.660): the wall takes the normal part only. Enki slides at 5.163 and 8.833 cm/s, because a
    contact impulse tilts its next step's velocity (docs/simulator.md#where-the-simulator-departs-from-enki)."""
    run, states = wall_run(label)
    theta = np.deg2rad(heading_deg)
    hull_x = [hull(p, a)[:, 0].max() for p, a, _ in states]
    touching = [k for k, x in enumerate(hull_x) if x > 100 - 1e-6]
    enki_touching = [k for k in range(len(states)) if enki_after(run, k)["hull_max_x"] > 100 - 1e-6]
    assert touching[0] == enki_touching[0]
    assert max(hull_x) <= 100 + 1e-9
    for k, (position, angle, _) in enumerate(states):
        enki = enki_after(run, k)
        assert position[0] == pytest.approx(enki["x"], abs=1e-6)
        assert angle == enki["angle"]
        if k < touching[0]:
            assert position[1] == pytest.approx(enki["y"], abs=1e-9)
    ys = np.array([p[1] for p, _, _ in states[touching[0] + 1 :]])
    np.testing.assert_allclose(np.diff(ys) / DT, 10 * np.sin(theta), rtol=1e-9)
    enki_ys = np.array([enki_after(run, k)["y"] for k in range(touching[0] + 1, len(states))])
    assert np.diff(enki_ys).mean() / DT == pytest.approx({30: 5.163, 60: 8.833}[heading_deg], abs=1e-3)


@pytest.mark.parametrize("label", ["along_wall_inward_5.5_4.5", "along_wall_inward_10_9"])
def test_turning_into_a_wall_keeps_turning_and_slides_along_it(label):
    """Turning into the wall on its right: the heading follows the wheels at every step as in
    Enki, the hull touches the wall from Enki's step on and never crosses it, and each step's
    slide along the wall is the tangential part of the wheels' motion, exactly; x stays within
    0.01 cm of Enki's (whose contact impulses also nudge it)."""
    run, states = wall_run(label)
    left, right = run["motor_targets_cm_s"]
    v, omega = (left + right) / 2, (right - left) / WHEEL_DISTANCE_CM
    hull_x = np.array([hull(p, a)[:, 0].max() for p, a, _ in states])
    assert hull_x.max() <= 100 + 1e-9
    first = int(np.argmax(hull_x > 100 - 1e-9))
    enki_first = next(k for k in range(len(states)) if enki_after(run, k)["hull_max_x"] > 100 - 1e-9)
    assert first == enki_first
    assert np.all(hull_x[first:] > 100 - 1e-9)
    for k, (position, angle, _) in enumerate(states):
        enki = enki_after(run, k)
        assert angle == pytest.approx(enki["angle"], abs=1e-12)
        assert position[0] == pytest.approx(enki["x"], abs=0.01)
    for k in range(first, len(states) - 1):
        (p0, a0, _), (p1, _, _) = states[k], states[k + 1]
        assert p1[1] - p0[1] == pytest.approx(v * DT * np.sin(a0 + omega * DT / 2), rel=1e-9)


def test_robots_started_in_or_beyond_a_wall_are_pushed_out():
    """Robots whose hulls cross the walls of a square and a circular arena (their centres inside)
    are inside after one step with motors at 0, touching the wall they crossed."""
    for size, placements in (
        ((100.0, 100.0), [((95.0, 50.0), 0.0), ((50.0, 1.0), 1.0), ((2.0, 2.0), 3.5), ((97.0, 99.0), -0.3)]),
        ((50.0,), [((45.0, 0.0), 0.0), ((0.0, -48.0), 2.0), ((30.0, 35.0), 0.7)]),
    ):
        world = quiet_world(*size)
        world.add_robots([p for p, _ in placements], [a for _, a in placements])
        world.step(DT)
        for position, angle in zip(world.positions, world.angles):
            vertices = hull(position, angle)
            if len(size) == 2:
                gap = min(vertices.min(), 100 - vertices.max())
            else:
                gap = 50 - np.hypot(*vertices.T).max()
            assert -TOUCH_CM <= gap <= 1e-9, (size, position, gap)


# ---------------------------------------------------------------------------------- obstacles
def push_run(label: str) -> tuple[dict, World, list[tuple[np.ndarray, float]]]:
    run = next(r for r in reference("obstacles_sweep.json")["push_runs"] if r["label"] == label)
    spec = run["object"]
    world = quiet_world()
    if spec["type"] == "rect":
        world.add_obstacle(Rectangle(spec["x"], spec["y"], spec["l1"], spec["l2"], spec["angle"], spec["height"]))
    else:
        world.add_obstacle(Circle(spec["x"], spec["y"], spec["radius"], spec["height"]))
    start = run["robot_start"]
    world.add_robots([(start["x"], start["y"])], [start["angle"]])
    world.motor_targets[:] = run["motor_targets_cm_s"]
    states = []
    for _ in range(run["n_steps"] - 1):
        world.step(DT)
        states.append((world.positions[0].copy(), float(world.angles[0])))
    return run, world, states


def obstacle_depth(world: World, position: np.ndarray, angle: float) -> float:
    (obstacle,) = world.arena.obstacles
    if isinstance(obstacle, Circle):
        return circle_depth(hull(position, angle), np.array([obstacle.x, obstacle.y]), obstacle.radius)
    return overlap_depth(hull(position, angle), obstacle.polygon())


@pytest.mark.parametrize("label", ["box20_static_centred", "box20_static_centred_reverse", "circle_r10_static_centred_reverse"])
def test_driving_into_a_static_box_or_backing_into_a_circle_stops_as_in_enki(label):
    """Front-first into a box, or back-first into a box or a circle, the robot stops touching it
    (x = -18 and -13) at Enki's step and stays there. Backing into the box, Enki's robot also
    drifts 0.097 cm a step sideways (a contact impulse); ours does not move
    sideways at all."""
    run, world, states = push_run(label)
    for k, (position, angle) in enumerate(states):
        enki = run["trajectory"][k + 2]["robot"]
        assert position[0] == pytest.approx(enki["x"], abs=1e-9), k
        assert abs(position[1]) < 1e-12 and angle == enki["angle"]
        assert obstacle_depth(world, position, angle) <= TOUCH_CM
    assert obstacle_depth(world, *states[-1]) >= -1e-9  # touching
    if label == "box20_static_centred_reverse":
        assert run["trajectory"][-1]["robot"]["y"] == pytest.approx(2.23, abs=0.01)


@pytest.mark.parametrize("label,radius", [("circle_r10_static_centred", 10.0), ("circle_r3_static_centred", 3.0)])
def test_driving_front_first_into_a_circle_stops_at_it(label, radius):
    """Enki pushes a robot that drives front-first into a circle about 30 cm forward, through it
    (its polygon-circle test picks the back edge). Physics: the robot stops with
    its tip on the circle, x = -radius - 8, until the end."""
    run, world, states = push_run(label)
    assert run["trajectory"][-1]["robot"]["x"] > radius  # Enki's robot ended beyond the circle
    for k, (position, angle) in enumerate(states):
        assert obstacle_depth(world, position, angle) <= TOUCH_CM
        assert position[0] <= -radius - 8 + 1e-9
    assert tuple(states[-1][0]) == pytest.approx((-radius - 8, 0.0), abs=1e-9)


def test_a_robot_that_hits_a_circle_off_centre_slides_around_it():
    """With its centre 8 cm beside the circle's a side edge hits it and the robot slides around,
    as in Enki (to within its contact impulses, 0.1 cm); 5 cm beside, Enki pushes the robot
    through the circle, while ours slides around it, never overlapping, heading unchanged."""
    run, world, states = push_run("circle_r10_static_offset8")
    for k, (position, _) in enumerate(states):
        enki = run["trajectory"][k + 2]["robot"]
        np.testing.assert_allclose(position, (enki["x"], enki["y"]), atol=0.1)
    run, world, states = push_run("circle_r10_static_offset5")
    assert max(run["trajectory"][k]["robot"]["x"] for k in range(len(run["trajectory"]))) > 10
    ys = [p[1] for p, _ in states]
    assert ys[-1] > 14 and np.all(np.diff(ys) >= -1e-12)
    for position, angle in states:
        assert angle == 0.0
        assert obstacle_depth(world, position, angle) <= TOUCH_CM


def test_a_crowd_never_enters_walls_or_obstacles():
    """30 robots driven at random for 150 steps in a 120 x 90 arena with boxes, circles and a
    polygon: after every step every hull is inside the walls and out of every obstacle (checked
    by brute-force separating axes), up to the contact tolerance."""
    obstacles = [
        Rectangle(30.0, 30.0, 12.0, 6.0, 0.4),
        Circle(80.0, 60.0, 7.0),
        Circle(60.0, 20.0, 2.0, height=2.0),
        ConvexPolygon(((90.0, 15.0), (105.0, 20.0), (100.0, 35.0))),
    ]
    world = World(120.0, 90.0, seed=3, obstacles=obstacles)
    rng = np.random.default_rng(0)
    starts = []
    while len(starts) < 30:
        p = rng.uniform((10, 10), (110, 80))
        if world.arena.inside_obstacle(p[None])[0] < 0 and all(np.hypot(*(p - q)) > 12 for q in starts):
            starts.append(p)
    world.add_robots(np.array(starts), rng.uniform(-np.pi, np.pi, 30))
    worst = -np.inf
    for _ in range(150):
        world.motor_targets[:] = rng.uniform(-16.6, 16.6, (30, 2))
        world.step(DT)
        for position, angle in zip(world.positions, world.angles):
            vertices = hull(position, angle)
            worst = max(worst, -vertices.min(), vertices[:, 0].max() - 120, vertices[:, 1].max() - 90)
            for obstacle in obstacles:
                if isinstance(obstacle, Circle):
                    depth = circle_depth(vertices, np.array([obstacle.x, obstacle.y]), obstacle.radius)
                else:
                    depth = overlap_depth(vertices, obstacle.polygon())
                worst = max(worst, depth)
    assert worst <= TOUCH_CM
    assert world.stats.collision_passes >= 1


def test_an_arena_world_is_seeded_and_copies_carry_on_bit_for_bit():
    """With noise on, one seed gives one trajectory in an arena, and a pickled copy continues it."""

    def build() -> World:
        world = World(100.0, 100.0, seed=5, obstacles=[Circle(50.0, 50.0, 5.0), Rectangle(20.0, 20.0, 5.0, 5.0)])
        world.add_robots([(50.0, 40.0), (30.0, 30.0), (90.0, 90.0)], [1.5, 0.2, 0.8])
        world.comm_enabled[:] = True
        world.motor_targets[:] = 12.0
        return world

    a, b = build(), build()
    for _ in range(10):
        a.step(DT)
        b.step(DT)
    c = pickle.loads(pickle.dumps(a))
    for _ in range(40):
        for world in (a, b, c):
            world.step(DT)
        for other in (b, c):
            assert np.array_equal(a.positions, other.positions) and np.array_equal(a.prox_values, other.prox_values)
            assert np.array_equal(a.comm_intensities, other.comm_intensities)
    assert a.prox_values.any()


# ---------------------------------------------------------------------------------- bad geometry
@pytest.mark.parametrize(
    "size,match",
    [
        ((0.0, 10.0), "width must be a finite number of cm > 0, got 0.0"),
        ((10.0, -1.0), "height must be a finite number of cm > 0, got -1.0"),
        ((0.0,), "radius must be a finite number of cm > 0, got 0.0"),
        ((float("nan"),), "radius must be a finite number of cm > 0"),
        ((1.0, 2.0, 3.0), r"World\(\), World\(radius\) or World\(width, height\), got 3 sizes"),
    ],
)
def test_bad_arenas_are_refused(size, match):
    with pytest.raises(ValueError, match=match):
        World(*size)


def test_bad_obstacles_and_placements_are_refused():
    with pytest.raises(ValueError, match=r"obstacles\[0\] .* must lie inside the arena \(0 <= x <= 100.0, 0 <= y <= 50.0\)"):
        World(100.0, 50.0, obstacles=[Rectangle(95.0, 25.0, 20.0, 5.0)])
    with pytest.raises(ValueError, match=r"must lie inside the arena \(x\^2 \+ y\^2 <= 30.0\^2\)"):
        World(30.0).add_obstacle(Circle(25.0, 0.0, 6.0))
    with pytest.raises(ValueError, match="l2 must be a finite number of cm > 0, got 0"):
        Rectangle(0.0, 0.0, 5.0, 0)
    with pytest.raises(ValueError, match="radius must be a finite number of cm > 0"):
        CircularObject(-2.0)
    with pytest.raises(ValueError, match="convex polygon"):
        ConvexPolygon(((0, 0), (4, 0), (1, 1), (0, 4)))
    with pytest.raises(ValueError, match="mass must be < 0 .* movable objects are not simulated yet"):
        RectangularObject(5.0, 5.0, 10.0, 50.0)
    world = World(100.0, 100.0, obstacles=[Circle(50.0, 50.0, 10.0)])
    with pytest.raises(ValueError, match=r"robot\(s\) \[1\] lies inside obstacle\(s\) \[0\]"):
        world.add_robots([(20.0, 20.0), (52.0, 49.0)])
    with pytest.raises(ValueError, match=r"robot\(s\) \[0\] must lie inside the arena \(0 <= x <= 100.0"):
        world.add_robots([(-1.0, 20.0)])
    world.add_robots([(20.0, 20.0)])
    with pytest.raises(ValueError, match=r"robot\(s\) \[0\] lies inside obstacle"):
        world.set_poses([0], [(45.0, 50.0)])
    with pytest.raises(ValueError, match=r"would hold robot\(s\) \[0\]"):
        world.add_obstacle(Rectangle(20.0, 20.0, 4.0, 4.0))
    assert world.n_robots == 1 and len(world.arena.obstacles) == 1


def test_pyenki_objects_are_static_obstacles():
    """pyenki's protocol: objects, then robots; colour is free, and a placed object stays put."""
    world = World(100.0, 100.0, seed=0, sensor_noise=False, motor_noise=False)
    box = RectangularObject(20.0, 20.0, 10.0, -1.0, (0.2, 0.3, 0.4))
    box.position, box.angle = (50.0, 50.0), 0.3
    world.add_object(box)
    assert world.arena.obstacles == (Rectangle(50.0, 50.0, 20.0, 20.0, 0.3, 10.0),)
    assert world.objects == [box]
    with pytest.raises(ValueError, match="does not move once it is in a world"):
        box.position = (10.0, 10.0)
    with pytest.raises(ValueError, match="already in a world"):
        world.add_object(box)


def test_the_core_world_imports_nothing_from_the_pyenki_face():
    tree = ast.parse(Path(world_module.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert "thymio" not in imported and not any(m and m.endswith("thymio") for m in imported)
    assert not hasattr(world_module.World, "add_object")
