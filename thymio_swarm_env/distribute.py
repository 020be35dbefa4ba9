"""Task "distribute": the inner robots spread out until the row is equally spaced (SPEC 1, 3, 4.1, 4.3)."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from .row import MESSAGE_FIELD, ActionField, ThymioRowEnv
from .sim.robot import MAX_WHEEL_SPEED_CM_S

#: An inner robot closer than this to its goal has reached it (SPEC 3.4).
GOAL_TOLERANCE_CM = 0.1


class DistributeEnv(ThymioRowEnv):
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

    The simulator multiplies each wheel by 1 + U(-0.027, 0.027) (motor noise) and clamps to ±16.6.
    With ``flat_action=True``: ``Box([-16.6, 0], [16.6, 2047], (2,), float32)`` = (speed, message),
    the message rounded to the nearest integer.

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(16,)`` in this order):

    | key           | shape | dtype   | bounds      | meaning                                           |
    |---------------|-------|---------|-------------|---------------------------------------------------|
    | `prox_values` | (7,)  | float32 | 0 ... 4505  | proximity readings, 0 or >= 1000 (SPEC 2.4)      |
    | `prox_comm`   | (7,)  | float32 | 0 ... 4600  | max communication intensity per sensor (SPEC 2.5) |
    | `messages`    | (2,)  | float32 | 0 ... 2047  | raw payloads received from behind and from the front, 0 if none |

    The observation after a step pairs the sensing of the new configuration with the messages sent
    during that step (SPEC 2.7). At reset every robot has broadcast once (ends `end_message`,
    inner robots 0).

    ## Rewards
    ``reward="progress"`` (default): the decrease of the agent's distance to its goal in this step,
    |x(t-1) - goal| - |x(t) - goal| (cm); an episode's sum is the initial minus the final distance.
    ``reward="distance"``: minus the distance to the goal after the step, -|x(t) - goal| (cm).

    ## Starting state
    The row of SPEC 3.1: N-1 free gaps drawn from U(0, 2 avg_gap) and rescaled to mean exactly
    avg_gap, robot i+1 at x_i + 11.0 + gap_i, robot 0 at x = 0, all headings 0. Goals are equally
    spaced between the ends, which start on theirs. ``reset(options={"positions": ...})`` or
    ``{"gaps": ...}`` gives the row explicitly.

    ## Episode end
    Termination (all agents at once) when every inner robot is within 0.1 cm of its goal
    (``terminate_when_solved``, SPEC 3.4); truncation after `max_cycles` steps (default 40, i.e.
    4 s; the thesis recorded at most 38). Agents leave `agents` when the episode ends.

    ## End robots
    They never move and broadcast `end_message` (SPEC 3.2): they are fixed in the simulator, so an
    inner robot that drives into an end is stopped by it as by a wall.

    ## Infos (per agent)
    ``index``, ``position`` (x, cm), ``goal`` (x, cm), ``distance_to_goal`` (cm), ``goal_colour``
    (1 blue / 0 red), ``colour`` (always -1 here), ``messages_raw`` (behind, front payloads).

    ## Arguments
    See `ThymioRowEnv`; in addition ``reward`` ("progress" or "distance").

    ## Version history
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    metadata: ClassVar[dict[str, Any]] = {**ThymioRowEnv.metadata, "name": "thymio_distribute_v0"}
    ACTION_FIELDS = (ActionField("speed", -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S, False, "cm/s"), MESSAGE_FIELD)

    def __init__(self, *args, reward: Literal["progress", "distance"] = "progress", **kwargs) -> None:
        if reward not in ("progress", "distance"):
            raise ValueError(f"reward must be 'progress' or 'distance', got {reward!r}")
        self.reward = reward
        super().__init__(*args, **kwargs)

    def _apply_actions(self, values: np.ndarray) -> None:
        inner = self.inner
        # Both wheels get the same target: the robots stay on the x-axis.
        self.world.motor_targets[inner] = values[:, :1]
        self.world.comm_tx[inner] = values[:, 1].astype(np.int64)

    def _rewards(self, distances: np.ndarray) -> np.ndarray:
        inner = self.inner
        if self.reward == "progress":
            return self._distances[inner] - distances[inner]
        return -distances[inner]

    def _solved(self) -> bool:
        # Strictly below, as imitation's batched env counts a run as solved.
        return bool(np.all(self._distances[self.inner] < GOAL_TOLERANCE_CM))
