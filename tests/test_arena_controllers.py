"""The 2-D tasks' controllers against their experts, and the geometry their rules rest on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.sim.arena import Circle
from thymio_swarm_env.tasks.spread import (
    COVER_MARGIN,
    coverage_cost,
    coverage_points,
    free_grid,
    points_cost,
    voronoi_cells,
)


def _run(task: str, controller: str, b: int = 16, steps: int | None = None, **kwargs) -> tuple:
    """Every arena for `steps` steps under `controller`; returns the core and per-step solved (T, B)."""
    env = make_vec_env(task, b, seed=0, **kwargs)
    policy = ArenaControllerPolicy(env, controller)
    core = env.core
    td = env.reset()
    core.start = core.positions().copy()
    solved, rewards = [], []
    with torch.no_grad():
        for _ in range(steps or core.max_cycles):
            td = env.step(policy(td))["next"]
            solved.append(core.solved.copy())
            rewards.append(core.rewards.sum() / core.mask.sum())
    return core, np.array(solved), float(np.mean(rewards))


def test_coverage_points_of_a_square_are_the_centres_of_its_quarters() -> None:
    # The centroidal Voronoi partition of a square into 4 is its four quarters.
    points = coverage_points(4, 100.0, 100.0)
    expected = np.array([(25.0, 25.0), (75.0, 25.0), (25.0, 75.0), (75.0, 75.0)])
    order = np.lexsort((points[:, 0], points[:, 1]))
    np.testing.assert_allclose(points[order], expected, atol=1.0)


# Mean distance from the points of a unit square to its centre: (sqrt(2) + asinh(1)) / 6.
SQUARE_MEAN_DISTANCE = (np.sqrt(2) + np.arcsinh(1)) / 6


def test_coverage_cost_is_the_mean_distance_to_the_nearest_robot() -> None:
    # One robot at the centre of a 100 cm square, and four at the centres of its quarters (the
    # second arena has a fifth, padding slot far away that the mask leaves out).
    positions = np.array([
        [(50.0, 50.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)],
        [(25.0, 25.0), (75.0, 25.0), (25.0, 75.0), (75.0, 75.0), (1e4, 1e4)],
    ])
    mask = np.array([[True, False, False, False, False], [True, True, True, True, False]])
    cost = coverage_cost(positions, mask, 100.0, 100.0)
    np.testing.assert_allclose(cost, [100 * SQUARE_MEAN_DISTANCE, 50 * SQUARE_MEAN_DISTANCE], rtol=2e-3)
    # Every arena of a batch on its own gives the same figure.
    np.testing.assert_array_equal([coverage_cost(positions[i : i + 1], mask[i : i + 1], 100.0, 100.0)[0] for i in range(2)], cost)
    with pytest.raises(ValueError, match="at least one robot"):
        coverage_cost(positions, np.zeros_like(mask), 100.0, 100.0)


def test_voronoi_cells_have_the_cells_centroids_and_the_arena_s_coverage_cost() -> None:
    # A 100 cm square: one robot's cell is the square (centre 50, 50); two robots side by side
    # split it into halves; two in opposite corners split it along the other diagonal into
    # triangles, whose centroids stand at a third and two thirds of it. The padding slot of the
    # first arena keeps its position.
    positions = np.array([
        [(10.0, 80.0), (1e4, 1e4)],
        [(30.0, 40.0), (70.0, 40.0)],
        [(10.0, 10.0), (90.0, 90.0)],
    ])
    mask = np.array([[True, False], [True, True], [True, True]])
    got, cost = voronoi_cells(positions, mask, 100.0, 100.0)
    # The coverage cost beside them, against numpy's brute force over the same 2 cm samples.
    grid = free_grid(100.0, 100.0)
    brute = [np.hypot(*(grid[:, None] - p[m][None]).transpose(2, 0, 1)).min(axis=1).mean() for p, m in zip(positions, mask)]
    np.testing.assert_allclose(cost, brute, rtol=1e-12)
    third = 100.0 / 3
    expected = [[(50.0, 50.0), (1e4, 1e4)], [(25.0, 50.0), (75.0, 50.0)], [(third, third), (2 * third, 2 * third)]]
    # The 2 cm samples on the diagonal go to the first robot: a shift of about 1 / 3 cm.
    np.testing.assert_allclose(got, expected, atol=0.5)
    # An obstacle is no part of a cell: a disc of radius 20 cm at (80, 50) moves the right cell's
    # centroid (75, 50) left, to the mean of the cell's area less the disc's.
    disc, right, hole = (Circle(80.0, 50.0, 20.0),), 50.0 * 100.0, np.pi * 20.0**2
    x = (right * 75.0 - hole * 80.0) / (right - hole)
    np.testing.assert_allclose(voronoi_cells(positions[1:2], mask[1:2], 100.0, 100.0, disc)[0][0], [(25.0, 50.0), (x, 50.0)], atol=0.1)


def test_the_task_s_centroids_and_coverage_are_each_arena_s_own() -> None:
    # Arenas of different robot counts (padding slots), sizes and obstacles in one batch: after the
    # reset and after a step, each arena's centroids and coverage cost are those of it alone.
    env = make_vec_env("spread", 6, seed=2, n_robots=(5, 9), width=(100.0, 140.0), obstacles=(0, 3))
    policy = ArenaControllerPolicy(env, "omniscient")
    td = env.reset()
    core = env.core
    assert len({(lay.n_robots, lay.width, lay.obstacles) for lay in core.layouts}) > 1
    for _ in range(2):
        for b, lay in enumerate(core.layouts):
            n = lay.n_robots
            centroids, cost = voronoi_cells(core.positions()[b : b + 1, :n], core.mask[b : b + 1, :n], lay.width, lay.height, lay.obstacles)
            np.testing.assert_array_equal(core.centroids[b, :n], centroids[0])
            assert core.coverage[b] == cost[0]
        with torch.no_grad():
            td = env.step(policy(td))["next"]


def test_the_spread_expert_reaches_a_centroidal_configuration_and_repel_covers_nearly_as_well() -> None:
    core, solved, reward = _run("spread", "omniscient", steps=150, terminate_when_solved=False)
    off = np.hypot(*(core.positions() - voronoi_cells(core.positions(), core.mask, 120.0, 120.0)[0]).transpose(2, 0, 1))
    points = coverage_cost(coverage_points(8, 120.0, 120.0)[None], np.ones((1, 8), bool), 120.0, 120.0)[0]
    end = coverage_cost(core.positions(), core.mask, 120.0, 120.0)
    # Lloyd's descent ends at a centroidal Voronoi configuration within 15 s, from a start's 27 cm
    # of mean distance at a few cm/s along the heading of a robot that turns on the spot: every
    # robot near its own cell's centroid, and the arena covered about as well as by the centroidal
    # Voronoi points themselves (another such configuration, turned or locally different, scores
    # up to a few % more). So every arena passes the success test, which no clustered start does.
    assert off.max() < 3.0 and reward > 0
    assert end.mean() < 1.01 * points and end.max() < 1.03 * points
    assert solved[-1].all() and not solved[0].any()
    core, _, reward = _run("spread", "repel", terminate_when_solved=False)
    start = coverage_cost(core.start, core.mask, 120.0, 120.0)
    end = coverage_cost(core.positions(), core.mask, 120.0, 120.0)
    # From a cluster (about 26 cm) to within 6 % of the centroidal Voronoi points' 16.5 cm on
    # average and 10 % in every arena, from its own readings only; driving into the walls, as a
    # controller that stops where it hears no one does, leaves about 21 cm.
    assert start.min() > 1.4 * points and reward > 0
    assert end.mean() < 1.06 * points and end.max() < 1.10 * points


def test_spread_is_solved_at_a_turned_pattern_and_not_with_a_robot_astray_or_in_stripes() -> None:
    # The success test takes any centroidal Voronoi configuration of low cost. The default arena's
    # 8 points turned by a quarter about its centre pass, though no robot is near its own point.
    # One robot moved 10 cm off (a quarter of a cell's side) stands 4.6 cm from its new cell's
    # centroid, beyond a tenth of the side; 8 robots at the centres of 8 vertical stripes are
    # centroidal, but cover the arena 80 % worse.
    env = make_vec_env("spread", 4, seed=0, terminate_when_solved=False)
    env.reset()
    core = env.core
    points = coverage_points(8, 120.0, 120.0)
    turned = np.column_stack([120.0 - points[:, 1], points[:, 0]])
    astray = points.copy()
    astray[0, 0] += 10.0 if points[0, 0] < 60.0 else -10.0
    stripes = np.column_stack([np.arange(7.5, 120.0, 15.0), np.full(8, 60.0)])
    scenes = np.stack([points, turned, astray, stripes])
    # Each arena's robots teleported there (the world holds the arenas side by side).
    shift = core.world.positions[core.flat] - core.positions()
    core.world.set_poses(core.flat.ravel(), (scenes + shift).reshape(-1, 2))
    core.task.observed(core)
    np.testing.assert_array_equal(core.task.solved(core), [True, True, False, False])
    assert np.hypot(*(turned - points).T).min() > 10.0
    assert core.coverage[3] > 1.8 * points_cost(8, 120.0, 120.0) and core.coverage[1] < (1 + COVER_MARGIN) * core.coverage[0]


@pytest.mark.parametrize("noise", [False, True])
def test_repel_solves_four_robots_whose_partition_has_the_arena_s_symmetries(noise: bool) -> None:
    # The four quarters of a square look the same from every side, so a controller without a
    # compass can find them (the 8-point partition of the default arena it finds turned as often).
    _, solved, _ = _run("spread", "repel", n_robots=4, width=80.0, height=80.0, sensor_noise=noise, motor_noise=noise)
    assert solved.any(axis=0).mean() >= 0.8


@pytest.mark.parametrize("task", ["majority", "majority_moving"])
def test_majority_gossip_beats_silence_and_silence_solves_only_unanimous_starts(task: str) -> None:
    _, solved, expert = _run(task, "omniscient", steps=20)
    assert solved.all() and expert == 1.0
    core, solved, silent = _run(task, "silent", steps=20)
    opinions = core.opinion[..., 0]
    unanimous = np.array([len(set(opinions[b, : core.n[b]].tolist())) == 1 for b in range(core.num_envs)])
    np.testing.assert_array_equal(solved[-1], unanimous)
    _, solved, gossip = _run(task, "gossip", steps=100)
    # Gossip ends right in runs that silence cannot solve (here 0.69 and 0.50 of them, against
    # 0.19 unanimous starts).
    assert solved[-1].mean() >= unanimous.mean() + 0.25
    if task == "majority":
        # Standing robots hear each other from the start, so gossip is ahead over the whole
        # episode; moving ones meet later, and their reward over it is only about silence's.
        assert gossip > silent + 0.05


@pytest.mark.parametrize("noise", [False, True])
def test_the_relay_reaches_the_expert_and_nothing_silent_comes_close(noise: bool) -> None:
    kwargs = {"sensor_noise": noise, "motor_noise": noise}
    core, solved, relay = _run("hops", "relay", **kwargs)
    hops = core.hops[core.mask]
    # Breadth-first search settles one hop per step: every arena solved by the end.
    assert solved[-1].all()
    assert (core.hops.max(axis=1) >= 3).mean() >= 0.5, "most starts need three hops or more"
    if not noise:
        first = solved.argmax(axis=0) + 1
        assert (first <= core.hops.max(axis=1) + 2).all()
    _, _, silent = _run("hops", "silent", **kwargs)
    assert relay > 0.9 and silent < 0.6 and hops.max() >= 5
