"""The expert and hand-written controllers of both tasks (SPEC 4).

Each controller is a plain policy, ``policy(observations, env) -> actions`` with one action per
agent of ``env.agents``, in the env's action format (Dict or flat). The omniscient ones read the
global state (``env.unwrapped.state_dict()``); the manual ones only what each robot senses, plus N
for the counting protocol, as in the thesis. Behind each policy is a vectorised function over
arrays of robots, so that other code can use the controllers without the PettingZoo loop:

* `omniscient_distribute_speed(positions, angles, goals)` (SPEC 4.1)
* `manual_distribute_speed(prox_values, prox_comm, sensing)` (SPEC 4.3)
* `counting_protocol(behind, front, n_robots)` (SPEC 4.4)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .row import BLUE, RED, ROW_SPACING_CM, ThymioRowEnv
from .sim import World
from .sim.robot import BACK_SENSORS, HULL_CM, MAX_WHEEL_SPEED_CM_S, SENSOR_POS_CM

#: Gain of the omniscient controller (SPEC 4.1): full speed until the goal is closer than 1.66 cm.
OMNISCIENT_GAIN = 10.0
#: Gain of the manual proportional controller (SPEC 4.3).
MANUAL_GAIN = 5.0
FRONT_SENSOR = 2
FRONT_SENSORS = [0, 1, 2, 3, 4]
Sensing = Literal["prox_values", "prox_comm", "all_sensors"]


def _unwrapped(env: Any) -> ThymioRowEnv:
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, ThymioRowEnv):
        raise ValueError(f"env must be a thymio_swarm_env task (or a wrapper of one), got {type(base).__name__}")  # noqa: TRY004
    return base


# ---------------------------------------------------------------------------------------- distribute
def omniscient_distribute_speed(positions: np.ndarray, angles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Speed (K,) cm/s: 10 times the signed distance to the goal along the heading, clipped (SPEC 4.1).

    Args:
        positions: (K, 2) cm; angles: (K,) rad; goals: (K,) goal x in cm (the goals lie on y = 0).
    """
    heading = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    to_goal = np.stack([goals, np.zeros_like(goals)], axis=-1) - positions
    signed = np.einsum("...i,...i->...", to_goal, heading)
    return np.clip(OMNISCIENT_GAIN * signed, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S)


def _front_hull_x(y: float) -> float:
    """x of the front arc of the hull at lateral offset y (cm): where the rear sensors of the robot in
    front look at it."""
    front = HULL_CM[HULL_CM[:, 0] > 0]
    order = np.argsort(front[:, 1])
    return float(np.interp(y, front[order, 1], front[order, 0]))


#: Distance from the front sensor to the back of the robot in front, minus the free gap (cm).
FRONT_SENSOR_OFFSET_CM = ROW_SPACING_CM + HULL_CM[:, 0].min() - SENSOR_POS_CM[FRONT_SENSOR, 0]
#: Distance from a rear sensor to the front hull of the robot behind, minus the free gap (cm).
BACK_SENSOR_OFFSET_CM = ROW_SPACING_CM + SENSOR_POS_CM[BACK_SENSORS[0], 0] - _front_hull_x(SENSOR_POS_CM[BACK_SENSORS[0], 1])
#: SPEC 4.3's correction 7.95 - 7.4115: the front sensor's x minus the x of the front hull where the
#: rear sensors of the robot behind look at it. (It leaves the equilibrium 0.05 cm off equal gaps,
#: the 0.05 between the rear sensors and the flat back; the thesis had it so.)
BACK_CORRECTION_CM = SENSOR_POS_CM[FRONT_SENSOR, 0] - _front_hull_x(SENSOR_POS_CM[BACK_SENSORS[0], 1])


