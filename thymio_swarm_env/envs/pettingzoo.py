"""The PettingZoo view of the task core: one row (B = 1) of any registered task, agents as dicts,
gymnasium spaces.

`CoreEnv` is the view of any batched core (tasks/batched.py) of one env slot: it reads the task's
tables (action and observation fields) and runs its rules through the core. `ThymioRowEnv(task,
config)` is it over a `RowsCore`, and adds the row's infos, state, reset options and rendering: the
N-2 inner robots of the row are the agents, named ``thymio_1`` ... ``thymio_{N-2}`` by their index
in the row. `ThymioArenaEnv` (envs/arena_pettingzoo.py) is it over an `ArenaCore`. `ControllerPolicy`
runs a controller of a task's table as a ``policy(observations, env)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from ..sim import World
from ..tasks import get_task
from ..tasks.arguments import check_bool, check_number_list, numeric
from ..tasks.batched import BatchedCore
from ..tasks.config import EnvConfig
from ..tasks.core import RowsCore
from ..tasks.rows import ROW_SPACING_CM, STEPS_PER_SECOND, agent_name, row_from_gaps
from ..tasks.task import Task


class CoreEnv(ParallelEnv):
    """The PettingZoo env of one env slot (B = 1) of a batched core: spaces, reset, step, checks of
    actions, the controllers' formats, the state and rendering's checks. A subclass gives the core
    class and its task family's infos (`_observe`), `controller_inputs`, `state_dict` and `_draw`."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": STEPS_PER_SECOND, "is_parallelizable": True}

    def _setup(
        self,
        core_class: type[BatchedCore],
        task: Any,
        config: Any,
        kwargs: dict[str, Any],
        ignore_inactive_agent_actions: bool,
        render_mode: str | None,
        render_messages: bool,
    ) -> None:
        task_cls = get_task(task)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.task, self.config = core_class.configure(task_cls, config, kwargs)
        self.core = core = core_class(self.task, self.config, 1)
        self.metadata = {**CoreEnv.metadata, "name": f"thymio_{task_cls.name}_v{task_cls.version}"}
        counts = core.counts
        self.n_robots_range = (counts.n_min, counts.n_max)
        self.max_cycles = core.max_cycles
        self.flat_observation = self.config.flat_observation
        self.flat_action = self.config.flat_action
        self.clip_actions = self.config.clip_actions
        self.ignore_inactive_agent_actions = check_bool("ignore_inactive_agent_actions", ignore_inactive_agent_actions)
        self.render_mode = render_mode
        self.render_messages = check_bool("render_messages", render_messages)
        self.possible_agents = [agent_name(core.agent_offset + j) for j in range(core.n_agents)]
        self.agents: list[str] = []
        self._started = False
        # One space object per agent, so that seeding one agent's space does not reseed another's; the
        # dicts as PettingZoo's own envs keep them, which some wrappers read.
        self.observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        low, high = core.state_limits()
        self.state_space = gymnasium.spaces.Box(low, high, low.shape, np.float32)
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def _make_observation_space(self) -> gymnasium.Space:
        fields = self.task.observation_fields
        if self.flat_observation:
            low = np.concatenate([np.full(f.width, f.low, np.float32) for f in fields])
            high = np.concatenate([np.full(f.width, f.high, np.float32) for f in fields])
            return gymnasium.spaces.Box(low, high, dtype=np.float32)
        return gymnasium.spaces.Dict({f.name: gymnasium.spaces.Box(f.low, f.high, (f.width,), np.float32) for f in fields})

    def _make_action_space(self) -> gymnasium.Space:
        if self.flat_action:
            low, high = self.core.action_bounds
            return gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        return gymnasium.spaces.Dict({f.name: f.space() for f in self.task.action_fields})

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.action_spaces:
            raise ValueError(f"unknown agent {agent!r}: the agents are {self.possible_agents[0]} ... {self.possible_agents[-1]}")
        return agent

    # ------------------------------------------------------------------ the episode
    @property
    def world(self) -> World | None:
        """The simulator world of the current episode (None before the first reset)."""
        return self.core.world

    @property
    def n_robots(self) -> int:
        """Robots in the current episode (of a row, ends included)."""
        return int(self.core.n[0])

    @property
    def inner(self) -> np.ndarray:
        """Robot indices of the agents, in the order of `agents` at reset."""
        offset = self.core.agent_offset
        return np.arange(offset, self.n_robots - offset)

    @property
    def num_cycles(self) -> int:
        """Steps taken in the current episode."""
        return int(self.core.steps[0])

    @property
    def run(self) -> int:
        """The run number of the current episode: 0 after ``reset(seed=s)``, then 1, 2, ..."""
        return int(self.core.run_id[0])

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode.

        Args:
            seed: the seed of the starts and the noise. ``reset(seed=s)`` draws run 0 of seed s, and
                the resets after it without a seed draw runs 1, 2, ...: run r's row depends only on
                (s, r), so the batched env (`make_vec_env`) gives the same rows for the same seed.
                Without any seed, one is drawn from the operating system at the first reset.
            options: for a row task, ``{"positions": [x_0, ..., x_{N-1}]}`` (cm, increasing, hulls
                not overlapping) or ``{"gaps": [g_0, ..., g_{N-2}]}`` (free gaps >= 0 cm, row from
                x = 0) give the row explicitly, so that controllers can be compared on the same
                rows. Its length sets N, which must lie in the `n_robots` range. The run number
                still advances. The 2-D tasks take no options (a warning says they are ignored).
        """
        given = self._reset_options(options)
        if seed is not None or not self._started:
            self.core.seed(seed)
            self._started = True
        self.core.reset(**given)
        self.agents = [agent_name(i) for i in self.inner]
        observations, infos = self._observe()
        if self.render_mode == "human":
            self.render()
        return observations, infos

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
        values = np.zeros((1, self.core.n_agents, len(self.task.action_fields)))
        values[0, : len(self.agents)] = [self._parse_action(a, actions[a]) for a in self.agents]
        checked, bad = self.core.check_actions(values, self.clip_actions)
        if bad is not None:
            _, j, col = bad
            f = self.task.action_fields[col]
            where = f"[{col}]" if self.flat_action else f"[{f.name!r}]"
            raise ValueError(
                f"actions[{self.agents[j]!r}]{where} ({f.name}) must be {f.describe()}, got {values[0, j, col]!r}"
                + ("" if self.clip_actions else " (clip_actions=True clips actions to their bounds)")
            )
        return checked

    def _parse_action(self, agent: str, action: Any) -> list[float]:
        fields = self.task.action_fields
        if self.flat_action:
            flat = numeric(action)
            if flat is None:
                raise ValueError(f"actions[{agent!r}] must be an array of {len(fields)} numbers, got {action!r}")
            if flat.shape != (len(fields),):
                raise ValueError(f"actions[{agent!r}] must have shape ({len(fields)},), got {np.shape(action)}")
            return list(flat)
        if not isinstance(action, Mapping) or set(action) != {f.name for f in fields}:
            raise ValueError(f"actions[{agent!r}] must be a dict with keys {[f.name for f in fields]}, got {action!r}")
        out = []
        for f in fields:
            v = numeric(action[f.name])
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
        names = [f.name for f in self.task.action_fields]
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
                for f, c in zip(self.task.action_fields, columns)
            }
        return out

    def observation_arrays(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Stack per-agent observations into one (N-2, ...) array per observation key, in `agents` order."""
        if self.flat_observation:
            flat = np.stack([np.asarray(observations[a], dtype=np.float32) for a in self.agents])
            return self.task.split_observation(flat)
        keys = [f.name for f in self.task.observation_fields]
        return {k: np.stack([np.asarray(observations[a][k], dtype=np.float32) for a in self.agents]) for k in keys}

    def state(self) -> np.ndarray:
        """The global state (the core's `state`) as one float32 vector: each per-robot field of the
        state for robots 0 ... max N-1 (field-major, robots padded with 0 and ``present`` = 0 beyond N)."""
        if self.world is None:
            raise ValueError("the env has no state before the first reset(): call reset() first")
        return self.core.state()[0]

    def render(self) -> np.ndarray | None:
        """Draw the episode (the task family's drawing: `_draw`).

        Returns an RGB array (H, W, 3) uint8 in "rgb_array" mode, None in "human" mode.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; set render_mode='rgb_array' or 'human'")
            return None
        if self.world is None:
            raise ValueError("render() needs an episode: call reset() first")
        return self._draw(f"{self.metadata['name']}  step {self.num_cycles}")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _observe(self) -> tuple[dict[str, Any], dict[str, dict]]:
        """Observations and infos (`_infos`) of the agents, from the core after the last sensing."""
        core, inner = self.core, self.inner
        parts = {f.name: f.read(core)[0, inner].astype(np.float32) for f in self.task.observation_fields}
        if self.flat_observation:
            flat = np.concatenate(list(parts.values()), axis=1)
            observations = dict(zip(self.agents, flat))
        else:
            observations = {a: {k: v[j] for k, v in parts.items()} for j, a in enumerate(self.agents)}
        return observations, self._infos()

    # ------------------------------------------------------------------ the task family's parts
    def _reset_options(self, options: dict | None) -> dict[str, Any]:
        """The keywords of the core's reset from `reset`'s options (checked before any seeding)."""
        raise NotImplementedError

    def _infos(self) -> dict[str, dict]:
        """The infos of the agents, from the core after the last sensing."""
        raise NotImplementedError

    def controller_inputs(self, observations: dict[str, Any], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The inputs `keys` of a controller (tasks/task.py) for the agents, in `agents` order."""
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """The global state's named fields."""
        raise NotImplementedError

    def _draw(self, title: str) -> np.ndarray | None:
        raise NotImplementedError


