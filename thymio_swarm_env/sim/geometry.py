"""Vectorised geometry: neighbour search and rays against robot hulls."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .robot import HULL_BOUNDING_RADIUS_CM, hull_edges

_HULL_NORMALS, _HULL_OFFSETS = hull_edges()


def neighbour_pairs(positions: np.ndarray, radius: float) -> np.ndarray:
    """Ordered pairs (i, j), i != j, of robots whose centres are at most `radius` apart, shape (P, 2).

    A k-d tree keeps the cost proportional to the number of close pairs rather than N^2.
    """
    if len(positions) < 2:
        return np.empty((0, 2), dtype=np.intp)
    pairs = cKDTree(positions).query_pairs(radius, output_type="ndarray").astype(np.intp)
    return np.concatenate([pairs, pairs[:, ::-1]])


def rotate(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 2) counter-clockwise by the angle whose cosine and sine are given."""
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)


def cast_rays(
    origins: np.ndarray,
    directions: np.ndarray,
    centres: np.ndarray,
    angles: np.ndarray,
    pairs: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance along each robot's rays to the nearest hull of another robot.

    Args:
        origins: ray origins in the world frame, shape (N, R, 2), R rays per robot.
        directions: unit ray directions, shape (N, R, 2).
        centres: robot positions, shape (N, 2); angles: robot headings, shape (N,).
        pairs: ordered pairs (ray owner i, target robot j) that are close enough to matter.
        max_range: ray length; rays that hit nothing read this.

    Returns:
        Distances, shape (N, R): 0 where the origin lies inside another hull.
    """
    n, r = origins.shape[:2]
    dist = np.full((n, r), max_range)
    if len(pairs) == 0:
        return dist
    owner, target = pairs[:, 0], pairs[:, 1]
    # Cheap rejection first: the ray must pass within the hull's bounding circle.
    to_centre = centres[target][:, None, :] - origins[owner]
    along = np.einsum("prk,prk->pr", to_centre, directions[owner])
    perp2 = np.einsum("prk,prk->pr", to_centre, to_centre) - along * along
    radius = HULL_BOUNDING_RADIUS_CM
    near = (perp2 <= radius * radius) & (along >= -radius) & (along <= max_range + radius)
    pair_idx, ray_idx = np.nonzero(near)
    if len(pair_idx) == 0:
        return dist
    own, tgt = owner[pair_idx], target[pair_idx]
    cos, sin = np.cos(angles[tgt]), np.sin(angles[tgt])
    # Into the target's frame, where the hull's edges are constants (Cyrus-Beck clipping).
    o = rotate(origins[own, ray_idx] - centres[tgt], cos, -sin)
    u = rotate(directions[own, ray_idx], cos, -sin)
    num = _HULL_OFFSETS - o @ _HULL_NORMALS.T
    den = u @ _HULL_NORMALS.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    t_enter = np.where(den < 0, t, -np.inf).max(axis=1)
    t_exit = np.where(den > 0, t, np.inf).min(axis=1)
    outside_parallel = ((den == 0) & (num < 0)).any(axis=1)
    hit = (t_enter <= t_exit) & (t_exit >= 0) & ~outside_parallel
    d = np.where(hit, np.maximum(t_enter, 0.0), np.inf)
    np.minimum.at(dist.reshape(-1), own * r + ray_idx, d)
    return dist
