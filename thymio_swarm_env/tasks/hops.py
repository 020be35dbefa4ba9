"""Task "hops": each robot shows a colour by its hop distance from a marked robot, which it can
only learn over several hops of messages.

One file: the rules (`Hops`) and the controllers, vectorised functions over robots:

* the omniscient expert shows the colour of its true hop distance (it reads the state);
* `relay_hops(source, message_payload)`: the hand-written protocol, a distributed breadth-first
  search. The marked robot sends 1; every other robot sends one more than the smallest payload it
  hears, and shows the colour of that payload minus one.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from ..sim.robot import MAX_PAYLOAD
from .arena_core import ARENA_MESSAGE_FIELD, ARENA_SENSING, ArenaCore, ArenaTask
from .layouts import ArenaSpec
from .task import ActionField, Controller, ObservationField

#: Colours by hop distance modulo 3: 0 red, 1 blue, 2 green (the LED codes of arena_core).
N_HOP_COLOURS = 3
COLOUR_FIELD = ActionField("colour", 0, N_HOP_COLOURS - 1, True, "code")
SOURCE_FIELD = ObservationField("source", 1, 0, 1, "source")
#: Hop distance of a robot the marked one cannot reach (it must show nothing: LED off).
UNREACHED = -1


def hop_distances(n: int, senders: np.ndarray, receivers: np.ndarray, source: int) -> np.ndarray:
    """Hops (n,) from `source` along the directed links sender -> receiver; `UNREACHED` where none."""
    graph = csr_matrix((np.ones(len(senders)), (senders, receivers)), shape=(n, n))
    d = shortest_path(graph, directed=True, unweighted=True, indices=source)
    return np.where(np.isfinite(d), d, UNREACHED).astype(np.int64)


def relay_hops(source: np.ndarray, message_payload: np.ndarray) -> dict[str, np.ndarray]:
    """The relay protocol's colour and message (K,) each.

    Args:
        source: (K, 1) 1 for the marked robot; message_payload: (K, 7) payloads heard per sensor.
    """
    heard = np.where(message_payload > 0, message_payload, np.iinfo(np.int64).max).min(axis=1)
    hops = np.where(source[:, 0] > 0, 0, np.where(heard < np.iinfo(np.int64).max, heard, -1))
    message = np.where(hops >= 0, np.minimum(hops + 1, MAX_PAYLOAD), 0)
    # A robot that hears nothing yet shows red, the most common colour of the near robots.
    colour = np.where(hops >= 0, hops % N_HOP_COLOURS, 0)
    return {"colour": colour.astype(np.int64), "message": message.astype(np.int64)}


def _expert(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    hops = inputs["hops"].astype(np.int64)
    return {"colour": np.where(hops >= 0, hops % N_HOP_COLOURS, 0), "message": np.zeros_like(hops)}


def _silent(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    source = inputs["source"][:, 0]
    # Alone, a robot knows only whether it is the marked one: the others show one constant colour
    # (blue, 30.5 % of them; green, the most common, is 30.9 %: docs/hops.md).
    colour = np.where(source > 0, 0, 1).astype(np.int64)
    return {"colour": colour, "message": np.zeros_like(colour)}


def _relay(inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return relay_hops(inputs["source"], inputs["message_payload"])


class Hops(ArenaTask):
    """N Thymio II robots stand in a long arena; one is marked. Each must show the colour of its hop
    distance from the marked robot, modulo 3, in the graph of who hears whom: a link j -> i when
    j's message is the strongest at one of i's sensors (what i can observe).

    ## Agents
    ``thymio_0`` ... ``thymio_{N-1}``.

    ## Action space (per agent)
    ``Dict`` (``flat_action=True``: ``Box([0, 0], [2, 2047], (2,))`` = (colour, message)):

    | key       | space            | meaning                                            |
    |-----------|------------------|----------------------------------------------------|
    | `colour`  | `Discrete(3)`    | the LED colour: 0 red, 1 blue, 2 green             |
    | `message` | `Discrete(2048)` | broadcast in this step, received after it          |

    The robots stand still (no wheels in the action).

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(29,)`` in this order): `prox_values`,
    `prox_comm`, `message_payload`, `message_intensity` (7,) each, as in "spread", and `source`
    (1,), 1 for the marked robot.

    ## Rewards
    1 per agent and step when its LED shows (hops mod 3), with hops its distance from the marked
    robot in the directed graph of the links of that step (j -> i when j's message was the strongest
    at one of i's sensors), else 0. A robot the marked one cannot reach (10 % of the robots of the
    default starts) cannot know anything: it scores 1 whatever it shows, and does not hold up success.

    ## Starting state
    A chain (default 12 robots in 200 x 80 cm): the first near the x = 0 wall, each next one
    18 ... 26 cm from one of the three placed before it, leaning along +x; every robot faces along
    the x-axis, either way, within 30 degrees. The marked robot is drawn uniformly. Run r's start
    depends only on (seed, r).

    ## Episode end
    Solved when every robot shows its colour; not terminated when solved by default;
    truncation after `max_cycles` steps (default 40, 4 s).

    ## Controllers
    ``"omniscient"`` (reads ``hops`` from the state), ``"relay"`` (`relay_hops`) and ``"silent"``
    (no communication: red if marked, else one constant colour).

    ## Version history
    * v0: first version.
    """

    name = "hops"
    version = 0
    action_fields = (COLOUR_FIELD, ARENA_MESSAGE_FIELD)
    observation_fields = (*ARENA_SENSING, SOURCE_FIELD)
    state_fields = (("source", 1, 0, 1), ("hops", 1, UNREACHED, np.inf))
    controllers: Mapping[str, Controller] = {
        "omniscient": Controller(_expert, ("hops",), doc="shows the colour of its true hop distance"),
        "relay": Controller(_relay, ("source", "message_payload"), doc="distributed breadth-first search"),
        "silent": Controller(_silent, ("source",), doc="no communication: red if marked, else blue"),
    }
    default_layout = ArenaSpec(n_robots=12, width=200.0, height=80.0, start="chain")
    max_cycles = 40
    terminate_when_solved = False
    reward_range = (0.0, 1.0)

    def reset_rows(self, core: ArenaCore, rows: np.ndarray) -> None:
        if not hasattr(core, "source"):
            core.source = np.zeros((core.num_envs, core.n_max, 1), dtype=np.int64)
            core.hops = np.full((core.num_envs, core.n_max), UNREACHED, dtype=np.int64)
        for b in np.flatnonzero(rows):
            core.source[b] = 0
            core.source[b, int(core.task_rngs[b].integers(0, core.n[b])), 0] = 1

    def update_hops(self, core: ArenaCore) -> None:
        """The hop distances of the links of the last step (at reset: of the sensing of the start)."""
        sender = core.message_sender
        core.hops[:] = UNREACHED
        for b in range(core.num_envs):
            n = int(core.n[b])
            heard = sender[b, :n] >= 0
            r = np.nonzero(heard)[0]
            s = sender[b, :n][heard]
            core.hops[b, :n] = hop_distances(n, s, r, int(np.argmax(core.source[b, :n, 0])))

    def state_arrays(self, core: ArenaCore) -> dict[str, np.ndarray]:
        return {"source": core.source[..., 0], "hops": core.hops}

    def _right(self, core: ArenaCore) -> np.ndarray:
        return core.mask & ((core.hops < 0) | (core.colours == core.hops % N_HOP_COLOURS))

    def rewards(self, core: ArenaCore, before: np.ndarray) -> np.ndarray:
        return self._right(core).astype(float)

    def observed(self, core: ArenaCore) -> None:
        self.update_hops(core)

    def solved(self, core: ArenaCore) -> np.ndarray:
        return ~np.any(core.mask & ~self._right(core), axis=1)
