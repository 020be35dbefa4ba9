"""Task "distribute": the inner robots spread out until the row is equally spaced.

Its rules for the batched core (`DistributeRules`: actions, rewards, success) and, beside them, its
controllers, as a VMAS scenario keeps its heuristic: the omniscient expert, which reads the state,
and the hand-written proportional controller, which reads only each robot's own sensing. The env
docs are in docs/distribute.md.

Each controller has a vectorised function over arrays of robots, usable without any env:

* `omniscient_distribute_speed(positions, angles, goals)`
* `manual_distribute_speed(prox_values, prox_comm, sensing)`
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..sim import World
from ..sim.robot import BACK_SENSORS, HULL_CM, MAX_WHEEL_SPEED_CM_S, SENSOR_POS_CM
from .arguments import check_choice
from .core import MESSAGE_FIELD, ActionField, RowsCore, TaskRules, row_env
from .rows import ROW_SPACING_CM

#: An inner robot closer than this to its goal has reached it (strictly).
GOAL_TOLERANCE_CM = 0.1
#: Gain of the omniscient controller: full speed until the goal is closer than 1.66 cm.
OMNISCIENT_GAIN = 10.0
#: Gain of the manual proportional controller.
MANUAL_GAIN = 5.0
FRONT_SENSOR = 2
FRONT_SENSORS = [0, 1, 2, 3, 4]
Sensing = Literal["prox_values", "prox_comm", "all_sensors"]
REWARDS = ("progress", "distance")
SPEED_FIELD = ActionField("speed", -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S, False, "cm/s")


class DistributeRules(TaskRules):
    """Actions (speed cm/s, message), per-agent rewards and the success test of task "distribute".

    Args:
        reward: "progress", the decrease of the agent's distance to its goal in the step,
            |x(t-1) - goal| - |x(t) - goal| cm, within ±1.66 · (1 + 0.027) cm a step (a pushed robot
            can move farther); or "distance", -|x(t) - goal| cm, in (-(row length), 0].
    """

    name = "distribute"
    ACTION_FIELDS = (SPEED_FIELD, MESSAGE_FIELD)

    def __init__(self, reward: Literal["progress", "distance"] = "progress") -> None:
        self.reward = check_choice("reward", reward, REWARDS)

    def apply(self, core: RowsCore, values: np.ndarray) -> None:
        w = core.world
        # Both wheels get the same target: the robots stay on the x-axis.
        w.motor_targets[core.agent_robots] = values[:, :1]
        w.comm_tx[core.agent_robots] = values[:, 1].astype(np.int64)

    def rewards(self, core: RowsCore, before: np.ndarray) -> np.ndarray:
        gained = before - core.distances if self.reward == "progress" else -core.distances
        return np.where(core.inner, gained, 0.0)

    def solved(self, core: RowsCore) -> np.ndarray:
        return ~np.any(core.inner & (core.distances >= GOAL_TOLERANCE_CM), axis=1)


# ---------------------------------------------------------------------------------------- controllers
def omniscient_distribute_speed(positions: np.ndarray, angles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Speed (K,) cm/s: 10 times the signed distance to the goal along the heading, clipped to ±16.6.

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
#: The manual controller's correction (docs/distribute.md, Controllers) 7.95 - 7.4115: the front sensor's x minus the x of the front hull where the
#: rear sensors of the robot behind look at it. (It leaves the equilibrium 0.05 cm off equal gaps,
#: the 0.05 between the rear sensors and the flat back; the thesis had it so.)
BACK_CORRECTION_CM = SENSOR_POS_CM[FRONT_SENSOR, 0] - _front_hull_x(SENSOR_POS_CM[BACK_SENSORS[0], 1])


@dataclass(frozen=True)
class ResponseTables:
    """Noise-free readings of the middle of three robots at free gaps 0 ... 47 cm on both sides
    (docs/distribute.md, Controllers), keyed by the distance from the sensor to the hull it sees.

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

    The communication intensity is inverted with its own table (the thesis's code used the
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
    """Speed (K,) cm/s of the proportional controller (docs/distribute.md, Controllers), from local sensing only.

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
    """The expert of task "distribute": reads the true poses and goals from the state. Message 0."""

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = row_env(env)
        s = base.state_dict()
        inner = base.inner
        speed = omniscient_distribute_speed(s["positions"][inner], s["angles"][inner], s["goals"][inner])
        return base.make_actions(speed=speed, message=np.zeros(len(inner), dtype=np.int64))


class ManualDistribute:
    """The hand-written proportional controller of task "distribute", from each robot's own sensing
    only. Message 0.

    Args:
        sensing: "prox_values", "prox_comm" or "all_sensors" (default).
    """

    def __init__(self, sensing: Sensing = "all_sensors") -> None:
        self.sensing = check_choice("sensing", sensing, ("prox_values", "prox_comm", "all_sensors"))

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = row_env(env)
        obs = base.observation_arrays(observations)
        speed = manual_distribute_speed(obs["prox_values"], obs["prox_comm"], self.sensing)
        return base.make_actions(speed=speed, message=np.zeros(len(speed), dtype=np.int64))