class ThymioRowEnv(CoreEnv):
    """The PettingZoo env of one row of a task: `CoreEnv` over a `RowsCore` of one row, with the
    row's infos, state, reset options and rendering. The task's docstring
    (`Distribute`, `Colour`) tables its spaces, rewards and episode end.

    Args:
        task: a registered task's name ("distribute", "colour") or a `Task` subclass.
        config: the episodes' settings; or give them as keywords: n_robots, avg_gap, max_cycles,
            sensor_noise, motor_noise, end_message, initial_message, terminate_when_solved,
            clip_actions, flat_observation, flat_action (`EnvConfig`). The other keywords are the
            task's options (``reward`` of "distribute").
        ignore_inactive_agent_actions: accept (and ignore) actions for agents of `possible_agents`
            that are not in the current episode, as torchrl's `PettingZooWrapper` sends them for
            a variable `n_robots`. Names outside `possible_agents` are always an error.
        render_mode: None, "human" or "rgb_array".
        render_rays: draw the central ray of every proximity sensor.
        render_messages: write each robot's transmitted payload above it.
    """

    def __init__(
        self,
        task: str | type[Task],
        config: EnvConfig | None = None,
        *,
        ignore_inactive_agent_actions: bool = False,
        render_mode: str | None = None,
        render_rays: bool = False,
        render_messages: bool = True,
        **kwargs: Any,
    ) -> None:
        self._setup(RowsCore, task, config, kwargs, ignore_inactive_agent_actions, render_mode, render_messages)
        config = self.config
        self.sensor_noise = config.sensor_noise
        self.motor_noise = config.motor_noise
        self.end_message = config.end_message
        self.terminate_when_solved = config.terminate_when_solved
        self.render_rays = check_bool("render_rays", render_rays)
        self.max_n_robots = config.rows.n_max

    # ------------------------------------------------------------------ the row of this episode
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

    def _reset_options(self, options: dict | None) -> dict[str, Any]:
        x = self._row_from_options(options)
        return {"given": None if x is None else {0: x}}

    def _row_from_options(self, options: dict | None) -> np.ndarray | None:
        if options is None:
            return None
        if not isinstance(options, Mapping):
            raise ValueError(f"options must be a dict with 'positions' or 'gaps', got {type(options).__name__}")  # noqa: TRY004
        unknown = set(options) - {"positions", "gaps"}
        if unknown:
            warnings.warn(f"reset options {sorted(unknown)} are ignored; the known options are 'positions' and 'gaps'", stacklevel=4)
        if "positions" in options and "gaps" in options:
            raise ValueError("options must give either 'positions' or 'gaps', not both")
        low, high = self.n_robots_range
        if "gaps" in options:
            gaps = check_number_list("options['gaps']", options["gaps"], low - 1, high - 1, "cm")
            if np.any(gaps < 0):
                raise ValueError(f"options['gaps'] must be free gaps >= 0 cm, got {gaps.tolist()}")
            return row_from_gaps(gaps)
        if "positions" in options:
            x = check_number_list("options['positions']", options["positions"], low, high, "cm")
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

    def controller_inputs(self, observations: dict[str, Any], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The inputs `keys` of a controller (tasks/task.py) for the agents, in `agents` order: the
        observation keys from `observations`, the privileged keys from the true state."""
        keys_observed = {f.name for f in self.task.observation_fields}
        observed = self.observation_arrays(observations) if keys_observed & set(keys) else {}
        s = self.state_dict()
        inner = self.inner
        privileged = {
            "position": lambda: s["positions"][inner],
            "angle": lambda: s["angles"][inner],
            "goal": lambda: s["goals"][inner],
            "goal_colour": lambda: s["goal_colours"][inner],
            "n_robots": lambda: np.full(len(inner), self.n_robots, dtype=np.int64),
        }
        return {k: observed[k] if k in observed else privileged[k]() for k in keys}

    # ------------------------------------------------------------------ observing
    def _infos(self) -> dict[str, dict]:
        """Per agent its row index, position, goal, distance to it, goal colour, colour shown and
        the raw payloads received from behind and from the front."""
        core, inner = self.core, self.inner
        x = core.positions()[0, :, 0]
        behind, front = core.messages[0, :, 0], core.messages[0, :, 1]
        return {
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

    # ------------------------------------------------------------------ rendering
    def _draw(self, title: str) -> np.ndarray | None:
        """Draw the row: hulls in their LED colours, goals, optionally rays and messages."""
        # Imported here: matplotlib costs about half a second, and most envs never render.
        from ..rendering import RowRenderer

        if self._renderer is None:
            self._renderer = RowRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        w = self.world
        rays = None
        if self.render_rays:
            points, axes = w.sensor_frames()
            rays = (points, axes, w.ray_distances)
        return self._renderer.draw(
            self.state_dict(), led=w.led_top, rays=rays, show_messages=self.render_messages, title=title,
            goal_x=self.task.goal_marker_x(self.core, 0),
        )


class ControllerPolicy:
    """A controller of a task's table as a PettingZoo-style policy: ``policy(observations, env)``
    returns every agent's action, for an env of that task (or a wrapper of one).

    Args:
        task: the task's name or class.
        controller: the name of a controller in its table (``"omniscient"``, ``"manual"``).
        args, options: the controller's options (``sensing`` of the manual "distribute" one).
    """

    def __init__(self, task: str | type[Task], controller: str, *args: Any, **options: Any) -> None:
        self.task = get_task(task)
        self.name = controller
        self.controller = self.task.controller(controller)
        self.options = self.controller.bind(*args, **options)

    def __call__(self, observations: dict[str, Any], env: Any) -> dict[str, Any]:
        base = getattr(env, "unwrapped", env)
        # A row env or a 2-D one (envs/arena_pettingzoo.py): both give controller_inputs and make_actions.
        if type(getattr(base, "task", None)) is not self.task or not hasattr(base, "controller_inputs"):
            raise ValueError(f"env must be a {self.task.name!r} env of thymio_swarm_env (or a wrapper of one), got {type(base).__name__}")
        if isinstance(base, ThymioRowEnv):
            self.controller.check_end_message(base.end_message, f"{self.task.name!r} {self.name!r}")
        out = self.controller.fn(base.controller_inputs(observations, self.controller.reads), **self.options)
        return base.make_actions(**out)
