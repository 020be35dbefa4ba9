"""Infrared proximity sensors (SPEC 2.4): five rays per sensor, the central ray's response curve."""

from __future__ import annotations

import numpy as np

from .geometry import cast_rays, cone_may_reach
from .robot import (
    CENTRAL_RAY,
    HULL_BOUNDING_RADIUS_CM,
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
_RAY_SPREAD = float(np.abs(RAY_OFFSETS_RAD).max())
_RAY_INDEX = np.arange(N_RAYS)


def ray_distances(
    sensor_points: np.ndarray,
    sensor_axes: np.ndarray,
    axis_vectors: np.ndarray,
    centres: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
    owner: np.ndarray,
    target: np.ndarray,
) -> np.ndarray:
    """Distance (N, 7, 5) along each sensor's five rays to the nearest hull of another robot.

    48 where nothing is hit, 0 where the sensor lies inside another hull. Only the robot pairs
    (owner, target) given are tested, and only the sensors whose cone may reach the target.
    """
    dist = np.full((len(centres), N_SENSORS, N_RAYS), RAY_LENGTH_CM)
    p, k = np.nonzero(
        cone_may_reach(
            sensor_points[owner],
            axis_vectors[owner],
            centres[target][:, None, :],
            _RAY_SPREAD,
            RAY_LENGTH_CM,
            HULL_BOUNDING_RADIUS_CM,
        )
    )
    if len(p) == 0:
        return dist
    robot = owner[p]
    angle = (sensor_axes[robot, k][:, None] + RAY_OFFSETS_RAD).reshape(-1)
    origin = sensor_points[robot, k]
    ox, oy = np.repeat(origin[:, 0], N_RAYS), np.repeat(origin[:, 1], N_RAYS)
    ray_id = ((robot * N_SENSORS + k)[:, None] * N_RAYS + _RAY_INDEX).reshape(-1)
    return cast_rays(
        ox, oy, np.cos(angle), np.sin(angle), ray_id, dist.size, centres, cos, sin, np.repeat(target[p], N_RAYS),
        RAY_LENGTH_CM,
    ).reshape(dist.shape)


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
    ratio = np.divide(2 * (d[..., CENTRAL_RAY] - PROX_C_CM) ** 2, denominator, out=np.zeros_like(z), where=z > 0)
    v = np.where(z > 0, PROX_MAX / (1 + ratio), 0.0)
    return np.where((d <= PROX_C_CM).any(axis=-1), PROX_MAX, v)


def apply_cutoff(v: np.ndarray) -> np.ndarray:
    """Clamp to 0 ... 4505 and read exactly 0 below the detection threshold of 1000."""
    v = np.clip(v, 0.0, PROX_MAX)
    return np.where(v < PROX_CUTOFF, 0.0, v)
