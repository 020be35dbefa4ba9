"""A world of Thymio II robots, in an arena or on an unbounded plane, with pymunk's collision detection.

The state of every robot lives in numpy arrays (one row per robot), which compiled kernels read
and write for all robots at once (docs/simulator.md, "How it is fast"). The pyenki-compatible face
on those arrays (`Thymio2`, `add_object`) is `sim/thymio.py`, above this module.

One step, `World.step(dt)` (docs/robot-model.md#one-simulation-step):

1. Motion: the wheel targets set before the step, with motor noise and the ±16.6 cm/s clamp, give
   each robot a velocity along its mid-step heading, integrated as pymunk's step would (a kernel,
   bit for bit); pymunk's narrow phase finds the hulls that now overlap, among the robots close
   enough to (sim/contacts.py); overlapping robots are separated along the minimum translation
   vector, half each, as Enki does (a fixed robot does not move: the other takes all of it);
   robots that overlap a wall or a static obstacle are pushed out of it, all the way.
2. Proximity sensing of the new configuration.
3. Communication: every robot with communication enabled broadcasts the payload set before this
   step, and every robot receives.

Timing differs from Enki in one way: Enki applies a wheel target one step late, while here a target
set before `step(dt)` moves the robot during that same step (observe, act, advance, observe).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import NamedTuple

import numba
import numpy as np

from . import communication, contacts, geometry, proximity
from .arena import Arena, Obstacle
from .contacts import COLLISION_PASSES
from .kernels import KERNEL
from .robot import (
    BACK_SENSORS,
    COMM_RANGE_CM,
    HULL_BOUNDING_RADIUS_CM,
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
    WHEEL_DISTANCE_CM,
)
from .validation import check_finite, check_seed, shaped

__all__ = ["INTERACTION_RANGE_CM", "MAX_DT_S", "StepStats", "World", "check_dt"]

#: Robots whose centres are farther apart than this cannot see or hear each other: a sensor sits
#: within the bounding radius of its centre, and rays and messages reach 48 cm.
INTERACTION_RANGE_CM = max(RAY_LENGTH_CM, COMM_RANGE_CM) + 2 * HULL_BOUNDING_RADIUS_CM
#: Every sensor's rays and emitter slices lie within this angle of its axis.
RAY_SPREAD_RAD = float(np.abs(RAY_OFFSETS_RAD).max())
#: (cos, sin) of the half-angles of the culling cones: the rays and emitter slices, the receivers.
_CULL_CONES = np.array([[np.cos(h), np.sin(h)] for h in (RAY_SPREAD_RAD, RECEIVER_HALF_ANGLE_RAD)])
assert RAY_SPREAD_RAD <= geometry.CONE_HALF_ANGLE_RAD and RECEIVER_HALF_ANGLE_RAD <= geometry.CONE_HALF_ANGLE_RAD
_CULL_LENGTH_CM = max(RAY_LENGTH_CM, COMM_RANGE_CM)
#: Longest step (s): at 16.6 cm/s a longer one can carry a robot through another between two
#: collision checks.
MAX_DT_S = 0.5
#: Within one step the separation passes keep a list of the pairs that might come into contact,
#: those within `contacts.CONTACT_REACH_CM` plus twice this (cm), and rebuild it when a robot has
#: moved farther than this since.
_CONTACT_SKIN_CM = 1.0

#: No motor noise (N, 2) and no sensor noise (n,), for the kernels.
_NO_MOTOR_NOISE, _NO_SENSOR_NOISE = np.empty((0, 2)), np.empty(0)
#: In place of the robots of the last pass's contacts: every robot (the first pass).
_ALL_ROBOTS = np.empty(0, dtype=np.bool_)
#: A robot's rays reach obstacles whose bounding circle lies this close to its centre (cm).
_OBSTACLE_REACH_CM = RAY_LENGTH_CM + HULL_BOUNDING_RADIUS_CM


class StepStats(NamedTuple):
    """What the last `World.step` did: a public record for benchmarks and diagnostics.

    Attributes:
        collision_passes: separation passes of the collision phase (0 when nothing overlapped).
        motion_s, collisions_s, sensing_s: CPU seconds of the motion kernel, the collision phase
            and the sensing and communication, when the world was built with `profile=True`
            (0.0 otherwise: timing costs a few microseconds a step).
    """

    collision_passes: int = 0
    motion_s: float = 0.0
    collisions_s: float = 0.0
    sensing_s: float = 0.0


def check_dt(dt: object) -> float:
    """`dt` as a step length in seconds, in (0, MAX_DT_S], or a ValueError that says why not."""
    try:
        if isinstance(dt, (str, bytes, bool)):
            raise TypeError
        value = float(dt)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a number of seconds in (0, {MAX_DT_S}], got {dt!r}") from None
    if not 0 < value <= MAX_DT_S:
        advice = " (longer steps let robots pass through each other: split them)" if value > MAX_DT_S else ""
        raise ValueError(f"dt must be a number of seconds in (0, {MAX_DT_S}], got {value}{advice}")
    return value


def _is_array(value: object, shape: tuple[int, ...], dtype: type) -> bool:
    """Whether `value` is a C-contiguous numpy array of exactly this shape and dtype (the arrays
    the world made, unless a user rebound them)."""
    return (
        type(value) is np.ndarray and value.shape == shape and value.dtype == dtype and value.flags.c_contiguous
    )


@numba.njit(**KERNEL)
def _inputs_valid(targets: np.ndarray, tx: np.ndarray, led: np.ndarray) -> bool:
    """Whether the motor targets are finite, the payloads in 0 ... 2047 and the LED channels in [0, 1]."""
    for i in range(targets.shape[0]):
        for w in range(targets.shape[1]):
            if not np.isfinite(targets[i, w]):
                return False
    for v in tx:
        if v < 0 or v > MAX_PAYLOAD:
            return False
    for i in range(led.shape[0]):
        for c in range(led.shape[1]):
            if not 0 <= led[i, c] <= 1:
                return False
    return True


@numba.njit(**KERNEL)
def _motion(
    targets: np.ndarray, noise: np.ndarray, fixed: np.ndarray, positions: np.ndarray, angles: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wheel speeds (N, 2) from the targets, the motor noise U(-0.027, 0.027) (N, 2) (or nothing),
    the clamp and the fixed robots; and the poses after dt, positions (N, 2) and angles (N,).

    Each robot moves in a straight line at its velocity along its mid-step heading and turns at
    its angular velocity. The integration is pymunk's (`cpBodyUpdatePosition`: p + (v + v_bias) dt,
    a + (w + w_bias) dt, with bias velocities of 0 since nothing here makes any), operation by
    operation, so that the poses are those pymunk's step gave, bit for bit."""
    n = len(angles)
    speeds = np.empty((n, 2))
    new_positions, new_angles = np.empty((n, 2)), np.empty(n)
    for i in range(n):
        for w in range(2):
            x = targets[i, w] * (1 + noise[i, w]) if len(noise) else targets[i, w]
            speeds[i, w] = 0.0 if fixed[i] else min(max(x, -MAX_WHEEL_SPEED_CM_S), MAX_WHEEL_SPEED_CM_S)
        v = (speeds[i, 0] + speeds[i, 1]) / 2
        omega = (speeds[i, 1] - speeds[i, 0]) / WHEEL_DISTANCE_CM
        heading = angles[i] + omega * dt / 2
        vx, vy = v * np.cos(heading), v * np.sin(heading)
        new_positions[i, 0] = positions[i, 0] + (vx + 0.0) * dt
        new_positions[i, 1] = positions[i, 1] + (vy + 0.0) * dt
        new_angles[i] = angles[i] + (omega + 0.0) * dt
    return speeds, new_positions, new_angles


