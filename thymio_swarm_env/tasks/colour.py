"""Task "colour": each inner robot lights blue in the first half of the row and red in the second.

Its rules for the batched core (`ColourRules`: actions, rewards, success) and, beside them, its
controllers: the omniscient expert (the goal colour from the first step) and the hand-written
counting protocol, from the received messages and N only. The env docs are in docs/colour.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .core import MESSAGE_FIELD, ActionField, RowsCore, TaskRules, row_env
from .rows import BLUE, LED_TABLE, RED

COLOUR_FIELD = ActionField("colour", 0, BLUE, True, "(0 red, 1 blue)")


class ColourRules(TaskRules):
    """Actions (colour, message), per-agent rewards and the success test of task "colour".

    The robots do not move. Reward: 1 per agent and step if its colour is its goal colour after the
    step, else 0. The ends show their goal colours throughout; the agents show none (-1) until their
    first action.
    """

    name = "colour"
    ACTION_FIELDS = (COLOUR_FIELD, MESSAGE_FIELD)
    reward_range = (0.0, 1.0)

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


class OmniscientColour:
    """The expert of task "colour": every robot shows its goal colour from the first step. Message 0."""

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = row_env(env)
        s = base.state_dict()
        inner = base.inner
        return base.make_actions(colour=s["goal_colours"][inner], message=np.zeros(len(inner), dtype=np.int64))


class ManualColour:
    """The counting protocol of task "colour", from the received messages and N only.

    The env's ends must broadcast 1 (``end_message=1``), distinct from "not informed" (0).
    """

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = row_env(env)
        if base.end_message != 1:
            raise ValueError(f"ManualColour needs an env with end_message=1 (the ends start the count), got {base.end_message}")
        messages = base.observation_arrays(observations)["messages"]
        colours, sent = counting_protocol(messages[:, 0], messages[:, 1], base.n_robots)
        return base.make_actions(colour=colours, message=sent)
