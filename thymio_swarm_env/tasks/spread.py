"""Task "spread": robots started in a cluster spread out until they cover the arena evenly.

One file: the task's tables and rules (`Spread`, whose docstring is the env's reference) and its
controllers, each a vectorised function over robots:

* `lloyd_wheels(positions, angles, centroids)`: the omniscient expert's wheels: Lloyd's descent
  to a centroidal Voronoi configuration, each robot towards the centroid of its current Voronoi
  cell (`voronoi_cells`), moving as the hand-written controller does (turning on the spot);
* `repel_wheels(prox_values, prox_comm)`: the hand-written decentralised controller, which turns on
  the spot to sweep its sensors and drives away from what they sense;
* `coverage_cost(positions, mask, width, height)`: how evenly robots cover an arena (the spreading
  score that the expert's figure is the reference of), and `points_cost`, its value at the
  arena's coverage points (the success test's reference);
* `voronoi_cells(positions, mask, width, height)`: each robot's Voronoi cell centroid and the
  coverage cost, from one pass of a compiled kernel over the arena's samples.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from ..sim.robot import COMM_MAX, MAX_WHEEL_SPEED_CM_S, PROX_MAX, SENSOR_AXIS_RAD, WHEEL_DISTANCE_CM
from .arena_core import (
    ARENA_MESSAGE_FIELD,
    ARENA_SENSING,
    LEFT_FIELD,
    RIGHT_FIELD,
    SENT_FIELD,
    ArenaCore,
    ArenaTask,
)
from .layouts import ArenaSpec
from .task import Controller

#: The arena is covered at a centroidal Voronoi configuration of low cost, whichever way its pattern
#: is turned: every robot within `COVER_TOLERANCE` of a cell's side (sqrt(area / N)) of the
#: centroid of its own Voronoi cell, and the coverage cost within `COVER_MARGIN` above that of
#: robots at the centroidal Voronoi points (`points_cost`), which rules out the poor centroidal
#: configurations (robots in a line of stripes, say). The expert ends within about 0.05 cell sides
#: and 3 % (docs/spread.md#episode-end).
COVER_TOLERANCE = 0.1
COVER_MARGIN = 0.05
#: Lloyd iterations and sample spacing (cm) of the centroidal Voronoi points.
LLOYD_ITERATIONS = 80
LLOYD_SAMPLE_CM = 2.0
#: Expert ("omniscient", `lloyd_wheels`): it turns on the spot at `EXPERT_SPIN_RAD_S`, plus up to
#: `EXPERT_ALIGN_RAD_S` towards the axis through its cell's centroid (fully from `EXPERT_ALIGN_CM`
#: away), and drives along its heading at `EXPERT_GAIN` (1/s) times the centroid's component on
#: it, within what the turn leaves of the wheels' range.
EXPERT_SPIN_RAD_S = 2.0
EXPERT_ALIGN_RAD_S = 2.0
EXPERT_ALIGN_CM = 5.0
EXPERT_GAIN = 2.0
#: Hand-written controller ("repel", `repel_wheels`): it turns on the spot at `REPEL_SPIN_RAD_S`,
#: plus up to `REPEL_ALIGN_RAD_S` towards the axis of the push it senses (fully from a push of
#: `REPEL_ALIGN_PUSH`), and drives along its heading at `REPEL_GAIN_CM_S` times the push's
#: component on it, within `REPEL_SPEED_CM_S`. A sensor's push is `REPEL_WALL` times its proximity
#: reading / 4505 plus ((intensity / 4600 - `REPEL_HEARD`) / (1 - `REPEL_HEARD`))^2 above
#: `REPEL_HEARD`. Tuned on the starts of seed 123 (docs/spread.md#controllers).
REPEL_SPIN_RAD_S = 2.0
REPEL_ALIGN_RAD_S = 2.0
REPEL_ALIGN_PUSH = 1.0
REPEL_GAIN_CM_S = 22.0
REPEL_SPEED_CM_S = 11.0
REPEL_WALL = 5.0
REPEL_HEARD = 0.45
_SENSOR_UNIT = np.stack([np.cos(SENSOR_AXIS_RAD), np.sin(SENSOR_AXIS_RAD)], axis=-1)


# ---------------------------------------------------------------------------------------- geometry
@functools.lru_cache(maxsize=256)
def free_grid(width: float, height: float, obstacles: tuple = ()) -> np.ndarray:
    """The centres (P, 2) of the `LLOYD_SAMPLE_CM` grid cells of the arena outside its obstacles:
    the samples of the free area that the coverage points and the coverage cost are computed on."""
    xs = np.arange(LLOYD_SAMPLE_CM / 2, width, LLOYD_SAMPLE_CM)
    ys = np.arange(LLOYD_SAMPLE_CM / 2, height, LLOYD_SAMPLE_CM)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    for o in obstacles:
        grid = grid[np.hypot(grid[:, 0] - o.x, grid[:, 1] - o.y) > o.radius]
    grid.flags.writeable = False
    return grid


@functools.lru_cache(maxsize=256)
def coverage_points(n: int, width: float, height: float, obstacles: tuple = ()) -> np.ndarray:
    """The N points (N, 2) of a centroidal Voronoi partition of the free arena (Lloyd's algorithm on
    a 2 cm grid, from a deterministic start): each is the centroid of the region nearest to it."""
    grid = free_grid(width, height, obstacles)
    # Start from a low-discrepancy sequence over the arena: the same for the same arena.
    k = np.arange(1, n + 1)
    golden = (np.sqrt(5) - 1) / 2
    points = np.column_stack([(k * golden % 1.0) * width, (k - 0.5) / n * height])
    for _ in range(LLOYD_ITERATIONS):
        nearest = np.argmin(((grid[:, None, :] - points[None]) ** 2).sum(-1), axis=1)
        counts = np.bincount(nearest, minlength=n)
        sums = np.stack([np.bincount(nearest, grid[:, d], minlength=n) for d in (0, 1)], axis=-1)
        points = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], points)
    points.flags.writeable = False
    return points


def coverage_cost(positions: np.ndarray, mask: np.ndarray, width: float, height: float, obstacles: tuple = ()) -> np.ndarray:
    """How well robots cover their arenas: per arena, the mean over the free arena's 2 cm grid
    (`free_grid`) of the distance (cm) from each point to the nearest robot.

    The locational cost that a centroidal Voronoi partition keeps low (with distances rather than
    their squares): a robot alone at the centre of a square of side a scores 0.3826 a, robots at
    the coverage points about 0.39 sqrt(w h / N) (16.5 cm for 8 robots in 120 x 120 cm), and the
    more unevenly robots stand, the more it grows.

    Args:
        positions: (B, M, 2) robot centres in the arena's frame (cm).
        mask: (B, M) bool, the real robots (at least one per arena).
        width, height, obstacles: the arena, the same for the B arenas (as in `coverage_points`).

    Returns:
        (B,) float, cm.
    """
    positions, mask = _checked(positions, mask)
    grid = free_grid(float(width), float(height), tuple(obstacles))
    return _cells(grid, positions, mask)[2] / len(grid)


@functools.lru_cache(maxsize=256)
def points_cost(n: int, width: float, height: float, obstacles: tuple = ()) -> float:
    """The coverage cost (cm) of robots at the arena's `coverage_points`: the success test's reference."""
    return float(coverage_cost(coverage_points(n, width, height, obstacles)[None], np.ones((1, n), dtype=bool), width, height, obstacles)[0])


def _checked(positions: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    positions = np.ascontiguousarray(positions, dtype=float)
    mask = np.ascontiguousarray(mask, dtype=bool)
    if positions.ndim != 3 or positions.shape[2] != 2 or mask.shape != positions.shape[:2]:
        raise ValueError(f"positions must be (B, M, 2) and mask (B, M), got {positions.shape} and {mask.shape}")
    if not mask.any(axis=1).all():
        raise ValueError("mask: every arena needs at least one robot")
    return positions, mask


@numba.njit(cache=True)
def _cells(grid: np.ndarray, positions: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the samples `grid` (P, 2): per arena and robot, the number of samples nearest
    to it among the real robots of its arena and their sum (B, M, 2), the first robot of equal
    distances winning (as `np.argmin`); per arena, the sum of the samples' distances to their
    nearest robot (B,)."""
    b, m = mask.shape
    counts = np.zeros((b, m))
    sums = np.zeros((b, m, 2))
    distances = np.zeros(b)
    for a in range(b):
        for g in range(len(grid)):
            x, y = grid[g, 0], grid[g, 1]
            best, nearest = np.inf, -1
            for r in range(m):
                if mask[a, r]:
                    d = (x - positions[a, r, 0]) ** 2 + (y - positions[a, r, 1]) ** 2
                    if d < best:
                        best, nearest = d, r
            if nearest >= 0:
                counts[a, nearest] += 1.0
                sums[a, nearest, 0] += x
                sums[a, nearest, 1] += y
                distances[a] += np.sqrt(best)
    return counts, sums, distances


