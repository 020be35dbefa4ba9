"""Contacts between robot hulls and their separation (docs/robot-model.md#collisions).

Which hulls overlap, along which normal and how deep, is what pymunk's step would find: its
narrow phase, `cpShapesCollide`, gives the contacts. The kernel here calls it by its address, on two
pymunk polygons that it poses at the two robots of each pair in turn. Posing a polygon means writing
the world-frame edges that pymunk's `cpBodySetAngle`, `cpBodySetPosition` and `cpShapeCacheBB` would
write, bit for bit (tests/test_sim_contacts.py checks both against pymunk's own calls). So nothing
goes through Python per pair, and a world needs two pymunk shapes, not one body per robot.

Only pairs whose hulls may overlap reach pymunk: centres close enough, and no separating axis
found with a margin (`_hulls_apart`). Overlapping robots are pushed apart as Enki does (`_separation`),
pass after pass (`separate`: compiled kernels, a pass loop in Python). In an arena each pass also pushes robots out of
the walls (by their half-planes or circle) and out of the static obstacles, whose pymunk shapes
(`ObstacleShapes`) sit at their place in the world (`_push_out`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _cp

from .arena import WALLS_CIRCLE, WALLS_NONE, WALLS_RECTANGLE, Arena
from .kernels import KERNEL
from .robot import HULL_BOUNDING_RADIUS_CM, HULL_CM, hull_edges

__all__ = [
    "COINCIDENT_CM",
    "COLLISION_PASSES",
    "CONTACT_REACH_CM",
    "CONTACT_TOLERANCE_CM",
    "Hulls",
    "ObstacleShapes",
    "pair_contacts",
    "separate",
]

#: Separating one overlap can create another (a robot pushing a chain); each pass resolves all
#: current overlaps at once, and what survives the last pass is left for the next step.
COLLISION_PASSES = 200
#: Penetration depth (cm) below which hulls count as touching.
CONTACT_TOLERANCE_CM = 1e-4
#: Robots whose centres are closer than this (cm) count as coincident: pymunk finds no direction
#: to separate them in, so they are first drawn apart along the x-axis (see `_separation`).
COINCIDENT_CM = 1e-6
#: How far apart (cm) coincident robots are drawn: enough for pymunk to find the contact normal.
COINCIDENT_SPLIT_CM = 0.5
#: Hulls whose centres are farther apart than this (cm) cannot overlap.
CONTACT_REACH_CM = 2 * HULL_BOUNDING_RADIUS_CM * (1 + 1e-9)
#: Hulls this far apart (cm), by our arithmetic, are apart by pymunk's too: far above the rounding
#: of either.
_APART_MARGIN_CM = 1e-6

_HULL_NORMALS, _HULL_OFFSETS = hull_edges()
N_EDGES = len(HULL_CM)

#: pymunk's `cpContactPointSet`, as float64 words: the contact count (an int, then padding), the
#: normal (x, y), then per contact point a (x, y), point b (x, y) and a distance.
_CONTACT_SET_BYTES = _ffi.sizeof("cpContactPointSet")
_CONTACT_SET_WORDS = _CONTACT_SET_BYTES // 8
#: The words of the normal and of the first point, and the words per point.
_NORMAL_WORD, _POINTS_WORD, _POINT_WORDS = 1, 3, 5
assert (_CONTACT_SET_WORDS, _ffi.offsetof("cpContactPointSet", "normal"), _ffi.offsetof("cpContactPointSet", "points")) == (
    _POINTS_WORD + 2 * _POINT_WORDS, 8 * _NORMAL_WORD, 8 * _POINTS_WORD
), "unexpected layout of pymunk's cpContactPointSet"
#: Where chipmunk's `cpPolyShape` (chipmunk_structs.h, opaque to pymunk's bindings) keeps, on 64-bit
#: machines: its bounding box (l, b, r, t; pymunk's GJK starts from the line between the two boxes'
#: centres); its vertex count (an int); and the pointer to its edges (`cpSplittingPlane`: a vertex
#: and the outward normal of the edge that starts there, 4 doubles), the world-frame edges first,
#: then the polygon's own.
_BB_OFFSET, _COUNT_OFFSET, _PLANES_OFFSET = 64, 200, 208
#: The address of `cpShapesCollide`. It changes from process to process, so kernels take it as an
#: argument (a cached kernel must not hold it as a constant).
_COLLIDE_ADDRESS = int(_ffi.cast("uintptr_t", _ffi.addressof(_cp, "cpShapesCollide")))


def _word_at(address: int) -> int:
    return int(_ffi.cast("uintptr_t *", address)[0])


class Hulls:
    """Two pymunk polygons of the robot's hull, which `pair_contacts` poses at the robots of each
    pair, and the addresses the kernel needs: (shape a, shape b, edges of a, edges of b, the
    address of `cpShapesCollide`) in `handles`."""

    def __init__(self) -> None:
        # Made as pymunk's `Poly(None, HULL_CM)` makes them, without its Python object, which sits
        # in a reference cycle: these are freed as soon as their world is.
        identity = _ffi.new("cpTransform *", (1.0, 0.0, 0.0, 1.0, 0.0, 0.0))[0]
        vertices = [(float(x), float(y)) for x, y in HULL_CM]
        self._shapes = [
            _ffi.gc(_cp.cpPolyShapeNew(_ffi.NULL, N_EDGES, vertices, identity, 0.0), _cp.cpShapeFree) for _ in range(2)
        ]
        shapes = [int(_ffi.cast("uintptr_t", shape)) for shape in self._shapes]
        if _ffi.sizeof("void *") != 8 or any(_ffi.cast("int *", s + _COUNT_OFFSET)[0] != N_EDGES for s in shapes):
            raise RuntimeError("unexpected layout of pymunk's cpPolyShape: this pymunk is not supported")
        planes = [_word_at(s + _PLANES_OFFSET) for s in shapes]
        own = np.frombuffer(_ffi.buffer(_ffi.cast("char *", planes[0] + N_EDGES * 32), N_EDGES * 32))
        vertices_found = own.reshape(N_EDGES, 4)[:, :2]
        if not np.allclose(np.sort(vertices_found, axis=0), np.sort(HULL_CM, axis=0), atol=1e-12):
            raise RuntimeError("unexpected layout of pymunk's cpPolyShape: this pymunk is not supported")
        self.handles = np.array([*shapes, *planes, _COLLIDE_ADDRESS], dtype=np.intp)

    def __reduce__(self) -> tuple:
        # The polygons hold nothing between calls: a copy (of a world, say) gets new ones.
        return (Hulls, ())


class ObstacleShapes:
    """pymunk shapes of an arena's obstacles (polygons and circles), at their place in the world,
    for `separate`'s narrow phase between robots and obstacles: their addresses in `handles` (K,)."""

    def __init__(self, arena: Arena) -> None:
        identity = _ffi.new("cpTransform *", (1.0, 0.0, 0.0, 1.0, 0.0, 0.0))[0]
        self._arena = arena
        self._shapes = []
        for obstacle in arena.obstacles:
            polygon = obstacle.polygon()
            if polygon is None:
                shape = _cp.cpCircleShapeNew(_ffi.NULL, obstacle.radius, (obstacle.x, obstacle.y))
            else:
                vertices = [(float(x), float(y)) for x, y in polygon]
                shape = _cp.cpPolyShapeNew(_ffi.NULL, len(vertices), vertices, identity, 0.0)
            # World-frame data and bounding box, as a static body at the origin would give them.
            _cp.cpShapeUpdate(shape, identity)
            self._shapes.append(_ffi.gc(shape, _cp.cpShapeFree))
        self.handles = np.array([int(_ffi.cast("uintptr_t", shape)) for shape in self._shapes], dtype=np.intp)

    def __reduce__(self) -> tuple:
        return (ObstacleShapes, (self._arena,))


