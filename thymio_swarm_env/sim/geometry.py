"""Vectorised geometry: neighbour search, cone culling and rays against robot hulls."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .robot import HULL_CM, hull_edges

_HULL_NORMALS, _HULL_OFFSETS = hull_edges()
#: A disc inside the hull (centre on the robot's x-axis, cm): touches the back and the sides and
#: stays clear of the chords of the front arc.
_INNER_X, _INNER_R = 2.5, 5.0
#: The hull's smallest enclosing circle (centre on the robot's x-axis, cm), widened by far more than
#: rounding so that no ray that touches the hull is rejected.
_OUTER_X = 1.4
_OUTER_R = float(np.hypot(HULL_CM[:, 0] - _OUTER_X, HULL_CM[:, 1]).max()) + 1e-9
#: Rays clipped against the hull at once, so that the (13, block) temporaries stay in cache.
CLIP_BLOCK = 4096
#: Below this many robots a dense distance matrix is cheaper than building a k-d tree.
DENSE_NEIGHBOUR_LIMIT = 64


def neighbour_pairs(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, of robots whose centres are at most `radius` apart.

    Returns the two index arrays, of even length 2M: the first M pairs have i < j and the last M
    are the same pairs reversed, so pair q and pair (q + M) % 2M look at each other. The cost grows
    with the number of close pairs, not with N^2 (a k-d tree above `DENSE_NEIGHBOUR_LIMIT` robots).
    """
    n = len(positions)
    if n <= DENSE_NEIGHBOUR_LIMIT:
        dx = positions[:, None, 0] - positions[None, :, 0]
        dy = positions[:, None, 1] - positions[None, :, 1]
        i, j = np.nonzero(np.triu(dx * dx + dy * dy <= radius * radius, 1))
    else:
        i, j = cKDTree(positions).query_pairs(radius, output_type="ndarray").astype(np.intp).T
    return np.concatenate([i, j]), np.concatenate([j, i])


