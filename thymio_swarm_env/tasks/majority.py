"""Tasks "majority" and "majority_moving": every robot must end showing the colour most of the
swarm started with, which only messages can tell.

One file: the rules (`Majority`, standing still, and `MajorityMoving`, the same rules for robots
that wander), and their controllers, each a vectorised function over robots:

* the omniscient expert shows the majority colour (it reads the state);
* `average_gossip(opinion, sent, message_payload)`: the hand-written protocol. Each robot keeps
  an estimate of the share of blue opinions in its one register (the payload it sent), and sets it
  to the mean of its own estimate and the distinct estimates it hears; it shows blue while the
  estimate is above one half;
* `wander_wheels(prox_values)`: the motion of "majority_moving" (both controllers drive so).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..sim.robot import MAX_WHEEL_SPEED_CM_S, PROX_MAX
from .arena_core import (
    ARENA_MESSAGE_FIELD,
    ARENA_SENSING,
    BLUE,
    LEFT_FIELD,
    RED,
    RIGHT_FIELD,
    SENT_FIELD,
    ArenaCore,
    ArenaTask,
)
from .layouts import ArenaSpec
from .task import ActionField, Controller, ObservationField

#: The colour a robot shows: 0 red, 1 blue.
COLOUR_FIELD = ActionField("colour", 0, 1, True, "code")
OPINION_FIELD = ObservationField("opinion", 1, 0, 1, "opinion")
#: Gossip payloads: 0 says nothing; 1 + round(x * ESTIMATE_SCALE) carries an estimate x in [0, 1].
ESTIMATE_SCALE = 2000
#: Wandering: cruise speed (cm/s) and how hard a proximity reading turns the robot away.
WANDER_SPEED_CM_S = 8.0
WANDER_TURN_CM_S = 12.0
_FRONT_WEIGHTS = np.array([1.0, 0.7, 0.2, -0.7, -1.0])


def encode(x: np.ndarray) -> np.ndarray:
    """The payload (K,) of estimates x (K,) in [0, 1]."""
    return 1 + np.rint(np.clip(x, 0.0, 1.0) * ESTIMATE_SCALE).astype(np.int64)


def decode(payload: np.ndarray) -> np.ndarray:
    """Estimates of payloads (NaN for 0, nothing said; payloads above the scale read as 1)."""
    p = np.asarray(payload, dtype=float)
    return np.where(p > 0, np.clip((p - 1) / ESTIMATE_SCALE, 0.0, 1.0), np.nan)


def average_gossip(opinion: np.ndarray, sent: np.ndarray, message_payload: np.ndarray) -> dict[str, np.ndarray]:
    """The gossip protocol's colour and message (K,) each.

    Args:
        opinion: (K, 1) the robot's own opinion (1 blue, 0 red); sent: (K, 1) the payload it sent in
            the last step (0 before the first); message_payload: (K, 7) the payloads heard per sensor.
    """
    own = np.where(sent[:, 0] > 0, decode(sent[:, 0]), opinion[:, 0])
    heard = decode(message_payload)
    # A neighbour is often heard on several sensors: each distinct payload counts once.
    ordered = np.sort(np.where(np.isnan(heard), np.inf, heard), axis=1)
    distinct = np.isfinite(ordered) & np.r_["1", np.ones((len(ordered), 1), bool), ordered[:, 1:] != ordered[:, :-1]]
    total = own + np.where(distinct, ordered, 0.0).sum(axis=1)
    estimate = total / (1 + distinct.sum(axis=1))
    colour = np.where(estimate > 0.5, BLUE, np.where(estimate < 0.5, RED, opinion[:, 0]))
    return {"colour": colour.astype(np.int64), "message": encode(estimate)}


def wander_wheels(prox_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel targets (left, right) (K,) cm/s: forward at 8 cm/s, turning away from what the front
    sensors see (backing off when it is close ahead)."""
    front = prox_values[:, :5] / PROX_MAX
    turn = WANDER_TURN_CM_S * (front @ _FRONT_WEIGHTS)
    ahead = front[:, 1:4].max(axis=1)
    forward = WANDER_SPEED_CM_S * (1.0 - 2.0 * ahead)
    # Turning on the spot when straight ahead is blocked and both sides see it alike.
    turn = np.where((ahead > 0.5) & (np.abs(turn) < 2.0), WANDER_TURN_CM_S, turn)
    clip = lambda v: np.clip(v, -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S)
    return clip(forward + turn), clip(forward - turn)


