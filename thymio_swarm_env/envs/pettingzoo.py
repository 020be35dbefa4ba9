"""The PettingZoo view of the task core: one row (B = 1), agents as dicts, gymnasium spaces.

The N-2 inner robots of the row are the agents, named ``thymio_1`` ... ``thymio_{N-2}`` by their
index in the row. The task's rules live in thymio_swarm_env/tasks; this module only translates
between PettingZoo's per-agent dicts and the core's arrays, checks the actions, and renders.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from ..sim import World
from ..sim.robot import COMM_MAX, MAX_PAYLOAD, N_SENSORS, PROX_MAX
from ..tasks.arguments import check_int
from ..tasks.colour import ColourRules
from ..tasks.core import ActionField, RowsCore, TaskRules
from ..tasks.distribute import DistributeRules
from ..tasks.rows import ROW_SPACING_CM, RowSpec, agent_name, row_from_gaps

#: Order of the fields in the flat observation (not gymnasium's alphabetical `flatten` order).
OBSERVATION_KEYS = ("prox_values", "prox_comm", "messages")
OBSERVATION_HIGH = {
    "prox_values": np.full(N_SENSORS, PROX_MAX, np.float32),
    "prox_comm": np.full(N_SENSORS, COMM_MAX, np.float32),
    "messages": np.full(2, MAX_PAYLOAD, np.float32),
}


def _numeric(value: Any) -> np.ndarray | None:
    """`value` as a float array if it holds numbers (not bools, not strings), else None."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        return None
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return None
    if arr.dtype.kind not in "iuf":
        return None
    return arr.astype(float)


