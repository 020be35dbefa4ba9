"""2-D starts in a rectangular arena: (seed, run) -> arena size, obstacles, robot poses.

The seeding rule is the rows' (tasks/rows.py): run r's start depends only on (seed, r), so the
PettingZoo env (run 0 at ``reset(seed=s)``, then 1, 2, ...) and every arena of a batched env (arena
b of B draws runs b, b + B, ...) get the same starts whatever the batch size. A task's own random
start (opinions, the marked robot) comes from `task_rng`, a stream of its own beside the layout's.

An arena is the rectangle [0, width] x [0, height] (cm) of the arena's own frame, with walls on its
four sides; obstacles are static discs inside it. Robots never start overlapping each other, a wall
or an obstacle: their centres keep `ROBOT_CLEARANCE_CM` from one another and half of it from walls
and obstacles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..sim.arena import Circle, Obstacle
from ..sim.robot import HULL_BOUNDING_RADIUS_CM
from .arguments import check_choice, int_range
from .rows import RobotCounts

#: Two robot centres at least this far apart never overlap (twice the hull's bounding radius, 8 cm,
#: and a little air).
ROBOT_CLEARANCE_CM = 2 * HULL_BOUNDING_RADIUS_CM + 0.5
#: Radii (cm) of the random disc obstacles.
OBSTACLE_RADIUS_CM = (4.0, 8.0)
#: The smallest arena side (cm): room for one robot and its clearance.
MIN_SIDE_CM = 2 * ROBOT_CLEARANCE_CM
#: How robots start: "cluster" (packed around a random point, the spreading task), "uniform" (anywhere,
#: not overlapping) and "chain" (each robot 18 ... 26 cm from an earlier one, so the swarm is one
#: connected group that stretches along the arena, each robot facing along it, either way).
STARTS = ("cluster", "uniform", "chain")
Start = Literal["cluster", "uniform", "chain"]
#: Distances (cm) from a chain robot to the earlier one it is placed beside.
CHAIN_LINK_CM = (18.0, 26.0)
#: Chain robots face along the arena's x-axis, either way, give or take this much (rad).
CHAIN_HEADING_RAD = np.pi / 6
_TRIES = 20_000
#: Whole draws of a start's robots before it is found not to fit (`_place`).
_ATTEMPTS = 5

FloatRange = tuple[float, float]


@dataclass(frozen=True)
class Layout:
    """One drawn start: the arena's size, its obstacles (discs here; any `sim.arena` obstacle for a
    layout of one's own) and the robots' poses in the arena's frame."""

    width: float
    height: float
    obstacles: tuple[Obstacle, ...]
    positions: np.ndarray
    angles: np.ndarray

    @property
    def n_robots(self) -> int:
        return len(self.angles)

    def geometry(self) -> tuple[Any, ...]:
        """What a world must be rebuilt for when it changes: robot count, size and obstacles."""
        return (self.n_robots, self.width, self.height, self.obstacles)


def _side_range(name: str, value: Any) -> FloatRange:
    pair = isinstance(value, Sequence) and not isinstance(value, str)
    values = list(value) if pair else [value]
    if len(values) not in (1, 2) or any(isinstance(v, (bool, str)) for v in values):
        raise ValueError(f"{name} must be a number of cm >= {MIN_SIDE_CM:g} or a (low, high) range, got {value!r}")
    try:
        low, high = (float(values[0]), float(values[-1]))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number of cm >= {MIN_SIDE_CM:g} or a (low, high) range, got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)) or low < MIN_SIDE_CM or high < low:
        raise ValueError(f"{name} must be a number of cm >= {MIN_SIDE_CM:g} or a (low, high) range with low <= high, got {value!r}")
    return low, high