def _expert(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    majority = inputs["majority"].astype(np.int64)
    out = {"colour": majority, "message": np.zeros_like(majority)}
    if "prox_values" in inputs:
        out["left"], out["right"] = wander_wheels(inputs["prox_values"])
    return out


def _own(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    opinion = inputs["opinion"][:, 0].astype(np.int64)
    out = {"colour": opinion, "message": np.zeros_like(opinion)}
    if "prox_values" in inputs:
        out["left"], out["right"] = wander_wheels(inputs["prox_values"])
    return out


def _gossip(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = average_gossip(inputs["opinion"], inputs["sent"], inputs["message_payload"])
    if "prox_values" in inputs:
        out["left"], out["right"] = wander_wheels(inputs["prox_values"])
    return out


class Majority(ArenaTask):
    """N Thymio II robots, each with a private opinion (red or blue), must all show the colour of the
    majority. They stand still; only messages can tell them what the others think.

    ## Agents
    ``thymio_0`` ... ``thymio_{N-1}``.

    ## Action space (per agent)
    ``Dict`` (``flat_action=True``: ``Box([0, 0], [1, 2047], (2,))`` = (colour, message)):

    | key       | space            | meaning                                     |
    |-----------|------------------|---------------------------------------------|
    | `colour`  | `Discrete(2)`    | the LED colour shown: 0 red, 1 blue         |
    | `message` | `Discrete(2048)` | broadcast in this step, received after it   |

    "majority_moving" adds `left` and `right`, `Box(-16.6, 16.6, (1,))` cm/s, first.

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(30,)`` in this order): `prox_values`,
    `prox_comm`, `message_payload`, `message_intensity` (7,) each, as in "spread"; `opinion` (1,),
    the robot's own opinion (1 blue, 0 red); `sent` (1,), the payload it broadcast in the last step.

    ## Rewards
    1 per agent and step when its LED shows the majority's colour, else 0.

    ## Starting state
    Robots in a cluster (default 9 in 100 x 100 cm; "majority_moving": anywhere in 150 x 150 cm),
    random headings. A minority of k robots, k uniform in 0 ... ceil(N/2) - 1, holds the colour
    drawn for it, the rest the other one, in a random order: the majority varies from run to run,
    from unanimity down to one robot. The LEDs start off. Run r's start depends only on (seed, r).

    ## Episode end
    Solved when every robot shows the majority colour; episodes are not terminated when solved
    by default (``terminate_when_solved=False``: the colours must hold); truncation after
    `max_cycles` steps (default 100, 10 s).

    ## Controllers
    ``"omniscient"`` (reads ``majority`` from the state), ``"gossip"`` (`average_gossip`) and
    ``"silent"`` (no communication: it shows its own opinion, the best a robot can do alone); with
    motion all three wander (`wander_wheels`).

    ## Version history
    * v0: first version.
    """

    name = "majority"
    version = 0
    action_fields = (COLOUR_FIELD, ARENA_MESSAGE_FIELD)
    observation_fields = (*ARENA_SENSING, OPINION_FIELD, SENT_FIELD)
    state_fields = (("opinion", 1, 0, 1), ("majority", 1, 0, 1))
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_expert, ("majority",), doc="shows the majority colour"),
        "gossip": Controller(_gossip, ("opinion", "sent", "message_payload"), doc="averages the estimates it hears"),
        "silent": Controller(_own, ("opinion",), doc="no communication: shows its own opinion"),
    }
    default_layout = ArenaSpec(n_robots=9, width=100.0, height=100.0, start="cluster")
    max_cycles = 100
    terminate_when_solved = False
    reward_range = (0.0, 1.0)

    def reset_rows(self, core: ArenaCore, rows: np.ndarray) -> None:
        if not hasattr(core, "opinion"):
            core.opinion = np.zeros((core.num_envs, core.n_max, 1), dtype=np.int64)
            core.majority = np.zeros((core.num_envs, core.n_max), dtype=np.int64)
        for b in np.flatnonzero(rows):
            rng, n = core.task_rngs[b], int(core.n[b])
            minority = int(rng.integers(0, (n + 1) // 2))
            minority_colour = int(rng.integers(0, 2))
            opinions = np.full(n, 1 - minority_colour)
            opinions[:minority] = minority_colour
            core.opinion[b] = 0
            core.opinion[b, :n, 0] = rng.permutation(opinions)
            core.majority[b] = 0
            core.majority[b, :n] = 1 - minority_colour

    def state_arrays(self, core: ArenaCore) -> dict[str, np.ndarray]:
        return {"opinion": core.opinion[..., 0], "majority": core.majority}

    def _right(self, core: ArenaCore) -> np.ndarray:
        return core.mask & (core.colours == core.majority)

    def rewards(self, core: ArenaCore, before: np.ndarray) -> np.ndarray:
        return self._right(core).astype(float)

    def solved(self, core: ArenaCore) -> np.ndarray:
        return ~np.any(core.mask & ~self._right(core), axis=1)


class MajorityMoving(Majority):
    """"majority" for robots that drive: the same rules, with the wheels in the action (docstring of `Majority`)."""

    name = "majority_moving"
    version = 0
    action_fields = (LEFT_FIELD, RIGHT_FIELD, COLOUR_FIELD, ARENA_MESSAGE_FIELD)
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_expert, ("majority", "prox_values"), doc="shows the majority colour, wanders"),
        "gossip": Controller(_gossip, ("opinion", "sent", "message_payload", "prox_values"), doc="averages the estimates it hears, wanders"),
        "silent": Controller(_own, ("opinion", "prox_values"), doc="no communication: shows its own opinion, wanders"),
    }
    default_layout = ArenaSpec(n_robots=9, width=150.0, height=150.0, start="uniform")