class ThymioRowEnv(ParallelEnv):
    """Base of the row tasks' PettingZoo envs: spaces, reset, checks of actions, observations, state,
    infos, rendering, over a `RowsCore` of one row.

    Args:
        n_robots: robots in the row, ends included: an int >= 3, or an inclusive (low, high) range
            drawn uniformly per episode.
        avg_gap: mean free gap between neighbours (cm): a number >= 0, or an inclusive (low, high)
            range from which an integer is drawn per episode, as the thesis did.
        max_cycles: steps after which the episode is truncated.
        sensor_noise, motor_noise: the simulator's noise (docs/simulator.md).
        end_message: payload (0 ... 2047) the two end robots broadcast every step.
        flat_observation: one Box(16,) per agent, ``prox_values + prox_comm + messages``, instead of a Dict.
        flat_action: one Box per agent, the action fields in `ACTION_FIELDS` order; integer fields
            are rounded to the nearest integer.
        terminate_when_solved: end the episode as soon as the task is solved; set it False to
            always run `max_cycles` steps, as the colour demonstrations do.
        clip_actions: clip actions outside their bounds to the bounds (as VMAS clamps them), for
            Gaussian policies; by default such an action is an error. NaN is always an error.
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
        clip_actions: bool = False,
        ignore_inactive_agent_actions: bool = False,
        render_mode: str | None = None,
        render_rays: bool = False,
        render_messages: bool = True,
    ) -> None:
        rows = RowSpec(n_robots, avg_gap)
        check_int("max_cycles", max_cycles, 1)
        check_int("end_message", end_message, 0, MAX_PAYLOAD)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.core = RowsCore(
            self._rules(),
            rows,
            1,
            max_cycles=max_cycles,
            sensor_noise=sensor_noise,
            motor_noise=motor_noise,
            end_message=end_message,
            terminate_when_solved=terminate_when_solved,
        )
        self.n_robots_range = (rows.n_min, rows.n_max)
        self.max_cycles = self.core.max_cycles
        self.sensor_noise = self.core.sensor_noise
        self.motor_noise = self.core.motor_noise
        self.end_message = self.core.end_message
        self.terminate_when_solved = self.core.terminate_when_solved
        self.flat_observation = bool(flat_observation)
        self.flat_action = bool(flat_action)
        self.clip_actions = bool(clip_actions)
        self.ignore_inactive_agent_actions = bool(ignore_inactive_agent_actions)
        self.render_mode = render_mode
        self.render_rays = bool(render_rays)
        self.render_messages = bool(render_messages)

        self.max_n_robots = rows.n_max
        self.possible_agents = [agent_name(i) for i in range(1, self.max_n_robots - 1)]
        self.agents: list[str] = []
        self._started = False
        # One space object per agent, so that seeding one agent's space does not reseed another's; the
        # dicts as PettingZoo's own envs keep them, which some wrappers read.
        self.observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        low, high = RowsCore.state_bounds(self.max_n_robots)
        self.state_space = gymnasium.spaces.Box(low, high, low.shape, np.float32)
        self._renderer = None

    def _rules(self) -> TaskRules:
        raise NotImplementedError

    # ------------------------------------------------------------------ spaces
    def _make_observation_space(self) -> gymnasium.Space:
        high = OBSERVATION_HIGH
        if self.flat_observation:
            flat_high = np.concatenate([high[k] for k in OBSERVATION_KEYS])
            return gymnasium.spaces.Box(np.zeros_like(flat_high), flat_high, dtype=np.float32)
        return gymnasium.spaces.Dict(
            {k: gymnasium.spaces.Box(np.zeros_like(h), h, dtype=np.float32) for k, h in high.items()}
        )

    def _make_action_space(self) -> gymnasium.Space:
        if self.flat_action:
            low, high = self.core.action_bounds
            return gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        return gymnasium.spaces.Dict({f.name: f.space() for f in self.ACTION_FIELDS})

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.action_spaces:
            raise ValueError(f"unknown agent {agent!r}: the agents are {self.possible_agents[0]} ... {self.possible_agents[-1]}")
        return agent

    # ------------------------------------------------------------------ the row of this episode
    @property
    def world(self) -> World | None:
        """The simulator world of the current episode (None before the first reset)."""
        return self.core.world

    @property
    def n_robots(self) -> int:
        """Robots in the current episode, ends included."""
        return int(self.core.n[0])

    @property
    def inner(self) -> np.ndarray:
        """Row indices of the inner robots (the agents), in the order of `agents` at reset."""
        return np.arange(1, self.n_robots - 1)

    @property
    def goals(self) -> np.ndarray:
        """Goal x (N,) of every robot (cm)."""
        return self.core.goals[0, : self.n_robots].copy()

    @property
    def goal_colours(self) -> np.ndarray:
        """Goal colour (N,) of every robot: 1 blue, 0 red."""
        return self.core.goal_colours[0, : self.n_robots].copy()

    @property
    def colours(self) -> np.ndarray:
        """Colour (N,) each robot shows: 1 blue, 0 red, -1 none."""
        return self.core.colours[0, : self.n_robots].copy()

    @property
    def num_cycles(self) -> int:
        """Steps taken in the current episode."""
        return int(self.core.steps[0])

    @property
    def run(self) -> int:
        """The run number of the current episode: 0 after ``reset(seed=s)``, then 1, 2, ..."""
        return int(self.core.run_id[0])

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode.

        Args:
            seed: the seed of the rows and the noise. ``reset(seed=s)`` draws run 0 of seed s, and
                the resets after it without a seed draw runs 1, 2, ...: run r's row depends only on
                (s, r), so the batched env (`make_vec_env`) gives the same rows for the same seed.
                Without any seed, one is drawn from the operating system at the first reset.
            options: ``{"positions": [x_0, ..., x_{N-1}]}`` (cm, increasing, hulls not
                overlapping) or ``{"gaps": [g_0, ..., g_{N-2}]}`` (free gaps >= 0 cm, row from
                x = 0) give the row explicitly, so that controllers can be compared on the same
                rows. Its length sets N, which must lie in the `n_robots` range. The run number
                still advances.
        """
        x = self._row_from_options(options)
        if seed is not None or not self._started:
            self.core.seed(seed)
            self._started = True
        self.core.reset(given=None if x is None else {0: x})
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
        if not self._started:
            raise ValueError("call reset() before step()")
        if not self.agents:
            raise ValueError("the episode is over (no agents left): call reset() before step()")
        values = self._parse_actions(actions)
        core = self.core
        core.step(values)
        agents = self.agents
        rewards = dict(zip(agents, core.rewards[0, self.inner].tolist()))
        terminated, truncated = bool(core.terminated[0]), bool(core.truncated[0])
        observations, infos = self._observe()
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _parse_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """The actions as the core's (1, M-2, fields) array, after checking every one of them."""
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict from agent name to action, got {type(actions).__name__}")  # noqa: TRY004
        active = set(self.agents)
        for agent in actions:
            if agent not in active:
                if agent in self.action_spaces and self.ignore_inactive_agent_actions:
                    continue
                state = "finished or not in this episode" if agent in self.action_spaces else "unknown"
                raise ValueError(f"action for {state} agent {agent!r}; the active agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions are missing for agents {missing}; every active agent must act")
        values = np.zeros((1, self.core.n_agents, len(self.ACTION_FIELDS)))
        values[0, : len(self.agents)] = [self._parse_action(a, actions[a]) for a in self.agents]
        checked, bad = self.core.check_actions(values, self.clip_actions)
        if bad is not None:
            _, j, col = bad
            f = self.ACTION_FIELDS[col]
            where = f"[{col}]" if self.flat_action else f"[{f.name!r}]"
            raise ValueError(
                f"actions[{self.agents[j]!r}]{where} ({f.name}) must be {f.describe()}, got {values[0, j, col]!r}"
                + ("" if self.clip_actions else " (clip_actions=True clips actions to their bounds)")
            )
        return checked

    def _parse_action(self, agent: str, action: Any) -> list[float]:
        fields = self.ACTION_FIELDS
        if self.flat_action:
            flat = _numeric(action)
            if flat is None:
                raise ValueError(f"actions[{agent!r}] must be an array of {len(fields)} numbers, got {action!r}")
            if flat.shape != (len(fields),):
                raise ValueError(f"actions[{agent!r}] must have shape ({len(fields)},), got {np.shape(action)}")
            return list(flat)
        if not isinstance(action, Mapping) or set(action) != {f.name for f in fields}:
            raise ValueError(f"actions[{agent!r}] must be a dict with keys {[f.name for f in fields]}, got {action!r}")
        out = []
        for f in fields:
            v = _numeric(action[f.name])
            ok = v is not None and v.shape in ((), (1,))
            if ok:
                v = v.reshape(-1)
                ok = not (f.discrete and np.isfinite(v[0]) and not float(v[0]).is_integer())
            if not ok:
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

    # ------------------------------------------------------------------ observing
    def _observe(self) -> tuple[dict[str, Any], dict[str, dict]]:
        """Observations and infos of the agents, from the core after the last sensing."""
        core, inner = self.core, self.inner
        parts = {
            "prox_values": core.prox_values[0, inner].astype(np.float32),
            "prox_comm": core.prox_comm[0, inner].astype(np.float32),
            "messages": core.messages[0, inner].astype(np.float32),
        }
        if self.flat_observation:
            flat = np.concatenate([parts[k] for k in OBSERVATION_KEYS], axis=1)
            observations = dict(zip(self.agents, flat))
        else:
            observations = {a: {k: v[j] for k, v in parts.items()} for j, a in enumerate(self.agents)}
        x = core.positions()[0, :, 0]
        behind, front = core.messages[0, :, 0], core.messages[0, :, 1]
        infos = {
            a: {
                "index": int(i),
                "position": float(x[i]),
                "goal": float(core.goals[0, i]),
                "distance_to_goal": float(core.distances[0, i]),
                "goal_colour": int(core.goal_colours[0, i]),
                "colour": int(core.colours[0, i]),
                "messages_raw": (int(behind[i]), int(front[i])),
            }
            for a, i in zip(self.agents, inner)
        }
        return observations, infos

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
            "goals": self.goals,
            "goal_colours": self.goal_colours,
            "colours": self.colours,
            "messages": w.comm_tx.copy(),
            "n_robots": self.n_robots,
            "step": self.num_cycles,
        }

    def state(self) -> np.ndarray:
        """The global state as one float32 vector: each field of `STATE_FIELDS` (tasks/core.py) for
        robots 0 ... max N-1 (field-major, robots padded with 0 and ``present`` = 0 beyond N)."""
        if self.world is None:
            raise ValueError("the env has no state before the first reset(): call reset() first")
        return self.core.state()[0]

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
        # Imported here: matplotlib costs about half a second, and most envs never render.
        from ..rendering import RowRenderer

        if self._renderer is None:
            self._renderer = RowRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        w = self.world
        rays = None
        if self.render_rays:
            points, axes = w.sensor_frames()
            rays = (points, axes, w.ray_distances)
        title = f"{self.metadata['name']}  step {self.num_cycles}"
        return self._renderer.draw(
            self.state_dict(), led=w.led_top, rays=rays, show_messages=self.render_messages, title=title,
            goal_x=self.core.rules.goal_marker_x(self.core, 0),
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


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

    A speed outside ±16.6 (or NaN) is an error; with ``clip_actions=True`` it is clipped to ±16.6
    (NaN stays an error). The simulator multiplies each wheel by 1 + U(-0.027, 0.027) (motor noise)
    and clamps to ±16.6.
    With ``flat_action=True``: ``Box([-16.6, 0], [16.6, 2047], (2,), float32)`` = (speed, message),
    the message rounded to the nearest integer.

    ## Observation space (per agent)
    ``Dict`` (``flat_observation=True``: one ``Box(16,)`` in this order):

    | key           | shape | dtype   | bounds      | meaning                                           |
    |---------------|-------|---------|-------------|---------------------------------------------------|
    | `prox_values` | (7,)  | float32 | 0 ... 4505  | proximity readings, 0 or >= 1000      |
    | `prox_comm`   | (7,)  | float32 | 0 ... 4600  | max communication intensity per sensor |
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
    (``terminate_when_solved``); truncation after `max_cycles` steps (default 40, i.e.
    4 s; the thesis recorded at most 38). Agents leave `agents` when the episode ends.

    ## End robots
    They never move and broadcast `end_message`: they are fixed in the simulator, so an
    inner robot that drives into an end is stopped by it as by a wall.

    ## Infos (per agent)
    ``index``, ``position`` (x, cm), ``goal`` (x, cm), ``distance_to_goal`` (cm), ``goal_colour``
    (1 blue / 0 red), ``colour`` (always -1 here), ``messages_raw`` (behind, front payloads).

    ## Arguments
    See `ThymioRowEnv`; in addition ``reward`` ("progress" or "distance").

    ## Version history
    * v1: one task core for this env and the batched `make_vec_env`. The row of an episode comes
      from (seed, run): ``reset(seed=s)`` draws run 0 of s and the unseeded resets after it runs
      1, 2, ..., so a seed gives other rows and noise than in v0, which drew both from one
      generator. New ``clip_actions``. A string, a bool, or an array of more than one number is no
      longer taken as a number in an action. ``thymio/distribute-v0`` still makes this env, with a
      warning.
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    metadata: ClassVar[dict[str, Any]] = {**ThymioRowEnv.metadata, "name": "thymio_distribute_v1"}
    ACTION_FIELDS = DistributeRules.ACTION_FIELDS

    def __init__(self, *args: Any, reward: Literal["progress", "distance"] = "progress", **kwargs: Any) -> None:
        self._task_rules = DistributeRules(reward)
        self.reward = reward
        super().__init__(*args, **kwargs)

    def _rules(self) -> TaskRules:
        return self._task_rules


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
    +1 per agent and step if its colour is its goal colour after the step, else 0 (range 0 ... 1).

    ## Starting state
    The row of task "distribute". Goal colours: the first ceil(N/2) robots are blue
    (1), the rest red (0); the middle robot of an odd row is blue. The inner robots show no colour
    (-1) until their first action; the ends show their goal colours throughout.

    ## Episode end
    Termination when every inner robot shows its goal colour (``terminate_when_solved``); truncation after `max_cycles` steps (default 40). The colour demonstrations run the
    full episode: pass ``terminate_when_solved=False``.

    ## End robots
    They never move and broadcast `end_message` every step. The hand-written counting protocol
    (`ManualColour`) needs ``end_message=1``; the learned controllers used 0.

    ## Infos (per agent)
    ``index``, ``position``, ``goal``, ``distance_to_goal`` (cm), ``goal_colour``, ``colour``
    (current, -1 before the first step), ``messages_raw`` (behind, front payloads).

    ## Arguments
    See `ThymioRowEnv`.

    ## Version history
    * v1: one task core for this env and the batched `make_vec_env`. The row of an episode comes
      from (seed, run): ``reset(seed=s)`` draws run 0 of s and the unseeded resets after it runs
      1, 2, ..., so a seed gives other rows and noise than in v0, which drew both from one
      generator. New ``clip_actions``. A string, a bool, or an array of more than one number is no
      longer taken as a number in an action. ``thymio/colour-v0`` still makes this env, with a
      warning.
    * v0: first version, on the Enki-faithful pymunk simulator.
    """

    metadata: ClassVar[dict[str, Any]] = {**ThymioRowEnv.metadata, "name": "thymio_colour_v1"}
    ACTION_FIELDS = ColourRules.ACTION_FIELDS

    def _rules(self) -> TaskRules:
        return ColourRules()
