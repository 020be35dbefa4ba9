"""Arenas (walls) and static obstacles, as the kernels read them (docs/simulator.md#arenas-and-obstacles).

Walls have zero thickness and infinite height, as in Enki: a rectangular arena of width w and
height h has the walls x = 0, x = w, y = 0 and y = h (pyenki's `World(w, h)`, not centred on the
origin); a circular arena of radius r is centred at the origin (pyenki's `World(r)`).

Obstacles are static convex shapes: rectangles, circles and convex polygons. Each has a height;
one lower than the sensors (`SENSOR_HEIGHT_CM`, 3.4 cm; Enki's test is strict) is invisible to the
proximity sensors, and so to communication, whose only occlusion model is the emitter's own rays,
but robots still collide with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .robot import SENSOR_HEIGHT_CM

__all__ = [
    "DEFAULT_OBSTACLE_HEIGHT_CM",
    "WALLS_CIRCLE",
    "WALLS_NONE",
    "WALLS_RECTANGLE",
    "Arena",
    "Circle",
    "ConvexPolygon",
    "Obstacle",
    "Rectangle",
]

#: The kind of walls, for the kernels: none (an unbounded plane), the rectangle
#: [x0, x1] x [y0, y1], the circle of radius r centred at (cx, cy).
WALLS_NONE, WALLS_RECTANGLE, WALLS_CIRCLE = 0, 1, 2
#: Obstacles are 10 cm high unless told otherwise (the height of Enki's reference obstacles).
DEFAULT_OBSTACLE_HEIGHT_CM = 10.0
#: A point this close to a wall (cm) counts as on it, for the checks of bad geometry only.
_GEOMETRY_TOLERANCE_CM = 1e-9


def _number(name: str, value: object, *, positive: bool = False) -> float:
    """`value` as a finite float (> 0 if `positive`), or a ValueError that names it."""
    rule = "a finite number of cm > 0" if positive else "a finite number"
    try:
        if isinstance(value, (bool, np.bool_, str, bytes)):
            raise TypeError
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {rule}, got {value!r}") from None
    if not math.isfinite(x) or (positive and not x > 0):
        raise ValueError(f"{name} must be {rule}, got {value!r}")
    return x


def _height(value: object) -> float:
    return _number("height", value, positive=True)


@dataclass(frozen=True)
class ConvexPolygon:
    """A static convex polygon: its vertices (K, 2) in cm, in either winding (kept counter-clockwise)."""

    vertices: tuple[tuple[float, float], ...]
    height: float = DEFAULT_OBSTACLE_HEIGHT_CM

    def __post_init__(self) -> None:
        try:
            v = np.array(self.vertices, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"vertices must be numbers of shape (K, 2), K >= 3, got {self.vertices!r}") from None
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"vertices must be finite numbers of shape (K, 2), K >= 3, got {self.vertices!r}")
        edges = np.roll(v, -1, axis=0) - v
        turns = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
        if np.all(turns < 0):
            v, turns = v[::-1], -turns[::-1]
        if not np.all(turns > 0):
            raise ValueError(
                "vertices must be those of a convex polygon with no three in a line, in order around it, "
                f"got {v.tolist()}"
            )
        object.__setattr__(self, "vertices", tuple((float(x), float(y)) for x, y in v))
        object.__setattr__(self, "height", _height(self.height))

    def polygon(self) -> np.ndarray | None:
        """The vertices (K, 2), counter-clockwise."""
        return np.array(self.vertices)


@dataclass(frozen=True)
class Rectangle:
    """A static rectangle centred at (x, y), l1 along its own x-axis and l2 across, turned by angle (rad)."""

    x: float
    y: float
    l1: float
    l2: float
    angle: float = 0.0
    height: float = DEFAULT_OBSTACLE_HEIGHT_CM

    def __post_init__(self) -> None:
        for name in ("x", "y", "angle"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        for name in ("l1", "l2"):
            object.__setattr__(self, name, _number(name, getattr(self, name), positive=True))
        object.__setattr__(self, "height", _height(self.height))

    def polygon(self) -> np.ndarray | None:
        """The vertices (4, 2), counter-clockwise: (±l1/2, ±l2/2) turned by `angle`, about (x, y)."""
        a, b = self.l1 / 2, self.l2 / 2
        local = np.array([(-a, -b), (a, -b), (a, b), (-a, b)])
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.column_stack([self.x + c * local[:, 0] - s * local[:, 1], self.y + s * local[:, 0] + c * local[:, 1]])


@dataclass(frozen=True)
class Circle:
    """A static disc of `radius` centred at (x, y)."""

    x: float
    y: float
    radius: float
    height: float = DEFAULT_OBSTACLE_HEIGHT_CM

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        object.__setattr__(self, "radius", _number("radius", self.radius, positive=True))
        object.__setattr__(self, "height", _height(self.height))

    def polygon(self) -> np.ndarray | None:
        """None: a circle is no polygon."""
        return None


Obstacle = Rectangle | Circle | ConvexPolygon


@dataclass(frozen=True)
class Arena:
    """The walls of a world: none, a rectangle [0, width] x [0, height], or a circle of `radius`
    centred at the origin; and the static obstacles inside them.

    `has_contacts`: whether a robot can touch anything but robots; `is_seen`: whether the
    sensors can see anything but robots (walls, or an obstacle at least as high as they are).

    The kernels read `walls_kind` and `walls` (4,) (see `WALLS_RECTANGLE`, `WALLS_CIRCLE`) and the
    obstacle arrays: `bounds` (K, 3), each obstacle's bounding circle (centre and radius; for a
    circle, the circle itself), `is_circle` (K,), `visible` (K,) (at least as high as the sensors)
    and, for the polygons, their edges `start` (K + 1,) into `normals` (E, 2) and `offsets` (E,)
    (outward unit normals; inside is n . p <= offset) and `vertices` (E, 2).
    """

    width: float | None = None
    height: float | None = None
    radius: float | None = None
    obstacles: tuple[Obstacle, ...] = ()

    def __post_init__(self) -> None:
        if self.radius is not None and (self.width is not None or self.height is not None):
            raise ValueError("an arena is rectangular (width, height) or circular (radius), not both")
        if (self.width is None) != (self.height is None):
            raise ValueError("a rectangular arena needs both width and height")
        if self.width is not None:
            object.__setattr__(self, "width", _number("width", self.width, positive=True))
            object.__setattr__(self, "height", _number("height", self.height, positive=True))
        if self.radius is not None:
            object.__setattr__(self, "radius", _number("radius", self.radius, positive=True))
        if self.width is not None:
            kind = WALLS_RECTANGLE
        else:
            kind = WALLS_CIRCLE if self.radius is not None else WALLS_NONE
        # A plain attribute, not a property: a world reads it at every step.
        object.__setattr__(self, "walls_kind", kind)
        for k, obstacle in enumerate(self.obstacles):
            if not isinstance(obstacle, (Rectangle, Circle, ConvexPolygon)):
                raise TypeError(
                    f"obstacles[{k}] must be a Rectangle, Circle or ConvexPolygon, got {type(obstacle).__name__}"
                )
            self._check_inside(k, obstacle)
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        self._build_arrays()

    @classmethod
    def from_size(cls, size: Sequence[float]) -> Arena:
        """pyenki's arguments: () for no walls, (radius,) for a circle, (width, height) for a rectangle."""
        if len(size) == 0:
            return cls()
        if len(size) == 1:
            return cls(radius=size[0])
        if len(size) == 2:
            return cls(width=size[0], height=size[1])
        raise ValueError(f"an arena is World(), World(radius) or World(width, height), got {len(size)} sizes")

    def with_obstacle(self, obstacle: Obstacle) -> Arena:
        """This arena with one more obstacle."""
        return Arena(self.width, self.height, self.radius, (*self.obstacles, obstacle))

    # ------------------------------------------------------------------ geometry
    def inside_walls(self, points: np.ndarray) -> np.ndarray:
        """Which points (M, 2) lie inside the walls or on them (M,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        tol = _GEOMETRY_TOLERANCE_CM
        if self.walls_kind == WALLS_RECTANGLE:
            return (p[:, 0] >= -tol) & (p[:, 0] <= self.width + tol) & (p[:, 1] >= -tol) & (p[:, 1] <= self.height + tol)
        if self.walls_kind == WALLS_CIRCLE:
            return np.hypot(p[:, 0], p[:, 1]) <= self.radius + tol
        return np.ones(len(p), dtype=bool)

    def inside_obstacle(self, points: np.ndarray) -> np.ndarray:
        """For each point (M, 2), the index of an obstacle whose interior holds it, or -1 (M,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        found = np.full(len(p), -1)
        for k in range(len(self.obstacles) - 1, -1, -1):
            if self.is_circle[k]:
                cx, cy, r = self.bounds[k]
                inside = np.hypot(p[:, 0] - cx, p[:, 1] - cy) < r - _GEOMETRY_TOLERANCE_CM
            else:
                a, b = self.start[k], self.start[k + 1]
                inside = np.all(p @ self.normals[a:b].T < self.offsets[a:b] - _GEOMETRY_TOLERANCE_CM, axis=1)
            found[inside] = k
        return found

    def _check_inside(self, k: int, obstacle: Obstacle) -> None:
        if self.walls_kind == WALLS_NONE:
            return
        polygon = obstacle.polygon()
        if polygon is None:
            c = np.array([obstacle.x, obstacle.y])
            r = obstacle.radius
            if self.walls_kind == WALLS_CIRCLE:
                ok = math.hypot(*c) + r <= self.radius + _GEOMETRY_TOLERANCE_CM
            else:
                ok = bool(self.inside_walls((c - r)[None])[0] and self.inside_walls((c + r)[None])[0])
        else:
            ok = bool(self.inside_walls(polygon).all())
        if not ok:
            raise ValueError(f"obstacles[{k}] ({obstacle}) must lie inside the arena ({self.describe_walls()})")

    def describe_walls(self) -> str:
        if self.walls_kind == WALLS_RECTANGLE:
            return f"0 <= x <= {self.width}, 0 <= y <= {self.height}"
        if self.walls_kind == WALLS_CIRCLE:
            return f"x^2 + y^2 <= {self.radius}^2"
        return "no walls"

    def _build_arrays(self) -> None:
        kind = self.walls_kind
        walls = np.zeros(4)
        if kind == WALLS_RECTANGLE:
            walls[:] = (0.0, 0.0, self.width, self.height)
        elif kind == WALLS_CIRCLE:
            walls[:] = (0.0, 0.0, self.radius, 0.0)
        k = len(self.obstacles)
        bounds, is_circle = np.zeros((k, 3)), np.zeros(k, dtype=np.bool_)
        visible = np.array([o.height >= SENSOR_HEIGHT_CM for o in self.obstacles], dtype=np.bool_)
        start = np.zeros(k + 1, dtype=np.intp)
        normals, offsets, vertices = [], [], []
        for q, obstacle in enumerate(self.obstacles):
            polygon = obstacle.polygon()
            if polygon is None:
                bounds[q] = (obstacle.x, obstacle.y, obstacle.radius)
                is_circle[q] = True
                start[q + 1] = start[q]
                continue
            centre = polygon.mean(axis=0)
            bounds[q, :2] = centre
            bounds[q, 2] = np.hypot(*(polygon - centre).T).max()
            edge = np.roll(polygon, -1, axis=0) - polygon
            n = np.column_stack([edge[:, 1], -edge[:, 0]])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            normals.append(n)
            offsets.append(np.einsum("ij,ij->i", n, polygon))
            vertices.append(polygon)
            start[q + 1] = start[q] + len(polygon)
        object.__setattr__(self, "has_contacts", kind != WALLS_NONE or k > 0)
        object.__setattr__(self, "is_seen", kind != WALLS_NONE or bool(visible.any()))
        for name, value in (
            ("walls", walls),
            ("bounds", bounds),
            ("is_circle", is_circle),
            ("visible", visible),
            ("start", start),
            ("normals", np.concatenate(normals) if normals else np.zeros((0, 2))),
            ("offsets", np.concatenate(offsets) if offsets else np.zeros(0)),
            ("vertices", np.concatenate(vertices) if vertices else np.zeros((0, 2))),
        ):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
