"""Task "distribute": the inner robots spread out until the row is equally spaced.

One file: the task's tables and rules (`Distribute`, whose docstring is the env's reference) and,
beside them, its controllers, as a VMAS scenario keeps its heuristic: the omniscient expert, which
reads the state, and the hand-written proportional controller, which reads only each robot's own
sensing. Each is a vectorised function over arrays of robots, usable without any env:

* `omniscient_distribute_speed(positions, angles, goals)`
* `manual_distribute_speed(prox_values, prox_comm, sensing)`
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..sim import World
from ..sim.robot import BACK_SENSORS, HULL_CM, MAX_WHEEL_SPEED_CM_S, N_SENSORS, RAY_LENGTH_CM, SENSOR_POS_CM
from .arguments import check_choice
from .core import MESSAGE_FIELD, ROW_OBSERVATION, RowsCore
from .rows import ROW_SPACING_CM
from .task import ActionField, Controller, Task

#: An inner robot closer than this to its goal has reached it (strictly).
GOAL_TOLERANCE_CM = 0.1
#: Gain of the omniscient controller: full speed until the goal is closer than 1.66 cm.
OMNISCIENT_GAIN = 10.0
#: Gain of the manual proportional controller.
MANUAL_GAIN = 5.0
FRONT_SENSOR = 2
FRONT_SENSORS = [i for i in range(N_SENSORS) if i not in BACK_SENSORS]
Sensing = Literal["prox_values", "prox_comm", "all_sensors"]
SENSINGS = ("all_sensors", "prox_values", "prox_comm")
#: The simulated response tables cover the free gaps 0 ... 47 cm, up to the sensors' reach (48 cm).
RESPONSE_GAPS_CM = int(RAY_LENGTH_CM)
REWARDS = ("progress", "distance")
SPEED_FIELD = ActionField("speed", -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S, False, "cm/s")


# ---------------------------------------------------------------------------------------- controllers
def omniscient_distribute_speed(positions: np.ndarray, angles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Speed (K,) cm/s: 10 times the signed distance to the goal along the heading, clipped to ±16.6.

    Args:
        positions: (K, 2) cm; angles: (K,) rad; goals: (K,) goal x in cm (the goals lie on y = 0).
    """
    positions, angles, goals = (np.asarray(a, dtype=np.float64) for a in (positions, angles, goals))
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
        front_distance, back_distance: (RESPONSE_GAPS_CM,) cm, for the front sensor and the rear sensors.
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
    gaps = np.arange(RESPONSE_GAPS_CM, dtype=float)
    rows = []
    for g in gaps:
        world = World(seed=0, sensor_noise=False, motor_noise=False)
        x = np.array([0.0, ROW_SPACING_CM + g, 2 * (ROW_SPACING_CM + g)])
        world.add_robots(np.column_stack([x, np.zeros(len(x))]), np.zeros(len(x)))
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
        prox_values, prox_comm: (K, N_SENSORS) readings.
        sensing: which readings to use: "prox_values", "prox_comm" or "all_sensors" (both, the
            communication intensities where the proximity sensors read 0).
    """
    check_choice("sensing", sensing, SENSINGS)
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


def _omniscient(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    speed = omniscient_distribute_speed(inputs["position"], inputs["angle"], inputs["goal"])
    return {"speed": speed, "message": np.zeros(len(speed), dtype=np.int64)}


def _manual(inputs: Mapping[str, np.ndarray], sensing: Sensing) -> dict[str, np.ndarray]:
    speed = manual_distribute_speed(inputs["prox_values"], inputs["prox_comm"], sensing)
    return {"speed": speed, "message": np.zeros(len(speed), dtype=np.int64)}


# ---------------------------------------------------------------------------------------- the task
class Distribute(Task):
    """N Thymio II robots in a row; the N-2 inner ones move forward or backward until all N are
    equally spaced between the two passive ends.

    ## Agents
    ``thymio_1`` ... ``thymio_{N-2}``, the inner robots by their index in the row (index 0 stands at
    x = 0). `possible_agents` covers the largest N of the `n_robots` range.

    ## Action space (per agent)
    ``Dict``:

    | key       | space                                   | unit   | meaning                                      |
    |-----------|-----------------------------------------|--------|----------------------------------------------|
    | `speed`   | `Box(-16.6, 16.6, (1,), float32)`       | cm/s   | target of both wheels (the robot drives straight) |
    | `message` | `Discrete(2048)`                        | payload| broadcast in this step, received after it     |

    A speed outside ±16.6 (or NaN) is an error; with ``clip_actions=True`` it is clipped to ±16.6
    (NaN stays an error). The simulator multiplies each wheel by 1 + U(-0.027, 0.027) (motor noise)
    and clamps to ±16.6.
    With ``flat_action=True``: ``Box([-16.6, 0], [16.6, 2047], (2,), float32)`` = (speed, message),
    the message rounded to the nearest integer.

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(16,)`` in this order):

    | key           | shape | dtype   | bounds      | meaning                                           |
    |---------------|-------|---------|-------------|---------------------------------------------------|
    | `prox_values` | (7,)  | float32 | 0 ... 4505  | proximity readings, 0 or >= 1000                  |
    | `prox_comm`   | (7,)  | float32 | 0 ... 4600  | max communication intensity per sensor            |
    | `messages`    | (2,)  | float32 | 0 ... 2047  | raw payloads received from behind and from the front, 0 if none |

    The observation after a step pairs the sensing of the new configuration with the messages sent
    during that step. At reset every robot has broadcast once (ends `end_message`,
    inner robots 0).

    ## Rewards
    ``reward="progress"`` (default): the decrease of the agent's distance to its goal in this step,
    |x(t-1) - goal| - |x(t) - goal| (cm); an episode's sum is the initial minus the final distance.
    ``reward="distance"``: minus the distance to the goal after the step, -|x(t) - goal| (cm).

    | reward       | range per agent and step                                                      |
    |--------------|-------------------------------------------------------------------------------|
    | `"progress"` | within ±1.66 cm when the robot drives freely (16.6 cm/s · 0.1 s); a robot pushed by a neighbour or stopped by an end can gain or lose more, up to the row's length |
    | `"distance"` | -(row length) ... 0 cm                                                        |

    ## Starting state
    The row: N-1 free gaps drawn from U(0, 2 avg_gap) and rescaled to mean exactly
    avg_gap, robot i+1 at x_i + 11.0 + gap_i, robot 0 at x = 0, all headings 0. Goals are equally
    spaced between the ends, which start on theirs. ``reset(options={"positions": ...})`` or
    ``{"gaps": ...}`` gives the row explicitly. Seeding: run r's row depends only on (seed, r);
    ``reset(seed=s)`` draws run 0, the unseeded resets after it runs 1, 2, ...

    ## Episode end
    Termination (all agents at once) when every inner robot is within 0.1 cm of its goal
    (``terminate_when_solved``, default True: with the "progress" reward nothing is left to gain,
    with "distance" nothing to lose); truncation after `max_cycles` steps (default 40, i.e.
    4 s; the thesis recorded at most 38). Agents leave `agents` when the episode ends.

    ## End robots
    They never move and broadcast `end_message`: they are fixed in the simulator, so an
    inner robot that drives into an end is stopped by it as by a wall.

    ## Infos (per agent)
    ``index``, ``position`` (x, cm), ``goal`` (x, cm), ``distance_to_goal`` (cm), ``goal_colour``
    (1 blue / 0 red), ``colour`` (always -1 here), ``messages_raw`` (behind, front payloads).

    ## Controllers
    ``"omniscient"`` (reads the poses and goals; `omniscient_distribute_speed`) and ``"manual"``
    (reads its own sensing, option ``sensing``; `manual_distribute_speed`), message 0.

    ## Arguments
    Those of `EnvConfig`, and ``reward`` ("progress" or "distance").

    ## Version history
    * v1: one task core for this env and the batched `make_vec_env`. The row of an episode comes
      from (seed, run): ``reset(seed=s)`` draws run 0 of s and the unseeded resets after it runs
      1, 2, ..., so a seed gives other rows and noise than in v0, which drew both from one
      generator. New ``clip_actions``. A string, a bool, or an array of more than one number is no
      longer taken as a number in an action. ``thymio/distribute-v0`` is an error that says so.
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    name = "distribute"
    version = 1
    action_fields = (SPEED_FIELD, MESSAGE_FIELD)
    observation_fields = ROW_OBSERVATION
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_omniscient, ("position", "angle", "goal"), doc="the signed distance to the goal times 10"),
        "manual": Controller(_manual, ("prox_values", "prox_comm"), {"sensing": SENSINGS}, doc="the proportional controller"),
    }
    terminate_when_solved = True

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
