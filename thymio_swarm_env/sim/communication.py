"""Infrared communication between Thymio II robots (SPEC 2.5)."""

from __future__ import annotations

import numpy as np

from .robot import (
    COMM_CUTOFF,
    COMM_D_OFFSET_CM,
    COMM_EMITTER_EXPONENT,
    COMM_GAIN,
    COMM_MAX,
    COMM_RANGE_CM,
    COMM_RECEIVER_EXPONENT,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SLICE_MARGIN_CM,
)

_SLICE_LO = RAY_OFFSETS_RAD[:-1]
_SLICE_HI = RAY_OFFSETS_RAD[1:]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def slice_radii(ray_distances: np.ndarray) -> np.ndarray:
    """Radius of each emitter slice (N, 7, 4) from the ray distances (N, 7, 5): the slice ends 0.5 cm
    beyond the farther first hit of its two edge rays. This is Enki's only occlusion model."""
    return np.maximum(ray_distances[..., :-1], ray_distances[..., 1:]) + SLICE_MARGIN_CM


def intensity(s: np.ndarray) -> np.ndarray:
    """Received intensity from the summed slice weights S, with the cut-off at 1400 applied."""
    with np.errstate(divide="ignore"):
        i = np.where(s > 0, COMM_MAX / (1 + 1 / (s * COMM_GAIN)), 0.0)
    return np.where(i < COMM_CUTOFF, 0.0, i)


def transmit(
    sensor_points: np.ndarray,
    sensor_axes: np.ndarray,
    ray_distances: np.ndarray,
    pairs: np.ndarray,
    enabled: np.ndarray,
    angular_weights: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free reception of every enabled robot's broadcast by its neighbours.

    Args:
        sensor_points: world positions of the sensors, (N, 7, 2); sensor_axes: their axes, (N, 7).
        ray_distances: the proximity rays' distances (N, 7, 5), which bound the emitter slices.
        pairs: ordered candidate pairs (sender, receiver).
        enabled: which robots transmit, (N,).
        angular_weights: use Enki's intended cos^18 * cos^9 weights instead of the weights of 1
            that the thesis's build had.

    Returns:
        (receiver, sender, intensities): one row per sender heard by a receiver on at least one
        sensor, intensities of shape (E, 7), 0 on the sensors that did not receive.
    """
    pairs = pairs[enabled[pairs[:, 0]]]
    sender, receiver = pairs[:, 0], pairs[:, 1]
    # v[p, e, r]: from sender p's emitting sensor e to receiver p's sensor r.
    v = sensor_points[receiver][:, None, :, :] - sensor_points[sender][:, :, None, :]
    d = np.hypot(v[..., 0], v[..., 1])
    direction = np.arctan2(v[..., 1], v[..., 0])
    a_emit = wrap_angle(direction - sensor_axes[sender][:, :, None])
    a_recv = wrap_angle(direction + np.pi - sensor_axes[receiver][:, None, :])
    in_sector = (d <= COMM_RANGE_CM) & (np.abs(a_recv) <= RECEIVER_HALF_ANGLE_RAD)
    radii = slice_radii(ray_distances)[sender][:, :, None, :]
    in_slice = (
        (a_emit[..., None] >= _SLICE_LO)
        & (a_emit[..., None] <= _SLICE_HI)
        & (d[..., None] <= radii)
    )
    weight = in_slice.sum(axis=-1) * in_sector
    if angular_weights:
        weight = weight * (
            np.cos(a_emit) ** COMM_EMITTER_EXPONENT * np.cos(a_recv) ** COMM_RECEIVER_EXPONENT
        )
    # Sensor points closer than the offset only occur between overlapping hulls; keep S finite.
    gap = np.maximum(d - COMM_D_OFFSET_CM, 1e-9)
    s = (weight / gap**2).sum(axis=1)
    intensities = intensity(s)
    heard = (intensities > 0).any(axis=1)
    return receiver[heard], sender[heard], intensities[heard]