@dataclass(frozen=True)
class ResponseTables:
    """Noise-free readings of the middle of three robots at free gaps 0 ... 47 cm on both sides
    (SPEC 4.3), keyed by the distance from the sensor to the hull it sees.

    Attributes:
        front_distance, back_distance: (48,) cm, for the front sensor and the rear sensors.
        prox_front, prox_back: proximity readings of sensor 2 and the mean of sensors 5 and 6.
        comm_front, comm_back: communication intensities of the same sensors.
    """

    front_distance: np.ndarray
    back_distance: np.ndarray
    prox_front: np.ndarray
    prox_back: np.ndarray
    comm_front: np.ndarray
    comm_back: np.ndarray

    @staticmethod
    def invert(reading: np.ndarray, table: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """Distance (cm) for each reading by linear interpolation of the response curve; NaN for a
        reading of 0 (nothing sensed). Readings above the curve's largest give its nearest distance.

        Only the entries that read something count (the front sensor does not hear the robot in
        front below a gap of about 6 cm). Where the curve rises again (a second emitter slice
        starts to count), the nearer branch wins: the curve is made non-increasing.
        """
        seen = table > 0
        curve = np.minimum.accumulate(table[seen])
        # np.interp wants increasing x: read the curve from far to near.
        d = np.interp(reading, curve[::-1], distance[seen][::-1])
        return np.where(reading > 0, d, np.nan)

    @staticmethod
    def reach(table: np.ndarray, distance: np.ndarray) -> tuple[float, float]:
        """The nearest and the farthest distance (cm) at which `table` reads something."""
        seen = np.flatnonzero(table > 0)
        return float(distance[seen[0]]), float(distance[seen[-1]])


@functools.cache
def response_tables() -> ResponseTables:
    """The lookup tables of the manual controller, simulated once with noise off and cached.

    As the thesis did: three robots with equal free gaps g = 0 ... 47 cm, all broadcasting; the
    middle robot's front sensor sees the robot in front, its rear sensors the robot behind.
    """
    gaps = np.arange(48, dtype=float)
    rows = []
    for g in gaps:
        world = World(seed=0, sensor_noise=False, motor_noise=False)
        x = np.array([0.0, ROW_SPACING_CM + g, 2 * (ROW_SPACING_CM + g)])
        world.add_robots(np.column_stack([x, np.zeros(3)]), np.zeros(3))
        world.comm_enabled[:] = True
        world.sense()
        back = list(BACK_SENSORS)
        rows.append(
            (
                world.prox_values[1, FRONT_SENSOR],
                world.prox_values[1, back].mean(),
                world.prox_comm[1, FRONT_SENSOR],
                world.prox_comm[1, back].mean(),
            )
        )
    prox_front, prox_back, comm_front, comm_back = np.array(rows).T
    return ResponseTables(
        gaps + FRONT_SENSOR_OFFSET_CM, gaps + BACK_SENSOR_OFFSET_CM, prox_front, prox_back, comm_front, comm_back
    )


def _estimate(
    prox: np.ndarray, comm: np.ndarray, prox_table: np.ndarray, comm_table: np.ndarray, distance: np.ndarray, sensing: Sensing
) -> np.ndarray:
    """Distance (cm) from a proximity and a communication reading, NaN where nothing is sensed.

    The communication intensity is inverted with its own table (SPEC 6: the original code used the
    proximity table for it); with all_sensors it fills in where the proximity sensor reads 0.
    """
    tables = response_tables()
    from_prox = tables.invert(prox, prox_table, distance)
    from_comm = tables.invert(comm, comm_table, distance)
    if sensing == "prox_values":
        return from_prox
    if sensing == "prox_comm":
        return from_comm
    return np.where(np.isnan(from_prox), from_comm, from_prox)


def manual_distribute_speed(prox_values: np.ndarray, prox_comm: np.ndarray, sensing: Sensing = "all_sensors") -> np.ndarray:
    """Speed (K,) cm/s of the proportional controller of SPEC 4.3, from local sensing only.

    ``speed = clip(5 e, ±16.6)`` with ``e = d_front - (d_back - 0.5385)``, d_front estimated from
    sensor 2 and d_back from the mean of sensors 5 and 6 by inverting the simulated response
    curves. A side that senses nothing counts as the farthest distance its curve reaches (it is at
    least that far), except in front when another front sensor senses something: sensor 2 does not
    hear a robot less than about 6 cm in front (its emitting rear sensors are 2.95 cm off the axis),
    so the robot is then nearer than the near end of the curve and counts as that near. A robot that
    senses nothing at all does not move.

    Args:
        prox_values, prox_comm: (K, 7) readings.
        sensing: which readings to use: "prox_values", "prox_comm" or "all_sensors" (both, the
            communication intensities where the proximity sensors read 0).
    """
    if sensing not in ("prox_values", "prox_comm", "all_sensors"):
        raise ValueError(f"sensing must be 'prox_values', 'prox_comm' or 'all_sensors', got {sensing!r}")
    t = response_tables()
    back = list(BACK_SENSORS)
    d_front = _estimate(prox_values[:, FRONT_SENSOR], prox_comm[:, FRONT_SENSOR], t.prox_front, t.comm_front, t.front_distance, sensing)
    d_back = _estimate(prox_values[:, back].mean(axis=1), prox_comm[:, back].mean(axis=1), t.prox_back, t.comm_back, t.back_distance, sensing)
    # The reach of the readings in use (with all_sensors, communication reaches farther).
    front_table, back_table = (t.prox_front, t.prox_back) if sensing == "prox_values" else (t.comm_front, t.comm_back)
    front_near, front_far = t.reach(front_table, t.front_distance)
    _, back_far = t.reach(back_table, t.back_distance)
    readings = {"prox_values": prox_values, "prox_comm": prox_comm, "all_sensors": np.maximum(prox_values, prox_comm)}[sensing]
    front_heard = (readings[:, FRONT_SENSORS] > 0).any(axis=1)
    nothing = np.isnan(d_front) & np.isnan(d_back) & ~front_heard
    d_front = np.where(np.isnan(d_front), np.where(front_heard, front_near, front_far), d_front)
    e = d_front - (np.nan_to_num(d_back, nan=back_far) - BACK_CORRECTION_CM)
    return np.where(nothing, 0.0, np.clip(MANUAL_GAIN * e, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S))


class OmniscientDistribute:
    """The expert of task "distribute" (SPEC 4.1): reads the true poses and goals from the state.

    Message 0, as in the thesis.
    """

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = _unwrapped(env)
        s = base.state_dict()
        inner = base.inner
        speed = omniscient_distribute_speed(s["positions"][inner], s["angles"][inner], s["goals"][inner])
        return base.make_actions(speed=speed, message=np.zeros(len(inner), dtype=np.int64))


class ManualDistribute:
    """The hand-written proportional controller of task "distribute" (SPEC 4.3), from each robot's
    own sensing only. Message 0.

    Args:
        sensing: "prox_values", "prox_comm" or "all_sensors" (default).
    """

    def __init__(self, sensing: Sensing = "all_sensors") -> None:
        if sensing not in ("prox_values", "prox_comm", "all_sensors"):
            raise ValueError(f"sensing must be 'prox_values', 'prox_comm' or 'all_sensors', got {sensing!r}")
        self.sensing = sensing

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = _unwrapped(env)
        obs = base.observation_arrays(observations)
        speed = manual_distribute_speed(obs["prox_values"], obs["prox_comm"], self.sensing)
        return base.make_actions(speed=speed, message=np.zeros(len(speed), dtype=np.int64))


# ---------------------------------------------------------------------------------------- colour
def counting_protocol(behind: np.ndarray, front: np.ndarray, n_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour and message (K,) of each robot from the payloads it received (SPEC 4.4).

    A message is the sender's hop count from its nearer end plus one: the ends send 1, and 0 means
    "not informed yet". A robot that has heard a neighbour knows its own index: a message m from
    behind comes from index m - 1, so the robot is at index m; a message m from the front makes
    it index N - 1 - m. The smaller message wins: it comes from the nearer end, whose count has
    reached the robot first and is right. (Equal messages only reach the middle robot of an odd
    row, which counts from behind.) Then the robot is blue iff its index is below ceil(N/2) (the
    goal-colour rule of SPEC 3.1) and sends min(index, N-1-index) + 1. This converges in
    floor((N-1)/2) steps when every robot hears both neighbours.

    Args:
        behind, front: (K,) payloads received from behind and from the front, 0 if none.
        n_robots: N, ends included; the one thing about the row that every robot knows.

    Returns:
        (colours, messages): colour 1 blue / 0 red; an uninformed robot shows red (the action space
        has no "off") and sends 0.
    """
    behind = np.asarray(behind, dtype=np.int64)
    front = np.asarray(front, dtype=np.int64)
    use_behind = (behind > 0) & ((front == 0) | (behind <= front))
    informed = (behind > 0) | (front > 0)
    index = np.where(use_behind, behind, n_robots - 1 - front)
    colours = np.where(informed & (index < -(-n_robots // 2)), BLUE, RED)
    messages = np.where(informed, np.minimum(index, n_robots - 1 - index) + 1, 0)
    return colours, messages


class OmniscientColour:
    """The expert of task "colour" (SPEC 4.2): every robot shows its goal colour from the first step.
    Message 0."""

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = _unwrapped(env)
        s = base.state_dict()
        inner = base.inner
        return base.make_actions(colour=s["goal_colours"][inner], message=np.zeros(len(inner), dtype=np.int64))


class ManualColour:
    """The counting protocol of task "colour" (SPEC 4.4), from the received messages and N only.

    The env's ends must broadcast 1 (``end_message=1``), distinct from "not informed" (0).
    """

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = _unwrapped(env)
        if base.end_message != 1:
            raise ValueError(f"ManualColour needs an env with end_message=1 (the ends start the count), got {base.end_message}")
        messages = base.observation_arrays(observations)["messages"]
        colours, sent = counting_protocol(messages[:, 0], messages[:, 1], base.n_robots)
        return base.make_actions(colour=colours, message=sent)
