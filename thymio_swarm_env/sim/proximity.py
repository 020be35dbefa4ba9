"""Infrared proximity sensors (SPEC 2.4): five rays per sensor, the central ray's response curve."""

from __future__ import annotations

import numpy as np

from .geometry import cast_rays
from .robot import (
    CENTRAL_RAY,
    INCIDENCE_RANGE_CM,
    N_RAYS,
    N_SENSORS,
    PROX_C_CM,
    PROX_CUTOFF,
    PROX_M,
    PROX_MAX,
    RAY_LENGTH_CM,
    RAY_OFFSETS_RAD,
)

_RAY_STEP = float(RAY_OFFSETS_RAD[1] - RAY_OFFSETS_RAD[0])
_SIN_STEP, _COS_STEP = np.sin(_RAY_STEP), np.cos(_RAY_STEP)
_RAY_INDEX = np.arange(N_RAYS)
_COS_OFFSETS, _SIN_OFFSETS = np.cos(RAY_OFFSETS_RAD), np.sin(RAY_OFFSETS_RAD)
#: Fans (sensor, target) cast at once: larger worlds go in blocks that keep the temporaries in cache.
FAN_BLOCK = 4096


def ray_distances(
    sensor_points: np.ndarray,
    axis_vectors: np.ndarray,
    centres: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    owner: np.ndarray,
    target: np.ndarray,
    sees: np.ndarray,
) -> np.ndarray:
    """Distance (N, 7, 5) along each sensor's five rays to the nearest hull of another robot.

    48 where nothing is hit, 0 where the sensor lies inside another hull. Only the robot pairs
    (owner, target) are tested, and of those only the sensors that may see the target, `sees` (P, 7).
    """
    n = len(centres)
    p, k = np.nonzero(sees)
    if len(p) == 0:
        return np.full((n, N_SENSORS, N_RAYS), RAY_LENGTH_CM)
    sensor, target = owner[p] * N_SENSORS + k, target[p]
    n_rays = n * N_SENSORS * N_RAYS
    if len(sensor) <= FAN_BLOCK:
        return _cast_fans(sensor_points, axis_vectors, centres, cos, sin, sensor, target, n_rays).reshape(
            n, N_SENSORS, N_RAYS
        )
    # Large worlds go in blocks of whole sensors (all the fans of a sensor in one block, so each
    # block finds its rays' nearest hits), which keeps the temporaries in cache.
    order = np.argsort(sensor, kind="stable")
    sensor, target = sensor[order], target[order]
    cuts = np.unique(np.searchsorted(sensor, sensor[FAN_BLOCK::FAN_BLOCK]))
    cuts = cuts[cuts > 0]  # (a sensor with more than FAN_BLOCK fans stays whole)
    d = np.full(n_rays, RAY_LENGTH_CM)
    for block in np.split(np.arange(len(sensor)), cuts):
        np.minimum(
            d,
            _cast_fans(sensor_points, axis_vectors, centres, cos, sin, sensor[block], target[block], n_rays),
            out=d,
        )
    return d.reshape(n, N_SENSORS, N_RAYS)


def _cast_fans(
    sensor_points: np.ndarray,
    axis_vectors: np.ndarray,
    centres: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    sensor: np.ndarray,
    target: np.ndarray,
    n_rays: int,
) -> np.ndarray:
    """Flat ray distances (n_rays,) for the fans of five rays that `sensor` (flat sensor indices)
    casts at `target` (robots), max range for the rays of other sensors."""
    # Each fan's five rays are its sensor's axis turned by the fixed offsets, as (ray, fan) arrays:
    # the long axis last.
    axes = axis_vectors.reshape(-1, 2)
    ax, ay = axes[sensor, 0], axes[sensor, 1]
    ux = ax * _COS_OFFSETS[:, None] - ay * _SIN_OFFSETS[:, None]
    uy = ay * _COS_OFFSETS[:, None] + ax * _SIN_OFFSETS[:, None]
    points = sensor_points.reshape(-1, 2)
    ray_id = sensor * N_RAYS + _RAY_INDEX[:, None]
    return cast_rays(
        points[sensor, 0], points[sensor, 1], ux, uy, ray_id, n_rays, centres, cos, sin, target, RAY_LENGTH_CM
    )


def central_incidence(d: np.ndarray) -> np.ndarray:
    """Enki's incidence factor z of the central ray, from the five ray distances (..., 5).

    Each pair of neighbouring rays that both hit within 28 cm gives each of its rays the cosine of
    the incidence angle on the segment between the two hits; a ray keeps the larger of its two.
    """
    centre = d[..., CENTRAL_RAY]
    z = np.zeros(centre.shape)
    for side in (d[..., CENTRAL_RAY - 1], d[..., CENTRAL_RAY + 1]):
        chord = np.sqrt(side**2 + centre**2 - 2 * side * centre * _COS_STEP)
        valid = (side <= INCIDENCE_RANGE_CM) & (centre <= INCIDENCE_RANGE_CM) & (chord > 0)
        z = np.maximum(z, np.divide(_SIN_STEP * side, chord, out=np.zeros_like(chord), where=valid))
    return z


def proximity_response(d: np.ndarray) -> np.ndarray:
    """Noise-free reading (0 ... 4505) of each sensor from its five ray distances (..., 5), in cm."""
    z = central_incidence(d)
    denominator = PROX_M * z
    ratio = np.divide(
        2 * (d[..., CENTRAL_RAY] - PROX_C_CM) ** 2, denominator, out=np.zeros_like(z), where=z > 0
    )
    v = np.where(z > 0, PROX_MAX / (1 + ratio), 0.0)
    # (the nearest of the five rays, as elementwise minima: a reduction over 5 is slow in numpy)
    nearest = np.minimum(
        np.minimum(d[..., 0], d[..., 1]), np.minimum(np.minimum(d[..., 2], d[..., 3]), d[..., 4])
    )
    return np.where(nearest <= PROX_C_CM, PROX_MAX, v)


def apply_cutoff(v: np.ndarray) -> np.ndarray:
    """Clamp to 0 ... 4505 and read exactly 0 below the detection threshold of 1000."""
    v = np.clip(v, 0.0, PROX_MAX)
    return np.where(v < PROX_CUTOFF, 0.0, v)