@numba.njit(**KERNEL)
def _same_poses_and_senders(
    positions: np.ndarray, angles: np.ndarray, enabled: np.ndarray, old_positions: np.ndarray,
    old_angles: np.ndarray, old_enabled: np.ndarray,
) -> bool:
    """Whether the poses and who transmits equal the old ones (as `np.array_equal` has it)."""
    n = len(angles)
    if len(old_angles) != n or len(positions) != n or len(old_positions) != n or len(enabled) != len(old_enabled):
        return False
    for i in range(n):
        if positions[i, 0] != old_positions[i, 0] or positions[i, 1] != old_positions[i, 1] or angles[i] != old_angles[i]:
            return False
    for i in range(len(enabled)):
        if enabled[i] != old_enabled[i]:
            return False
    return True


def _same_configuration(old: tuple, key: tuple) -> bool:
    """Whether `key` (positions, angles, comm_enabled, comm_angular_weights) equals `old`."""
    if old[3] != key[3]:
        return False
    if _is_array(key[2], (len(key[1]),), np.bool_) and key[2].shape == old[2].shape:
        return _same_poses_and_senders(key[0], key[1], key[2], old[0], old[1], old[2])
    # A rebound comm_enabled that is not yet a bool array (the next step converts it).
    return all(np.array_equal(a, b) for a, b in zip(old, key))


