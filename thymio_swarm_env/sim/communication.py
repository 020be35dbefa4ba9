"""Infrared communication between Thymio II robots (docs/robot-model.md#communication)."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .geometry import lowest_bit
from .kernels import KERNEL
from .robot import (
    COMM_CUTOFF,
    COMM_D_OFFSET_CM,
    COMM_EMITTER_EXPONENT,
    COMM_GAIN,
    COMM_MAX,
    COMM_RANGE_CM,
    COMM_RECEIVER_EXPONENT,
    N_RAYS,
    N_SENSORS,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SENSOR_POS_CM,
    SLICE_MARGIN_CM,
)

#: Each sensor emits in the 4 slices between its 5 ray directions.
N_SLICES = N_RAYS - 1
#: An angle this close to a slice edge (rad) counts as on it.
EDGE_TOLERANCE_RAD = 1e-9
_SLICE_LO = RAY_OFFSETS_RAD[:-1] - EDGE_TOLERANCE_RAD
_SLICE_HI = RAY_OFFSETS_RAD[1:] + EDGE_TOLERANCE_RAD
#: Tangents of the widest emitter angle and of the receiver's half-angle, widened by a margin (rad)
#: far above rounding, for the pre-test that must never drop a triple that counts.
_PRETEST_MARGIN_RAD = 1e-6
_EMIT_TAN = np.tan(float(np.abs(RAY_OFFSETS_RAD).max()) + EDGE_TOLERANCE_RAD + _PRETEST_MARGIN_RAD)
_RECV_TAN = np.tan(RECEIVER_HALF_ANGLE_RAD + _PRETEST_MARGIN_RAD)
_COS_RAYS, _SIN_RAYS = np.cos(RAY_OFFSETS_RAD), np.sin(RAY_OFFSETS_RAD)
_SIN_MARGIN = np.sin(EDGE_TOLERANCE_RAD + _PRETEST_MARGIN_RAD)
#: A receiving sensor within this tangent of its axis, less the margin, certainly hears the line.
_RECV_TAN_INSIDE = np.tan(RECEIVER_HALF_ANGLE_RAD - _PRETEST_MARGIN_RAD)
#: `_slice_of` where the line lies outside every slice, or too near an edge to say which.
_OUTSIDE, _NEAR_EDGE = -2, -1
#: A margin (cm) far above rounding, for the pre-tests on distances.
_PRETEST_MARGIN_CM = 1e-6
#: No sensor lies farther than this from its robot's centre (cm).
_SENSOR_REACH_CM = float(np.hypot(SENSOR_POS_CM[:, 0], SENSOR_POS_CM[:, 1]).max())


@dataclass(frozen=True)
class ProxCommEvent:
    """A message received in the last step, as pyenki has it.

    Attributes:
        rx: the payload.
        payloads: the payload on each of the 7 sensors that received it, 0 elsewhere.
        intensities: the received intensity on each of the 7 sensors (0 or 1400 ... 4600).
    """

    rx: int
    payloads: tuple[int, ...]
    intensities: tuple[int, ...]


class Scratch:
    """Working arrays kept from step to step, each at least as large as the largest yet asked for.

    A step that made them anew would ask the system for fresh memory and pay a page fault for every
    4 KB it touched (some 300 a step in 1,024 rows of 5 robots); kept, they are reused. They hold
    nothing between calls: every element a kernel reads, it has written in the same call.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def kept(self, name: str, shape: tuple[int, ...], dtype: type) -> np.ndarray:
        """The working array `name` with all the rows it has (none before the first `take`)."""
        have = self._arrays.get(name)
        return np.empty((0, *shape), dtype) if have is None else have

    def take(self, name: str, rows: int, shape: tuple[int, ...], dtype: type) -> np.ndarray:
        """The working array `name`: `rows` rows of `shape`, contents undefined."""
        have = self._arrays.get(name)
        if have is None or len(have) < rows:
            grown = 0 if have is None else len(have) * 3 // 2
            have = self._arrays[name] = np.empty((max(rows, grown), *shape), dtype)
        return have[:rows]


