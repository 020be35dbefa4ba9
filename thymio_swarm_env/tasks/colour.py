"""Task "colour": each inner robot lights blue in the first half of the row and red in the second.

One file: the task's tables and rules (`Colour`, whose docstring is the env's reference) and,
beside them, its controllers: the omniscient expert (the goal colour from the first step) and the
hand-written counting protocol (`counting_protocol`), from the received messages and N only.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .core import MESSAGE_FIELD, ROW_OBSERVATION, RowsCore
from .rows import BLUE, LED_TABLE, NO_COLOUR, RED
from .task import ActionField, Controller, Task

COLOUR_FIELD = ActionField("colour", RED, BLUE, True, "(0 red, 1 blue)", none=NO_COLOUR)


# ---------------------------------------------------------------------------------------- controllers
def counting_protocol(behind: np.ndarray, front: np.ndarray, n_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour and message (K,) of each robot from the payloads it received (docs/colour.md, Controllers).

    A message is the sender's hop count from its nearer end plus one: the ends send 1, and 0 means
    "not informed yet". A robot that has heard a neighbour knows its own index: a message m from
    behind comes from index m - 1, so the robot is at index m; a message m from the front makes
    it index N - 1 - m. The smaller message wins: it comes from the nearer end, whose count has
    reached the robot first and is right. (Equal messages only reach the middle robot of an odd
    row, which counts from behind.) Then the robot is blue iff its index is below ceil(N/2) (the
    goal-colour rule of tasks/rows.py) and sends min(index, N-1-index) + 1. This converges in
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


def _omniscient(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    colour = np.asarray(inputs["goal_colour"], dtype=np.int64)
    return {"colour": colour, "message": np.zeros(len(colour), dtype=np.int64)}


def _counting(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    messages = inputs["messages"]
    colour, message = counting_protocol(messages[:, 0], messages[:, 1], np.asarray(inputs["n_robots"], dtype=np.int64))
    return {"colour": colour, "message": message}


# ---------------------------------------------------------------------------------------- the task
class Colour(Task):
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
    +1 per agent and step if its colour is its goal colour after the step, else 0 (range 0 ... 1).

    ## Starting state
    The row of task "distribute". Goal colours: the first ceil(N/2) robots are blue
    (1), the rest red (0); the middle robot of an odd row is blue. The inner robots show no colour
    (-1) until their first action; the ends show their goal colours throughout.

    ## Episode end
    Truncation after `max_cycles` steps (default 40). By default the episode does not end when
    every inner robot shows its goal colour: a row must stay right, not be right once, and random
    colours are all right by luck (at N = 7, 1 row in 32 at the first step), which would end an
    RL episode and cut off its rewards. ``terminate_when_solved=True`` ends it there.

    ## End robots
    They never move and broadcast `end_message` every step. The hand-written counting protocol
    (controller ``"manual"``) needs ``end_message=1``; the learned controllers used 0.

    ## Infos (per agent)
    ``index``, ``position``, ``goal``, ``distance_to_goal`` (cm), ``goal_colour``, ``colour``
    (current, -1 before the first step), ``messages_raw`` (behind, front payloads).

    ## Controllers
    ``"omniscient"`` (shows the goal colour from the first step, message 0) and ``"manual"`` (the
    counting protocol, `counting_protocol`, from the received messages and N).

    ## Arguments
    Those of `EnvConfig`.

    ## Version history
    * v2: ``terminate_when_solved`` defaults to False (it was True), for the reasons under
      "Episode end"; pass True for v1's episodes. ``thymio/colour-v1`` is an error that says so.
    * v1: one task core for this env and the batched `make_vec_env`. The row of an episode comes
      from (seed, run), so a seed gives other rows and noise than in v0. New ``clip_actions``. A
      string, a bool, or an array of more than one number is no longer taken as a number in an action.
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    name = "colour"
    version = 2
    action_fields = (COLOUR_FIELD, MESSAGE_FIELD)
    observation_fields = ROW_OBSERVATION
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_omniscient, ("goal_colour",), doc="the goal colour from the first step"),
        "manual": Controller(_counting, ("messages", "n_robots"), end_message=1, doc="the counting protocol"),
    }
    reward_range = (0.0, 1.0)
    terminate_when_solved = False

    def reset_rows(self, core: RowsCore, rows: np.ndarray) -> None:
        ends = core.mask & ~core.inner & rows[:, None]
        core.colours[ends] = core.goal_colours[ends]

    def apply(self, core: RowsCore, values: np.ndarray) -> None:
        w = core.world
        agents = core.agent_robots
        w.motor_targets[agents] = 0.0
        colours = values[:, 0].astype(np.int64)
        core.colours[core.inner] = colours
        w.led_top[agents] = LED_TABLE[colours]
        w.comm_tx[agents] = values[:, 1].astype(np.int64)

    def rewards(self, core: RowsCore, before: np.ndarray) -> np.ndarray:
        return (core.inner & (core.colours == core.goal_colours)).astype(np.float64)

    def solved(self, core: RowsCore) -> np.ndarray:
        return ~np.any(core.inner & (core.colours != core.goal_colours), axis=1)

    def goal_marker_x(self, core: RowsCore, row: int) -> np.ndarray:
        # The robots do not move: mark each one's goal colour under the robot itself.
        return core.positions()[row, : core.n[row], 0]


