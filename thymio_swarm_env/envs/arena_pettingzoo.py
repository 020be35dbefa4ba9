"""The PettingZoo view of the 2-D task core: one arena (B = 1) of any registered 2-D task.

`ThymioArenaEnv(task, config)` is generic over the `ArenaTask` tables, as `ThymioRowEnv` is over
the row tasks, and shares its parsing of actions and building of spaces (the same fields, the
same messages). Every robot is an agent: ``thymio_0`` ... ``thymio_{N-1}``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from ..sim import World
from ..tasks import get_task
from ..tasks.arena_core import ArenaConfig, ArenaCore, ArenaTask, arena_task_and_config
from ..tasks.arguments import check_bool
from ..tasks.rows import STEPS_PER_SECOND, agent_name
from .pettingzoo import ThymioRowEnv


class ThymioArenaEnv(ParallelEnv):
    """The PettingZoo env of one arena of a 2-D task; the task's docstring (`Spread`, `Majority`,
    `Hops`) tables its spaces, rewards and episode end.

    Args:
        task: a registered 2-D task's name ("spread", "majority", "majority_moving", "hops") or class.
        config: the episodes' settings (`ArenaConfig`); or give them as keywords: n_robots, width,
            height, obstacles, start, max_cycles, sensor_noise, motor_noise, initial_message,
            terminate_when_solved, clip_actions, flat_observation, flat_action.
        ignore_inactive_agent_actions: accept (and ignore) actions for agents of `possible_agents`
            that are not in the current episode (variable `n_robots`).
        render_mode: None, "human" or "rgb_array".
        render_messages: write each robot's transmitted payload beside it.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": STEPS_PER_SECOND, "is_parallelizable": True}

    def __init__(
        self,
        task: str | type[ArenaTask],
        config: ArenaConfig | None = None,
        *,
        ignore_inactive_agent_actions: bool = False,
        render_mode: str | None = None,
        render_messages: bool = True,
        **kwargs: Any,
    ) -> None:
        task_cls = get_task(task)
        if not issubclass(task_cls, ArenaTask):
            raise ValueError(f"task {task_cls.name!r} is a row task: use ThymioRowEnv")  # noqa: TRY004
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.task, self.config = arena_task_and_config(task_cls, config, kwargs)
        self.core = ArenaCore(self.task, self.config, 1)
        self.metadata = {**ThymioArenaEnv.metadata, "name": f"thymio_{task_cls.name}_v{task_cls.version}"}
        layout = self.config.layout
        self.n_robots_range = (layout.n_min, layout.n_max)
        self.max_cycles = self.core.max_cycles
        self.flat_observation = self.config.flat_observation
        self.flat_action = self.config.flat_action
        self.clip_actions = self.config.clip_actions
        self.ignore_inactive_agent_actions = check_bool("ignore_inactive_agent_actions", ignore_inactive_agent_actions)
        self.render_mode = render_mode
        self.render_messages = check_bool("render_messages", render_messages)
        self.possible_agents = [agent_name(i) for i in range(layout.n_max)]
        self.agents: list[str] = []
        self._started = False
        self.observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        low, high = self.core.state_bounds()
        self.state_space = gymnasium.spaces.Box(low, high, low.shape, np.float32)
        self._renderer = None

    # The spaces, the checks of actions and the controllers' formats are the row env's.
    _make_observation_space = ThymioRowEnv._make_observation_space
    _make_action_space = ThymioRowEnv._make_action_space
    observation_space = ThymioRowEnv.observation_space
    action_space = ThymioRowEnv.action_space
    _known = ThymioRowEnv._known
    _parse_actions = ThymioRowEnv._parse_actions
    _parse_action = ThymioRowEnv._parse_action
    make_actions = ThymioRowEnv.make_actions
    observation_arrays = ThymioRowEnv.observation_arrays

    @property
    def world(self) -> World | None:
        """The simulator world of the current episode (None before the first reset)."""
        return self.core.world

    @property
    def n_robots(self) -> int:
        return int(self.core.n[0])

    @property
    def inner(self) -> np.ndarray:
        """Slots of the agents (every robot), in the order of `agents` at reset."""
        return np.arange(self.n_robots)

    @property
    def num_cycles(self) -> int:
        return int(self.core.steps[0])

    @property
    def run(self) -> int:
        """The run of the current episode: 0 after ``reset(seed=s)``, then 1, 2, ..."""
        return int(self.core.run_id[0])

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``reset(seed=s)`` draws run 0 of seed s, the unseeded resets after it
        runs 1, 2, ... (`make_vec_env` gives the same starts for the same seed). `options` is not used."""
        if options:
            gymnasium.logger.warn(f"reset options {sorted(options)} are ignored by the 2-D tasks")
        if seed is not None or not self._started:
            self.core.seed(seed)
            self._started = True
        self.core.reset()
        self.agents = [agent_name(i) for i in self.inner]
        observations, infos = self._observe()
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply every agent's action, advance the simulator by 0.1 s, and observe."""
        if not self._started:
            raise ValueError("call reset() before step()")
        if not self.agents:
            raise ValueError("the episode is over (no agents left): call reset() before step()")
        core = self.core
        core.step(self._parse_actions(actions))
        agents = self.agents
        rewards = dict(zip(agents, core.rewards[0, self.inner].tolist()))
        terminated, truncated = bool(core.terminated[0]), bool(core.truncated[0])
        observations, infos = self._observe()
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, dict.fromkeys(agents, terminated), dict.fromkeys(agents, truncated), infos

    def _observe(self) -> tuple[dict[str, Any], dict[str, dict]]:
        core, n = self.core, self.n_robots
        parts = {f.name: f.read(core)[0, :n].astype(np.float32) for f in self.task.observation_fields}
        names = [agent_name(i) for i in range(n)]
        if self.flat_observation:
            observations = dict(zip(names, np.concatenate(list(parts.values()), axis=1)))
        else:
            observations = {a: {k: v[j] for k, v in parts.items()} for j, a in enumerate(names)}
        privileged = core.privileged(core.state()[0])
        infos = {a: {"index": j, **{k: v[j].copy() for k, v in privileged.items() if k != "present"}} for j, a in enumerate(names)}
        return observations, infos

    def controller_inputs(self, observations: dict[str, Any], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The inputs `keys` of a controller for the agents, in `agents` order: observation keys
        from `observations`, privileged keys from the true state."""
        observed = self.observation_arrays(observations) if {f.name for f in self.task.observation_fields} & set(keys) else {}
        privileged = self.core.privileged(self.core.state()[0])
        return {k: observed[k] if k in observed else privileged[k][: self.n_robots] for k in keys}

    def state(self) -> np.ndarray:
        """The global state (`ArenaCore.state`) of the arena, one float32 vector."""
        if self.world is None:
            raise ValueError("the env has no state before the first reset(): call reset() first")
        return self.core.state()[0]

    def state_dict(self) -> dict[str, Any]:
        """The state's named fields for the N robots, and ``arena`` (width, height), ``step``."""
        s = self.core.privileged(self.state())
        n = self.n_robots
        out = {k: np.array(v[:n]) for k, v in s.items() if k not in ("present", "arena", "n_robots")}
        return {**out, "arena": tuple(self.core.size[0]), "n_robots": n, "step": self.num_cycles}

    def render(self) -> np.ndarray | None:
        """Draw the arena: walls, obstacles, hulls in their LED colours, messages, the task's goals.

        Returns an RGB array (H, W, 3) uint8 in "rgb_array" mode, None in "human" mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; set render_mode='rgb_array' or 'human'")
            return None
        if self.world is None:
            raise ValueError("render() needs an episode: call reset() first")
        from ..rendering import ArenaRenderer

        if self._renderer is None:
            self._renderer = ArenaRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        return self._renderer.draw_arena(self.core, 0, show_messages=self.render_messages, title=f"{self.metadata['name']}  step {self.num_cycles}")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