_I8_PTR = ir.IntType(8).as_pointer()


@intrinsic
def _shapes_collide(typingctx, collide, a, b, out):
    """Call `cpShapesCollide(a, b)` at address `collide`, its contact point set returned into the
    13 words at address `out` (the C ABI returns so large a struct through a hidden pointer: `sret`)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        collide, a, b, out = args
        contact_set = ir.ArrayType(ir.DoubleType(), _CONTACT_SET_WORDS)
        fn_type = ir.FunctionType(ir.VoidType(), [contact_set.as_pointer(), _I8_PTR, _I8_PTR])
        fn = builder.inttoptr(collide, fn_type.as_pointer())
        builder.call(
            fn,
            [builder.inttoptr(out, contact_set.as_pointer()), builder.inttoptr(a, _I8_PTR), builder.inttoptr(b, _I8_PTR)],
            arg_attrs={0: ("sret", "noalias")},
        )
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _doubles_at(typingctx, address):
    """The doubles at `address`, as a pointer for `numba.carray`."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


@intrinsic
def _contact_count(typingctx, address):
    """The contact count (a C int) at the start of the contact point set at `address`."""
    sig = types.int32(types.intp)

    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.IntType(32).as_pointer()))

    return sig, codegen


@numba.njit(**KERNEL)
def _pose(shape: int, planes: int, x: float, y: float, angle: float) -> None:
    """Put the polygon `shape`, whose edges are at `planes`, at pose (x, y, angle), as pymunk's
    calls would: its body's transform, a rotation (cos, sin) and a translation less a centre of
    gravity of 0 (a kinematic body's), applied to each own vertex and normal (`cpTransformPoint`,
    `cpTransformVect`), and the bounding box of the vertices (its radius is 0)."""
    c, s = math.cos(angle), math.sin(angle)
    tx, ty = x - (0.0 * c - 0.0 * s), y - (0.0 * s + 0.0 * c)
    edges = numba.carray(_doubles_at(planes), (2 * N_EDGES, 4))
    left, bottom, right, top = np.inf, np.inf, -np.inf, -np.inf
    for k in range(N_EDGES):
        vx, vy, nx, ny = edges[N_EDGES + k, 0], edges[N_EDGES + k, 1], edges[N_EDGES + k, 2], edges[N_EDGES + k, 3]
        wx, wy = c * vx + (-s) * vy + tx, s * vx + c * vy + ty
        edges[k, 0], edges[k, 1] = wx, wy
        edges[k, 2], edges[k, 3] = c * nx + (-s) * ny, s * nx + c * ny
        left, right, bottom, top = min(left, wx), max(right, wx), min(bottom, wy), max(top, wy)
    box = numba.carray(_doubles_at(shape + _BB_OFFSET), (4,))
    box[0], box[1], box[2], box[3] = left, bottom, right, top


