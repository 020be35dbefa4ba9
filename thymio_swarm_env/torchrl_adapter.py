"""The tasks in torchrl: a `PettingZooWrapper` with the right options, and the controllers as torchrl policies.

    from thymio_swarm_env.torchrl_adapter import make_torchrl_env, TorchRLPolicy
    env = make_torchrl_env("distribute", n_robots=5, avg_gap=8)
    rollout = env.rollout(40, policy=TorchRLPolicy(OmniscientDistribute(), env))

All agents form one group, ``"thymio"``, of ``len(possible_agents)`` agents; observations are at
``("thymio", "observation", key)`` (Dict observations) or ``("thymio", "observation")`` (flat),
actions at ``("thymio", "action", field)`` or ``("thymio", "action")``, and the global state at
``"state"``.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from .colour import ColourEnv
from .distribute import DistributeEnv
from .rollout import Policy
from .row import AGENT_PREFIX, ThymioRowEnv

TASKS = {"distribute": DistributeEnv, "colour": ColourEnv}


def make_torchrl_env(
    task: Literal["distribute", "colour"], device: str = "cpu", batched_step: bool = True, **kwargs: Any
) -> ThymioPettingZooWrapper:
    """A task wrapped for torchrl; `kwargs` go to the task's constructor.

    With a variable `n_robots` the absent agents are masked (``("thymio", "mask")``) and their
    actions ignored; the episode ends when all agents are done. ``batched_step=False`` steps with
    torchrl's own per-agent code instead (the same output, slower).
    """
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    variable = "n_robots" in kwargs and not isinstance(kwargs["n_robots"], (int, np.integer))
    env = TASKS[task](ignore_inactive_agent_actions=variable, **kwargs)
    wrapper = ThymioPettingZooWrapper(env, return_state=True, use_mask=variable, done_on_any=False, device=device)
    wrapper.batched_step = batched_step
    return wrapper


class ThymioPettingZooWrapper(PettingZooWrapper):
    """torchrl's `PettingZooWrapper`, fitted to the row tasks.

    * At reset torchrl needs an observation for every agent of `possible_agents`: the agents absent
      from an episode with fewer robots get zeros (and are masked out).
    * `_step` fills the group's tensors from arrays stacked over the agents, where torchrl's encodes
      and copies every agent's observation, reward, flags and infos one at a time through its specs
      (3 to 28 ms per step for 5 to 50 robots). The output is the same; the tests compare the two.
      The tasks have no action masks, which torchrl's step also handles.
    """

    def _reset_parallel(self, **kwargs: Any) -> tuple[dict, dict]:
        observations, infos = super()._reset_parallel(**kwargs)
        task = self._env.unwrapped
        template = infos[task.agents[0]]
        for agent in task.possible_agents:
            if agent not in observations:
                observations[agent] = _zeros(observations[task.agents[0]])
                infos[agent] = _zeros(template)
        return observations, infos

    #: Fill the outputs from stacked arrays; False steps with torchrl's own per-agent code.
    batched_step = True

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self.batched_step:
            return super()._step(tensordict)
        observations, rewards, terminations, truncations, infos = self._step_parallel(tensordict)
        out = self.cached_step_output_zero.clone()
        self._update_agent_mask(out)
        for group, names in self.group_map.items():
            live = [a for a in names if a in observations]
            rows = torch.as_tensor([names.index(a) for a in live], dtype=torch.long)
            data = out.get(group)
            obs = data.get("observation")
            if isinstance(obs, TensorDictBase):
                for key in obs.keys():  # noqa: SIM118 (iterating a TensorDict runs over its batch)
                    obs.get(key)[rows] = _stack(obs.get(key), [observations[a][key] for a in live])
            else:
                obs[rows] = _stack(obs, [observations[a] for a in live])
            data.get("reward")[rows] = _stack(data.get("reward"), [rewards[a] for a in live])
            terminated = torch.as_tensor([bool(terminations[a]) for a in live]).reshape(-1, 1)
            truncated = torch.as_tensor([bool(truncations[a]) for a in live]).reshape(-1, 1)
            # Agents absent from this episode (masked) count as done, as in torchrl's step.
            data.get("terminated")[:] = True
            data.get("truncated")[:] = True
            data.get("done")[:] = True
            data.get("terminated")[rows] = terminated
            data.get("truncated")[rows] = truncated
            data.get("done")[rows] = terminated | truncated
            info = data.get("info", None)
            if info is not None:
                for key in info.keys():  # noqa: SIM118
                    info.get(key)[rows] = _stack(info.get(key), [infos[a][key] for a in live])
        done, terminated, truncated = self._aggregate_done(out, use_any=self.done_on_any)
        out.set("done", done)
        out.set("terminated", terminated)
        out.set("truncated", truncated)
        if self.return_state:
            out.set("state", self.observation_spec["state"].encode(self.state()))
        return out


def _stack(target: torch.Tensor, values: list) -> torch.Tensor:
    """Per-agent values as one tensor shaped and typed for `target`'s rows of those agents."""
    return torch.as_tensor(np.asarray(values), dtype=target.dtype, device=target.device).reshape((len(values), *target.shape[1:]))


def _zeros(example: Any) -> Any:
    """Zeros shaped like an observation or an info (a dict of arrays or numbers, or an array)."""
    if isinstance(example, dict):
        return {k: _zeros(v) for k, v in example.items()}
    return np.zeros_like(np.asarray(example))


class TorchRLPolicy:
    """Runs a ``policy(observations, env)`` controller as a torchrl policy (``td -> td``) on a
    `PettingZooWrapper` of a task.

    The observations are read from the tensordict; the omniscient controllers also read the state
    of the wrapped env, so the policy must run on the same env instance as the wrapper (as in
    ``env.rollout`` or a single-env `Collector`). Absent agents (variable N) get zero actions.
    """

    def __init__(self, policy: Policy, env: PettingZooWrapper, group: str = AGENT_PREFIX) -> None:
        self.policy = policy
        self.env = env
        self.group = group
        # Made once: building a zero action from the spec costs more than the controller.
        self._zero_action = env.full_action_spec[group, "action"].zero()

    @property
    def _task(self) -> ThymioRowEnv:
        # torchrl keeps the wrapped env in `_env`; it has no public accessor.
        return self.env._env.unwrapped

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        task = self._task
        observation = td.get((self.group, "observation"))
        rows = [task.possible_agents.index(a) for a in task.agents]
        if task.flat_observation:
            flat = observation.cpu().numpy()
            obs = {a: flat[r] for a, r in zip(task.agents, rows)}
        else:
            arrays = {k: v.cpu().numpy() for k, v in observation.items()}
            obs = {a: {k: v[r] for k, v in arrays.items()} for a, r in zip(task.agents, rows)}
        actions = self.policy(obs, task)
        action = self._zero_action.clone()
        if task.flat_action:
            action[rows] = _stack(action, [actions[a] for a in task.agents])
        else:
            for field in action.keys():  # noqa: SIM118 (iterating a TensorDict runs over its batch)
                target = action.get(field)
                target[rows] = _stack(target, [actions[a][field] for a in task.agents])
        td.set((self.group, "action"), action)
        return td
