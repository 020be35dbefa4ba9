"""Geometry kernels: sensor frames, neighbour search, cone culls, and rays against robot hulls,
walls and obstacles.

The kernels are compiled with numba (no fast-math: every operation rounds as numpy's would) and
loop over robots, sensors and rays; see docs/simulator.md ("How it is fast") for why.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from .arena import WALLS_CIRCLE, WALLS_RECTANGLE
from .kernels import KERNEL
from .robot import (
    HULL_BOUNDING_RADIUS_CM,
    HULL_CM,
    N_RAYS,
    N_SENSORS,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SENSOR_AXIS_RAD,
    SENSOR_POS_CM,
    hull_edges,
)

_HULL_NORMALS, _HULL_OFFSETS = hull_edges()
N_EDGES = len(HULL_CM)
#: The hull's smallest enclosing circle (centre on the robot's x-axis, cm), widened by far more than
#: rounding so that no ray that touches the hull is rejected.
_OUTER_X = 1.4
_OUTER_R = float(np.hypot(HULL_CM[:, 0] - _OUTER_X, HULL_CM[:, 1]).max()) + 1e-9
_OUTER_R2 = _OUTER_R**2
_COS_OFFSETS, _SIN_OFFSETS = np.cos(RAY_OFFSETS_RAD), np.sin(RAY_OFFSETS_RAD)
#: A circle inside the hull (cm, centre on the robot's x-axis), narrowed by far more than rounding:
#: a ray through it certainly crosses the hull.
_INNER_X = 2.492
_INNER_R2 = (float(np.min(_HULL_OFFSETS - _HULL_NORMALS[:, 0] * _INNER_X)) - 1e-6) ** 2
#: The order in which a ray is clipped by the hull's edges (any order gives the same result): the
#: long back and side edges first, which end most misses soonest.
_EDGE_ORDER = np.array([5, 11, 10, 12, 0, 9, 1, 8, 2, 7, 3, 6, 4], dtype=np.intp)
#: The guess of the edge a ray enters the hull by (`_entry_guess`): the front is the arc of
#: edges 0 ... 9 between vertices on the circle of radius `_ARC_R_CM` (x >= `_ARC_X_CM`, the
#: interior vertices at heights `_ARC_Y_CM`); edges 10, 11 and 12 are the left side, the back and
#: the right side, at |y| = `_SIDE_Y_CM`.
_ARC_R_CM = 8.0
_ARC_X_CM = float(HULL_CM[0, 0])
_ARC_Y_CM = HULL_CM[1:10, 1].copy()
_SIDE_Y_CM = float(HULL_CM[10, 1])
_LEFT_SIDE, _BACK, _RIGHT_SIDE = 10, 11, 12
_PREVIOUS_EDGE = np.roll(np.arange(len(HULL_CM)), 1)
_NEXT_EDGE = np.roll(np.arange(len(HULL_CM)), -1)
#: A guessed entry point must lie this far inside both neighbouring edges' lines (cm): far above
#: the rounding of the point, so that the guessed edge is certainly the one the ray enters by.
_ENTRY_MARGIN_CM = 1e-7


def _least_margin_to_other_edges() -> float:
    """The least distance from an edge's end points to the line of an edge not next to it (cm)."""
    n = len(HULL_CM)
    return min(
        float(_HULL_OFFSETS[e] - _HULL_NORMALS[e] @ HULL_CM[v])
        for g in range(n)
        for v in (g, (g + 1) % n)
        for e in range(n)
        if e not in (g, (g - 1) % n, (g + 1) % n)
    )