def reverse_pairs(n_pairs: int) -> np.ndarray:
    """Index of the reverse of each pair in the layout of `neighbour_pairs`."""
    return (np.arange(n_pairs) + n_pairs // 2) % max(n_pairs, 1)


def rotate(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 2) counter-clockwise by the angle whose cosine and sine are given."""
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)


def cone_may_reach(
    apex: np.ndarray,
    axis: np.ndarray,
    centre: np.ndarray,
    half_angles: tuple[float, ...],
    length: float,
    radius: float,
) -> list[np.ndarray]:
    """Conservative tests: may a disc of `radius` around `centre` meet the cone at `apex`?

    The cone opens each of `half_angles` either side of the unit vector `axis` and is `length`
    long; one mask is returned per half-angle. False means certainly not; True means perhaps (the
    exact test comes later). Broadcasts over leading dimensions; the last one is (x, y).
    """
    wx, wy = centre[..., 0] - apex[..., 0], centre[..., 1] - apex[..., 1]
    ax, ay = axis[..., 0], axis[..., 1]
    along = wx * ax + wy * ay
    across = np.abs(wx * ay - wy * ax)
    reach = length + radius
    near = wx * wx + wy * wy <= reach * reach
    # Distance from the centre to the line of the cone's nearer edge.
    return [near & (across * np.cos(h) - along * np.sin(h) <= radius) for h in half_angles]


def _clip(origin: np.ndarray, direction: np.ndarray, max_range: float) -> np.ndarray:
    """Cyrus-Beck: distance along each ray (origins, directions (2, M) in the hull's frame) to the
    hull, clipped to 0 ... max_range, max_range where it misses. Arrays are (edge, ray) so that the
    reductions over the 13 edges run along contiguous memory."""
    num = _HULL_OFFSETS[:, None] - _HULL_NORMALS @ origin
    den = _HULL_NORMALS @ direction
    # A ray parallel to an edge is unconstrained by it if it starts inside the edge's half-plane
    # (t = -inf, an entry that never binds) and misses the hull otherwise (t = +inf).
    parallel = den == 0
    if parallel.any():
        den[parallel] = -1.0
        num[parallel] = np.where(num[parallel] < 0, -np.inf, np.inf)
    t = num / den
    entering = den < 0
    t_enter = np.where(entering, t, -np.inf).max(axis=0)
    t_exit = np.where(entering, np.inf, t).min(axis=0)
    hit = (t_enter <= t_exit) & (t_exit >= 0)
    return np.where(hit, np.clip(t_enter, 0.0, max_range), max_range)


def cast_rays(
    ox: np.ndarray,
    oy: np.ndarray,
    ux: np.ndarray,
    uy: np.ndarray,
    ray_id: np.ndarray,
    n_rays: int,
    centres: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    targets: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance along each ray to the nearest of its candidate target hulls.

    The rays come in fans: fan f has its origin (ox[f], oy[f]), R unit directions (ux[:, f],
    uy[:, f]) and one target robot, targets[f]. A ray may be in several fans (one per candidate
    target). Ray arrays are (R, F), so that operations broadcast along the long axis.

    Args:
        ox, oy: fan origins in the world frame, (F,); ux, uy: ray directions, (R, F).
        ray_id: the ray (0 ... n_rays - 1) of each direction, (R, F).
        centres: robot positions (N, 2); cos, sin: of the robot headings (N,).
        targets: the robot each fan is tested against (F,), never the robot that casts it.
        max_range: ray length.

    Returns:
        (n_rays,) distances: 0 where the origin lies inside a hull, max_range where nothing is hit.
    """
    c, s = cos[targets], sin[targets]
    wx, wy = centres[targets, 0] - ox, centres[targets, 1] - oy
    # Cheap rejection first: the ray must pass within the hull's smallest enclosing circle (centre
    # qx, qy from the origin). Everything after works on the rays that do, gathered flat.
    qx, qy = wx + c * _OUTER_X, wy + s * _OUTER_X
    along = qx * ux + qy * uy
    outer = _OUTER_R**2 - ((qx * qx + qy * qy) - along * along)
    near = np.flatnonzero((outer >= 0) & (along >= -_OUTER_R) & (along <= max_range + _OUTER_R))
    fan = near % len(targets)
    along, outer = along.take(near), outer.take(near)
    dx, dy, rid = ux.take(near), uy.take(near), ray_id.take(near)
    c, s, wx, wy = c.take(fan), s.take(fan), wx.take(fan), wy.take(fan)
    # Occlusion: a ray that enters a target's inscribed disc (centre ix, iy from the origin) hits
    # that hull no farther away, so targets whose bounding circle starts beyond that bound cannot be
    # the nearest hit.
    ix, iy = wx + c * _INNER_X, wy + s * _INNER_X
    inner_along = ix * dx + iy * dy
    inner = _INNER_R**2 - ((ix * ix + iy * iy) - inner_along * inner_along)
    inner_half = np.sqrt(np.maximum(inner, 0.0))
    # The ray crosses the disc, and leaves it ahead of its origin.
    sure = (inner >= 0) & (inner_along + inner_half >= 0)
    bound = np.full(n_rays, np.inf)
    np.minimum.at(bound, rid[sure], np.maximum(inner_along[sure] - inner_half[sure], 0.0))
    keep = np.flatnonzero(along - np.sqrt(np.maximum(outer, 0.0)) <= bound[rid])
    c, s, wx, wy, dx, dy, rid = (a.take(keep) for a in (c, s, wx, wy, dx, dy, rid))
    # Cyrus-Beck clipping in the target's frame, where the hull's edges are constants: in blocks,
    # so that the (edge, ray) arrays stay in cache.
    local = np.empty((4, len(keep)))
    local[0], local[1] = -(c * wx + s * wy), s * wx - c * wy
    local[2], local[3] = c * dx + s * dy, c * dy - s * dx
    entry = np.empty(len(keep))
    for start in range(0, len(keep), CLIP_BLOCK):
        block = slice(start, start + CLIP_BLOCK)
        entry[block] = _clip(local[:2, block], local[2:, block], max_range)
    dist = np.full(n_rays, max_range)
    np.minimum.at(dist, rid, entry)
    return dist
