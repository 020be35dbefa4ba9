"""Infrared proximity sensors (SPEC 2.4): five rays per sensor, the central ray's response curve."""

from __future__ import annotations

import numpy as np

from .robot import (
    CENTRAL_RAY,
    INCIDENCE_RANGE_CM,
    PROX_C_CM,
    PROX_CUTOFF,
    PROX_M,
    PROX_MAX,
    RAY_OFFSETS_RAD,
)

_RAY_STEP = float(RAY_OFFSETS_RAD[1] - RAY_OFFSETS_RAD[0])
_SIN_STEP, _COS_STEP = np.sin(_RAY_STEP), np.cos(_RAY_STEP)


def central_incidence(d: np.ndarray) -> np.ndarray:
    """Enki's incidence factor z of the central ray, from the five ray distances (..., 5).

    Each pair of neighbouring rays that both hit within 28 cm gives each of its rays the cosine of
    the incidence angle on the segment between the two hits; a ray keeps the larger of its two.
    """
    left, centre, right = d[..., CENTRAL_RAY - 1], d[..., CENTRAL_RAY], d[..., CENTRAL_RAY + 1]
    z = np.zeros(np.broadcast_shapes(left.shape, right.shape))
    for side in (left, right):
        chord = np.sqrt(side**2 + centre**2 - 2 * side * centre * _COS_STEP)
        valid = (side <= INCIDENCE_RANGE_CM) & (centre <= INCIDENCE_RANGE_CM) & (chord > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.maximum(z, np.where(valid, _SIN_STEP * side / chord, 0.0))
    return z


def proximity_response(d: np.ndarray) -> np.ndarray:
    """Noise-free reading (0 ... 4505) of each sensor from its five ray distances (..., 5), in cm."""
    dc = d[..., CENTRAL_RAY]
    z = central_incidence(d)
    with np.errstate(divide="ignore"):
        v = np.where(z > 0, PROX_MAX / (1 + 2 * (dc - PROX_C_CM) ** 2 / (PROX_M * z)), 0.0)
    return np.where((d <= PROX_C_CM).any(axis=-1), PROX_MAX, v)


def apply_cutoff(v: np.ndarray) -> np.ndarray:
    """Clamp to 0 ... 4505 and read exactly 0 below the detection threshold of 1000."""
    v = np.clip(v, 0.0, PROX_MAX)
    return np.where(v < PROX_CUTOFF, 0.0, v)
