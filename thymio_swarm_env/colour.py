"""Task "colour": each inner robot lights blue in the first half of the row and red in the second (SPEC 1, 3, 4.2, 4.4)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .row import BLUE, MESSAGE_FIELD, ActionField, ThymioRowEnv


class ColourEnv(ThymioRowEnv):
    """N Thymio II robots in a row that do not move; each inner robot must show its goal colour,
    which it can only find out by exchanging messages with its neighbours.

    ## Agents
    ``thymio_1`` ... ``thymio_{N-2}``, the inner robots by their index in the row.

    ## Action space (per agent)
    ``Dict``:

    | key       | space            | meaning                                          |
    |-----------|------------------|--------------------------------------------------|
    | `colour`  | `Discrete(2)`    | top LED: 0 red, 1 blue                           |
    | `message` | `Discrete(2048)` | payload broadcast in this step, received after it |

    With ``flat_action=True``: ``Box([0, 0], [1, 2047], (2,), float32)`` = (colour, message), both
    rounded to the nearest integer (blue iff the first value is > 0.5).

    ## Observation space (per agent)
    As in task "distribute": ``prox_values`` (7,) 0 ... 4505, ``prox_comm`` (7,) 0 ... 4600 and
    ``messages`` (2,) the raw payloads 0 ... 2047 from behind and from the front (0 if none), all
    float32; ``flat_observation=True`` gives one ``Box(16,)`` in this order. The robots do not move,
    so the sensing only changes by its noise; the messages are what matters.

    ## Rewards
    +1 per agent and step if its colour is its goal colour after the step, else 0.

    ## Starting state
    The row of SPEC 3.1 (see task "distribute"). Goal colours: the first ceil(N/2) robots are blue
    (1), the rest red (0); the middle robot of an odd row is blue. The inner robots show no colour
    (-1) until their first action; the ends show their goal colours throughout.

    ## Episode end
    Termination when every inner robot shows its goal colour (``terminate_when_solved``,
    SPEC 3.4); truncation after `max_cycles` steps (default 40). The colour demonstrations run the
    full episode: pass ``terminate_when_solved=False``.

    ## End robots
    They never move and broadcast `end_message` every step. The hand-written counting protocol
    (`ManualColour`, SPEC 4.4) needs ``end_message=1``; the learned controllers used 0.

    ## Infos (per agent)
    ``index``, ``position``, ``goal``, ``distance_to_goal`` (cm), ``goal_colour``, ``colour``
    (current, -1 before the first step), ``messages_raw`` (behind, front payloads).

    ## Arguments
    See `ThymioRowEnv`.

    ## Version history
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    metadata: ClassVar[dict[str, Any]] = {**ThymioRowEnv.metadata, "name": "thymio_colour_v0"}
    ACTION_FIELDS = (ActionField("colour", 0, BLUE, True, "(0 red, 1 blue)"), MESSAGE_FIELD)

    def _reset_task(self) -> None:
        self.colours[[0, -1]] = self.goal_colours[[0, -1]]

    def _apply_actions(self, values: np.ndarray) -> None:
        inner = self.inner
        self.world.motor_targets[inner] = 0.0
        self.colours[inner] = values[:, 0].astype(np.int64)
        self.world.comm_tx[inner] = values[:, 1].astype(np.int64)

    def _rewards(self, distances: np.ndarray) -> np.ndarray:
        inner = self.inner
        return (self.colours[inner] == self.goal_colours[inner]).astype(np.float64)

    def _goal_marker_x(self) -> np.ndarray:
        # The robots do not move: mark each one's goal colour under the robot itself.
        return self.world.positions[:, 0]

    def _solved(self) -> bool:
        inner = self.inner
        return bool(np.all(self.colours[inner] == self.goal_colours[inner]))