@numba.njit(inline="always", **KERNEL)
def _hulls_apart(dx: float, dy: float, ci: float, si: float, cj: float, sj: float) -> bool:
    """Whether the hulls of two robots, the second at (dx, dy) from the first, with headings
    (cos, sin) (ci, si) and (cj, sj), are certainly apart: more than `_APART_MARGIN_CM` between
    them along the line through their centres or along the normal of an edge of one of them
    (separating axes)."""
    d = math.sqrt(dx * dx + dy * dy)
    ux, uy = dx / d, dy / d
    # Each hull's extent along the line of centres, towards the other: the support function in
    # the hull's own frame.
    reach_i, reach_j = -np.inf, -np.inf
    for v in range(N_EDGES):
        x, y = HULL_CM[v, 0], HULL_CM[v, 1]
        reach_i = max(reach_i, x * (ci * ux + si * uy) + y * (ci * uy - si * ux))
        reach_j = max(reach_j, -(x * (cj * ux + sj * uy) + y * (cj * uy - sj * ux)))
    if d - (reach_i + reach_j) > _APART_MARGIN_CM:
        return True
    for side in range(2):
        # The other hull's vertices in this one's frame, against this one's edges.
        if side == 0:
            ox, oy, c, s, co, so = dx, dy, ci, si, cj, sj
        else:
            ox, oy, c, s, co, so = -dx, -dy, cj, sj, ci, si
        lx, ly = c * ox + s * oy, c * oy - s * ox
        rc, rs = c * co + s * so, c * so - s * co  # the other's heading relative to this one
        for e in range(N_EDGES):
            nx, ny = _HULL_NORMALS[e, 0], _HULL_NORMALS[e, 1]
            closest = np.inf
            for v in range(N_EDGES):
                x, y = HULL_CM[v, 0], HULL_CM[v, 1]
                px, py = lx + (rc * x - rs * y), ly + (rs * x + rc * y)
                closest = min(closest, nx * px + ny * py)
            if closest - _HULL_OFFSETS[e] > _APART_MARGIN_CM:
                return True
    return False