@numba.njit(inline="always", **KERNEL)
def slice_radius(ray_distances: np.ndarray, robot: int, sensor: int, k: int) -> float:
    """Radius of emitter slice k of a sensor: 0.5 cm beyond the farther first hit of its two edge
    rays. This is Enki's only occlusion model."""
    return max(ray_distances[robot, sensor, k], ray_distances[robot, sensor, k + 1]) + SLICE_MARGIN_CM


@numba.njit(inline="always", **KERNEL)
def apply_cutoff(i: float) -> float:
    """Clamp to 0 ... 4600 and receive nothing below the threshold of 1400."""
    i = min(max(i, 0.0), COMM_MAX)
    return 0.0 if i < COMM_CUTOFF else i


@numba.njit(inline="always", **KERNEL)
def intensity(s: float) -> float:
    """Received intensity from the summed slice weights S, with the cut-off at 1400 applied."""
    return apply_cutoff(COMM_MAX / (1 + (1.0 / (s * COMM_GAIN) if s > 0 else np.inf)))


@numba.njit(**KERNEL)
def noisy_events(
    intensities: np.ndarray, receiver: np.ndarray, n_robots: int, noise: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The published intensities of the events (E, 7): the noise (or nothing) added to the
    non-zero ones in order, the cut-off, integers; and each robot's largest intensity per sensor
    over its events (N, 7)."""
    received = intensities.copy()
    prox_comm = np.empty((n_robots, N_SENSORS))
    for i in range(n_robots):
        for k in range(N_SENSORS):
            prox_comm[i, k] = 0.0
    used = 0
    for e in range(len(received)):
        for k in range(N_SENSORS):
            if len(noise) and received[e, k] > 0:
                received[e, k] += noise[used]
                used += 1
            received[e, k] = np.trunc(apply_cutoff(received[e, k]))
            prox_comm[receiver[e], k] = max(prox_comm[receiver[e], k], received[e, k])
    return received, prox_comm


@numba.njit(inline="always", **KERNEL)
def _slice_of(x: float, y: float, d: float) -> int:
    """Where the line (x, y) of length d in the emitter's frame (x > 0) lies among the emitter's
    slices: the slice k whose inside it lies in, clear of both edges (where slices overlap) by
    `_PRETEST_MARGIN_RAD`; `_OUTSIDE` where it lies outside every slice; `_NEAR_EDGE` otherwise.
    The sign of the cross product with each ray direction, sin(angle - offset) * d, places the line
    without its angle."""
    sin_margin = _SIN_MARGIN * d
    if y * _COS_RAYS[0] - x * _SIN_RAYS[0] < -sin_margin or x * _SIN_RAYS[-1] - y * _COS_RAYS[-1] < -sin_margin:
        return _OUTSIDE
    for k in range(N_SLICES):
        above_lo = y * _COS_RAYS[k] - x * _SIN_RAYS[k]
        below_hi = x * _SIN_RAYS[k + 1] - y * _COS_RAYS[k + 1]
        if above_lo > sin_margin and below_hi > sin_margin:
            return k
    return _NEAR_EDGE


@numba.njit(**KERNEL)
def behind_and_front(
    receiver: np.ndarray, payload: np.ndarray, intensities: np.ndarray, n_robots: int, back_sensors: tuple
) -> tuple[np.ndarray, np.ndarray]:
    """Per robot, the payload of the strongest event (largest summed intensity; the later event of
    a tie) from behind, with a non-zero intensity on one of `back_sensors`, and of the strongest
    from the front, any other; 0 where none, (N,) each."""
    payloads = np.empty((2, n_robots), dtype=np.int64)
    strongest = np.empty((2, n_robots))
    for side in range(2):
        for r in range(n_robots):
            payloads[side, r], strongest[side, r] = 0, -1.0
    for e in range(len(receiver)):
        side = 1
        for k in back_sensors:
            if intensities[e, k] > 0:
                side = 0
        # Integers of at most 4600: the sum is exact in any order.
        strength = 0.0
        for k in range(N_SENSORS):
            strength += intensities[e, k]
        r = receiver[e]
        if strength >= strongest[side, r]:
            strongest[side, r], payloads[side, r] = strength, payload[e]
    return payloads[0], payloads[1]


@numba.njit(**KERNEL)
def _candidates(
    positions: np.ndarray,
    points: np.ndarray,
    axes: np.ndarray,
    ray_distances: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    emits: np.ndarray,
    hears: np.ndarray,
    enabled: np.ndarray,
    weights_of_one: bool,
    index: np.ndarray,
    line: np.ndarray,
) -> tuple[int, int]:
    """The (pair, emitting sensor, receiving sensor) triples that may count, in that order, with
    the line between the two sensors in the emitter's frame and in the receiver's (x towards the
    other sensor when it lies ahead) and its length, written into the first T rows of `index`
    (R, 4) and `line` (R, 5) where they fit (T <= R); returns T and how many of them need their
    angles (below).

    A triple counts only if the emitter may face the receiving robot, the receiving sensor may face
    the sender (the culls), both within range, a conservative test on the tangents (with a
    margin far above rounding) passes and the line is not certainly occluded (outside every slice,
    or inside one only and beyond its radius, `_slice_of`); the rest have weight 0.

    With `weights_of_one` (no angular weights), `index[t, 3]` is 1 where the triple's weight is
    certainly 1: the line lies inside one slice, within its radius, and inside the receiver's
    half-angle, each clear of the edges by far more than the angles' rounding. The reception then
    needs no angle for it. Elsewhere it is 0.
    """
    n_pairs = len(sender)
    half = n_pairs // 2
    # Each emitter's longest slice radius, once per sensor rather than once per pair.
    longest = np.empty((len(ray_distances), N_SENSORS))
    for i in range(len(ray_distances)):
        for e in range(N_SENSORS):
            longest[i, e] = slice_radius(ray_distances, i, e, 0)
            for k in range(1, N_SLICES):
                longest[i, e] = max(longest[i, e], slice_radius(ray_distances, i, e, k))
    t = unsure = 0
    for p in range(n_pairs):
        i, j = sender[p], receiver[p]
        if not emits[p] or not enabled[i]:
            continue
        back = (p + half) % n_pairs  # the pair (j, i): what j's sensors may hear of i
        heard_by = hears[back]
        if not heard_by:
            continue
        emitting = np.int64(emits[p])
        while emitting:
            e = lowest_bit(emitting)
            emitting &= emitting - 1
            px, py = points[i, e, 0], points[i, e, 1]
            # No receiving sensor lies farther from its robot's centre than `_SENSOR_REACH_CM`:
            # a receiver beyond the emitter's reach by more than that hears none of it.
            reach = min(longest[i, e], COMM_RANGE_CM)
            cx, cy = positions[j, 0] - px, positions[j, 1] - py
            if cx * cx + cy * cy > (reach + _SENSOR_REACH_CM + _PRETEST_MARGIN_CM) ** 2:
                continue
            ex, ey = axes[i, e, 0], axes[i, e, 1]
            hearing = np.int64(heard_by)
            while hearing:
                r = lowest_bit(hearing)
                hearing &= hearing - 1
                vx = points[j, r, 0] - px
                vy = points[j, r, 1] - py
                emit_x, emit_y = ex * vx + ey * vy, ex * vy - ey * vx
                if not abs(emit_y) <= _EMIT_TAN * emit_x:
                    continue
                rx, ry = axes[j, r, 0], axes[j, r, 1]
                recv_x, recv_y = -(rx * vx + ry * vy), ry * vx - rx * vy
                if not abs(recv_y) <= _RECV_TAN * recv_x:
                    continue
                d = np.sqrt(vx * vx + vy * vy)
                if not (d <= COMM_RANGE_CM and d <= longest[i, e]):
                    continue
                k = _slice_of(emit_x, emit_y, d)
                if k == _OUTSIDE or (k >= 0 and d > slice_radius(ray_distances, i, e, k)):
                    continue
                sure = weights_of_one and k >= 0 and abs(recv_y) <= _RECV_TAN_INSIDE * recv_x
                if t < len(index) and t < len(line):
                    index[t, 0], index[t, 1], index[t, 2], index[t, 3] = p, e, r, sure
                    line[t, 0], line[t, 1], line[t, 2], line[t, 3], line[t, 4] = emit_x, emit_y, recv_x, recv_y, d
                t += 1
                unsure += not sure
    return t, unsure


@numba.njit(**KERNEL)
def _receive(
    ray_distances: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    index: np.ndarray,
    line: np.ndarray,
    a_emit: np.ndarray,
    a_recv: np.ndarray,
    angular: np.ndarray,
    heard: np.ndarray,
    heard_intensities: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum the slice weights of the triples per (pair, receiving sensor) and keep the pairs heard on
    at least one sensor, sorted by receiver, then sender. `index` (T, 4) and `line` (T, 5) hold the
    triples as `_candidates` wrote them (the length last). `a_emit`, `a_recv` hold the angles of
    the lines of the triples whose weight is not certainly 1 (`index[t, 3]` 0), in order, and
    `angular` their angular weights, or nothing for weights of 1. The triples come grouped by pair
    (`_candidates`), so each pair's sums are made and read before the next pair's. `heard` (T,)
    and `heard_intensities` (T, 7) are working arrays, overwritten."""
    n_triples = len(index)
    s = np.empty(N_SENSORS)
    h = 0
    t = 0
    next_angle = 0
    while t < n_triples:
        p = index[t, 0]
        s[:] = 0.0
        reached = False
        while t < n_triples and index[t, 0] == p:
            e, r = index[t, 1], index[t, 2]
            d = line[t, 4]
            if index[t, 3]:
                weight = 1.0
            else:
                count = 0.0
                for k in range(N_SLICES):
                    if _SLICE_LO[k] <= a_emit[next_angle] <= _SLICE_HI[k] and d <= slice_radius(ray_distances, sender[p], e, k):
                        count += 1.0
                weight = count if abs(a_recv[next_angle]) <= RECEIVER_HALF_ANGLE_RAD and d <= COMM_RANGE_CM else 0.0
                if len(angular):
                    weight = weight * angular[next_angle]
                next_angle += 1
            # Sensor points closer than the offset only occur between overlapping hulls; keep S finite.
            gap = max(d - COMM_D_OFFSET_CM, 1e-9)
            s[r] += weight / (gap * gap)
            reached |= weight > 0
            t += 1
        if not reached:
            continue
        any_heard = False
        for r in range(N_SENSORS):
            # Nothing received reads 0, as it is.
            heard_intensities[h, r] = intensity(s[r]) if s[r] > 0 else 0.0
            any_heard |= heard_intensities[h, r] > 0
        if any_heard:
            heard[h] = p
            h += 1
    # Sorted by receiver (a counting sort), then sender (insertion: a robot hears few others).
    n = len(ray_distances)
    start = np.empty(n + 1, dtype=np.intp)
    for i in range(n + 1):
        start[i] = 0
    for q in range(h):
        start[receiver[heard[q]] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = np.empty(n, dtype=np.intp)
    for i in range(n):
        fill[i] = start[i]
    rows = np.empty(h, dtype=np.intp)
    for q in range(h):
        p = heard[q]
        r = receiver[p]
        slot = fill[r]
        fill[r] += 1
        while slot > start[r] and sender[heard[rows[slot - 1]]] > sender[p]:
            rows[slot] = rows[slot - 1]
            slot -= 1
        rows[slot] = q
    events_receiver, events_sender = np.empty(h, dtype=np.intp), np.empty(h, dtype=np.intp)
    events_intensities = np.empty((h, N_SENSORS))
    for q in range(h):
        p = heard[rows[q]]
        events_receiver[q], events_sender[q] = receiver[p], sender[p]
        for r in range(N_SENSORS):
            events_intensities[q, r] = heard_intensities[rows[q], r]
    return events_receiver, events_sender, events_intensities


def transmit(
    positions: np.ndarray,
    points: np.ndarray,
    axes: np.ndarray,
    ray_distances: np.ndarray,
    sender: np.ndarray,
    receiver: np.ndarray,
    emits: np.ndarray,
    hears: np.ndarray,
    enabled: np.ndarray,
    angular_weights: bool = False,
    scratch: Scratch | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free reception of every enabled robot's broadcast by its neighbours.

    Args:
        positions: the robots' centres, (N, 2).
        points: world positions of the sensors, (N, 7, 2); axes: the sensors' axes as unit
            vectors, (N, 7, 2).
        ray_distances: the proximity rays' distances (N, 7, 5), which bound the emitter slices.
        sender, receiver: the robot pairs of `geometry.neighbour_pairs`.
        emits, hears: bit masks (P,), bit k clear where sensor k of pair p's first robot certainly
            cannot emit to (or hear) the second robot (conservative culls, see
            `geometry.cone_culls`).
        enabled: which robots transmit, (N,).
        angular_weights: use Enki's intended cos^18 * cos^9 weights instead of the weights of 1
            that the thesis's build had.
        scratch: where to keep the working arrays from call to call (a world passes its own); by
            default they are made anew.

    Returns:
        (receiver, sender, intensities): one row per sender heard by a receiver on at least one
        sensor, sorted by receiver, then sender; intensities of shape (E, 7), 0 on the sensors
        that did not receive.
    """
    scratch = Scratch() if scratch is None else scratch
    args = positions, points, axes, ray_distances, sender, receiver, emits, hears, enabled, not angular_weights
    # As much room as the largest call yet needed, and where that is too little, as much as this
    # call needs and a second search.
    index, line = scratch.kept("index", (4,), np.intp), scratch.kept("line", (5,), np.float64)
    t, u = _candidates(*args, index, line)
    if t > len(index):
        index, line = scratch.take("index", t, (4,), np.intp), scratch.take("line", t, (5,), np.float64)
        t, u = _candidates(*args, index, line)
    index, line = index[:t], line[:t]
    # The angles, of the triples whose weight is not certainly 1 (usually none), go through numpy's
    # arctan2 and power, whose results the kernels' libm calls do not match to the last bit. Their
    # lines keep their layout (columns of a (U, 5) array), so that numpy takes the same loop.
    a_emit = a_recv = line[:0, 0]
    if u:
        unsure = line if u == t else line[index[:, 3] == 0]
        a_emit = np.arctan2(unsure[:, 1], unsure[:, 0], out=scratch.take("a_emit", u, (), np.float64))
        a_recv = np.arctan2(unsure[:, 3], unsure[:, 2], out=scratch.take("a_recv", u, (), np.float64))
    angular = (
        np.cos(a_emit) ** COMM_EMITTER_EXPONENT * np.cos(a_recv) ** COMM_RECEIVER_EXPONENT
        if angular_weights
        else line[:0, 0]
    )
    heard, heard_intensities = scratch.take("heard", t, (), np.intp), scratch.take("heard_intensities", t, (N_SENSORS,), np.float64)
    return _receive(ray_distances, sender, receiver, index, line, a_emit, a_recv, angular, heard, heard_intensities)
