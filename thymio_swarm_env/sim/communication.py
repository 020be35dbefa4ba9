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
    N_SENSORS,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SENSOR_POS_CM,
    SLICE_MARGIN_CM,
)
from .geometry import cone_may_reach

_SLICE_LO = RAY_OFFSETS_RAD[:-1]
_SLICE_HI = RAY_OFFSETS_RAD[1:]
_SLICE_SPREAD = float(np.abs(RAY_OFFSETS_RAD).max())
#: Radius of the circle around a robot's centre that holds all its sensors (cm).
SENSOR_RADIUS_CM = float(np.hypot(SENSOR_POS_CM[:, 0], SENSOR_POS_CM[:, 1]).max())


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def slice_radii(ray_distances: np.ndarray) -> np.ndarray:
    """Radius of each emitter slice (N, 7, 4) from the ray distances (N, 7, 5): the slice ends 0.5 cm
    beyond the farther first hit of its two edge rays. This is Enki's only occlusion model."""
    return np.maximum(ray_distances[..., :-1], ray_distances[..., 1:]) + SLICE_MARGIN_CM


def intensity(s: np.ndarray) -> np.ndarray:
    """Received intensity from the summed slice weights S, with the cut-off at 1400 applied."""
    i = COMM_MAX / (1 + np.divide(1.0, s * COMM_GAIN, out=np.full_like(s, np.inf), where=s > 0))
    return np.where(i < COMM_CUTOFF, 0.0, i)


def transmit(
    sensor_points: np.ndarray,
    sensor_axes: np.ndarray,
    axis_vectors: np.ndarray,
    centres: np.ndarray,
    ray_distances: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    enabled: np.ndarray,
    angular_weights: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free reception of every enabled robot's broadcast by its neighbours.

    Args:
        sensor_points: world positions of the sensors, (N, 7, 2); sensor_axes: their axes, (N, 7);
            axis_vectors: the axes as unit vectors, (N, 7, 2); centres: robot positions, (N, 2).
        ray_distances: the proximity rays' distances (N, 7, 5), which bound the emitter slices.
        sender, receiver: ordered candidate pairs of robots close enough to matter.
        enabled: which robots transmit, (N,).
        angular_weights: use Enki's intended cos^18 * cos^9 weights instead of the weights of 1
            that the thesis's build had.

    Returns:
        (receiver, sender, intensities): one row per sender heard by a receiver on at least one
        sensor, intensities of shape (E, 7), 0 on the sensors that did not receive.
    """
    keep = enabled[sender]
    sender, receiver = sender[keep], receiver[keep]
    radii = slice_radii(ray_distances)
    reach = np.minimum(radii.max(axis=-1), COMM_RANGE_CM)
    # Cull (emitter sensor, receiving sensor) combinations that cannot meet before the
    # trigonometry, which is where the time goes.
    emits = cone_may_reach(
        sensor_points[sender], axis_vectors[sender], centres[receiver][:, None, :], _SLICE_SPREAD,
        reach[sender], SENSOR_RADIUS_CM,
    )
    accepts = cone_may_reach(
        sensor_points[receiver], axis_vectors[receiver], centres[sender][:, None, :],
        RECEIVER_HALF_ANGLE_RAD, COMM_RANGE_CM, SENSOR_RADIUS_CM,
    )
    p, e, r = np.nonzero(emits[:, :, None] & accepts[:, None, :])
    s_robot, r_robot = sender[p], receiver[p]
    v = sensor_points[r_robot, r] - sensor_points[s_robot, e]
    d = np.hypot(v[:, 0], v[:, 1])
    direction = np.arctan2(v[:, 1], v[:, 0])
    a_emit = wrap_angle(direction - sensor_axes[s_robot, e])
    a_recv = wrap_angle(direction + np.pi - sensor_axes[r_robot, r])
    in_slice = (a_emit[:, None] >= _SLICE_LO) & (a_emit[:, None] <= _SLICE_HI) & (d[:, None] <= radii[s_robot, e])
    weight = in_slice.sum(axis=1) * ((np.abs(a_recv) <= RECEIVER_HALF_ANGLE_RAD) & (d <= COMM_RANGE_CM))
    if angular_weights:
        weight = weight * (
            np.cos(a_emit) ** COMM_EMITTER_EXPONENT * np.cos(a_recv) ** COMM_RECEIVER_EXPONENT
        )
    # Sensor points closer than the offset only occur between overlapping hulls; keep S finite.
    gap = np.maximum(d - COMM_D_OFFSET_CM, 1e-9)
    s = np.zeros((len(sender), N_SENSORS))
    np.add.at(s, (p, r), weight / gap**2)
    intensities = intensity(s)
    heard = (intensities > 0).any(axis=1)
    return receiver[heard], sender[heard], intensities[heard]
