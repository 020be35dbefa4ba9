"""Infrared communication between Thymio II robots (SPEC 2.5)."""

from __future__ import annotations

import numpy as np

from .geometry import reverse_pairs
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
    SLICE_MARGIN_CM,
)

#: Each sensor emits in the 4 slices between its 5 ray directions.
_SLICE_LO, _SLICE_HI = RAY_OFFSETS_RAD[:-1], RAY_OFFSETS_RAD[1:]
N_SLICES = len(_SLICE_LO)
#: An angle this close to a slice edge (rad) counts as on it.
EDGE_TOLERANCE_RAD = 1e-9
#: Below this many candidate triples the pre-test costs more than it saves.
PRETEST_MIN_TRIPLES = 512
#: Robot pairs processed at once (about 8 candidate triples each).
PAIR_BLOCK = 2048
#: Tangents of the widest emitter angle and of the receiver's half-angle, widened by a margin (rad)
#: far above rounding, for the pre-test that must never drop a triple that counts.
_PRETEST_MARGIN_RAD = 1e-6
_EMIT_TAN = np.tan(float(np.abs(RAY_OFFSETS_RAD).max()) + EDGE_TOLERANCE_RAD + _PRETEST_MARGIN_RAD)
_RECV_TAN = np.tan(RECEIVER_HALF_ANGLE_RAD + _PRETEST_MARGIN_RAD)
#: Row c * 128 + h: the (emitter, receiver) sensor combinations, flattened, allowed by the 7-bit
#: masks c (emitting sensors) and h (receiving sensors).
_BIT_WEIGHTS = 1 << np.arange(N_SENSORS)
#: The emitting and the receiving sensor of each of those 49 combinations.
_EMITTING_SENSOR, _RECEIVING_SENSOR = np.divmod(np.arange(N_SENSORS * N_SENSORS), N_SENSORS)
_MASK_BITS = ((np.arange(1 << N_SENSORS)[:, None] >> np.arange(N_SENSORS)) & 1).astype(bool)
_COMBINATIONS = (_MASK_BITS[:, None, :, None] & _MASK_BITS[None, :, None, :]).reshape(
    1 << (2 * N_SENSORS), N_SENSORS * N_SENSORS
)


def slice_radii(ray_distances: np.ndarray) -> np.ndarray:
    """Radius of each emitter slice (N, 7, 4) from the ray distances (N, 7, 5): the slice ends 0.5 cm
    beyond the farther first hit of its two edge rays. This is Enki's only occlusion model."""
    return np.maximum(ray_distances[..., :-1], ray_distances[..., 1:]) + SLICE_MARGIN_CM


def apply_cutoff(i: np.ndarray) -> np.ndarray:
    """Clamp to 0 ... 4600 and receive nothing below the threshold of 1400."""
    i = np.clip(i, 0.0, COMM_MAX)
    return np.where(i < COMM_CUTOFF, 0.0, i)


def intensity(s: np.ndarray) -> np.ndarray:
    """Received intensity from the summed slice weights S, with the cut-off at 1400 applied."""
    return apply_cutoff(
        COMM_MAX / (1 + np.divide(1.0, s * COMM_GAIN, out=np.full_like(s, np.inf), where=s > 0))
    )