# An entry point inside edge g's neighbours' lines by the margin lies inside every other edge's
# line by far more than rounding: so the guessed edge's parameter is the largest of the entering
# edges', as Cyrus-Beck has it.
assert _least_margin_to_other_edges() > 1e3 * _ENTRY_MARGIN_CM
assert np.all(np.abs(np.hypot(HULL_CM[:11, 0], HULL_CM[:11, 1]) - _ARC_R_CM) < 1e-5)
#: The widest cone a sensor sees or hears in: its rays and emitter slices, or its receiver.
CONE_HALF_ANGLE_RAD = max(float(np.abs(RAY_OFFSETS_RAD).max()), RECEIVER_HALF_ANGLE_RAD)
#: Each sensor's cones point forward (+1: every direction within `CONE_HALF_ANGLE_RAD` of its axis
#: has a positive component along the robot's heading), backward (-1) or neither (0); so a disc
#: wholly behind the line x = (the sensor's x) in the robot's frame (ahead of it, for -1) meets
#: none of them.
_AXIS_WRAPPED = np.angle(np.exp(1j * SENSOR_AXIS_RAD))
_SENSOR_SIDE = np.where(
    np.abs(_AXIS_WRAPPED) + CONE_HALF_ANGLE_RAD < np.pi / 2, 1, np.where(np.abs(_AXIS_WRAPPED) - CONE_HALF_ANGLE_RAD > np.pi / 2, -1, 0)
).astype(np.int64)
_SENSOR_X, _SENSOR_Y = SENSOR_POS_CM[:, 0].copy(), SENSOR_POS_CM[:, 1].copy()
_AXIS_COS, _AXIS_SIN = np.cos(SENSOR_AXIS_RAD), np.sin(SENSOR_AXIS_RAD)
#: Far above the rounding of a robot-frame coordinate (cm): the culls' tests are widened by it.
_CULL_MARGIN_CM = 1e-6
#: Rings of distance by which each robot's neighbours are taken, nearest first, for the rays.
_RINGS = 8
#: Below this many robots every pair is tested; above, a grid of cells or a sweep.
DENSE_NEIGHBOUR_LIMIT = 64
#: Above this many cells per robot the neighbour search sweeps instead of filling a grid.
SPARSE_CELLS_PER_ROBOT = 4


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (IEEE fused multiply-add, the same on every machine).

    The hull's edge projections n . p are computed as fma(n_y, p_y, n_x * p_x): the order in which
    the BLAS matrix products of the earlier numpy kernels computed them, so that the ray
    distances, and every trajectory recorded with them, stay the same bit for bit.
    """
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(fn, args)

    return sig, codegen


@intrinsic
def lowest_bit(typingctx, bits):
    """The index of the lowest set bit of a non-zero integer (LLVM's count of trailing zeros):
    a loop over the set bits of a sensor mask, `k = lowest_bit(m); m &= m - 1`, branches once
    per set bit, where a test of each of the 7 bits would mispredict on masks that vary."""
    sig = bits(bits)

    def codegen(context, builder, signature, args):
        [value] = args
        fnty = ir.FunctionType(value.type, [value.type, ir.IntType(1)])
        fn = builder.module.declare_intrinsic("llvm.cttz", [value.type], fnty)
        return builder.call(fn, [value, ir.Constant(ir.IntType(1), 1)])

    return sig, codegen


@numba.njit(**KERNEL)
def sensor_frames(positions: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, ...]:
    """cos and sin of the headings (N,), the sensors' world positions (N, 7, 2) and their axes
    as unit vectors (N, 7, 2)."""
    n = len(angles)
    cos, sin = np.empty(n), np.empty(n)
    points, axes = np.empty((n, N_SENSORS, 2)), np.empty((n, N_SENSORS, 2))
    for i in range(n):
        c, s = math.cos(angles[i]), math.sin(angles[i])
        cos[i], sin[i] = c, s
        for k in range(N_SENSORS):
            x, y = SENSOR_POS_CM[k, 0], SENSOR_POS_CM[k, 1]
            points[i, k, 0] = positions[i, 0] + (c * x - s * y)
            points[i, k, 1] = positions[i, 1] + (s * x + c * y)
            axis = angles[i] + SENSOR_AXIS_RAD[k]
            axes[i, k, 0], axes[i, k, 1] = math.cos(axis), math.sin(axis)
    return cos, sin, points, axes


def _search(positions: np.ndarray, radius: float, both_ways: bool, room: int) -> tuple[np.ndarray, int]:
    """The pairs of `pairs_within` in the columns of an array (2, >= 2M), then, if `both_ways`,
    the same pairs reversed; and M."""
    find = _dense_pairs if len(positions) <= DENSE_NEIGHBOUR_LIMIT else _spread_pairs
    # Room for a few pairs per robot, or for `room` (twice, for the reversed ones); where there
    # are more, a second search fills an array of the right size.
    pairs = np.empty((2, 2 * max(4 * len(positions) + 16, room)), dtype=np.intp)
    found = find(positions, radius, pairs, both_ways)
    if 2 * found > pairs.shape[1]:
        pairs = np.empty((2, 2 * found), dtype=np.intp)
        find(positions, radius, pairs, both_ways)
    return pairs, found


def pairs_within(positions: np.ndarray, radius: float, room: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j), i < j, of robots whose centres are at most `radius` apart, as two index
    arrays (M,). `room` is how many pairs to expect (the last step's M, say): where more than
    that and a few per robot are found, the search is run a second time into more room.

    Up to `DENSE_NEIGHBOUR_LIMIT` robots every pair is tested; above, the pairs come from a grid
    of square cells of side `radius` (each robot against the robots of its own and the 8 cells
    around), or, where that grid would have more than `SPARSE_CELLS_PER_ROBOT` cells per robot
    (robots far apart, such as rows stacked far from each other), a sweep along the longer side
    of the scene. Either way the cost grows with the pairs near each robot, not with N^2. The
    order of the pairs differs between the three; nothing that uses them depends on it. The two
    searches are separate kernels, so that a small world compiles only the first.
    """
    pairs, found = _search(positions, radius, False, room)
    return pairs[0, :found], pairs[1, :found]


def neighbour_pairs(positions: np.ndarray, radius: float, room: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, of robots whose centres are at most `radius` apart.

    Returns the two index arrays, of even length 2M: the first M pairs have i < j (those of
    `pairs_within`) and the last M are the same pairs reversed, so pair q and pair (q + M) % 2M
    look at each other. `room` is as for `pairs_within`.
    """
    pairs, found = _search(positions, radius, True, room)
    return pairs[0, : 2 * found], pairs[1, : 2 * found]


@numba.njit(inline="always", **KERNEL)
def _keep(pairs: np.ndarray, found: int, i: int, j: int) -> None:
    """Write the candidate pair (i, j) into column `found` of `pairs` where it fits; the caller
    then counts it only if it is a pair. Writing every candidate and counting the pairs, rather
    than branching on each test, spares the mispredicted branches (which candidates are pairs
    varies from robot to robot); a candidate that is not a pair is overwritten by the next."""
    if 2 * found < pairs.shape[1]:
        pairs[0, found], pairs[1, found] = i, j


@numba.njit(inline="always", **KERNEL)
def _mirror(pairs: np.ndarray, found: int) -> None:
    """Write the reversed pairs (j, i) of the first `found` columns of `pairs` after them."""
    for q in range(found):
        pairs[0, found + q], pairs[1, found + q] = pairs[1, q], pairs[0, q]


@numba.njit(**KERNEL)
def _dense_pairs(positions: np.ndarray, radius: float, pairs: np.ndarray, both_ways: bool) -> int:
    """The pairs (i, j), i < j, of `pairs_within` among few robots, every pair tested, written
    into the columns of `pairs` (2, 2M) where they fit, then (`both_ways`) the same pairs
    reversed; returns M."""
    n = len(positions)
    r2 = radius * radius
    found = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = positions[i, 0] - positions[j, 0], positions[i, 1] - positions[j, 1]
            _keep(pairs, found, i, j)
            found += dx * dx + dy * dy <= r2
    if both_ways and 2 * found <= pairs.shape[1]:
        _mirror(pairs, found)
    return found


@numba.njit(**KERNEL)
def _spread_pairs(positions: np.ndarray, radius: float, pairs: np.ndarray, both_ways: bool) -> int:
    """`_dense_pairs` among many robots: from a grid of cells or a sweep (`pairs_within`)."""
    n = len(positions)
    r2 = radius * radius
    found = 0
    # Plain loops: numpy's min and max would each be compiled along.
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        x0, x1 = min(x0, positions[i, 0]), max(x1, positions[i, 0])
        y0, y1 = min(y0, positions[i, 1]), max(y1, positions[i, 1])
    # Wider than the radius by far more than rounding, so that two robots within it always lie in
    # the same or neighbouring cells.
    side = radius * (1 + 1e-9)
    columns_f, rows_f = math.floor((x1 - x0) / side) + 1.0, math.floor((y1 - y0) / side) + 1.0
    if columns_f * rows_f <= SPARSE_CELLS_PER_ROBOT * n:
        columns, rows = int(columns_f), int(rows_f)
        cell = np.empty(n, dtype=np.intp)
        start = np.empty(columns * rows + 1, dtype=np.intp)
        for c in range(columns * rows + 1):
            start[c] = 0
        for i in range(n):
            cell[i] = int((positions[i, 0] - x0) / side) * rows + int((positions[i, 1] - y0) / side)
            start[cell[i] + 1] += 1
        for c in range(columns * rows):
            start[c + 1] += start[c]
        fill = np.empty(columns * rows, dtype=np.intp)
        for c in range(columns * rows):
            fill[c] = start[c]
        members = np.empty(n, dtype=np.intp)
        for i in range(n):
            members[fill[cell[i]]] = i
            fill[cell[i]] += 1
        for i in range(n):
            column, row = cell[i] // rows, cell[i] % rows
            for a in range(max(column - 1, 0), min(column + 2, columns)):
                for b in range(max(row - 1, 0), min(row + 2, rows)):
                    c = a * rows + b
                    for m in range(start[c], start[c + 1]):
                        j = members[m]
                        if j <= i:
                            continue
                        dx, dy = positions[i, 0] - positions[j, 0], positions[i, 1] - positions[j, 1]
                        _keep(pairs, found, i, j)
                        found += dx * dx + dy * dy <= r2
    else:
        axis = 0 if x1 - x0 >= y1 - y0 else 1
        order = _stable_order(positions, axis)
        for a in range(n):
            i = order[a]
            for b in range(a + 1, n):
                j = order[b]
                if positions[j, axis] - positions[i, axis] > radius:
                    break
                dx, dy = positions[i, 0] - positions[j, 0], positions[i, 1] - positions[j, 1]
                if dx * dx + dy * dy <= r2:
                    if 2 * found < pairs.shape[1]:
                        pairs[0, found], pairs[1, found] = min(i, j), max(i, j)
                    found += 1
    if both_ways and 2 * found <= pairs.shape[1]:
        _mirror(pairs, found)
    return found


@numba.njit(**KERNEL)
def _stable_order(positions: np.ndarray, axis: int) -> np.ndarray:
    """The indices that sort the positions (N, 2) along `axis`, equal keys in their order (a
    bottom-up merge sort: what numpy's stable argsort gives, in plain loops that compile in a
    fraction of its time)."""
    n = len(positions)
    order, merged = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
    keys, merged_keys = np.empty(n), np.empty(n)
    for i in range(n):
        order[i], keys[i] = i, positions[i, axis]
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid, hi = min(lo + width, n), min(lo + 2 * width, n)
            a, b = lo, mid
            for out in range(lo, hi):
                # The left run first on ties: stable.
                if a < mid and (b >= hi or keys[a] <= keys[b]):
                    merged[out], merged_keys[out] = order[a], keys[a]
                    a += 1
                else:
                    merged[out], merged_keys[out] = order[b], keys[b]
                    b += 1
        order, merged = merged, order
        keys, merged_keys = merged_keys, keys
        width *= 2
    return order


@numba.njit(**KERNEL)
def cone_culls(
    positions: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    owner: np.ndarray,
    target: np.ndarray,
    cones: np.ndarray,
    length: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Conservative tests: may the hull of robot target[p] (its smallest enclosing circle, which
    holds its sensors too) meet a cone of sensor k of robot owner[p]?

    There are two cones per sensor, of the half-angles whose (cos, sin) are the rows of `cones`
    (2, 2; at most `CONE_HALF_ANGLE_RAD`) either side of the sensor's axis, each `length` long.
    `cos`, `sin` (N,) are the robots' headings. Returns a bit mask (P,) of uint8 per cone, bit k
    for sensor k: clear means certainly not; set means perhaps (the exact tests come later). A
    circle behind a forward sensor, or ahead of a backward one (`_SENSOR_SIDE`), is out of its
    cones at once.

    The tests run in the owner's frame, where the sensors' places and axes are constants; they
    are widened by `_CULL_MARGIN_CM`, far above the rounding by which that frame's coordinates
    differ from the world's, so that no cone the world-frame rays reach is ever dropped.
    """
    n_pairs = len(owner)
    reach2 = (length + _OUTER_R + _CULL_MARGIN_CM) ** 2
    near = _OUTER_R + _CULL_MARGIN_CM
    # The centre of each target's enclosing circle in its owner's frame.
    ahead, left = np.empty(n_pairs), np.empty(n_pairs)
    for p in range(n_pairs):
        i, j = owner[p], target[p]
        dx = (positions[j, 0] + _OUTER_X * cos[j]) - positions[i, 0]
        dy = (positions[j, 1] + _OUTER_X * sin[j]) - positions[i, 1]
        ahead[p], left[p] = dx * cos[i] + dy * sin[i], dy * cos[i] - dx * sin[i]
    first, second = np.empty(n_pairs, dtype=np.uint8), np.empty(n_pairs, dtype=np.uint8)
    for p in range(n_pairs):
        first[p], second[p] = 0, 0
    cos0, sin0, cos1, sin1 = cones[0, 0], cones[0, 1], cones[1, 0], cones[1, 1]
    # One sensor at a time over all the pairs, without branches: the compiler runs several pairs
    # side by side (SIMD), about 4 times faster than a loop over each pair's sensors.
    for k in range(N_SENSORS):
        sx, sy, ax, ay = _SENSOR_X[k], _SENSOR_Y[k], _AXIS_COS[k], _AXIS_SIN[k]
        lowest = sx - near if _SENSOR_SIDE[k] > 0 else -np.inf
        highest = sx + near if _SENSOR_SIDE[k] < 0 else np.inf
        bit = np.uint8(1 << k)
        for p in range(n_pairs):
            wx, wy = ahead[p] - sx, left[p] - sy
            along = wx * ax + wy * ay
            across = abs(wx * ay - wy * ax)
            within = (ahead[p] >= lowest) & (ahead[p] <= highest) & (wx * wx + wy * wy <= reach2)
            # No farther from the line of the cone's nearer edge than `near`.
            first[p] |= bit * np.uint8(within & (across * cos0 - along * sin0 <= near))
            second[p] |= bit * np.uint8(within & (across * cos1 - along * sin1 <= near))
    return first, second


@numba.njit(inline="always", **KERNEL)
def _entry_guess(lx: float, ly: float, dx: float, dy: float) -> int:
    """A guess of the edge by which the ray from (lx, ly) in the unit direction (dx, dy), in the
    hull's frame, enters it: by where it first crosses the circle of the front arc's vertices. -1
    where it misses that circle. Only a guess: `ray_to_hull` checks it."""
    b = lx * dx + ly * dy
    disc = b * b - (lx * lx + ly * ly - _ARC_R_CM * _ARC_R_CM)
    if disc < 0:
        return -1
    t = -b - math.sqrt(disc)
    x, y = lx + t * dx, ly + t * dy
    if x >= _ARC_X_CM:
        g = 0
        for m in range(len(_ARC_Y_CM)):
            g += y > _ARC_Y_CM[m]
        return g
    return _LEFT_SIDE if y >= _SIDE_Y_CM else (_RIGHT_SIDE if y <= -_SIDE_Y_CM else _BACK)


@numba.njit(inline="always", **KERNEL)
def ray_to_hull(
    ox: float, oy: float, ux: float, uy: float, cx: float, cy: float, c: float, s: float, limit: float
) -> float:
    """Distance along the ray from (ox, oy) in the unit direction (ux, uy) to the hull of the robot
    at (cx, cy) with heading cos c, sin s, 0 if the origin lies inside, if that is less than
    `limit`; otherwise `limit` (a miss, or a hit no nearer than an earlier one)."""
    if not may_hit_hull(ox, oy, ux, uy, cx, cy, c, s, limit):
        return limit
    return clip_to_hull(ox, oy, ux, uy, cx, cy, c, s, limit)


@numba.njit(inline="always", **KERNEL)
def may_hit_hull(
    ox: float, oy: float, ux: float, uy: float, cx: float, cy: float, c: float, s: float, limit: float
) -> bool:
    """The cheap rejection of `ray_to_hull`: False where the ray certainly misses the hull or hits
    it no nearer than `limit`, for it passes outside the hull's smallest enclosing circle, or
    beyond the limit. Without branches (& of comparisons), so that a sensor tests its five rays
    with one branch on the result."""
    qx, qy = (cx - ox) + c * _OUTER_X, (cy - oy) + s * _OUTER_X
    along = qx * ux + qy * uy
    outer = _OUTER_R2 - ((qx * qx + qy * qy) - along * along)
    return (outer >= 0) & (along >= -_OUTER_R) & (along <= limit + _OUTER_R)


@numba.njit(inline="always", **KERNEL)
def clip_to_hull(
    ox: float, oy: float, ux: float, uy: float, cx: float, cy: float, c: float, s: float, limit: float
) -> float:
    """`ray_to_hull` for a ray that `may_hit_hull`: the exact distance, or `limit`."""
    wx, wy = cx - ox, cy - oy
    # The ray in the target's frame, where the hull's edges are constants.
    lx, ly = -(c * wx + s * wy), s * wx - c * wy
    dx, dy = c * ux + s * uy, c * uy - s * ux
    # Most rays that get this far hit the hull. Guess the edge they enter by and check that the
    # entry point lies inside its neighbours' lines: then that edge's parameter is the entry, the
    # very one the clipping below would give, for one division instead of up to 13.
    g = _entry_guess(lx, ly, dx, dy)
    if g >= 0:
        nx, ny = _HULL_NORMALS[g, 0], _HULL_NORMALS[g, 1]
        den = fma(ny, dy, nx * dx)
        if den < 0:
            t = (_HULL_OFFSETS[g] - fma(ny, ly, nx * lx)) / den
            if t >= 0:
                px, py = lx + t * dx, ly + t * dy
                a, b = _PREVIOUS_EDGE[g], _NEXT_EDGE[g]
                if (_HULL_NORMALS[a, 0] * px + _HULL_NORMALS[a, 1] * py < _HULL_OFFSETS[a] - _ENTRY_MARGIN_CM) and (
                    _HULL_NORMALS[b, 0] * px + _HULL_NORMALS[b, 1] * py < _HULL_OFFSETS[b] - _ENTRY_MARGIN_CM
                ):
                    return min(t, limit)
    # Cyrus-Beck clipping. The entering parameter only grows and the exiting one only shrinks, edge
    # by edge: once they cross, or the entry reaches the limit, the answer is known.
    t_enter, t_exit = -np.inf, np.inf
    ix, iy = _INNER_X - lx, -ly
    inner_along = ix * dx + iy * dy
    if inner_along >= 0 and (ix * ix + iy * iy) - inner_along * inner_along < _INNER_R2:
        # The ray passes through the hull's inscribed circle ahead of its origin: it enters and
        # leaves the hull, and the entry is the largest parameter of the edges it crosses
        # inwards, which Cyrus-Beck would give, bit for bit, after the edges it leaves by too.
        for e in range(N_EDGES):
            nx, ny = _HULL_NORMALS[e, 0], _HULL_NORMALS[e, 1]
            den = fma(ny, dy, nx * dx)
            if den < 0:
                t_enter = max(t_enter, (_HULL_OFFSETS[e] - fma(ny, ly, nx * lx)) / den)
        return min(max(t_enter, 0.0), limit)
    for e in _EDGE_ORDER:
        nx, ny = _HULL_NORMALS[e, 0], _HULL_NORMALS[e, 1]
        num = _HULL_OFFSETS[e] - fma(ny, ly, nx * lx)
        den = fma(ny, dy, nx * dx)
        if den == 0:
            # Parallel to the edge: unconstrained by it from inside its half-plane, a miss outside.
            if num < 0:
                return limit
            continue
        t = num / den
        if den < 0:
            t_enter = max(t_enter, t)
            if t_enter >= limit:
                return limit
        else:
            t_exit = min(t_exit, t)
        if t_enter > t_exit or t_exit < 0:
            return limit
    return min(max(t_enter, 0.0), limit)


@numba.njit(**KERNEL)
def _nearest_first(owner: np.ndarray, target: np.ndarray, positions: np.ndarray, sees: np.ndarray, reach: float) -> np.ndarray:
    """The indices of the pairs of which at least one sensor may see the target (bit masks `sees`
    (P,)), grouped by owner and, within each owner's, by the distance between the two centres in
    `_RINGS` rings out to `reach`, nearest first (a counting sort: any order within a ring gives
    the same rays, and the rings already take the nearer hulls first)."""
    n, m = len(positions), len(owner)
    ring_cm = reach / _RINGS
    ring = np.empty(m, dtype=np.intp)
    start = np.empty(n * _RINGS + 1, dtype=np.intp)
    for b in range(n * _RINGS + 1):
        start[b] = 0
    for p in range(m):
        if sees[p]:
            i, j = owner[p], target[p]
            dx, dy = positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1]
            ring[p] = i * _RINGS + min(int(math.sqrt(dx * dx + dy * dy) / ring_cm), _RINGS - 1)
            start[ring[p] + 1] += 1
    for b in range(n * _RINGS):
        start[b + 1] += start[b]
    order = np.empty(start[n * _RINGS], dtype=np.intp)
    for p in range(m):
        if sees[p]:
            order[start[ring[p]]] = p
            start[ring[p]] += 1
    return order


@numba.njit(**KERNEL)
def ray_distances(
    points: np.ndarray,
    axes: np.ndarray,
    positions: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    owner: np.ndarray,
    target: np.ndarray,
    sees: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance (N, 7, 5) along each sensor's five rays to the nearest hull of another robot.

    max_range where nothing is hit, 0 where the sensor lies inside another hull. Only the robot
    pairs (owner, target) are tested, and of those only the sensors that may see the target (the
    bits of `sees` (P,), `cone_culls`). Each robot's targets are taken nearest first, so that a
    ray soon has a short hit and the farther hulls, which cannot beat it, are rejected cheaply;
    the result is the minimum over the targets whatever their order.
    """
    n = len(positions)
    d = np.empty((n, N_SENSORS, N_RAYS))
    for i in range(n):
        for k in range(N_SENSORS):
            for q in range(N_RAYS):
                d[i, k, q] = max_range
    for p in _nearest_first(owner, target, positions, sees, max_range + 2 * HULL_BOUNDING_RADIUS_CM):
        i, j = owner[p], target[p]
        cx, cy, c, s = positions[j, 0], positions[j, 1], cos[j], sin[j]
        outer_x, outer_y = cx + c * _OUTER_X, cy + s * _OUTER_X
        seen = np.int64(sees[p])
        while seen:
            k = lowest_bit(seen)
            seen &= seen - 1
            ox, oy = points[i, k, 0], points[i, k, 1]
            # No point of the hull's enclosing circle is nearer than any ray's hit so far: none
            # of the rays can gain (the common case behind the nearest neighbours).
            farthest = d[i, k, 0]
            for q in range(1, N_RAYS):
                farthest = max(farthest, d[i, k, q])
            wx, wy = outer_x - ox, outer_y - oy
            if wx * wx + wy * wy > (farthest + _OUTER_R) * (farthest + _OUTER_R):
                continue
            # The rays' directions, made anew for each target: cheaper than keeping them in memory.
            # The five cheap rejections first, without branches, then only the rays they leave:
            # which rays pass varies from target to target.
            ax, ay = axes[i, k, 0], axes[i, k, 1]
            may = 0
            for q in range(N_RAYS):
                ux = ax * _COS_OFFSETS[q] - ay * _SIN_OFFSETS[q]
                uy = ay * _COS_OFFSETS[q] + ax * _SIN_OFFSETS[q]
                may |= may_hit_hull(ox, oy, ux, uy, cx, cy, c, s, d[i, k, q]) << q
            while may:
                q = lowest_bit(may)
                may &= may - 1
                ux = ax * _COS_OFFSETS[q] - ay * _SIN_OFFSETS[q]
                uy = ay * _COS_OFFSETS[q] + ax * _SIN_OFFSETS[q]
                d[i, k, q] = clip_to_hull(ox, oy, ux, uy, cx, cy, c, s, d[i, k, q])
    return d


@numba.njit(inline="always", **KERNEL)
def _ray_to_walls(ox: float, oy: float, ux: float, uy: float, kind: int, walls: np.ndarray, limit: float) -> float:
    """Distance along the ray from (ox, oy) in the unit direction (ux, uy) to the arena's walls
    (`arena.WALLS_*`), 0 from a point outside them, or `limit` if that is nearer."""
    if kind == WALLS_RECTANGLE:
        x0, y0, x1, y1 = walls[0], walls[1], walls[2], walls[3]
        if not (x0 <= ox <= x1 and y0 <= oy <= y1):
            return 0.0
        t = limit
        if ux > 0:
            t = min(t, (x1 - ox) / ux)
        elif ux < 0:
            t = min(t, (x0 - ox) / ux)
        if uy > 0:
            t = min(t, (y1 - oy) / uy)
        elif uy < 0:
            t = min(t, (y0 - oy) / uy)
        return t
    if kind == WALLS_CIRCLE:
        wx, wy, r = ox - walls[0], oy - walls[1], walls[2]
        c = wx * wx + wy * wy - r * r
        if c > 0:
            return 0.0
        b = wx * ux + wy * uy
        # The root ahead of a point inside the circle: the other one lies behind it.
        return min(-b + math.sqrt(b * b - c), limit)
    return limit


@numba.njit(inline="always", **KERNEL)
def _ray_to_polygon(
    ox: float, oy: float, ux: float, uy: float, normals: np.ndarray, offsets: np.ndarray, a: int, b: int, limit: float
) -> float:
    """Cyrus-Beck: distance along the ray to the convex polygon of edges a ... b - 1, 0 from a
    point inside it, or `limit` for a miss or a hit no nearer."""
    t_enter, t_exit = -np.inf, np.inf
    for e in range(a, b):
        num = offsets[e] - (normals[e, 0] * ox + normals[e, 1] * oy)
        den = normals[e, 0] * ux + normals[e, 1] * uy
        if den == 0:
            if num < 0:
                return limit
            continue
        t = num / den
        if den < 0:
            t_enter = max(t_enter, t)
            if t_enter >= limit:
                return limit
        else:
            t_exit = min(t_exit, t)
        if t_enter > t_exit or t_exit < 0:
            return limit
    return min(max(t_enter, 0.0), limit)


@numba.njit(inline="always", **KERNEL)
def _ray_to_circle(ox: float, oy: float, ux: float, uy: float, cx: float, cy: float, r: float, limit: float) -> float:
    """Distance along the ray to the disc of radius r at (cx, cy), 0 from a point inside it, or
    `limit` for a miss or a hit no nearer. Only the disc ahead of the ray counts (Enki's code also
    hits a disc behind the sensor, docs/simulator.md#arenas-and-obstacles)."""
    wx, wy = ox - cx, oy - cy
    c = wx * wx + wy * wy - r * r
    if c <= 0:
        return 0.0
    b = wx * ux + wy * uy
    disc = b * b - c
    if b >= 0 or disc < 0:
        return limit
    return min(-b - math.sqrt(disc), limit)


@numba.njit(**KERNEL)
def arena_ray_distances(
    points: np.ndarray,
    axes: np.ndarray,
    positions: np.ndarray,
    robot_distances: np.ndarray,
    walls_kind: int,
    walls: np.ndarray,
    bounds: np.ndarray,
    is_circle: np.ndarray,
    visible: np.ndarray,
    start: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    max_range: float,
    reach: float,
) -> np.ndarray:
    """The ray distances (N, 7, 5) of `robot_distances`, each lowered to the nearest hit on the
    walls (`arena.WALLS_*`, `walls`) or a visible obstacle (the arrays of an `arena.Arena`).

    An obstacle is tested only for the robots whose centre lies within `reach` (the rays' length
    plus the robot's bounding radius) of its bounding circle, and the sensors within `max_range`.
    """
    d = robot_distances.copy()
    n_obstacles = len(bounds)
    for i in range(len(positions)):
        for k in range(N_SENSORS):
            ox, oy = points[i, k, 0], points[i, k, 1]
            ax, ay = axes[i, k, 0], axes[i, k, 1]
            for q in range(N_RAYS):
                ux = ax * _COS_OFFSETS[q] - ay * _SIN_OFFSETS[q]
                uy = ay * _COS_OFFSETS[q] + ax * _SIN_OFFSETS[q]
                d[i, k, q] = _ray_to_walls(ox, oy, ux, uy, walls_kind, walls, d[i, k, q])
        for o in range(n_obstacles):
            if not visible[o]:
                continue
            cx, cy, r = bounds[o, 0], bounds[o, 1], bounds[o, 2]
            dx, dy = positions[i, 0] - cx, positions[i, 1] - cy
            if dx * dx + dy * dy > (reach + r) * (reach + r):
                continue
            for k in range(N_SENSORS):
                ox, oy = points[i, k, 0], points[i, k, 1]
                ax, ay = axes[i, k, 0], axes[i, k, 1]
                wx, wy = cx - ox, cy - oy
                # The bounding circle must lie within range and not wholly behind the sensor.
                if wx * wx + wy * wy > (max_range + r) * (max_range + r) or wx * ax + wy * ay < -r:
                    continue
                for q in range(N_RAYS):
                    ux = ax * _COS_OFFSETS[q] - ay * _SIN_OFFSETS[q]
                    uy = ay * _COS_OFFSETS[q] + ax * _SIN_OFFSETS[q]
                    if is_circle[o]:
                        d[i, k, q] = _ray_to_circle(ox, oy, ux, uy, cx, cy, r, d[i, k, q])
                    else:
                        d[i, k, q] = _ray_to_polygon(ox, oy, ux, uy, normals, offsets, start[o], start[o + 1], d[i, k, q])
    return d
