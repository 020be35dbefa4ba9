"""A world of Thymio II robots on an unbounded plane, with pymunk physics.

The state of every robot lives in numpy arrays (one row per robot), so that sensing and
communication are computed for all robots at once. `Thymio2` objects are a pyenki-compatible face
on those arrays.

One step, `World.step(dt)` (SPEC 2.7):

1. Motion: the wheel targets set before the step, with motor noise and the ±16.6 cm/s clamp, give
   each robot a velocity along its mid-step heading; pymunk integrates it and finds the hulls that
   now overlap; overlapping robots are separated along the minimum translation vector, half each,
   as Enki does (a fixed robot does not move: the other takes all of it).
2. Proximity sensing of the new configuration.
3. Communication: every robot with communication enabled broadcasts the payload set before this
   step, and every robot receives.

Timing differs from Enki in one way: Enki applies a wheel target one step late, while here a target
set before `step(dt)` moves the robot during that same step (observe, act, advance, observe).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pymunk
import pymunk.batch

from . import communication, proximity
from .geometry import cone_may_reach, neighbour_pairs, rotate
from .robot import (
    BACK_SENSORS,
    COMM_RANGE_CM,
    HULL_BOUNDING_RADIUS_CM,
    HULL_CM,
    MASS,
    MAX_PAYLOAD,
    MAX_WHEEL_SPEED_CM_S,
    MOTOR_NOISE_FRACTION,
    N_RAYS,
    N_SENSORS,
    RAY_LENGTH_CM,
    RAY_OFFSETS_RAD,
    RECEIVER_HALF_ANGLE_RAD,
    SENSOR_AXIS_RAD,
    SENSOR_NOISE_SD,
    SENSOR_POS_CM,
    WHEEL_DISTANCE_CM,
)

if TYPE_CHECKING:
    from .thymio import Thymio2

#: Robots whose centres are farther apart than this cannot see or hear each other: a sensor sits
#: within the bounding radius of its centre, and rays and messages reach 48 cm.
INTERACTION_RANGE_CM = max(RAY_LENGTH_CM, COMM_RANGE_CM) + 2 * HULL_BOUNDING_RADIUS_CM
#: Every sensor's rays and emitter slices lie within this angle of its axis.
RAY_SPREAD_RAD = float(np.abs(RAY_OFFSETS_RAD).max())
#: Separating one overlap can create another (a robot pushing a chain); each pass resolves all
#: current overlaps at once, and what survives the last pass is left for the next step.
COLLISION_PASSES = 200
#: Longest step (s): at 16.6 cm/s a longer one can carry a robot through another between two
#: collision checks.
MAX_DT_S = 0.5
#: Penetration depth (cm) below which hulls count as touching.
CONTACT_TOLERANCE_CM = 1e-4

_VELOCITY_FIELDS = pymunk.batch.BodyFields.VELOCITY | pymunk.batch.BodyFields.ANGULAR_VELOCITY
_POSE_FIELDS = pymunk.batch.BodyFields.ANGLE | pymunk.batch.BodyFields.POSITION
#: The hull as pymunk takes it, converted once rather than for every robot added.
_HULL_VERTICES = [(float(x), float(y)) for x, y in HULL_CM]
_ARBITER_FIELDS = (
    pymunk.batch.ArbiterFields.BODY_A_ID
    | pymunk.batch.ArbiterFields.BODY_B_ID
    | pymunk.batch.ArbiterFields.CONTACT_COUNT
    | pymunk.batch.ArbiterFields.NORMAL
    | pymunk.batch.ArbiterFields.DISTANCE_1
    | pymunk.batch.ArbiterFields.DISTANCE_2
)
# pymunk 7.4 never frees the C arrays of a `pymunk.batch.Buffer`, so a new one per call leaks about
# a kilobyte a step. One buffer reads (cleared and refilled by pymunk, which may grow it) and one
# writes (pointed at a numpy array, never grown by pymunk), for every world of the process.
_READ_BUFFER = pymunk.batch.Buffer()
_WRITE_BUFFER = pymunk.batch.Buffer()


def _read_buffer() -> pymunk.batch.Buffer:
    """The shared read buffer, emptied: its contents are valid until the next call."""
    _READ_BUFFER.clear()
    return _READ_BUFFER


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


def _shaped(
    name: str, value: object, shape: tuple[int, ...], dtype: type | None = float, strict: bool = False
) -> np.ndarray:
    """`value` as an array of `shape` (the same object if it already is one), broadcast from a
    scalar or a smaller shape unless `strict`."""
    try:
        array = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r}") from None
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r}")
    if array.shape == shape:
        return array
    if strict:
        raise ValueError(f"{name} must have shape {shape} (one row per robot), got {array.shape}")
    try:
        return np.broadcast_to(array, shape)
    except ValueError:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}") from None


def _check_finite(name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        bad = np.flatnonzero(~np.isfinite(np.asarray(value, dtype=float).reshape(len(value), -1)).all(axis=1))
        raise ValueError(
            f"{name} must be finite; robot(s) {bad.tolist()} have {np.asarray(value)[bad].tolist()}"
        )


class World:
    """A 2-D world of Thymio II robots: physics, proximity sensing and infrared communication.

    Args:
        seed: seeds the world's single random generator, from which all noise is drawn.
        sensor_noise: add N(0, 2.87) to every proximity and communication reading.
        motor_noise: multiply every wheel speed by 1 + U(-0.027, 0.027) each step.
        comm_angular_weights: use the angular weights that Enki's source intends
            (cos^18 at the emitter, cos^9 at the receiver) instead of the weights of 1 that the
            thesis's build of Enki had. Off by default, as in the reference data.

    Array interface (one row per robot, in the order they were added): `positions` (N, 2) cm,
    `angles` (N,) rad, `motor_targets` (N, 2) cm/s (left, right; writable), `wheel_speeds`
    (N, 2) cm/s, `prox_values` (N, 7), `ray_distances` (N, 7, 5) cm, `comm_enabled` (N,) bool
    (writable), `comm_tx` (N,) int (writable), `led_top` (N, 3) in [0, 1] (writable), `fixed`
    (N,) bool (writable: fixed robots never move), `prox_comm` (N, 7), and the events of the last
    step as parallel arrays `comm_receiver`, `comm_sender`, `comm_payload` (E,) and
    `comm_intensities` (E, 7). The arrays are rebound at every step: read them from the world.
    """

    def __init__(
        self,
        *,
        seed: int | None = None,
        sensor_noise: bool = True,
        motor_noise: bool = True,
        comm_angular_weights: bool = False,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.sensor_noise = bool(sensor_noise)
        self.motor_noise = bool(motor_noise)
        self.comm_angular_weights = bool(comm_angular_weights)
        self.time = 0.0
        self._space = pymunk.Space()
        # No bias velocity: the solver must not move bodies, overlaps are resolved the Enki way.
        self._space.collision_bias = 1.0
        self._bodies: list[pymunk.Body] = []
        self._robots: list[Thymio2 | None] = []
        self._controlled: list[Thymio2] = []
        self._body_ids = np.empty(0, dtype=np.int64)
        self._native_order = np.empty(0, dtype=np.intp)
        self._publish_poses(np.empty((0, 2)), np.empty(0))
        self.motor_targets = np.empty((0, 2))
        self.wheel_speeds = np.empty((0, 2))
        self.comm_enabled = np.empty(0, dtype=bool)
        self.comm_tx = np.empty(0, dtype=np.int64)
        self.led_top = np.empty((0, 3))
        self.fixed = np.empty(0, dtype=bool)
        self.ray_distances = np.empty((0, N_SENSORS, N_RAYS))
        self.prox_values = np.empty((0, N_SENSORS))
        self.prox_comm = np.empty((0, N_SENSORS))
        self._exact: tuple | None = None
        self._clear_events()

    # ------------------------------------------------------------------ building the world
    @property
    def n_robots(self) -> int:
        """Number of robots in the world."""
        return len(self.angles)

    @property
    def robots(self) -> list[Thymio2]:
        """The robots as pyenki-style `Thymio2` objects (created on demand for array-added robots)."""
        from .thymio import Thymio2

        for i, robot in enumerate(self._robots):
            if robot is None:
                self._robots[i] = Thymio2._attached(self, i)
        return list(self._robots)  # type: ignore[arg-type]

    def add_robots(
        self,
        positions: np.ndarray | Sequence,
        angles: np.ndarray | Sequence | float = 0.0,
        fixed: np.ndarray | Sequence | bool = False,
    ) -> np.ndarray:
        """Add robots at the given poses, positions (K, 2) in cm and angles (K,) in rad.

        `fixed` robots never move: their wheels are ignored and a robot that runs into one is
        pushed back the whole overlap, as by a wall (the passive ends of a row, SPEC 3.2).

        Returns the indices of the new robots. Sensing is updated at once, so the new robots'
        readings are valid before the first step.
        """
        try:
            positions = np.array(positions, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"positions must be numbers of shape (K, 2), got {positions!r}") from None
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"positions must have shape (K, 2), got {positions.shape}")
        k = len(positions)
        angles = _shaped("angles", angles, (k,)).copy()
        fixed = _shaped("fixed", fixed, (k,), bool).copy()
        _check_finite("position", positions)
        _check_finite("angle", angles)
        first = self.n_robots
        for p, a in zip(positions, angles):
            body = pymunk.Body(MASS, math.inf)
            body.position = (float(p[0]), float(p[1]))
            body.angle = float(a)
            shape = pymunk.Poly(body, _HULL_VERTICES)
            shape.friction = 0.0
            shape.elasticity = 0.0
            self._space.add(body, shape)
            self._bodies.append(body)
            self._robots.append(None)
        self._publish_poses(
            np.concatenate([self.positions, positions]), np.concatenate([self.angles, angles])
        )
        self.motor_targets = np.concatenate([self.motor_targets, np.zeros((k, 2))])
        self.wheel_speeds = np.concatenate([self.wheel_speeds, np.zeros((k, 2))])
        self.comm_enabled = np.concatenate([self.comm_enabled, np.zeros(k, dtype=bool)])
        self.comm_tx = np.concatenate([self.comm_tx, np.zeros(k, dtype=np.int64)])
        self.led_top = np.concatenate([self.led_top, np.zeros((k, 3))])
        self.fixed = np.concatenate([self.fixed, fixed])
        self._index_bodies()
        self._sense()
        return np.arange(first, first + k)

    def add_object(self, robot: Thymio2) -> None:
        """Add a `Thymio2` (pyenki's name for it). The robot's attributes then live in this world."""
        from .thymio import Thymio2

        if not isinstance(robot, Thymio2):
            raise TypeError(f"robot must be a Thymio2, got {type(robot).__name__}")
        if robot._world is not None:
            raise ValueError("robot is already in a world")
        init = robot._detached
        (index,) = self.add_robots([init["position"]], [init["angle"]])
        robot._attach(self, int(index))
        self._robots[index] = robot
        if type(robot).controlStep is not Thymio2.controlStep:
            self._controlled.append(robot)

    def set_poses(
        self,
        indices: np.ndarray | Sequence[int] | int,
        positions: np.ndarray | Sequence,
        angles: np.ndarray | Sequence | float | None = None,
    ) -> None:
        """Move robots to new poses (teleport): `indices` (K,) of robots, `positions` (K, 2) cm and
        optionally `angles` (K,) rad. Sensing is updated at once."""
        idx = np.atleast_1d(np.asarray(indices))
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise ValueError(
                f"indices must be robot indices (integers), got {np.asarray(indices).tolist()!r}"
            )
        if np.any((idx < 0) | (idx >= self.n_robots)):
            raise IndexError(f"robot index out of range 0 ... {self.n_robots - 1}: {idx.tolist()}")
        pos = _shaped("positions", positions, (len(idx), 2))
        _check_finite("position", pos)
        new_positions, new_angles = self.positions.copy(), self.angles.copy()
        new_positions[idx] = pos
        if angles is not None:
            ang = _shaped("angles", angles, (len(idx),))
            _check_finite("angle", ang)
            new_angles[idx] = ang
        self._publish_poses(new_positions, new_angles)
        self._push_poses()
        self._sense()

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> None:
        """Advance the world by dt seconds: motion, collisions, proximity sensing, communication."""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"dt must be a number of seconds in (0, {MAX_DT_S}], got {dt!r}") from None
        if not 0 < dt <= MAX_DT_S:
            raise ValueError(
                f"dt must be a number of seconds in (0, {MAX_DT_S}], got {dt} (longer steps let robots pass "
                "through each other: split them)"
            )
        for robot in self._controlled:
            robot.controlStep(dt)
        self._validate_inputs()
        self._move(dt)
        self._sense()
        self.time += dt

    def _validate_inputs(self) -> None:
        """Check the writable arrays, which users may also rebind, before they are used."""
        n = self.n_robots
        self.motor_targets = _shaped("motor_targets", self.motor_targets, (n, 2), strict=True)
        _check_finite("motor target", self.motor_targets)
        self.comm_enabled = _shaped("comm_enabled", self.comm_enabled, (n,), bool, strict=True)
        self.fixed = _shaped("fixed", self.fixed, (n,), bool, strict=True)
        tx = _shaped("comm_tx", self.comm_tx, (n,), None, strict=True)
        bad = np.flatnonzero(~((tx >= 0) & (tx <= MAX_PAYLOAD) & (tx == np.round(tx))) | (tx.dtype == bool))
        if len(bad):
            raise ValueError(
                f"prox_comm_tx must be an integer in 0 ... {MAX_PAYLOAD}; robot(s) {bad.tolist()} have {tx[bad].tolist()}"
            )
        self.comm_tx = tx.astype(np.int64, copy=False)
        led = self.led_top = _shaped("led_top", self.led_top, (n, 3), strict=True)
        bad = np.flatnonzero(~((led >= 0) & (led <= 1)).all(axis=1))
        if len(bad):
            raise ValueError(
                f"led_top channels must be in [0, 1]; robot(s) {bad.tolist()} have {led[bad].tolist()}"
            )

    def _move(self, dt: float) -> None:
        n = self.n_robots
        if n == 0:
            return
        speeds = self.motor_targets
        if self.motor_noise:
            speeds = speeds * (1 + self.rng.uniform(-MOTOR_NOISE_FRACTION, MOTOR_NOISE_FRACTION, (n, 2)))
        speeds = np.where(
            self.fixed[:, None], 0.0, np.clip(speeds, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S)
        )
        self.wheel_speeds = speeds
        v = speeds.mean(axis=1)
        omega = (speeds[:, 1] - speeds[:, 0]) / WHEEL_DISTANCE_CM
        # pymunk moves a body in a straight line at its velocity: aim it at the mid-step heading.
        heading = self.angles + omega * dt / 2
        velocity = np.empty((n, 3))
        velocity[:, 0] = v * np.cos(heading)
        velocity[:, 1] = v * np.sin(heading)
        velocity[:, 2] = omega
        self._set_bodies(_VELOCITY_FIELDS, velocity)
        self._space.step(dt)
        self._pull_poses()
        self._separate(dt)

    def _separate(self, dt: float) -> None:
        """Push overlapping robots apart along the minimum translation vector: half each (equal
        masses), or all of it for the one that is not fixed."""
        movable = (~self.fixed).astype(float)
        for _ in range(COLLISION_PASSES):
            a, b, shift = self._overlaps()
            if len(a) == 0:
                return
            share_a = movable[a] / (movable[a] + movable[b])
            moved = np.zeros_like(self.positions)
            np.add.at(moved, a, -shift * share_a[:, None])
            np.add.at(moved, b, shift * (1 - share_a)[:, None])
            self._publish_poses(self.positions + moved, self.angles)
            self._push_poses()
            # Detect again at the separated poses without moving anything.
            self._set_bodies(_VELOCITY_FIELDS, np.zeros((self.n_robots, 3)))
            self._space.step(dt)

    def _overlaps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs (a, b) of overlapping robots, not both fixed, and the translation of b out of a."""
        buf = _read_buffer()
        pymunk.batch.get_space_arbiters(self._space, _ARBITER_FIELDS, buf)
        ints = np.frombuffer(buf.int_buf(), dtype=np.int64).reshape(-1, 3)
        floats = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)
        if len(ints) == 0:
            empty = np.empty(0, dtype=np.intp)
            return empty, empty, np.empty((0, 2))
        count = ints[:, 2]
        depth = -np.where(count > 1, np.minimum(floats[:, 2], floats[:, 3]), floats[:, 2])
        keep = (count > 0) & (depth > CONTACT_TOLERANCE_CM)
        order = np.argsort(self._body_ids)
        a = order[np.searchsorted(self._body_ids, ints[keep, 0], sorter=order)]
        b = order[np.searchsorted(self._body_ids, ints[keep, 1], sorter=order)]
        shift = floats[keep, :2] * depth[keep, None]
        # pymunk's order of contacts, and which body of a pair is "a", follow memory addresses:
        # put each pair and the list in robot order, so that the sums are the same on every run.
        swap = a > b
        a, b = np.where(swap, b, a), np.where(swap, a, b)
        shift = np.where(swap[:, None], -shift, shift)
        order = np.lexsort((b, a))
        a, b, shift = a[order], b[order], shift[order]
        movable = ~(self.fixed[a] & self.fixed[b])
        return a[movable], b[movable], shift[movable]

    # ------------------------------------------------------------------ pymunk bookkeeping
    def _index_bodies(self) -> None:
        self._body_ids = np.array([b.id for b in self._bodies], dtype=np.int64)
        buf = _read_buffer()
        pymunk.batch.get_space_bodies(self._space, pymunk.batch.BodyFields.BODY_ID, buf)
        native_ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        lookup = {int(body_id): i for i, body_id in enumerate(self._body_ids)}
        self._native_order = np.array([lookup[int(i)] for i in native_ids], dtype=np.intp)

    def _set_bodies(self, fields: pymunk.batch.BodyFields, values: np.ndarray) -> None:
        data = np.ascontiguousarray(values[self._native_order], dtype=np.float64)
        _WRITE_BUFFER.set_float_buf(data.reshape(-1))
        pymunk.batch.set_space_bodies(self._space, fields, _WRITE_BUFFER)

    def _push_poses(self) -> None:
        self._set_bodies(_POSE_FIELDS, np.column_stack([self.angles, self.positions]))

    def _pull_poses(self) -> None:
        buf = _read_buffer()
        pymunk.batch.get_space_bodies(self._space, _POSE_FIELDS, buf)
        pose = np.empty((self.n_robots, 3))
        pose[self._native_order] = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 3)
        self._publish_poses(pose[:, 1:].copy(), pose[:, 0].copy())

    def _publish_poses(self, positions: np.ndarray, angles: np.ndarray) -> None:
        # Read-only: a pose written in place would never reach pymunk; `set_poses` teleports.
        positions.flags.writeable = False
        angles.flags.writeable = False
        self.positions, self.angles = positions, angles

    # ------------------------------------------------------------------ sensing
    def sensor_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 7, 2) and axis directions (N, 7) of every robot's sensors."""
        cos, sin = np.cos(self.angles)[:, None], np.sin(self.angles)[:, None]
        points = self.positions[:, None, :] + rotate(SENSOR_POS_CM, cos, sin)
        return points, self.angles[:, None] + SENSOR_AXIS_RAD

    def sense(self) -> None:
        """Sense and communicate again in the current configuration, without moving anything.

        For a change that should show before the next step, such as enabling communication after
        building a world (new noise is drawn).
        """
        self._validate_inputs()
        self._sense()

    def _sense(self) -> None:
        """Publish the readings of the current configuration: the exact model, then the noise."""
        key = (self.positions, self.angles, self.comm_enabled, self.comm_angular_weights)
        cached = self._exact
        # Sensing depends on the poses and on who transmits only: robots that stand still (all of
        # them in task "colour") reuse it, and only the noise is drawn anew.
        if cached is None or not all(np.array_equal(a, b) for a, b in zip(cached[0], key)):
            cached = self._exact = (tuple(np.copy(k) for k in key), *self._sense_exactly())
        _, self.ray_distances, prox, receiver, sender, intensities = cached
        self.prox_values = proximity.apply_cutoff(self._noisy(prox))
        if len(receiver) == 0:
            self._clear_events()
            return
        # Receivers report integer intensities.
        self.comm_intensities = np.trunc(communication.apply_cutoff(self._noisy(intensities)))
        self.comm_receiver, self.comm_sender = receiver, sender
        self.comm_payload = self.comm_tx[sender]
        self.prox_comm = np.zeros((self.n_robots, N_SENSORS))
        np.maximum.at(self.prox_comm, receiver, self.comm_intensities)

    def _sense_exactly(self) -> tuple[np.ndarray, ...]:
        """Noise-free ray distances, proximity readings and communication events (sorted by
        receiver, then sender) of the current configuration."""
        points, axes = self.sensor_frames()
        axis_vectors = np.stack([np.cos(axes), np.sin(axes)], axis=-1)
        cos, sin = np.cos(self.angles), np.sin(self.angles)
        owner, target = neighbour_pairs(self.positions, INTERACTION_RANGE_CM)
        # Conservative culls: which sensors of each robot may see (rays, emitter slices) and hear
        # (receiver sectors) each of its neighbours.
        sees, hears = cone_may_reach(
            points[owner],
            axis_vectors[owner],
            self.positions[target][:, None, :],
            (RAY_SPREAD_RAD, RECEIVER_HALF_ANGLE_RAD),
            max(RAY_LENGTH_CM, COMM_RANGE_CM),
            HULL_BOUNDING_RADIUS_CM,
        )
        ray_distances = proximity.ray_distances(
            points, axis_vectors, self.positions, cos, sin, owner, target, sees
        )
        prox = proximity.proximity_response(ray_distances)
        receiver, sender, intensities = communication.transmit(
            points,
            axis_vectors,
            ray_distances,
            owner,
            target,
            sees,
            hears,
            self.comm_enabled,
            self.comm_angular_weights,
        )
        order = np.lexsort((sender, receiver))
        exact = ray_distances, prox, receiver[order], sender[order], intensities[order]
        for array in exact:
            array.flags.writeable = False  # shared with later steps while nothing moves
        return exact

    def _noisy(self, values: np.ndarray) -> np.ndarray:
        """Add the sensor noise N(0, 2.87) to the non-zero readings.

        A zero reading plus noise stays far below both cut-offs (1000 and 1400) and reads 0
        again, so drawing noise for it would change nothing but the cost.
        """
        if not self.sensor_noise:
            return values
        values = values.copy()
        nonzero = values > 0
        values[nonzero] += self.rng.normal(0.0, SENSOR_NOISE_SD, int(nonzero.sum()))
        return values

    def _clear_events(self) -> None:
        self.comm_receiver = np.empty(0, dtype=np.intp)
        self.comm_sender = np.empty(0, dtype=np.intp)
        self.comm_payload = np.empty(0, dtype=np.int64)
        self.comm_intensities = np.empty((0, N_SENSORS))
        self.prox_comm = np.zeros((self.n_robots, N_SENSORS))

    def events_of(self, index: int) -> list[ProxCommEvent]:
        """The messages robot `index` received in the last step, as pyenki-style events."""
        rows = np.flatnonzero(self.comm_receiver == index)
        events = []
        for row in rows:
            intensities = self.comm_intensities[row]
            payload = int(self.comm_payload[row])
            events.append(
                ProxCommEvent(
                    rx=payload,
                    payloads=tuple(payload if i > 0 else 0 for i in intensities),
                    intensities=tuple(int(i) for i in intensities),
                )
            )
        return events

    def received_messages(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot, the payload from the neighbour behind and from the neighbour in front, (N,) each.

        An event with a non-zero intensity on a back sensor (5 or 6) comes from behind; any other
        event from the front. Where several events qualify, the strongest (largest summed
        intensity) wins. 0 where nothing arrived.
        """
        behind = np.zeros(self.n_robots, dtype=np.int64)
        front = np.zeros(self.n_robots, dtype=np.int64)
        if len(self.comm_receiver):
            from_back = (self.comm_intensities[:, list(BACK_SENSORS)] > 0).any(axis=1)
            strength = self.comm_intensities.sum(axis=1)
            for target, mask in ((behind, from_back), (front, ~from_back)):
                rows = np.flatnonzero(mask)
                if len(rows) == 0:
                    continue
                rows = rows[np.lexsort((strength[rows], self.comm_receiver[rows]))]
                receivers = self.comm_receiver[rows]
                last = np.append(receivers[1:] != receivers[:-1], True)
                target[receivers[last]] = self.comm_payload[rows[last]]
        return behind, front