@numba.njit(**KERNEL)
def pair_contacts(
    first: np.ndarray, second: np.ndarray, involved: np.ndarray, positions: np.ndarray, angles: np.ndarray,
    handles: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot pairs of the neighbour list (`first`, `second`) whose hulls may overlap, (K, 2),
    and pymunk's contacts of each: the contact count (K,) and the normal x, y and the depth of each
    contact (K, 4; zeros beyond a pair's contacts), as pymunk's step reports them in its arbiters.

    Only pairs with a robot in `involved` (N,; an empty array for all robots) are taken, and only
    those whose centres are at most `CONTACT_REACH_CM` apart and whose hulls are not certainly
    apart (pymunk finds no contact between hulls that are apart). Pairs whose centres coincide
    are kept, with no contact. `handles` are those of a `Hulls`.

    pymunk's arbiter keeps each contact point relative to its body, r = p - body position, and its
    depth is ((r_b - r_a) + (position_b - position_a)) . n: computed in that order, so that the
    bits are the arbiter's."""
    pairs = np.empty((len(first), 2), dtype=np.intp)
    counts = np.empty(len(first), dtype=np.int64)
    floats = np.empty((len(first), 4))
    contact_set = np.empty(_CONTACT_SET_WORDS)
    out = contact_set.ctypes.data
    k = 0
    for q in range(len(first)):
        i, j = first[q], second[q]
        if len(involved) and not (involved[i] or involved[j]):
            continue
        dx, dy = positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1]
        if dx * dx + dy * dy > CONTACT_REACH_CM * CONTACT_REACH_CM:
            continue
        coincident = abs(dx) <= COINCIDENT_CM and abs(dy) <= COINCIDENT_CM
        if not coincident and _hulls_apart(
            dx, dy, math.cos(angles[i]), math.sin(angles[i]), math.cos(angles[j]), math.sin(angles[j])
        ):
            continue
        pairs[k, 0], pairs[k, 1] = i, j
        counts[k] = 0
        for c in range(4):
            floats[k, c] = 0.0
        if not coincident:
            _pose(handles[0], handles[2], positions[i, 0], positions[i, 1], angles[i])
            _pose(handles[1], handles[3], positions[j, 0], positions[j, 1], angles[j])
            _shapes_collide(handles[4], handles[0], handles[1], out)
            count = _contact_count(out)
            counts[k] = count
            nx, ny = contact_set[_NORMAL_WORD], contact_set[_NORMAL_WORD + 1]
            floats[k, 0], floats[k, 1] = nx, ny
            for c in range(count):
                w = _POINTS_WORD + _POINT_WORDS * c
                ax, ay, bx, by = contact_set[w], contact_set[w + 1], contact_set[w + 2], contact_set[w + 3]
                ux = ((bx - positions[j, 0]) - (ax - positions[i, 0])) + (positions[j, 0] - positions[i, 0])
                uy = ((by - positions[j, 1]) - (ay - positions[i, 1])) + (positions[j, 1] - positions[i, 1])
                floats[k, 2 + c] = ux * nx + uy * ny
        k += 1
    return pairs[:k], counts[:k], floats[:k]


@numba.njit(inline="always", **KERNEL)
def _by_pair(a: np.ndarray, b: np.ndarray, m: int, n: int) -> np.ndarray:
    """The order of the first m pairs (a, b) of robots (of n) by a, then b: stable, as a counting
    sort by a and, within a robot's pairs, an insertion by b (a robot has few contacts). Plain
    loops, where numpy's argsort would cost seconds to compile."""
    start = np.empty(n + 1, dtype=np.intp)
    for i in range(n + 1):
        start[i] = 0
    for q in range(m):
        start[a[q] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = np.empty(n, dtype=np.intp)
    for i in range(n):
        fill[i] = start[i]
    order = np.empty(m, dtype=np.intp)
    for q in range(m):
        i = a[q]
        slot = fill[i]
        fill[i] += 1
        while slot > start[i] and b[order[slot - 1]] > b[q]:
            order[slot] = order[slot - 1]
            slot -= 1
        order[slot] = q
    return order


@numba.njit(**KERNEL)
def _separation(
    pairs: np.ndarray, counts: np.ndarray, floats: np.ndarray, fixed: np.ndarray, positions: np.ndarray,
    reference: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, float]:
    """One pass of pushing overlapping robots apart, from the contacts of robot pairs (K, 2),
    i < j (contact count (K,); normal x, y and the two contact depths, as `pair_contacts`
    gives them (K, 4)): the number of overlapping pairs (not both fixed), the positions after the
    pass, which robots were in those pairs (N,) and the largest distance of a robot it moved from
    its position in `reference` (N, 2).

    Each pair moves apart along its minimum translation vector, half each (equal masses), or all
    of it for the one that is not fixed. The shifts are summed in the order of the pairs (i, j),
    so that the sums do not depend on the order in which the pairs were found. Robots whose
    centres coincide have no such vector; they are drawn apart along the x-axis instead, the
    lower index towards -x.
    """
    n = len(positions)
    a, b = np.empty(len(pairs), dtype=np.intp), np.empty(len(pairs), dtype=np.intp)
    shift = np.empty((len(pairs), 2))
    m = 0
    for q in range(len(pairs)):
        i, j = pairs[q, 0], pairs[q, 1]
        if fixed[i] and fixed[j]:
            continue
        dx, dy = positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1]
        if abs(dx) <= COINCIDENT_CM and abs(dy) <= COINCIDENT_CM:
            sx, sy = COINCIDENT_SPLIT_CM, 0.0
        else:
            count = counts[q]
            depth = -(min(floats[q, 2], floats[q, 3]) if count > 1 else floats[q, 2])
            if not (count > 0 and depth > CONTACT_TOLERANCE_CM):
                continue
            sx, sy = floats[q, 0] * depth, floats[q, 1] * depth
        a[m], b[m], shift[m, 0], shift[m, 1] = i, j, sx, sy
        m += 1
    order = _by_pair(a, b, m, n)
    # Plain loops: numpy's array expressions and np.zeros would each be compiled along.
    moved = np.empty((n, 2))
    for i in range(n):
        moved[i, 0], moved[i, 1] = 0.0, 0.0
    share = np.empty(m)
    for q in order:
        movable_a, movable_b = 0.0 if fixed[a[q]] else 1.0, 0.0 if fixed[b[q]] else 1.0
        share[q] = movable_a / (movable_a + movable_b)
    for q in order:
        moved[a[q], 0] += -shift[q, 0] * share[q]
        moved[a[q], 1] += -shift[q, 1] * share[q]
    for q in order:
        moved[b[q], 0] += shift[q, 0] * (1 - share[q])
        moved[b[q], 1] += shift[q, 1] * (1 - share[q])
    involved = np.empty(n, dtype=np.bool_)
    for i in range(n):
        involved[i] = False
    for q in range(m):
        involved[a[q]] = involved[b[q]] = True
    separated = np.empty((n, 2))
    for i in range(n):
        separated[i, 0], separated[i, 1] = positions[i, 0] + moved[i, 0], positions[i, 1] + moved[i, 1]
    # For the next pass's neighbour list: how far the farthest robot that moved is from its
    # position in `reference`.
    drift2 = 0.0
    for q in range(m):
        for i in (a[q], b[q]):
            if fixed[i]:
                continue
            dx, dy = separated[i, 0] - reference[i, 0], separated[i, 1] - reference[i, 1]
            drift2 = max(drift2, dx * dx + dy * dy)
    return m, separated, involved, math.sqrt(drift2)


@numba.njit(inline="always", **KERNEL)
def _wall_shift(x: float, y: float, c: float, s: float, kind: int, walls: np.ndarray) -> tuple[float, float]:
    """The shift (cm) that brings the hull of a robot at (x, y) with heading (cos c, sin s) back
    inside the walls (`arena.WALLS_*`): along each wall's normal, by the depth of the hull's
    farthest vertex beyond it (0 for a depth within `CONTACT_TOLERANCE_CM`)."""
    sx, sy = 0.0, 0.0
    if kind == WALLS_RECTANGLE:
        lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
        for v in range(N_EDGES):
            px = x + (c * HULL_CM[v, 0] - s * HULL_CM[v, 1])
            py = y + (s * HULL_CM[v, 0] + c * HULL_CM[v, 1])
            lo_x, hi_x, lo_y, hi_y = min(lo_x, px), max(hi_x, px), min(lo_y, py), max(hi_y, py)
        if walls[0] - lo_x > CONTACT_TOLERANCE_CM:
            sx += walls[0] - lo_x
        if hi_x - walls[2] > CONTACT_TOLERANCE_CM:
            sx += walls[2] - hi_x
        if walls[1] - lo_y > CONTACT_TOLERANCE_CM:
            sy += walls[1] - lo_y
        if hi_y - walls[3] > CONTACT_TOLERANCE_CM:
            sy += walls[3] - hi_y
    elif kind == WALLS_CIRCLE:
        deepest, dx, dy = CONTACT_TOLERANCE_CM, 0.0, 0.0
        for v in range(N_EDGES):
            px = x + (c * HULL_CM[v, 0] - s * HULL_CM[v, 1]) - walls[0]
            py = y + (s * HULL_CM[v, 0] + c * HULL_CM[v, 1]) - walls[1]
            r = math.sqrt(px * px + py * py)
            if r - walls[2] > deepest:
                deepest, dx, dy = r - walls[2], px / r, py / r
        if deepest > CONTACT_TOLERANCE_CM:
            sx, sy = -deepest * dx, -deepest * dy
    return sx, sy


@numba.njit(**KERNEL)
def _push_out(
    positions: np.ndarray, angles: np.ndarray, fixed: np.ndarray, reference: np.ndarray, walls_kind: int,
    walls: np.ndarray, bounds: np.ndarray, obstacles: np.ndarray, handles: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, float]:
    """One pass of pushing robots out of the walls and the obstacles, which do not move (as a
    fixed robot does not): the number of robots pushed, their positions after the pass, which
    robots were pushed (N,) and the largest distance of one from its position in `reference` (N, 2).

    Each robot moves by the sum of its wall shifts (`_wall_shift`) and, for each obstacle
    (bounding circles `bounds` (K, 3), pymunk shapes at the addresses `obstacles` (K,)) that
    pymunk's narrow phase finds overlapping its hull, the minimum translation vector, all
    computed from the positions at the start of the pass. `handles` are those of a `Hulls`."""
    n = len(positions)
    # x + 0.0, as `_separation`'s sums give it (-0.0 becomes 0.0), where it was not called.
    separated = np.empty((n, 2))
    for i in range(n):
        separated[i, 0], separated[i, 1] = positions[i, 0] + 0.0, positions[i, 1] + 0.0
    touched = np.empty(n, dtype=np.bool_)
    for i in range(n):
        touched[i] = False
    contact_set = np.empty(_CONTACT_SET_WORDS)
    out = contact_set.ctypes.data
    count = 0
    drift2 = 0.0
    for i in range(n):
        if fixed[i]:
            continue
        x, y, a = positions[i, 0], positions[i, 1], angles[i]
        c, s = math.cos(a), math.sin(a)
        sx, sy = _wall_shift(x, y, c, s, walls_kind, walls)
        posed = False
        for o in range(len(bounds)):
            dx, dy = x - bounds[o, 0], y - bounds[o, 1]
            reach = HULL_BOUNDING_RADIUS_CM + bounds[o, 2] + _APART_MARGIN_CM
            if dx * dx + dy * dy > reach * reach:
                continue
            if not posed:
                _pose(handles[0], handles[2], x, y, a)
                posed = True
            _shapes_collide(handles[4], handles[0], obstacles[o], out)
            # The normal points from the robot to the obstacle, and the distance (pB - pA) . n is
            # negative where they overlap. It is computed from the points: chipmunk's own
            # distance has the wrong sign when it swapped the shapes (a circle comes first).
            nx, ny = contact_set[_NORMAL_WORD], contact_set[_NORMAL_WORD + 1]
            deepest = 0.0
            for p in range(_contact_count(out)):
                w = _POINTS_WORD + _POINT_WORDS * p
                ax, ay, bx, by = contact_set[w], contact_set[w + 1], contact_set[w + 2], contact_set[w + 3]
                deepest = min(deepest, (bx - ax) * nx + (by - ay) * ny)
            if -deepest > CONTACT_TOLERANCE_CM:
                sx += nx * deepest
                sy += ny * deepest
        if sx == 0.0 and sy == 0.0:
            continue
        separated[i, 0] += sx
        separated[i, 1] += sy
        touched[i] = True
        count += 1
        ex, ey = separated[i, 0] - reference[i, 0], separated[i, 1] - reference[i, 1]
        drift2 = max(drift2, ex * ex + ey * ey)
    return count, separated, touched, math.sqrt(drift2)


def separate(
    first: np.ndarray,
    second: np.ndarray,
    involved: np.ndarray,
    fixed: np.ndarray,
    positions: np.ndarray,
    angles: np.ndarray,
    handles: np.ndarray,
    skin: float,
    max_passes: int,
    walls_kind: int,
    walls: np.ndarray,
    bounds: np.ndarray,
    obstacles: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Separation passes (`_separation`) over the pairs of a neighbour list (`first`, `second`:
    the pairs within `CONTACT_REACH_CM` + 2 `skin` of `positions`, its reference), each with the
    contacts of `pair_contacts` for the pairs with a robot in the last pass's contacts
    (`involved`; an empty array for all robots).

    With walls (`walls_kind`, `walls`) or obstacles (`bounds`, `obstacles`: see `_push_out`),
    each pass also pushes the robots out of them.

    Stops when no pair overlaps and no robot overlaps a wall or an obstacle, after `max_passes`,
    or after a pass that moved a robot farther than `skin` from its reference position (the list
    may then miss a pair). Returns the positions, the robots of the last pass's contacts, the
    number of passes made and whether the robots are settled (no pair overlaps).

    A loop in Python over the kernels of a pass: a world without walls or obstacles never
    compiles `_push_out`, and a pass costs a few microseconds more than in a kernel (most steps
    make one or two)."""
    reference = positions
    drift = 0.0
    arena = bool(walls_kind != WALLS_NONE or len(bounds) > 0)
    for done in range(max_passes):
        # No robots near enough to touch: nothing to ask pymunk (nor to compile, in a world whose
        # robots start apart).
        pairs, counts, floats = (
            pair_contacts(first, second, involved, positions, angles, handles) if len(first) else ((), None, None)
        )
        if len(pairs):
            count, separated, involved, moved = _separation(pairs, counts, floats, fixed, positions, reference)
            # Read-only, as the world's own positions are: numba types the two kinds apart, and
            # each kernel is compiled for one.
            separated.flags.writeable = False
        elif not arena:
            return positions, involved, done, True
        else:
            # No pair touches: `_separation` is not needed (nor compiled, in a world where no
            # robots touch yet); `_push_out` starts from the positions as it would have.
            count, separated, involved, moved = 0, positions, None, 0.0
        if arena:
            pushed, separated, touched, pushed_drift = _push_out(
                separated, angles, fixed, reference, walls_kind, walls, bounds, obstacles, handles
            )
            separated.flags.writeable = False
            count += pushed
            involved = touched if involved is None else involved | touched
            moved = max(moved, pushed_drift)
        if count == 0:
            return positions, involved, done + 1, True
        positions = separated
        drift = max(drift, moved)
        if drift > skin:
            return positions, involved, done + 1, False
    return positions, involved, max_passes, False
