"""The torchrl view of the 2-D task core: B arenas in one world as one torchrl env of batch size (B,).

`make_vec_env("<2-D task>", B)` returns an `ArenaVecEnv`. Its keys follow the row tasks'
(docs/vec_env.md): one group ``"thymio"`` of `n_robots` max agents, observations at
``("thymio", "observation", key)`` (or flat), actions at ``("thymio", "action", field)`` (or
flat), per-agent ``reward``, ``done`` / ``terminated`` / ``truncated`` in the group and at the root,
the privileged per-agent infos at ``("thymio", "info")`` (the state's per-robot fields), the global
state at ``"state"``, with a variable `n_robots` the mask of present agents at ``("thymio", "mask")``,
and partial resets through ``"_reset"``. It is `ThymioVecEnv` over an `ArenaCore` (the same
construction, reset, step and action checks), with the 2-D tasks' infos, state and record.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from ..sim.robot import N_SENSORS
from ..tasks.arena_core import ArenaCore
from .torchrl import GROUP, ThymioVecEnv, VecControllerPolicy


class ArenaVecEnv(ThymioVecEnv):
    """B arenas of a 2-D task in one world, as a torchrl multi-agent env of batch size (B,).

    Args: those of `make_vec_env`. With ``record_robots`` the outputs hold the per-robot record
    "robots" (B, M) that demonstrations keep, keyed as the controllers read it: every observation
    field, every per-robot state field (``positions``, ``angles``, the task's), ``arena`` and
    ``n_robots``, ``message_sender`` (B, M, 7), the slot of the robot heard strongest at each
    receiving sensor (-1 for none), and ``index``, ``mask``, ``inner`` (every robot is an agent:
    ``inner`` is ``mask``); and "row" (B,): ``n_robots``, ``run_id``, ``step``, ``solved``.
    """

    core_class = ArenaCore

    def _info_widths(self) -> dict[str, int]:
        return {name: width for name, width, _, _ in self.core.state_fields if name != "present"}

    def _make_specs(self) -> None:
        # The row view's specs of the observations, actions, rewards and flags hold as they are;
        # the infos and the state are the 2-D task's.
        super()._make_specs()
        b, a = self.num_envs, self.n_agents
        agents = (b, a)
        info = Composite(
            {"index": Unbounded(agents), **{k: Unbounded((*agents, w)) if w > 1 else Unbounded(agents) for k, w in self._info_widths().items()}},
            shape=agents,
        )
        group = self.full_observation_spec[GROUP].clone()
        group["info"] = info
        low, high = self.core.state_bounds()
        observed = {GROUP: group, "state": Bounded(torch.as_tensor(low).expand(b, -1), torch.as_tensor(high).expand(b, -1), (b, len(low)))}
        if self.record_robots:
            observed.update(self._record_specs())
        self.full_observation_spec = Composite(observed, shape=(b,))

    def _record_specs(self) -> dict[str, Composite]:
        b, m = self.num_envs, self.core.n_max
        robots = (b, m)
        # An observation key names what the robot observes, also where the state holds it too.
        observed = {f.name for f in self.task.observation_fields}
        width = {name: w for name, w, _, _ in self.core.state_fields if name not in observed and name != "present"}
        width.update({f.name: f.width for f in self.task.observation_fields}, arena=2, n_robots=1)
        leaves = {k: Unbounded((*robots, w)) if w > 1 or k in {f.name for f in self.task.observation_fields} else Unbounded(robots)
                  for k, w in width.items()}  # fmt: skip
        leaves.update(message_sender=Unbounded((*robots, N_SENSORS), dtype=torch.int64))
        leaves.update(index=Unbounded(robots, dtype=torch.int64), mask=Categorical(2, robots, dtype=torch.bool),
                      inner=Categorical(2, robots, dtype=torch.bool))  # fmt: skip
        row = Composite(n_robots=Unbounded((b,), dtype=torch.int64), run_id=Unbounded((b,), dtype=torch.int64),
                        step=Unbounded((b,), dtype=torch.int64), solved=Categorical(2, (b,), dtype=torch.bool), shape=(b,))  # fmt: skip
        return {"robots": Composite(leaves, shape=robots), "row": row}

    def _record(self, state: np.ndarray) -> dict[str, TensorDict]:
        core = self.core
        b, m = self.num_envs, core.n_max
        f32 = lambda x: torch.from_numpy(np.array(x, dtype=np.float32))
        privileged = core.privileged(state)
        robots = {f.name: f32(f.read(core)) for f in self.task.observation_fields}
        robots.update({k: f32(v) for k, v in privileged.items() if k != "present" and k not in robots})
        # Who was heard: what imitation needs to unroll learned messages through the same links.
        robots["message_sender"] = torch.from_numpy(core.message_sender.copy())
        robots.update(index=torch.from_numpy(np.where(core.mask, np.arange(m)[None, :], 0)), mask=torch.from_numpy(core.mask.copy()),
                      inner=torch.from_numpy(core.mask.copy()))  # fmt: skip
        row = {"n_robots": torch.from_numpy(core.n.copy()), "run_id": torch.from_numpy(core.run_id.copy()),
               "step": torch.from_numpy(core.steps.copy()), "solved": torch.from_numpy(core.solved.copy())}  # fmt: skip
        return {"robots": TensorDict(robots, batch_size=(b, m)), "row": TensorDict(row, batch_size=(b,))}

    def _infos(self, state: np.ndarray) -> TensorDict:
        core = self.core
        b, a = self.num_envs, self.n_agents
        as_f = lambda x: torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
        privileged = core.privileged(state)
        info = {"index": as_f(np.where(core.agent_mask, np.arange(a)[None, :], 0))}
        info.update({k: as_f(privileged[k]) for k in self._info_widths()})
        return TensorDict(info, batch_size=(b, a))


class ArenaControllerPolicy(VecControllerPolicy):
    """A controller of a 2-D task's table as a torchrl policy (``td -> td``) over all arenas of an
    `ArenaVecEnv`: `VecControllerPolicy`, whose privileged inputs are the 2-D task's state fields
    (`ArenaCore.privileged`). Absent agents get zero actions.

    Args:
        env: the vector env; controller: a name in the task's table (``"omniscient"``, ...).
    """

    def _privileged(self, state: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        privileged = self.env.core.privileged(state)
        return privileged["present"] > 0, {k: (lambda v=v: v) for k, v in privileged.items()}