class World:
    """A 2-D world of Thymio II robots: physics, proximity sensing and infrared communication.

    Args:
        *size: the arena, as pyenki has it: nothing for an unbounded plane, `World(radius)` for a
            circular arena centred at the origin, `World(width, height)` for the rectangle with
            walls x = 0, x = width, y = 0, y = height (cm). Walls are seen by the proximity
            sensors and stop robots (docs/simulator.md#arenas-and-obstacles).
        seed: seeds the world's single random generator, from which all noise is drawn: None
            or an integer >= 0.
        sensor_noise: add N(0, 2.87) to every proximity and communication reading.
        motor_noise: multiply every wheel speed by 1 + U(-0.027, 0.027) each step.
        comm_angular_weights: use the angular weights that Enki's source intends
            (cos^18 at the emitter, cos^9 at the receiver) instead of the weights of 1 that the
            thesis's build of Enki had. Off by default, as in the reference data.
        obstacles: static obstacles (`arena.Rectangle`, `arena.Circle`, `arena.ConvexPolygon`),
            which `add_obstacle` adds to as well.
        profile: time the phases of each step into `stats` (CPU seconds).

    Array interface (one row per robot, in the order they were added): `positions` (N, 2) cm,
    `angles` (N,) rad, `motor_targets` (N, 2) cm/s (left, right; writable), `wheel_speeds`
    (N, 2) cm/s, `prox_values` (N, 7), `ray_distances` (N, 7, 5) cm, `comm_enabled` (N,) bool
    (writable), `comm_tx` (N,) int (writable), `led_top` (N, 3) in [0, 1] (writable), `fixed`
    (N,) bool (writable: fixed robots never move), `prox_comm` (N, 7), and the events of the last
    step as parallel arrays `comm_receiver`, `comm_sender`, `comm_payload` (E,) and
    `comm_intensities` (E, 7). The arrays are rebound at every step: read them from the world.
    `arena` holds the walls and obstacles, `stats` (a `StepStats`) what the last step did.
    """

    def __init__(
        self,
        *size: float,
        seed: int | None = None,
        sensor_noise: bool = True,
        motor_noise: bool = True,
        comm_angular_weights: bool = False,
        obstacles: Sequence[Obstacle] = (),
        profile: bool = False,
    ) -> None:
        self.rng = np.random.default_rng(check_seed(seed))
        walls = Arena.from_size(size)
        # All at once: adding them one by one rebuilds the arena each time (quadratic in their number).
        self.arena = Arena(walls.width, walls.height, walls.radius, tuple(obstacles))
        self._obstacle_shapes = contacts.ObstacleShapes(self.arena)
        self.profile = bool(profile)
        self.stats = StepStats()
        self.sensor_noise = bool(sensor_noise)
        self.motor_noise = bool(motor_noise)
        self.comm_angular_weights = bool(comm_angular_weights)
        self.time = 0.0
        self._hulls = contacts.Hulls()
        self._scratch = communication.Scratch()
        # How many pairs the last neighbour searches found, for the next ones (`neighbour_pairs`).
        self._neighbour_room = self._contact_room = 0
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

    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Add a static obstacle (`arena.Rectangle`, `arena.Circle` or `arena.ConvexPolygon`).

        It must lie inside the walls, and no robot's centre may lie inside it. Sensing is updated
        at once."""
        arena = self.arena.with_obstacle(obstacle)
        inside = arena.inside_obstacle(self.positions)
        if np.any(inside == len(arena.obstacles) - 1):
            robots = np.flatnonzero(inside == len(arena.obstacles) - 1)
            raise ValueError(f"obstacle {obstacle} would hold robot(s) {robots.tolist()}: robots may not start inside an obstacle")
        self.arena = arena
        self._obstacle_shapes = contacts.ObstacleShapes(arena)
        self._exact = None
        self._sense()

    def _check_placement(self, positions: np.ndarray, indices: np.ndarray) -> None:
        """A ValueError naming the robots (`indices`) whose centres (K, 2) lie outside the walls
        or inside an obstacle. A hull that only overlaps a wall or an obstacle is pushed out by
        the next step."""
        if not self.arena.has_contacts:
            return
        outside = np.flatnonzero(~self.arena.inside_walls(positions))
        if len(outside):
            raise ValueError(
                f"position of robot(s) {indices[outside].tolist()} must lie inside the arena "
                f"({self.arena.describe_walls()}), got {positions[outside].tolist()}"
            )
        inside = self.arena.inside_obstacle(positions)
        bad = np.flatnonzero(inside >= 0)
        if len(bad):
            raise ValueError(
                f"position of robot(s) {indices[bad].tolist()} lies inside obstacle(s) "
                f"{inside[bad].tolist()} ({self.arena.obstacles[inside[bad[0]]]}): robots may not start inside an obstacle"
            )

    def add_robots(
        self,
        positions: np.ndarray | Sequence,
        angles: np.ndarray | Sequence | float = 0.0,
        fixed: np.ndarray | Sequence | bool = False,
    ) -> np.ndarray:
        """Add robots at the given poses, positions (K, 2) in cm and angles (K,) in rad.

        `fixed` robots never move: their wheels are ignored and a robot that runs into one is
        pushed back the whole overlap, as by a wall (the passive ends of a row, docs/tasks.md#end-robots).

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
        angles = shaped("angles", angles, (k,)).copy()
        fixed = shaped("fixed", fixed, (k,), bool).copy()
        check_finite("position", positions)
        check_finite("angle", angles)
        first = self.n_robots
        self._check_placement(positions, np.arange(first, first + k))
        self._publish_poses(
            np.concatenate([self.positions, positions]), np.concatenate([self.angles, angles])
        )
        self.motor_targets = np.concatenate([self.motor_targets, np.zeros((k, 2))])
        self.wheel_speeds = np.concatenate([self.wheel_speeds, np.zeros((k, 2))])
        self.comm_enabled = np.concatenate([self.comm_enabled, np.zeros(k, dtype=bool)])
        self.comm_tx = np.concatenate([self.comm_tx, np.zeros(k, dtype=np.int64)])
        self.led_top = np.concatenate([self.led_top, np.zeros((k, 3))])
        self.fixed = np.concatenate([self.fixed, fixed])
        self._sense()
        return np.arange(first, first + k)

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
        pos = shaped("positions", positions, (len(idx), 2))
        check_finite("position", pos)
        self._check_placement(np.asarray(pos, dtype=float), idx)
        new_positions, new_angles = self.positions.copy(), self.angles.copy()
        new_positions[idx] = pos
        if angles is not None:
            ang = shaped("angles", angles, (len(idx),))
            check_finite("angle", ang)
            new_angles[idx] = ang
        self._publish_poses(new_positions, new_angles)
        self._sense()

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> None:
        """Advance the world by dt seconds: motion, collisions, proximity sensing, communication."""
        self._advance(check_dt(dt))

    def _advance(self, dt: float) -> None:
        """`step` of a checked dt."""
        self._validate_inputs()
        if self.profile:
            clock = time.process_time
            t0 = clock()
            self._move(dt)
            t1 = clock()
            passes = self._separate()
            t2 = clock()
            self._sense()
            self.stats = StepStats(passes, t1 - t0, t2 - t1, clock() - t2)
        else:
            self._move(dt)
            self.stats = StepStats(self._separate())
            self._sense()
        self.time += dt

    def _validate_inputs(self) -> None:
        """Check the writable arrays, which users may also rebind, before they are used."""
        n = self.n_robots
        if (
            _is_array(self.motor_targets, (n, 2), np.float64)
            and _is_array(self.comm_enabled, (n,), np.bool_)
            and _is_array(self.fixed, (n,), np.bool_)
            and _is_array(self.comm_tx, (n,), np.int64)
            and _is_array(self.led_top, (n, 3), np.float64)
            and _inputs_valid(self.motor_targets, self.comm_tx, self.led_top)
        ):
            return
        # Rebound or bad arrays: convert them, or say what is wrong.
        self.motor_targets = shaped("motor_targets", self.motor_targets, (n, 2), strict=True)
        check_finite("motor target", self.motor_targets)
        self.comm_enabled = shaped("comm_enabled", self.comm_enabled, (n,), bool, strict=True)
        self.fixed = shaped("fixed", self.fixed, (n,), bool, strict=True)
        tx = shaped("comm_tx", self.comm_tx, (n,), None, strict=True)
        bad = np.flatnonzero(~((tx >= 0) & (tx <= MAX_PAYLOAD) & (tx == np.round(tx))) | (tx.dtype == bool))
        if len(bad):
            raise ValueError(
                f"prox_comm_tx must be an integer in 0 ... {MAX_PAYLOAD}; robot(s) {bad.tolist()} have {tx[bad].tolist()}"
            )
        self.comm_tx = tx.astype(np.int64, copy=False)
        led = self.led_top = shaped("led_top", self.led_top, (n, 3), strict=True)
        bad = np.flatnonzero(~((led >= 0) & (led <= 1)).all(axis=1))
        if len(bad):
            raise ValueError(
                f"led_top channels must be in [0, 1]; robot(s) {bad.tolist()} have {led[bad].tolist()}"
            )

    def _move(self, dt: float) -> None:
        """Motion: wheel speeds and the poses after dt, before the collisions."""
        n = self.n_robots
        if n == 0:
            return
        noise = (
            self.rng.uniform(-MOTOR_NOISE_FRACTION, MOTOR_NOISE_FRACTION, (n, 2)) if self.motor_noise else _NO_MOTOR_NOISE
        )
        self.wheel_speeds, positions, angles = _motion(
            self.motor_targets, noise, self.fixed, self.positions, self.angles, dt
        )
        self._publish_poses(positions, angles)

    def _separate(self) -> int:
        """Push overlapping robots apart, and out of the walls and obstacles (`contacts.separate`),
        until none overlap, or for at most `COLLISION_PASSES` passes, with a neighbour list rebuilt
        whenever a robot has moved farther than `_CONTACT_SKIN_CM` since it was built. Returns the
        number of passes."""
        if self.n_robots == 0:
            return 0
        involved = _ALL_ROBOTS
        arena = self.arena
        passes = 0
        while passes < COLLISION_PASSES:
            positions = self.positions
            first, second = geometry.pairs_within(
                positions, contacts.CONTACT_REACH_CM + 2 * _CONTACT_SKIN_CM, self._contact_room
            )
            self._contact_room = len(first)
            positions, involved, done, settled = contacts.separate(
                first, second, involved, self.fixed, positions, self.angles, self._hulls.handles,
                _CONTACT_SKIN_CM, COLLISION_PASSES - passes, arena.walls_kind, arena.walls, arena.bounds,
                self._obstacle_shapes.handles,
            )
            passes += done
            self._publish_poses(positions, self.angles)
            if settled:
                break
        return passes

    def _publish_poses(self, positions: np.ndarray, angles: np.ndarray) -> None:
        # Read-only: a pose written in place would not be sensed; `set_poses` teleports.
        positions.flags.writeable = False
        angles.flags.writeable = False
        self.positions, self.angles = positions, angles

    # ------------------------------------------------------------------ sensing
    def sensor_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 7, 2) and axis directions (N, 7) of every robot's sensors."""
        _, _, points, _ = geometry.sensor_frames(self.positions, self.angles)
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
        if cached is None or not _same_configuration(cached[0], key):
            # The poses are published read-only and replaced, never written: kept as they are.
            cached = self._exact = ((key[0], key[1], np.copy(key[2]), key[3]), *self._sense_exactly())
        _, self.ray_distances, prox, receiver, sender, intensities, n_nonzero = cached
        # A zero reading plus noise stays far below both cut-offs (1000 and 1400) and reads 0
        # again, so noise is drawn for the non-zero readings only: the cost changes, not the
        # distribution.
        noise = self.rng.normal(0.0, SENSOR_NOISE_SD, n_nonzero) if self.sensor_noise else _NO_SENSOR_NOISE
        self.prox_values, used = proximity.noisy_readings(prox, noise)
        self.comm_intensities, self.prox_comm = communication.noisy_events(
            intensities, receiver, self.n_robots, noise[used:]
        )
        self.comm_receiver, self.comm_sender = receiver, sender
        self.comm_payload = self.comm_tx[sender]

    def _sense_exactly(self) -> tuple:
        """Noise-free ray distances, proximity readings and communication events (sorted by
        receiver, then sender) of the current configuration, and the number of their non-zero
        readings."""
        positions = self.positions
        cos, sin, points, axes = geometry.sensor_frames(positions, self.angles)
        # Room for as many pairs as last time: robots move little from one step to the next.
        owner, target = geometry.neighbour_pairs(positions, INTERACTION_RANGE_CM, self._neighbour_room)
        self._neighbour_room = len(owner) // 2
        # Conservative culls: which sensors of each robot may see (rays, emitter slices) and hear
        # (receiver sectors) each of its neighbours.
        sees, hears = geometry.cone_culls(
            positions, cos, sin, owner, target, _CULL_CONES, _CULL_LENGTH_CM
        )
        ray_distances = geometry.ray_distances(points, axes, positions, cos, sin, owner, target, sees, RAY_LENGTH_CM)
        arena = self.arena
        if arena.is_seen:
            ray_distances = geometry.arena_ray_distances(
                points, axes, positions, ray_distances, arena.walls_kind, arena.walls, arena.bounds, arena.is_circle,
                arena.visible, arena.start, arena.normals, arena.offsets, RAY_LENGTH_CM, _OBSTACLE_REACH_CM,
            )
        prox = proximity.proximity_response(ray_distances)
        receiver, sender, intensities = communication.transmit(
            positions, points, axes, ray_distances, owner, target, sees, hears, self.comm_enabled, self.comm_angular_weights,
            self._scratch,
        )
        exact = ray_distances, prox, receiver, sender, intensities
        for array in exact:
            array.flags.writeable = False  # shared with later steps while nothing moves
        return (*exact, np.count_nonzero(prox) + np.count_nonzero(intensities))

    def _clear_events(self) -> None:
        self.comm_receiver = np.empty(0, dtype=np.intp)
        self.comm_sender = np.empty(0, dtype=np.intp)
        self.comm_payload = np.empty(0, dtype=np.int64)
        self.comm_intensities = np.empty((0, N_SENSORS))
        self.prox_comm = np.zeros((self.n_robots, N_SENSORS))

    def received_messages(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot, the payload from the neighbour behind and from the neighbour in front, (N,) each.

        An event with a non-zero intensity on a back sensor (5 or 6) comes from behind; any other
        event from the front. Where several events qualify, the strongest (largest summed
        intensity) wins. 0 where nothing arrived.
        """
        return communication.behind_and_front(
            self.comm_receiver, self.comm_payload, self.comm_intensities, self.n_robots, BACK_SENSORS
        )