def voronoi_cells(positions: np.ndarray, mask: np.ndarray, width: float, height: float, obstacles: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """The centroid (B, M, 2) of each robot's Voronoi cell in the free arena, the mean of the
    `free_grid` samples nearer to it than to any other robot of its arena (its own position where
    no sample is, and for padding robots, ``~mask``), and each arena's `coverage_cost` (B,), from
    one pass over the samples.

    Args:
        positions: (B, M, 2) robot centres in the arena's frame (cm); mask: (B, M) the real robots;
        width, height, obstacles: the arena, the same for the B arenas.
    """
    positions, mask = _checked(positions, mask)
    grid = free_grid(float(width), float(height), tuple(obstacles))
    counts, sums, distances = _cells(grid, positions, mask)
    return np.where(counts[..., None] > 0, sums / np.maximum(counts, 1.0)[..., None], positions), distances / len(grid)


def assign(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Each robot's point (N, 2) under the assignment of least total squared distance."""
    cost = ((positions[:, None, :] - points[None]) ** 2).sum(-1)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty_like(positions)
    out[rows] = points[cols]
    return out


# ---------------------------------------------------------------------------------------- controllers
def lloyd_wheels(positions: np.ndarray, angles: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel targets (left, right) (K,) cm/s of the omniscient expert, from each robot's pose and
    the centroid of its current Voronoi cell (K, 2) (`voronoi_cells`).

    Every robot moves towards its centroid, so the swarm runs Lloyd's algorithm and settles at a
    centroidal Voronoi configuration. It moves as `repel_wheels` does, for its sensors' sake: it
    turns on the spot (`EXPERT_SPIN_RAD_S`), faster or slower to line the nearer end of its axis
    up with the centroid (`EXPERT_ALIGN_RAD_S`), and drives forwards or backwards along its heading
    by the centroid's component on it (`EXPERT_GAIN`). A robot that turned towards its goal and
    drove straight at it would hold its 7 sensors, which look only ahead and behind, in one
    direction, and what it then does depends on neighbours it does not sense: decentralised
    networks imitate this expert much more closely (docs/spread.md#controllers).
    """
    d = centroids - positions
    dist = np.hypot(d[:, 0], d[:, 1])
    error = np.arctan2(d[:, 1], d[:, 0]) - angles
    # sin(2 error) turns the nearer end of the robot's axis, front or back, towards the centroid.
    rate = EXPERT_SPIN_RAD_S + EXPERT_ALIGN_RAD_S * np.sin(2 * error) * np.minimum(1.0, dist / EXPERT_ALIGN_CM)
    turn = rate * WHEEL_DISTANCE_CM / 2
    room = np.maximum(MAX_WHEEL_SPEED_CM_S - np.abs(turn), 0.0)
    forward = np.clip(EXPERT_GAIN * dist * np.cos(error), -room, room)
    clip = lambda v: np.clip(v, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S)
    return clip(forward - turn), clip(forward + turn)


def repel_wheels(prox_values: np.ndarray, prox_comm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel targets (left, right) (K,) cm/s of the hand-written spreading controller, from each
    robot's own proximity readings and communication intensities (K, 7).

    Every sensor pushes the robot away along its axis: by `REPEL_WALL` times its proximity reading
    / 4505 (walls, obstacles and robots within about 11 cm) plus a push from the intensity it hears
    (other robots up to 48 cm), which is 0 below `REPEL_HEARD` of 4600 and grows quadratically to 1
    at 4600. The sensors look only ahead and behind, and a neighbour is heard only while the two
    face each other, front or back, so the robot never stands still: it turns on the spot (`REPEL_SPIN_RAD_S`) so that
    its sensors sweep every direction, turns faster or slower to line its axis up with the push
    (`REPEL_ALIGN_RAD_S`), and drives forwards or backwards along its heading by the push's
    component on it (`REPEL_GAIN_CM_S`, within `REPEL_SPEED_CM_S`). Over a turn it moves, on
    average, down the summed push: robots spread until their pushes balance against each other and
    the walls, about 40 cm apart and 15 ... 20 cm from the walls.
    """
    heard = np.clip((prox_comm / COMM_MAX - REPEL_HEARD) / (1.0 - REPEL_HEARD), 0.0, 1.0) ** 2
    push = -((REPEL_WALL * prox_values / PROX_MAX + heard) @ _SENSOR_UNIT)
    along, across = push[:, 0], push[:, 1]
    forward = np.clip(REPEL_GAIN_CM_S * along, -REPEL_SPEED_CM_S, REPEL_SPEED_CM_S)
    # sin(2 phi) turns the nearer end of the robot's axis, front or back, towards the push.
    phi = np.arctan2(across, along)
    rate = REPEL_SPIN_RAD_S + REPEL_ALIGN_RAD_S * np.sin(2 * phi) * np.minimum(1.0, np.hypot(along, across) / REPEL_ALIGN_PUSH)
    turn = rate * WHEEL_DISTANCE_CM / 2
    clip = lambda v: np.clip(v, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S)
    return clip(forward - turn), clip(forward + turn)


def _expert(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    left, right = lloyd_wheels(inputs["positions"], inputs["angles"], inputs["centroids"])
    return {"left": left, "right": right, "message": np.zeros(len(left), dtype=np.int64)}


def _repel(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    left, right = repel_wheels(inputs["prox_values"], inputs["prox_comm"])
    return {"left": left, "right": right, "message": np.zeros(len(left), dtype=np.int64)}


# ---------------------------------------------------------------------------------------- the task
class Spread(ArenaTask):
    """N Thymio II robots start in a cluster in a walled arena and spread until they cover it evenly.

    ## Agents
    ``thymio_0`` ... ``thymio_{N-1}``; `possible_agents` covers the largest N of `n_robots`.

    ## Action space (per agent)
    ``Dict`` (``flat_action=True``: ``Box([-16.6, -16.6, 0], [16.6, 16.6, 2047], (3,))`` = (left,
    right, message)):

    | key       | space                              | unit    | meaning                         |
    |-----------|------------------------------------|---------|---------------------------------|
    | `left`    | `Box(-16.6, 16.6, (1,), float32)`  | cm/s    | left wheel target               |
    | `right`   | `Box(-16.6, 16.6, (1,), float32)`  | cm/s    | right wheel target              |
    | `message` | `Discrete(2048)`                   | payload | broadcast in this step, received after it |

    Whatever it sends, a robot's broadcast lets the others sense it (`prox_comm`); the controllers of
    the table send 0.

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(29,)`` in this order):

    | key                 | shape | bounds     | meaning                                             |
    |---------------------|-------|------------|-----------------------------------------------------|
    | `prox_values`       | (7,)  | 0 ... 4505 | proximity readings (walls, obstacles, robots)       |
    | `prox_comm`         | (7,)  | 0 ... 4600 | strongest communication intensity per sensor        |
    | `message_payload`   | (7,)  | 0 ... 2047 | per receiving sensor, the payload heard strongest there |
    | `message_intensity` | (7,)  | 0 ... 4600 | its intensity there (0: nothing heard)              |
    | `sent`              | (1,)  | 0 ... 2047 | the payload it broadcast in the last step           |

    ## Rewards
    Each robot is assigned a point of the arena's centroidal Voronoi partition (N points), by the
    assignment of least total squared distance, recomputed every step. The reward is the decrease
    of the robot's distance to its point in the step (cm): within ±1.66 cm for a robot that drives
    freely; the points go to the state (``goals``) and infos, and so does the centroid of each
    robot's current Voronoi cell of the free arena (``centroids``, `voronoi_cells`). The reward
    follows the assigned points, the success test the cells' centroids: a swarm that settles at
    the points' pattern turned is solved, but its robots stand off their points (the expert's end
    8.6 cm from them on average), so its rewards sum to less than the start's distance.

    ## Starting state
    The robots in a disc around a random point, not overlapping, with random headings; arena
    `width` x `height` (default 120 x 120 cm), `obstacles` random discs (default 0). Run r's start
    depends only on (seed, r).

    ## Episode end
    Solved at a centroidal Voronoi configuration, whichever way its pattern is turned: every robot
    within 0.1 sqrt(w h / N) of the centroid of its own Voronoi cell (a tenth of a cell's side: 4.2
    cm for 8 robots in 120 x 120 cm), and the arena's coverage cost (`coverage_cost`) within 5 %
    above that of robots at its N points (`points_cost`: 16.47 cm there, a limit of 17.29 cm);
    termination when solved (``terminate_when_solved``, default True); truncation after
    `max_cycles` steps (default 250, 25 s).

    ## Controllers
    ``"omniscient"`` (reads poses and cell centroids; `lloyd_wheels`: Lloyd's descent, every
    robot's step depending only on where it and its Voronoi neighbours stand) and ``"repel"``
    (reads its own sensing; `repel_wheels`).

    ## Version history
    * v2: the omniscient expert runs Lloyd's descent (each robot towards the centroid of its current
      Voronoi cell, ``centroids``, a new state field) turning on the spot as ``"repel"`` does,
      instead of driving straight to its point of a global assignment: decentralised networks
      imitate it much more closely. Solved at a centroidal configuration (every robot within a
      tenth of a cell's side of its own cell's centroid, the coverage cost within 5 % of the
      points'); v1 asked every robot to be within a quarter of a cell's side of its assigned point,
      which a configuration as good but turned or mirrored fails. The rewards are the same.
    * v1: the robots choose the payload they broadcast (`message`) and observe the last one they
      sent (`sent`), so that a controller can learn to communicate while it spreads.
    * v0: first version (every robot broadcast payload 0).
    """

    name = "spread"
    version = 2
    action_fields = (LEFT_FIELD, RIGHT_FIELD, ARENA_MESSAGE_FIELD)
    observation_fields = (*ARENA_SENSING, SENT_FIELD)
    state_fields = (("goals", 2, -np.inf, np.inf), ("centroids", 2, -np.inf, np.inf))
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_expert, ("positions", "angles", "centroids"), doc="turns on the spot and drives to its Voronoi cell's centroid"),
        "repel": Controller(_repel, ("prox_values", "prox_comm"), doc="turns on the spot and drives away from what it senses"),
    }
    default_layout = ArenaSpec(n_robots=8, width=120.0, height=120.0, start="cluster")
    max_cycles = 250
    terminate_when_solved = True
    reward_range = (-np.inf, np.inf)

    def _assign(self, core: ArenaCore, positions: np.ndarray) -> np.ndarray:
        goals = np.zeros_like(positions)
        for b, lay in enumerate(core.layouts):
            n = lay.n_robots
            points = coverage_points(n, lay.width, lay.height, lay.obstacles)
            goals[b, :n] = assign(positions[b, :n], points)
        return goals

    def reset_rows(self, core: ArenaCore, rows: np.ndarray) -> None:
        if not hasattr(core, "goals"):
            core.goals = np.zeros((core.num_envs, core.n_max, 2))
            core.cover_limit = np.zeros(core.num_envs)
            core.tolerance = np.zeros(core.num_envs)
        core.goals[rows] = self._assign(core, core.positions())[rows]
        core.tolerance[rows] = COVER_TOLERANCE * np.sqrt(core.size[rows].prod(axis=1) / core.n[rows])
        for b in np.flatnonzero(rows):
            lay = core.layouts[b]
            core.cover_limit[b] = (1 + COVER_MARGIN) * points_cost(lay.n_robots, lay.width, lay.height, lay.obstacles)

    def observed(self, core: ArenaCore) -> None:
        core.centroids = np.zeros((core.num_envs, core.n_max, 2))
        core.coverage = np.zeros(core.num_envs)
        positions = core.positions()
        groups: dict = {}
        for b, lay in enumerate(core.layouts):
            groups.setdefault((lay.width, lay.height, lay.obstacles), []).append(b)
        for (w, h, obstacles), rows in groups.items():
            core.centroids[rows], core.coverage[rows] = voronoi_cells(positions[rows], core.mask[rows], w, h, obstacles)

    def rewards(self, core: ArenaCore, before: np.ndarray) -> np.ndarray:
        after = core.positions()
        core.goals = self._assign(core, after)
        return np.hypot(*(before - core.goals).transpose(2, 0, 1)) - np.hypot(*(after - core.goals).transpose(2, 0, 1))

    def solved(self, core: ArenaCore) -> np.ndarray:
        off = np.hypot(*(core.positions() - core.centroids).transpose(2, 0, 1))
        return ~np.any(core.mask & (off > core.tolerance[:, None]), axis=1) & (core.coverage <= core.cover_limit)
