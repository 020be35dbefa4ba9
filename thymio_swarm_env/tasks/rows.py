"""The row of Thymio II robots that both tasks share: geometry, goals, colour codes and the seeding rule.

N robots stand on the x-axis facing +x, with indices 0 ... N-1 from the x = 0 end; the two ends are
passive and the N-2 inner robots are the agents (docs/distribute.md, "Starting state"). This module
is below every task and every front end: rendering reads its colour codes without importing a task.

Seeding rule: the initial row of run r depends only on (seed, r) (`RowSpec.draw`), so a seed gives
the same rows to the PettingZoo env (run 0 at ``reset(seed=s)``, then runs 1, 2, ...) and to every
row of a batched env (row b of B draws runs b, b + B, ...), whatever the batch size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..sim.robot import ROBOT_LENGTH_CM
from .arguments import gap_range, int_range

#: Simulation step of one environment step (s).
DT = 0.1
#: Environment steps per second of simulated time: what real-time rendering plays.
STEPS_PER_SECOND = round(1 / DT)
#: Centre spacing of two robots whose hulls touch: 11.0 cm (the thesis's 10.9 overlapped them by 0.1).
ROW_SPACING_CM = ROBOT_LENGTH_CM
#: Colour codes: red 0, blue 1, and -1 for "no colour shown" (the LED off).
RED, BLUE, NO_COLOUR = 0, 1, -1
LED_RGB = {RED: (1.0, 0.0, 0.0), BLUE: (0.0, 0.0, 1.0), NO_COLOUR: (0.0, 0.0, 0.0)}
#: LED colour of each code, indexed by the code (-1, the last row, is off).
LED_TABLE = np.array([LED_RGB[RED], LED_RGB[BLUE], LED_RGB[NO_COLOUR]])
#: Rows sharing one world lie this far apart in y: more than the 48 cm reach of sensors and
#: messages plus two hull radii, so they cannot see or hear each other.
ROW_STRIDE_Y_CM = 200.0
AGENT_PREFIX = "thymio"
#: A network's message m in [0, 1) is the payload int(m * MESSAGE_SCALE) (0 ... 1023 of the 2048 a
#: robot can send), and a payload p reads back as p / MESSAGE_SCALE.
MESSAGE_SCALE = 1024


def agent_name(index: int) -> str:
    """The agent name of the inner robot with row index `index`."""
    return f"{AGENT_PREFIX}_{index}"


def draw_gaps(rng: np.random.Generator, n_robots: int, avg_gap: float) -> np.ndarray:
    """The N-1 free gaps of a random row: U(0, 2 avg_gap), rescaled to mean exactly avg_gap (cm)."""
    gaps = rng.uniform(0.0, 2.0 * avg_gap, n_robots - 1)
    mean = gaps.mean()
    # avg_gap = 0 draws only zeros: every hull touches its neighbours.
    return gaps * (avg_gap / mean) if mean > 0 else np.zeros(n_robots - 1)


def row_from_gaps(gaps: np.ndarray | Sequence[float], x0: float = 0.0) -> np.ndarray:
    """The x of every robot (N,) from the N-1 free gaps (cm): robot i+1 stands at x_i + L + gap_i."""
    gaps = np.asarray(gaps, dtype=float)
    return x0 + np.concatenate([[0.0], np.cumsum(ROW_SPACING_CM + gaps)])


def goal_positions(x: np.ndarray) -> np.ndarray:
    """Goals equally spaced between the two ends, (N,) cm; the ends start on theirs."""
    return np.linspace(x[0], x[-1], len(x))


def goal_colours(n_robots: int) -> np.ndarray:
    """Blue (1) for the first ceil(N/2) robots, red (0) for the rest: N = 5 gives [1, 1, 1, 0, 0]."""
    colours = np.full(n_robots, RED, dtype=np.int64)
    colours[: math.ceil(n_robots / 2)] = BLUE
    return colours


IntRange = tuple[int, int]


class RobotCounts:
    """The bounds of a spec's ``n_robots``, an int or an (low, high) range of ints."""

    n_robots: int | tuple[int, int]

    @property
    def n_max(self) -> int:
        """The largest number of robots an episode can have."""
        return self.n_robots[1] if isinstance(self.n_robots, tuple) else self.n_robots

    @property
    def n_min(self) -> int:
        """The smallest number of robots an episode can have."""
        return self.n_robots[0] if isinstance(self.n_robots, tuple) else self.n_robots

    @property
    def variable(self) -> bool:
        """Whether episodes can have different numbers of robots."""
        return self.n_min != self.n_max


@dataclass(frozen=True)
class RowSpec(RobotCounts):
    """How initial rows are drawn.

    Attributes:
        n_robots: robots in the row, ends included: an int >= 3, or an inclusive (low, high) range
            drawn uniformly per run.
        avg_gap: mean free gap between neighbours (cm): a number >= 0, or an inclusive (low, high)
            range of integers drawn per run, as the thesis did.
    """

    n_robots: int | IntRange = 5
    avg_gap: float | IntRange = 8.0

    def __post_init__(self) -> None:
        low, high = int_range("n_robots", self.n_robots, 3)
        g_low, g_high, drawn = gap_range(self.avg_gap)
        # Ranges become tuples of ints (a range of equal ends stays a range: it is drawn, which uses
        # the generator); single values stay as given, so that a configuration reads back the same.
        object.__setattr__(self, "n_robots", (low, high) if _is_pair(self.n_robots) else int(low))
        if drawn:
            object.__setattr__(self, "avg_gap", (int(g_low), int(g_high)))

    def label(self) -> str:
        """A short name, e.g. 'n5_gap8' or 'n5-10_gap5-24'."""

        def part(v: float | IntRange) -> str:
            return f"{v[0]}-{v[1]}" if isinstance(v, tuple) else f"{v:g}"

        return f"n{part(self.n_robots)}_gap{part(self.avg_gap)}"

    def draw(self, seed: int, run: int) -> np.ndarray:
        """The x positions (N,) of run `run`'s initial row; the same (seed, run) gives the same row."""
        rng = np.random.default_rng([int(seed), int(run)])
        n = self.n_robots
        n = int(rng.integers(n[0], n[1] + 1)) if isinstance(n, tuple) else n
        g = self.avg_gap
        gap = float(rng.integers(g[0], g[1] + 1)) if isinstance(g, tuple) else float(g)
        return row_from_gaps(draw_gaps(rng, n, gap))


def _is_pair(value: Any) -> bool:
    return isinstance(value, Sequence) and not isinstance(value, str)
