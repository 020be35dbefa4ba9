"""Infrared proximity sensors (docs/robot-model.md#proximity-sensors): five rays per sensor, the central ray's response curve."""

from __future__ import annotations

import numba
import numpy as np

from .kernels import KERNEL
from .robot import (
    CENTRAL_RAY,
    INCIDENCE_RANGE_CM,
    N_RAYS,
    N_SENSORS,
    PROX_C_CM,
    PROX_CUTOFF,
    PROX_M,
    PROX_MAX,
    RAY_OFFSETS_RAD,
)

_RAY_STEP = float(RAY_OFFSETS_RAD[1] - RAY_OFFSETS_RAD[0])
_SIN_STEP, _COS_STEP = np.sin(_RAY_STEP), np.cos(_RAY_STEP)


@numba.njit(inline="always", **KERNEL)
def _incidence(side: float, centre: float) -> float:
    """Cosine of the incidence angle on the segment between the hits of the central ray and a
    neighbouring ray, 0 unless both hit within 28 cm."""
    if not (side <= INCIDENCE_RANGE_CM and centre <= INCIDENCE_RANGE_CM):
        return 0.0
    chord = np.sqrt(side * side + centre * centre - 2 * side * centre * _COS_STEP)
    return _SIN_STEP * side / chord if chord > 0 else 0.0


@numba.njit(**KERNEL)
def proximity_response(d: np.ndarray) -> np.ndarray:
    """Noise-free reading (0 ... 4505) of each sensor (N, 7) from its five ray distances (N, 7, 5), cm.

    Enki's incidence factor z of the central ray: each pair of neighbouring rays that both hit
    within 28 cm gives the central ray the cosine of the incidence angle on the segment between
    the two hits; it keeps the larger of the two.
    """
    v = np.empty((len(d), N_SENSORS))
    for i in range(len(d)):
        for k in range(N_SENSORS):
            v[i, k] = 0.0
            nearest = d[i, k, 0]
            for q in range(1, N_RAYS):
                nearest = min(nearest, d[i, k, q])
            if nearest <= PROX_C_CM:
                v[i, k] = PROX_MAX
                continue
            centre = d[i, k, CENTRAL_RAY]
            if centre > INCIDENCE_RANGE_CM:
                continue  # z = 0: no reading
            z = max(0.0, _incidence(d[i, k, CENTRAL_RAY - 1], centre))
            z = max(z, _incidence(d[i, k, CENTRAL_RAY + 1], centre))
            if z > 0:
                gap = centre - PROX_C_CM
                v[i, k] = PROX_MAX / (1 + 2 * (gap * gap) / (PROX_M * z))
    return v


@numba.njit(inline="always", **KERNEL)
def apply_cutoff(v: float) -> float:
    """Clamp to 0 ... 4505 and read exactly 0 below the detection threshold of 1000."""
    v = min(max(v, 0.0), PROX_MAX)
    return 0.0 if v < PROX_CUTOFF else v


@numba.njit(**KERNEL)
def noisy_readings(prox: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, int]:
    """The published readings (N, 7): the noise (or nothing) added to the non-zero readings in
    order, then the cut-off; and how many noise values that took."""
    values = np.empty((len(prox), N_SENSORS))
    used = 0
    for i in range(len(prox)):
        for k in range(N_SENSORS):
            v = prox[i, k]
            if len(noise) and v > 0:
                v += noise[used]
                used += 1
            values[i, k] = apply_cutoff(v)
    return values, used