@dataclass(frozen=True)
class ArenaSpec(RobotCounts):
    """How 2-D starts are drawn.

    Attributes:
        n_robots: robots N, an int >= 1 or an inclusive (low, high) range drawn per run.
        width, height: the arena's sides (cm), a number or a (low, high) range drawn uniformly per run.
        obstacles: static discs of radius U(4, 8) cm, an int >= 0 or an inclusive range.
        start: "cluster", "uniform" or "chain" (`STARTS`).
    """

    n_robots: int | tuple[int, int] = 8
    width: float | FloatRange = 120.0
    height: float | FloatRange = 120.0
    obstacles: int | tuple[int, int] = 0
    start: Start = "cluster"

    def __post_init__(self) -> None:
        low, high = int_range("n_robots", self.n_robots, 1)
        object.__setattr__(self, "n_robots", (low, high) if isinstance(self.n_robots, Sequence) else int(low))
        o_low, o_high = int_range("obstacles", self.obstacles, 0)
        object.__setattr__(self, "obstacles", (o_low, o_high) if isinstance(self.obstacles, Sequence) else int(o_low))
        for name in ("width", "height"):
            value = getattr(self, name)
            lo, hi = _side_range(name, value)
            object.__setattr__(self, name, (lo, hi) if isinstance(value, Sequence) else lo)
        object.__setattr__(self, "start", check_choice("start", self.start, STARTS))

    @property
    def max_width(self) -> float:
        return self.width[1] if isinstance(self.width, tuple) else self.width

    @property
    def max_height(self) -> float:
        return self.height[1] if isinstance(self.height, tuple) else self.height

    def draw(self, seed: int, run: int) -> Layout:
        """The start of run `run`; the same (seed, run) gives the same start."""
        rng = np.random.default_rng([int(seed), int(run)])
        pick_int = lambda v: int(rng.integers(v[0], v[1] + 1)) if isinstance(v, tuple) else v
        pick_side = lambda v: float(rng.uniform(v[0], v[1])) if isinstance(v, tuple) else v
        n, width, height, k = pick_int(self.n_robots), pick_side(self.width), pick_side(self.height), pick_int(self.obstacles)
        obstacles = []
        r_lo, r_hi = OBSTACLE_RADIUS_CM
        for _ in range(_TRIES):
            if len(obstacles) == k:
                break
            r = float(rng.uniform(r_lo, r_hi))
            margin = r + ROBOT_CLEARANCE_CM
            if width <= 2 * margin or height <= 2 * margin:
                continue
            c = Circle(float(rng.uniform(margin, width - margin)), float(rng.uniform(margin, height - margin)), r)
            if all(math.hypot(c.x - o.x, c.y - o.y) > c.radius + o.radius + ROBOT_CLEARANCE_CM for o in obstacles):
                obstacles.append(c)
        if len(obstacles) < k:
            raise ValueError(f"obstacles: {k} discs do not fit in a {width:g} x {height:g} cm arena; use fewer or a larger arena")
        positions = _place(rng, n, width, height, obstacles, self.start)
        angles = rng.uniform(-np.pi, np.pi, n)
        if self.start == "chain":
            # Along the chain, forwards or backwards: a Thymio emits only ahead and behind.
            angles = rng.uniform(-CHAIN_HEADING_RAD, CHAIN_HEADING_RAD, n) + np.pi * rng.integers(0, 2, n)
        return Layout(width, height, tuple(obstacles), positions, angles)


def _free(p: np.ndarray, placed: list[np.ndarray], width: float, height: float, obstacles: list[Circle]) -> bool:
    half = ROBOT_CLEARANCE_CM / 2
    if not (half <= p[0] <= width - half and half <= p[1] <= height - half):
        return False
    if any(math.hypot(p[0] - o.x, p[1] - o.y) < o.radius + half for o in obstacles):
        return False
    return all(math.hypot(*(p - q)) >= ROBOT_CLEARANCE_CM for q in placed)


def _place(rng: np.random.Generator, n: int, width: float, height: float, obstacles: list[Circle], start: Start) -> np.ndarray:
    """Robot centres (n, 2), drawn one after the other by rejection.

    A chain can walk into a dead end (too near the far wall for the robots still to place), about
    one start in 3000 of hops' layout: then it is drawn anew from where the generator stands, up to
    `_ATTEMPTS` times, so that every start that fitted at the first attempt stays what it was."""
    for _ in range(_ATTEMPTS):
        placed = _draw_centres(rng, n, width, height, obstacles, start)
        if len(placed) == n:
            return np.array(placed)
    raise ValueError(f"n_robots: {n} robots do not fit a {start!r} start in a {width:g} x {height:g} cm arena; use fewer or a larger arena")


def _draw_centres(rng: np.random.Generator, n: int, width: float, height: float, obstacles: list[Circle], start: Start) -> list[np.ndarray]:
    """Up to n robot centres, drawn one after the other by rejection within `_TRIES` draws."""
    placed: list[np.ndarray] = []
    half = ROBOT_CLEARANCE_CM / 2
    if start == "cluster":
        # A disc about twice the area the robots need, around a point that leaves room for it.
        radius = ROBOT_CLEARANCE_CM * math.sqrt(2 * n) / 2
        r = min(radius, (min(width, height) - 2 * half) / 2)
        centre = np.array([rng.uniform(half + r, width - half - r), rng.uniform(half + r, height - half - r)])
    for _ in range(_TRIES):
        if len(placed) == n:
            break
        if start == "uniform" or (start == "chain" and not placed):
            if start == "chain":
                p = np.array([rng.uniform(half, min(width - half, half + 30.0)), rng.uniform(half, height - half)])
            else:
                p = np.array([rng.uniform(half, width - half), rng.uniform(half, height - half)])
        elif start == "cluster":
            a, s = rng.uniform(-np.pi, np.pi), r * math.sqrt(rng.uniform())
            p = centre + s * np.array([math.cos(a), math.sin(a)])
            # A crowded disc grows, so that any N fits.
            r = min(r * 1.0005, (min(width, height) - 2 * half) / 2)
        else:
            # Chain: beside one of the last three robots, leaning towards +x.
            q = placed[max(0, len(placed) - 1 - int(rng.integers(0, 3)))]
            a, d = rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(*CHAIN_LINK_CM)
            p = q + d * np.array([math.cos(a), math.sin(a)])
        if _free(p, placed, width, height, obstacles):
            placed.append(p)
    return placed


def task_rng(seed: int, run: int) -> np.random.Generator:
    """The generator of a task's own random start of run `run` (opinions, a marked robot)."""
    return np.random.default_rng([int(seed), int(run), 1])
