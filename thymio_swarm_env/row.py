"""The row of Thymio II robots that both tasks share (SPEC 3), and their common `ParallelEnv` base.

N robots stand on the x-axis facing +x, with indices 0 ... N-1 from the x = 0 end. The two ends are
passive; the N-2 inner robots are the agents, named ``thymio_1`` ... ``thymio_{N-2}`` by their index
in the row. Each environment step is one simulator step of 0.1 s (SPEC 2.7): the actions set before
the step move the robots and are broadcast during it, and the observation after it pairs the sensing
of the new configuration with the messages sent in the step.

The task modules (`distribute`, `colour`) subclass `ThymioRowEnv` and supply the action fields, what
an action does, the rewards and the success test.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .sim import World
from .sim.robot import COMM_MAX, MAX_PAYLOAD, N_SENSORS, PROX_MAX, ROBOT_LENGTH_CM

#: Simulation step of one environment step (s).
DT = 0.1
#: Centre spacing of two robots whose hulls touch (SPEC 3.1 uses L = 11.0, not the thesis's 10.9).
ROW_SPACING_CM = ROBOT_LENGTH_CM
AGENT_PREFIX = "thymio"
#: Colour codes (SPEC 2.6): red 0, blue 1, and -1 for "no colour shown".
RED, BLUE, NO_COLOUR = 0, 1, -1
LED_RGB = {RED: (1.0, 0.0, 0.0), BLUE: (0.0, 0.0, 1.0), NO_COLOUR: (0.0, 0.0, 0.0)}
_LED_TABLE = np.array([LED_RGB[RED], LED_RGB[BLUE], LED_RGB[NO_COLOUR]])
#: Order of the fields in the flat observation (not gymnasium's alphabetical `flatten` order).
OBSERVATION_KEYS = ("prox_values", "prox_comm", "messages")
#: Named per-robot arrays of `state_dict()`, with their widths and bounds, in the order of `state()`.
STATE_FIELDS: tuple[tuple[str, int, float, float], ...] = (
    ("positions", 2, -np.inf, np.inf),
    ("angles", 1, -np.pi, np.pi),
    ("goals", 1, -np.inf, np.inf),
    ("goal_colours", 1, 0, 1),
    ("colours", 1, NO_COLOUR, BLUE),
    ("messages", 1, 0, MAX_PAYLOAD),
    ("present", 1, 0, 1),
)


def agent_name(index: int) -> str:
    """The agent name of the inner robot with row index `index`."""
    return f"{AGENT_PREFIX}_{index}"


# ---------------------------------------------------------------------------------------- the row
def draw_gaps(rng: np.random.Generator, n_robots: int, avg_gap: float) -> np.ndarray:
    """The N-1 free gaps of a random row (SPEC 3.1): U(0, 2 avg_gap), rescaled to mean exactly avg_gap."""
    gaps = rng.uniform(0.0, 2.0 * avg_gap, n_robots - 1)
    mean = gaps.mean()
    # avg_gap = 0 draws only zeros: every hull touches its neighbours.
    return gaps * (avg_gap / mean) if mean > 0 else np.zeros(n_robots - 1)


def row_from_gaps(gaps: np.ndarray | Sequence[float], x0: float = 0.0) -> np.ndarray:
    """The x of every robot (N,) from the N-1 free gaps (cm): robot i+1 stands at x_i + L + gap_i."""
    gaps = np.asarray(gaps, dtype=float)
    return x0 + np.concatenate([[0.0], np.cumsum(ROW_SPACING_CM + gaps)])


def goal_positions(x: np.ndarray) -> np.ndarray:
    """Goals equally spaced between the two ends (SPEC 3.1), (N,) cm; the ends start on theirs."""
    return np.linspace(x[0], x[-1], len(x))


def goal_colours(n_robots: int) -> np.ndarray:
    """Blue (1) for the first ceil(N/2) robots, red (0) for the rest (SPEC 3.1)."""
    colours = np.full(n_robots, RED, dtype=np.int64)
    colours[: math.ceil(n_robots / 2)] = BLUE
    return colours


# ---------------------------------------------------------------------------------------- arguments
def _int_range(name: str, value: Any, minimum: int) -> tuple[int, int]:
    """An int or an inclusive (low, high) pair of ints, as a (low, high) tuple."""
    pair = value if isinstance(value, Sequence) and not isinstance(value, str) else (value, value)
    if len(pair) != 2 or not all(_is_integral(v) for v in pair):
        raise ValueError(f"{name} must be an int >= {minimum} or a (low, high) pair of ints, got {value!r}")
    low, high = int(pair[0]), int(pair[1])
    if low < minimum or high < low:
        raise ValueError(f"{name} must be >= {minimum}, with low <= high for a range, got {value!r}")
    return low, high


def _is_integral(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) or (
        isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer()
    )


def _gap_range(value: Any) -> tuple[float, float, bool]:
    """avg_gap as (low, high, drawn): a fixed number, or a range of integers drawn per episode."""
    if isinstance(value, Sequence) and not isinstance(value, str):
        low, high = _int_range("avg_gap", value, 0)
        return float(low), float(high), True
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool):
        raise ValueError(f"avg_gap must be a finite number >= 0 (cm) or a (low, high) pair of ints, got {value!r}")  # noqa: TRY004 (bad input is a ValueError throughout)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"avg_gap must be a finite number >= 0 (cm), got {value!r}")
    return float(value), float(value), False


@dataclass(frozen=True)
class ActionField:
    """One component of an action: a continuous value in [low, high] or an integer 0 ... high."""

    name: str
    low: float
    high: float
    discrete: bool
    unit: str = ""

    def space(self) -> gymnasium.Space:
        if self.discrete:
            return gymnasium.spaces.Discrete(int(self.high) + 1)
        return gymnasium.spaces.Box(self.low, self.high, (1,), np.float32)


MESSAGE_FIELD = ActionField("message", 0, MAX_PAYLOAD, True, "payload")


# ---------------------------------------------------------------------------------------- the env
class ThymioRowEnv(ParallelEnv):
    """Base of the row tasks: spaces, reset, validation of actions, observations, state, infos, rendering.

    Subclasses set `ACTION_FIELDS` and `metadata["name"]` and implement `_apply_actions`,
    `_rewards` and `_solved`; `_reset_task` may set per-task state.

    Args:
        n_robots: robots in the row, ends included: an int >= 3, or an inclusive (low, high) range
            drawn uniformly per episode.
        avg_gap: mean free gap between neighbours (cm): a number >= 0, or an inclusive (low, high)
            range from which an integer is drawn per episode, as the thesis did.
        max_cycles: steps after which the episode is truncated.
        sensor_noise, motor_noise: the simulator's noise (SPEC 2.2, 2.4, 2.5).
        end_message: payload (0 ... 2047) the two end robots broadcast every step.
        flat_observation: one Box(16,) per agent, ``prox_values + prox_comm + messages``, instead of a Dict.
        flat_action: one Box per agent, the action fields in `ACTION_FIELDS` order; integer fields
            are rounded to the nearest integer.
        terminate_when_solved: end the episode as soon as the task is solved (SPEC 3.4); set it
            False to always run `max_cycles` steps, as the colour demonstrations do.
        ignore_inactive_agent_actions: accept (and ignore) actions for agents of `possible_agents`
            that are not in the current episode, as torchrl's `PettingZooWrapper` sends them for
            a variable `n_robots`. Names outside `possible_agents` are always an error.
        render_mode: None, "human" or "rgb_array".
        render_rays: draw the central ray of every proximity sensor.
        render_messages: write each robot's transmitted payload above it.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 10, "is_parallelizable": True}
    ACTION_FIELDS: ClassVar[tuple[ActionField, ...]] = ()

    def __init__(
        self,
        n_robots: int | tuple[int, int] = 5,
        avg_gap: float | tuple[int, int] = 8,
        max_cycles: int = 40,
        sensor_noise: bool = True,
        motor_noise: bool = True,
        end_message: int = 0,
        flat_observation: bool = False,
        flat_action: bool = False,
        terminate_when_solved: bool = True,
        ignore_inactive_agent_actions: bool = False,
        render_mode: str | None = None,
        render_rays: bool = False,
        render_messages: bool = True,
    ) -> None:
        self.n_robots_range = _int_range("n_robots", n_robots, 3)
        self.avg_gap_low, self.avg_gap_high, self._avg_gap_drawn = _gap_range(avg_gap)
        if not _is_integral(max_cycles) or max_cycles < 1:
            raise ValueError(f"max_cycles must be an int >= 1, got {max_cycles!r}")
        if not _is_integral(end_message) or not 0 <= end_message <= MAX_PAYLOAD:
            raise ValueError(f"end_message must be an int in 0 ... {MAX_PAYLOAD}, got {end_message!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.max_cycles = int(max_cycles)
        self.sensor_noise = bool(sensor_noise)
        self.motor_noise = bool(motor_noise)
        self.end_message = int(end_message)
        self.flat_observation = bool(flat_observation)
        self.flat_action = bool(flat_action)
        self.terminate_when_solved = bool(terminate_when_solved)
        self.ignore_inactive_agent_actions = bool(ignore_inactive_agent_actions)
        self.render_mode = render_mode
        self.render_rays = bool(render_rays)
        self.render_messages = bool(render_messages)

        self.max_n_robots = self.n_robots_range[1]
        self.possible_agents = [agent_name(i) for i in range(1, self.max_n_robots - 1)]
        self.agents: list[str] = []
        # Bounds as the float32 spaces hold them, so that a sampled 16.6f passes the range check.
        self._action_low = np.array([f.low for f in self.ACTION_FIELDS], dtype=np.float32).astype(float)
        self._action_high = np.array([f.high for f in self.ACTION_FIELDS], dtype=np.float32).astype(float)
        self._discrete = np.array([f.discrete for f in self.ACTION_FIELDS], dtype=bool)
        # One space object per agent, so that seeding one agent's space does not reseed another's.
        self._observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self._action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        width = sum(w for _, w, _, _ in STATE_FIELDS)
        low = np.concatenate([np.full(w * self.max_n_robots, lo) for _, w, lo, _ in STATE_FIELDS])
        high = np.concatenate([np.full(w * self.max_n_robots, hi) for _, w, _, hi in STATE_FIELDS])
        self.state_space = gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32), (width * self.max_n_robots,), np.float32)

        self._np_random, self._np_random_seed = seeding.np_random(None)
        self.world: World | None = None
        self.goals = np.empty(0)
        self.goal_colours = np.empty(0, dtype=np.int64)
        self.colours = np.empty(0, dtype=np.int64)
        self.num_cycles = 0
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def _make_observation_space(self) -> gymnasium.Space:
        high = {
            "prox_values": np.full(N_SENSORS, PROX_MAX, np.float32),
            "prox_comm": np.full(N_SENSORS, COMM_MAX, np.float32),
            "messages": np.full(2, MAX_PAYLOAD, np.float32),
        }
        if self.flat_observation:
            flat_high = np.concatenate([high[k] for k in OBSERVATION_KEYS])
            return gymnasium.spaces.Box(np.zeros_like(flat_high), flat_high, dtype=np.float32)
        return gymnasium.spaces.Dict(
            {k: gymnasium.spaces.Box(np.zeros_like(h), h, dtype=np.float32) for k, h in high.items()}
        )

    def _make_action_space(self) -> gymnasium.Space:
        if self.flat_action:
            return gymnasium.spaces.Box(self._action_low.astype(np.float32), self._action_high.astype(np.float32), dtype=np.float32)
        return gymnasium.spaces.Dict({f.name: f.space() for f in self.ACTION_FIELDS})

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self._observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self._action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._action_spaces:
            raise ValueError(f"unknown agent {agent!r}: the agents are {self.possible_agents[0]} ... {self.possible_agents[-1]}")
        return agent

    # ------------------------------------------------------------------ episode
    @property
    def n_robots(self) -> int:
        """Robots in the current episode, ends included."""
        return len(self.goals)

    @property
    def inner(self) -> np.ndarray:
        """Row indices of the inner robots (the agents), in the order of `agents` at reset."""
        return np.arange(1, self.n_robots - 1)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode with a new row.

        Args:
            seed: reseeds the environment's generator, from which the row and the simulator's seed
                are drawn; without it the generator goes on, so consecutive episodes differ.
            options: ``{"positions": [x_0, ..., x_{N-1}]}`` (cm, increasing, hulls not
                overlapping) or ``{"gaps": [g_0, ..., g_{N-2}]}`` (free gaps >= 0 cm, row from
                x = 0) give the row explicitly, so that controllers can be compared on the same
                rows. Its length sets N, which must lie in the `n_robots` range.
        """
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        rng = self._np_random
        x = self._row_from_options(options)
        if x is None:
            n = int(rng.integers(self.n_robots_range[0], self.n_robots_range[1] + 1))
            gap = rng.integers(self.avg_gap_low, self.avg_gap_high + 1) if self._avg_gap_drawn else self.avg_gap_low
            x = row_from_gaps(draw_gaps(rng, n, float(gap)))
        n = len(x)
        self.goals = goal_positions(x)
        self.goal_colours = goal_colours(n)
        self.world = World(seed=int(rng.integers(2**63)), sensor_noise=self.sensor_noise, motor_noise=self.motor_noise)
        positions = np.column_stack([x, np.zeros(n)])
        # The ends are passive walls (SPEC 3.2): a robot that runs into one cannot move it.
        ends = np.zeros(n, dtype=bool)
        ends[[0, -1]] = True
        self.world.add_robots(positions, np.zeros(n), fixed=ends)
        self.colours = np.full(n, NO_COLOUR, dtype=np.int64)
        self._reset_task()
        # Every robot has broadcast once before the first observation: the ends their end_message,
        # the inner robots 0 ("nothing to say"), so that prox_comm is informative from the start.
        w = self.world
        w.comm_enabled[:] = True
        w.comm_tx[[0, -1]] = self.end_message
        self._show_colours()
        w.sense()
        self.num_cycles = 0
        self._distances = np.abs(w.positions[:, 0] - self.goals)
        self.agents = [agent_name(i) for i in self.inner]
        observations, infos = self._observe()
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def _row_from_options(self, options: dict | None) -> np.ndarray | None:
        if options is None:
            return None
        if not isinstance(options, Mapping):
            raise ValueError(f"options must be a dict with 'positions' or 'gaps', got {type(options).__name__}")  # noqa: TRY004
        unknown = set(options) - {"positions", "gaps"}
        if unknown:
            warnings.warn(f"reset options {sorted(unknown)} are ignored; the known options are 'positions' and 'gaps'", stacklevel=3)
        if "positions" in options and "gaps" in options:
            raise ValueError("options must give either 'positions' or 'gaps', not both")
        low, high = self.n_robots_range
        if "gaps" in options:
            gaps = self._option_array("gaps", options["gaps"], low - 1, high - 1)
            if np.any(gaps < 0):
                raise ValueError(f"options['gaps'] must be free gaps >= 0 cm, got {gaps.tolist()}")
            return row_from_gaps(gaps)
        if "positions" in options:
            x = self._option_array("positions", options["positions"], low, high)
            spacing = np.diff(x)
            # Touching hulls are allowed; a rounding error's worth of overlap too.
            if np.any(spacing < ROW_SPACING_CM - 1e-9):
                bad = np.flatnonzero(spacing < ROW_SPACING_CM - 1e-9)
                raise ValueError(
                    f"options['positions'] must be increasing x (cm) at least {ROW_SPACING_CM} apart "
                    f"(hulls not overlapping); robots {bad.tolist()} and {(bad + 1).tolist()} are closer"
                )
            return x
        return None

    @staticmethod
    def _option_array(key: str, value: Any, low: int, high: int) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"options[{key!r}] must be a sequence of numbers (cm), got {value!r}") from None
        if arr.ndim != 1 or not low <= len(arr) <= high:
            n = f"{low}" if low == high else f"{low} ... {high}"
            raise ValueError(f"options[{key!r}] must be a flat sequence of {n} numbers (cm), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"options[{key!r}] must be finite, got {arr.tolist()}")
        return arr

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply every agent's action, advance the simulator by 0.1 s, and observe.

        Raises:
            ValueError: an agent of the episode has no action, an action names an unknown or finished
                agent, or an action is outside its space (or NaN).
        """
        if not self.agents:
            raise ValueError("the episode is over (no agents left): call reset() before step()")
        values = self._parse_actions(actions)
        w = self.world
        w.motor_targets[[0, -1]] = 0.0
        w.comm_tx[[0, -1]] = self.end_message
        self._apply_actions(values)
        self._show_colours()
        w.step(DT)
        self.num_cycles += 1

        distances = np.abs(w.positions[:, 0] - self.goals)
        rewards_array = self._rewards(distances)
        self._distances = distances
        terminated = self.terminate_when_solved and self._solved()
        truncated = self.num_cycles >= self.max_cycles
        agents = self.agents
        observations, infos = self._observe()
        rewards = dict(zip(agents, rewards_array.tolist()))
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _parse_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """The actions as one (N-2, fields) array in row order, after checking every one of them."""
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict from agent name to action, got {type(actions).__name__}")  # noqa: TRY004
        active = set(self.agents)
        for agent in actions:
            if agent not in active:
                if agent in self._action_spaces and self.ignore_inactive_agent_actions:
                    continue
                state = "finished or not in this episode" if agent in self._action_spaces else "unknown"
                raise ValueError(f"action for {state} agent {agent!r}; the active agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions are missing for agents {missing}; every active agent must act")
        values = np.array([self._parse_action(a, actions[a]) for a in self.agents])
        bad = ~np.isfinite(values) | (values < self._action_low) | (values > self._action_high)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            f = self.ACTION_FIELDS[col]
            kind = "an int" if f.discrete else "a finite number"
            where = f"[{col}]" if self.flat_action else f"[{f.name!r}]"
            raise ValueError(
                f"actions[{self.agents[row]!r}]{where} ({f.name}) must be {kind} in "
                f"{self._action_low[col]:g} ... {self._action_high[col]:g} {f.unit}, got {values[row, col]!r}"
            )
        # Flat actions carry the integer fields as floats: round them to the nearest integer.
        values[:, self._discrete] = np.rint(values[:, self._discrete])
        return values

    def _parse_action(self, agent: str, action: Any) -> list[float]:
        fields = self.ACTION_FIELDS
        if self.flat_action:
            try:
                flat = np.asarray(action, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ValueError(f"actions[{agent!r}] must be an array of {len(fields)} numbers, got {action!r}") from None
            if flat.shape != (len(fields),):
                raise ValueError(f"actions[{agent!r}] must have shape ({len(fields)},), got {np.shape(action)}")
            return list(flat)
        if not isinstance(action, Mapping) or set(action) != {f.name for f in fields}:
            raise ValueError(f"actions[{agent!r}] must be a dict with keys {[f.name for f in fields]}, got {action!r}")
        out = []
        for f in fields:
            try:
                v = np.asarray(action[f.name], dtype=float).reshape(-1)
            except (TypeError, ValueError):
                v = np.empty(0)
            if v.shape != (1,) or (f.discrete and np.isfinite(v[0]) and not float(v[0]).is_integer()):
                kind = "an int" if f.discrete else "a number or an array of shape (1,)"
                raise ValueError(f"actions[{agent!r}][{f.name!r}] must be {kind}, got {action[f.name]!r}")
            out.append(v[0])
        return out

    def make_actions(self, **fields: np.ndarray) -> dict[str, Any]:
        """Actions for `agents` from one array (N-2,) per action field, in the env's action format.

        For example ``env.make_actions(speed=v, message=m)``: this is how the controllers produce
        actions for both the Dict and the flat action spaces.
        """
        names = [f.name for f in self.ACTION_FIELDS]
        if set(fields) != set(names):
            raise ValueError(f"make_actions needs exactly the fields {names}, got {sorted(fields)}")
        k = len(self.agents)
        columns = [np.broadcast_to(np.asarray(fields[n]), (k,)) for n in names]
        if self.flat_action:
            flat = np.column_stack(columns).astype(np.float32)
            return dict(zip(self.agents, flat))
        out = {}
        for j, agent in enumerate(self.agents):
            out[agent] = {
                f.name: int(c[j]) if f.discrete else np.array([c[j]], dtype=np.float32)
                for f, c in zip(self.ACTION_FIELDS, columns)
            }
        return out

    def observation_arrays(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Stack per-agent observations into one (N-2, ...) array per observation key, in `agents` order."""
        if self.flat_observation:
            flat = np.stack([np.asarray(observations[a], dtype=np.float32) for a in self.agents])
            parts = np.split(flat, [N_SENSORS, 2 * N_SENSORS], axis=1)
            return dict(zip(OBSERVATION_KEYS, parts))
        return {k: np.stack([np.asarray(observations[a][k], dtype=np.float32) for a in self.agents]) for k in OBSERVATION_KEYS}

    # ------------------------------------------------------------------ task hooks
    def _reset_task(self) -> None:
        """Per-task state at reset (after the robots are added, before the first sensing)."""

    def _apply_actions(self, values: np.ndarray) -> None:
        raise NotImplementedError

    def _rewards(self, distances: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _solved(self) -> bool:
        raise NotImplementedError

    def _show_colours(self) -> None:
        """Light every robot's top LED in its colour code (off for "no colour")."""
        # Indexed by the colour code: 0 red, 1 blue, and -1 (the last row) off.
        self.world.led_top[:] = _LED_TABLE[self.colours]

    # ------------------------------------------------------------------ observing
    def _observe(self) -> tuple[dict[str, Any], dict[str, dict]]:
        """Observations and infos of the agents, from the world after the last sensing."""
        behind, front = self.world.received_messages()
        return self._observations(behind, front), self._infos(behind, front)

    def _observations(self, behind: np.ndarray, front: np.ndarray) -> dict[str, Any]:
        w = self.world
        inner = self.inner
        parts = {
            "prox_values": w.prox_values[inner].astype(np.float32),
            "prox_comm": w.prox_comm[inner].astype(np.float32),
            "messages": np.column_stack([behind, front])[inner].astype(np.float32),
        }
        if self.flat_observation:
            flat = np.concatenate([parts[k] for k in OBSERVATION_KEYS], axis=1)
            return dict(zip(self.agents, flat))
        return {a: {k: v[j] for k, v in parts.items()} for j, a in enumerate(self.agents)}

    def _infos(self, behind: np.ndarray, front: np.ndarray) -> dict[str, dict]:
        x = self.world.positions[:, 0]
        return {
            a: {
                "index": int(i),
                "position": float(x[i]),
                "goal": float(self.goals[i]),
                "distance_to_goal": float(self._distances[i]),
                "goal_colour": int(self.goal_colours[i]),
                "colour": int(self.colours[i]),
                "messages_raw": (int(behind[i]), int(front[i])),
            }
            for a, i in zip(self.agents, self.inner)
        }

    def state_dict(self) -> dict[str, Any]:
        """The global state with named arrays for all N robots, ends included.

        ``positions`` (N, 2) cm, ``angles`` (N,) rad, ``goals`` (N,) x in cm, ``goal_colours`` (N,)
        1 blue / 0 red, ``colours`` (N,) the colour shown (-1 none), ``messages`` (N,) the payload
        each robot broadcast in the last step, and ``n_robots``, ``step``.
        """
        w = self.world
        if w is None:
            raise ValueError("the env has no state before the first reset(): call reset() first")
        return {
            "positions": w.positions.copy(),
            "angles": (w.angles + np.pi) % (2 * np.pi) - np.pi,
            "goals": self.goals.copy(),
            "goal_colours": self.goal_colours.copy(),
            "colours": self.colours.copy(),
            "messages": w.comm_tx.copy(),
            "n_robots": self.n_robots,
            "step": self.num_cycles,
        }

    def state(self) -> np.ndarray:
        """`state_dict()` as one float32 vector: each field of `STATE_FIELDS` for robots 0 ... max N-1
        (field-major, robots padded with 0 and ``present`` = 0 beyond N)."""
        d = self.state_dict()
        d["present"] = np.ones(self.n_robots)
        out = []
        for name, width, _, _ in STATE_FIELDS:
            padded = np.zeros((self.max_n_robots, width), dtype=np.float32)
            padded[: self.n_robots] = np.asarray(d[name], dtype=np.float32).reshape(self.n_robots, width)
            out.append(padded.reshape(-1))
        return np.concatenate(out)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the row: hulls in their LED colours, goals, optionally rays and messages.

        Returns an RGB array (H, W, 3) uint8 in "rgb_array" mode, None in "human" mode.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; set render_mode='rgb_array' or 'human'")
            return None
        if self.world is None:
            raise ValueError("render() needs an episode: call reset() first")
        from .rendering import RowRenderer

        if self._renderer is None:
            self._renderer = RowRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        w = self.world
        rays = None
        if self.render_rays:
            points, axes = w.sensor_frames()
            rays = (points, axes, w.ray_distances)
        title = f"{self.metadata['name']}  step {self.num_cycles}"
        return self._renderer.draw(
            self.state_dict(), led=w.led_top, rays=rays, show_messages=self.render_messages, title=title, goal_x=self._goal_marker_x()
        )

    def _goal_marker_x(self) -> np.ndarray:
        """Where the rendering marks each robot's goal (in its goal colour): at the goal position."""
        return self.goals

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