def transmit(
    sensor_points: np.ndarray,
    axis_vectors: np.ndarray,
    ray_distances: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    emits: np.ndarray,
    hears: np.ndarray,
    enabled: np.ndarray,
    angular_weights: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free reception of every enabled robot's broadcast by its neighbours.

    Args:
        sensor_points: world positions of the sensors, (N, 7, 2); axis_vectors: the sensors' axes
            as unit vectors, (N, 7, 2).
        ray_distances: the proximity rays' distances (N, 7, 5), which bound the emitter slices.
        sender, receiver: the robot pairs of `geometry.neighbour_pairs`.
        emits, hears: (P, 7), False where sensor k of pair p's first robot certainly cannot emit to
            (or hear) the second robot (conservative culls, see `geometry.cone_may_reach`).
        enabled: which robots transmit, (N,).
        angular_weights: use Enki's intended cos^18 * cos^9 weights instead of the weights of 1
            that the thesis's build had.

    Returns:
        (receiver, sender, intensities): one row per sender heard by a receiver on at least one
        sensor, intensities of shape (E, 7), 0 on the sensors that did not receive.
    """
    pairs = np.flatnonzero(enabled[sender])
    reverse = reverse_pairs(len(sender))[pairs]
    sender, receiver = sender[pairs], receiver[pairs]
    # Candidate (pair, emitting sensor, receiving sensor) triples: the emitter faces the receiving
    # robot and the receiving sensor faces the sender. (A table lookup on the two 7-bit masks is
    # cheaper than broadcasting them against each other.)
    codes = (emits[pairs] @ _BIT_WEIGHTS) * (1 << N_SENSORS) + hears[reverse] @ _BIT_WEIGHTS
    # One row per slice edge-pair: (4, N * 7), so that each slice's radii gather as one flat array.
    radii = slice_radii(ray_distances).reshape(-1, N_SLICES).T.copy()
    longest = np.maximum(np.maximum(radii[0], radii[1]), np.maximum(radii[2], radii[3]))
    frames = (sensor_points.reshape(-1, 2), axis_vectors.reshape(-1, 2), radii, longest)
    # Pairs are independent: blocks of them keep the per-triple temporaries in cache.
    parts = [
        _receive(*frames, sender[b], receiver[b], codes[b], angular_weights)
        for b in (slice(start, start + PAIR_BLOCK) for start in range(0, len(codes), PAIR_BLOCK))
    ]
    if not parts:
        return receiver, sender, np.empty((0, N_SENSORS))
    return tuple(np.concatenate(part) for part in zip(*parts))


def _receive(
    points: np.ndarray,
    axes: np.ndarray,
    radii: np.ndarray,
    longest: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    codes: np.ndarray,
    angular_weights: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`transmit` for some pairs: sensor points and axes (N * 7, 2), slice radii (4, N * 7) and
    their maximum (N * 7,), the pairs' robots and their emitter / receiver masks as table rows
    `codes` (P,)."""
    candidate = np.flatnonzero(_COMBINATIONS[codes])
    p, er = np.divmod(candidate, N_SENSORS * N_SENSORS)
    r = _RECEIVING_SENSOR[er]
    emitter = sender[p] * N_SENSORS + _EMITTING_SENSOR[er]
    receiving = receiver[p] * N_SENSORS + r
    vx = points[receiving, 0] - points[emitter, 0]
    vy = points[receiving, 1] - points[emitter, 1]
    ex, ey = axes[emitter, 0], axes[emitter, 1]
    rx, ry = axes[receiving, 0], axes[receiving, 1]
    # The line between the two sensors in the emitter's frame and in the receiver's (x towards the
    # other sensor when it lies ahead).
    emit_x, emit_y = ex * vx + ey * vy, ex * vy - ey * vx
    recv_x, recv_y = -(rx * vx + ry * vy), ry * vx - rx * vy
    d = np.sqrt(vx * vx + vy * vy)
    # Most triples fail the angle or range tests; a conservative pre-test on the tangents (with a
    # margin far above rounding) drops them before the arctangents. Few triples are cheaper to keep.
    close = (
        np.flatnonzero(
            (np.abs(emit_y) <= _EMIT_TAN * emit_x)
            & (np.abs(recv_y) <= _RECV_TAN * recv_x)
            & (d <= COMM_RANGE_CM)
            & (d <= longest[emitter])
        )
        if len(d) > PRETEST_MIN_TRIPLES
        else slice(None)
    )
    p, r, emitter, d = p[close], r[close], emitter[close], d[close]
    # Angles of the line between the two sensors in each sensor's own frame, in (-pi, pi].
    a_emit = np.arctan2(emit_y[close], emit_x[close])
    a_recv = np.arctan2(recv_y[close], recv_x[close])
    # The slices that hold a_emit, edges inclusive: an angle on an inner edge is in both slices.
    # The tolerance keeps that independent of rounding (of sin(pi), say) in the rotation.
    count = np.zeros(len(d))
    for lo, hi, radius in zip(_SLICE_LO, _SLICE_HI, radii):
        count += (
            (a_emit >= lo - EDGE_TOLERANCE_RAD) & (a_emit <= hi + EDGE_TOLERANCE_RAD) & (d <= radius[emitter])
        )
    weight = count * ((np.abs(a_recv) <= RECEIVER_HALF_ANGLE_RAD) & (d <= COMM_RANGE_CM))
    if angular_weights:
        weight = weight * (np.cos(a_emit) ** COMM_EMITTER_EXPONENT * np.cos(a_recv) ** COMM_RECEIVER_EXPONENT)
    # Sensor points closer than the offset only occur between overlapping hulls; keep S finite.
    gap = np.maximum(d - COMM_D_OFFSET_CM, 1e-9)
    s = np.bincount(p * N_SENSORS + r, weights=weight / (gap * gap), minlength=len(codes) * N_SENSORS)
    # Only the pairs with some weight can be heard. (bincount of nothing is an integer array.)
    reached = np.flatnonzero(np.bincount(p, weights=weight, minlength=len(codes)) > 0)
    intensities = intensity(s.astype(np.float64, copy=False).reshape(-1, N_SENSORS)[reached])
    audible = (intensities > 0).any(axis=1)
    heard = reached[audible]
    return receiver[heard], sender[heard], intensities[audible]
