"""The PettingZoo view of the 2-D task core: one arena (B = 1) of any registered 2-D task.

`ThymioArenaEnv(task, config)` is the generic view `CoreEnv` (envs/pettingzoo.py) over an
`ArenaCore`, as `ThymioRowEnv` is over a `RowsCore`: the same spaces, reset, step and checks of
actions (the same fields, the same messages); this module adds the 2-D tasks' infos, state and
drawing. Every robot is an agent: ``thymio_0`` ... ``thymio_{N-1}``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from ..tasks import get_task
from ..tasks.arena_core import ArenaConfig, ArenaCore, ArenaTask
from .pettingzoo import CoreEnv


class ThymioArenaEnv(CoreEnv):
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
        self._setup(ArenaCore, task_cls, config, kwargs, ignore_inactive_agent_actions, render_mode, render_messages)

    def _reset_options(self, options: dict | None) -> dict[str, Any]:
        if options:
            gymnasium.logger.warn(f"reset options {sorted(options)} are ignored by the 2-D tasks")
        return {}

    def _infos(self) -> dict[str, dict]:
        privileged = self.core.privileged(self.core.state()[0])
        return {a: {"index": j, **{k: v[j].copy() for k, v in privileged.items() if k != "present"}} for j, a in enumerate(self.agents)}

    def controller_inputs(self, observations: dict[str, Any], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The inputs `keys` of a controller for the agents, in `agents` order: observation keys
        from `observations`, privileged keys from the true state."""
        observed = self.observation_arrays(observations) if {f.name for f in self.task.observation_fields} & set(keys) else {}
        privileged = self.core.privileged(self.core.state()[0])
        return {k: observed[k] if k in observed else privileged[k][: self.n_robots] for k in keys}

    def state_dict(self) -> dict[str, Any]:
        """The state's named fields for the N robots, and ``arena`` (width, height), ``step``."""
        s = self.core.privileged(self.state())
        n = self.n_robots
        out = {k: np.array(v[:n]) for k, v in s.items() if k not in ("present", "arena", "n_robots")}
        return {**out, "arena": tuple(self.core.size[0]), "n_robots": n, "step": self.num_cycles}

    def _draw(self, title: str) -> np.ndarray | None:
        """Draw the arena: walls, obstacles, hulls in their LED colours, messages, the task's goals."""
        from ..rendering import ArenaRenderer

        if self._renderer is None:
            self._renderer = ArenaRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        return self._renderer.draw_arena(self.core, 0, show_messages=self.render_messages, title=title)
