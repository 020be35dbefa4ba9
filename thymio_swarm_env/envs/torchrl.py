"""The torchrl views of the task core, generic over the registered tasks.

* `make_vec_env(task, num_envs)`: B rows in one world as one torchrl `EnvBase` of batch size (B,),
  vectorised over the rows (docs/vec_env.md), and `VecControllerPolicy`, a task's controller over
  all rows at once.
* `make_torchrl_env(task)`: the PettingZoo env of one row in torchrl's `PettingZooWrapper`, and
  `TorchRLPolicy`, which runs the PettingZoo-style controllers on it.

Both have one agent group, ``"thymio"``, of ``len(possible_agents)`` agents; observations at
``("thymio", "observation", key)`` (Dict observations) or ``("thymio", "observation")`` (flat),
actions at ``("thymio", "action", field)`` or ``("thymio", "action")``, per-agent rewards and
done / terminated / truncated in the group, the privileged per-agent infos at ``("thymio", "info")``,
the global state at ``"state"``, and with a variable `n_robots` the mask of present agents at
``("thymio", "mask")``. The vector env has a leading ``num_envs`` dimension, and each action field
is one value per agent, (B, A) (the wrapper keeps PettingZoo's (A, 1) for a Box field).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from ..rollout import Policy
from ..sim.robot import N_SENSORS
from ..tasks import get_task
from ..tasks.arena_core import ArenaTask
from ..tasks.arguments import check_action_array, check_bool, check_mask
from ..tasks.batched import BatchedCore
from ..tasks.config import EnvConfig
from ..tasks.core import RowsCore, split_state
from ..tasks.rows import AGENT_PREFIX, agent_name
from ..tasks.task import Task
from .pettingzoo import ThymioRowEnv
from .registration import parallel_env

GROUP = AGENT_PREFIX
INFO_KEYS = ("index", "position", "goal", "distance_to_goal", "goal_colour", "colour")


def make_vec_env(task: str | type[Task], num_envs: int, **kwargs: Any) -> ThymioVecEnv:
    """`num_envs` rows of a task as one torchrl env of batch size ``(num_envs,)`` (docs/vec_env.md):
    a `ThymioVecEnv`, or for a 2-D task an `ArenaVecEnv` (the arenas' settings: `ArenaConfig`).

    Args (the keywords are the env class's, keyword-only):
        task: a registered task's name ("distribute", "colour") or a `Task` subclass.
        num_envs: B, the rows stepped together in one world.
        seed: row b draws the runs first_run + b, first_run + b + B, ... of this seed in the order
            of its resets: the rows of the PettingZoo env's ``reset(seed=seed)`` and the resets after it.
        device: where the output tensors live (the simulation runs on the CPU).
        config: the episodes' settings (`EnvConfig`); or give them as keywords: n_robots, avg_gap,
            max_cycles, sensor_noise, motor_noise, end_message, initial_message, first_run,
            terminate_when_solved, clip_actions, flat_observation, flat_action. The other keywords
            are the task's options (``reward`` of "distribute").
        record_robots: add the privileged per-robot record "robots" (B, M) and "row" (B,) that
            demonstrations keep (docs/vec_env.md).
    """
    if issubclass(get_task(task), ArenaTask):
        # A 2-D task (tasks/arena_core.py): the same keys, over arenas (envs/arena_torchrl.py).
        from .arena_torchrl import ArenaVecEnv

        return ArenaVecEnv(task, num_envs, **kwargs)
    return ThymioVecEnv(task, num_envs, **kwargs)


class ThymioVecEnv(EnvBase):
    """B rows of a task in one world, as a torchrl multi-agent env of batch size (B,); see
    `make_vec_env` for the arguments and docs/vec_env.md for the keys. Everything but the agents'
    observations and infos (`_agent_outputs`), the record and the infos' specs reads the core
    through the interface every batched core has (tasks/batched.py): `ArenaVecEnv` is this env
    over an `ArenaCore` (`core_class`).

    Episodes end per row; torchrl's partial resets (``"_reset"``) start new episodes in the rows
    that are done, so collectors and ``rollout(..., break_when_any_done=False)`` run rows whose
    episodes end at different steps.
    """

    #: The version of this view's interface (docs/vec_env.md, version history).
    version: ClassVar[int] = 2
    #: The batched core this view runs (tasks/batched.py).
    core_class: ClassVar[type[BatchedCore]] = RowsCore

    def __init__(
        self,
        task: str | type[Task],
        num_envs: int,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
        config: EnvConfig | None = None,
        record_robots: bool = False,
        **kwargs: Any,
    ) -> None:
        rules, config = self.core_class.configure(get_task(task), config, kwargs)
        self.core = self.core_class(rules, config, num_envs, seed=seed)
        device = _check_device(device)
        super().__init__(batch_size=torch.Size([self.core.num_envs]), device=device)
        self.task = rules
        self.config = config
        self.num_envs = self.core.num_envs
        self.flat_observation = config.flat_observation
        self.flat_action = config.flat_action
        self.clip_actions = config.clip_actions
        self.record_robots = check_bool("record_robots", record_robots)
        self.variable = self.core.counts.variable
        self.n_agents = self.core.n_agents
        self.agent_names = [agent_name(self.core.agent_offset + j) for j in range(self.n_agents)]
        self.group_map = {GROUP: self.agent_names}
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, a = self.batch_size[0], self.n_agents
        agents = (b, a)
        fields = self.task.observation_fields
        bounds = lambda f, edge: torch.full((f.width,), float(np.float32(edge)))
        if self.flat_observation:
            low = torch.cat([bounds(f, f.low) for f in fields])
            high = torch.cat([bounds(f, f.high) for f in fields])
            observation = Bounded(low.expand(*agents, -1), high.expand(*agents, -1), (*agents, len(high)))
        else:
            observation = Composite(
                {
                    f.name: Bounded(bounds(f, f.low).expand(*agents, -1), bounds(f, f.high).expand(*agents, -1), (*agents, f.width))
                    for f in fields
                },
                shape=agents,
            )
        info = Composite({k: Unbounded(agents) for k in INFO_KEYS}, messages_raw=Unbounded((*agents, 2)), shape=agents)
        group = {"observation": observation, "info": info}
        if self.variable:
            group["mask"] = Categorical(2, agents, dtype=torch.bool)
        low, high = self.core.state_limits()
        observed = {GROUP: Composite(group, shape=agents), "state": Bounded(torch.as_tensor(low).expand(b, -1), torch.as_tensor(high).expand(b, -1), (b, len(low)))}
        if self.record_robots:
            observed.update(self._record_specs())
        self.full_observation_spec = Composite(observed, shape=(b,))
        fields = self.task.action_fields
        if self.flat_action:
            lo, hi = self.core.action_bounds
            action = Bounded(
                torch.as_tensor(lo, dtype=torch.float32).expand(*agents, -1), torch.as_tensor(hi, dtype=torch.float32).expand(*agents, -1), (*agents, len(fields))
            )
        else:
            action = Composite(
                {
                    f.name: Categorical(int(f.high) + 1, agents, dtype=torch.int64)
                    if f.discrete
                    else Bounded(float(np.float32(f.low)), float(np.float32(f.high)), agents)
                    for f in fields
                },
                shape=agents,
            )
        self.full_action_spec = Composite({GROUP: Composite(action=action, shape=agents)}, shape=(b,))
        self.full_reward_spec = Composite({GROUP: Composite(reward=Unbounded((*agents, 1)), shape=agents)}, shape=(b,))
        flag = Categorical(2, (b, 1), dtype=torch.bool)
        agent_flag = Categorical(2, (*agents, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag,
            terminated=flag.clone(),
            truncated=flag.clone(),
            **{GROUP: Composite(done=agent_flag, terminated=agent_flag.clone(), truncated=agent_flag.clone(), shape=agents)},
            shape=(b,),
        )

    def _record_specs(self) -> dict[str, Composite]:
        b, m = self.batch_size[0], self.core.n_max
        robots = (b, m)
        return {
            "robots": Composite(
                prox_values=Unbounded((*robots, N_SENSORS)),
                prox_comm=Unbounded((*robots, N_SENSORS)),
                messages=Unbounded((*robots, 2), dtype=torch.int64),
                position=Unbounded((*robots, 2)),
                angle=Unbounded(robots),
                goal=Unbounded(robots),
                distance=Unbounded(robots),
                goal_colour=Unbounded(robots, dtype=torch.int64),
                index=Unbounded(robots, dtype=torch.int64),
                mask=Categorical(2, robots, dtype=torch.bool),
                inner=Categorical(2, robots, dtype=torch.bool),
                shape=robots,
            ),
            "row": Composite(
                n_robots=Unbounded((b,), dtype=torch.int64),
                run_id=Unbounded((b,), dtype=torch.int64),
                step=Unbounded((b,), dtype=torch.int64),
                solved=Categorical(2, (b,), dtype=torch.bool),
                shape=(b,),
            ),
        }

    def _record(self, state: np.ndarray) -> dict[str, TensorDict]:
        """The privileged per-robot record of every row (``record_robots=True``): what demonstrations
        and closed-loop evaluation keep, for all M robot slots, ends and padding included (from the
        core's arrays; `state` is the same step's `core.state()`)."""
        core = self.core
        b, m = self.batch_size[0], core.n_max
        w = core.world
        # Copies: the core updates its arrays in place.
        f32 = lambda x: torch.from_numpy(np.array(x, dtype=np.float32))
        i64 = lambda x: torch.from_numpy(np.array(x, dtype=np.int64))
        robots = TensorDict(
            {
                "prox_values": f32(core.prox_values),
                "prox_comm": f32(core.prox_comm),
                "messages": i64(core.messages),
                "position": f32(core.positions()),
                # Unwrapped, as the simulator has it (the state wraps it to [-pi, pi)).
                "angle": f32(np.where(core.mask, w.angles[core.flat], 0.0)),
                "goal": f32(core.goals),
                "distance": f32(core.distances),
                "goal_colour": i64(core.goal_colours),
                "index": i64(np.where(core.mask, np.arange(m)[None, :], 0)),
                "mask": torch.from_numpy(core.mask.copy()),
                "inner": torch.from_numpy(core.inner.copy()),
            },
            batch_size=(b, m),
        )
        row = TensorDict(
            {"n_robots": i64(core.n), "run_id": i64(core.run_id), "step": i64(core.steps), "solved": torch.from_numpy(core.solved.copy())},
            batch_size=(b,),
        )
        return {"robots": robots, "row": row}

    # ------------------------------------------------------------------ torchrl API
    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """A random action from the action spec, written into `tensordict` if one is given.

        The same draws as torchrl's `EnvBase.rand_action` (each leaf spec's `rand`, in the spec's
        order), assembled without tensordict's generic conversion of every sample, which looks
        for optional packages on disk each time (about a tenth of a millisecond a step).
        """

        def sample(spec: Composite) -> TensorDict:
            leaves = {key: sample(item) if isinstance(item, Composite) else item.rand() for key, item in spec.items()}
            return TensorDict(leaves, batch_size=spec.shape, device=spec.device)

        action = sample(self.full_action_spec)
        if tensordict is None:
            return action
        return tensordict.update(action)

    def _set_seed(self, seed: int | None) -> None:
        # Seeding restarts the run counters: the same seed gives the same rows in the same order.
        self.core.seed(0 if seed is None else seed)

    def reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """torchrl's reset; a ``"_reset"`` mask (docs/vec_env.md) is checked first, and the first reset
        starts every row whatever its mask says (there is no episode yet to keep)."""
        if tensordict is not None:
            self._reset_rows(tensordict)
            if self.core.world is None:
                # torchrl would return only the masked rows' outputs of a reset that started them all.
                tensordict = tensordict.exclude("_reset", (GROUP, "_reset"))
        return super().reset(tensordict, **kwargs)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        # reset(seed=s), as in Gymnasium and PettingZoo: set_seed(s), then every row's first run of seed s.
        seed = kwargs.pop("seed", None)
        if kwargs:
            raise TypeError(f"reset() got unexpected keyword arguments {sorted(kwargs)}: it takes tensordict and seed")
        if seed is not None:
            self.set_seed(seed)
            self.core.reset(None)
            return self._output(with_reward=False)
        self.core.reset(None if tensordict is None else self._reset_rows(tensordict))
        return self._output(with_reward=False)

    def _reset_rows(self, tensordict: TensorDictBase) -> np.ndarray | None:
        """The rows (B,) bool that a ``"_reset"`` mask of `tensordict` asks to reset (None: no mask,
        all rows): a bool tensor of shape (B,) or (B, 1) at the root, or (B, A) or (B, A, 1) in the group."""
        b, a = self.num_envs, self.n_agents
        for key, shapes in (("_reset", ((b,), (b, 1))), ((GROUP, "_reset"), ((b, a), (b, a, 1)))):
            mask = tensordict.get(key, None)
            if mask is None:
                continue
            if not isinstance(mask, torch.Tensor):
                raise ValueError(f"the reset mask {key!r} must be a bool tensor, got a {type(mask).__name__}")  # noqa: TRY004
            # As numpy in its own dtype (numpy has no bfloat16), for the check to name it.
            mask = mask.detach().cpu()
            checked = check_mask(f"the reset mask {key!r}", (mask.float() if mask.dtype == torch.bfloat16 else mask).numpy(), shapes)
            return checked.reshape(b, -1).any(-1)
        return None

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.core.world is None:
            raise ValueError("call reset() before step()")
        # rollout(break_when_all_done=True) marks the rows still running under every done key's
        # parent and takes back only the root's mark: the group's would make this step's entry
        # hold a key the step before's lacks, which the rollout cannot stack.
        tensordict.pop((GROUP, "_neg_step"), None)
        values = self._actions(tensordict)
        checked, bad = self.core.check_actions(values, self.clip_actions)
        if bad is not None:
            row, j, col = bad
            f = self.task.action_fields[col]
            key = (GROUP, "action") if self.flat_action else (GROUP, "action", f.name)
            raise ValueError(
                f"{key} of row {row}, agent {self.agent_names[j]!r} ({f.name}) must be {f.describe()}, got "
                f"{float(values[row, j, col])!r}" + ("" if self.clip_actions else "; make_vec_env(..., clip_actions=True) clips actions to their bounds")
            )
        self.core.step(checked)
        return self._output(with_reward=True)

    def _actions(self, tensordict: TensorDictBase) -> np.ndarray:
        """The agents' actions as the core's (B, A, fields) float64 array: each field (B, A), or the
        flat action (B, A, fields); numbers only, integral for an integer field (unless flat)."""
        action = tensordict.get((GROUP, "action"), None)
        if action is None:
            raise ValueError(f"the tensordict to step holds no {(GROUP, 'action')!r}: set the agents' actions there")
        fields = self.task.action_fields
        agents = (self.num_envs, self.n_agents)
        if self.flat_action:
            return check_action_array(str((GROUP, "action")), _array(action, "flat"), (*agents, len(fields)), discrete=False)
        if not isinstance(action, TensorDictBase):
            raise ValueError(f"{(GROUP, 'action')!r} must hold one tensor per field {[f.name for f in fields]}, got a {type(action).__name__}")  # noqa: TRY004
        columns = []
        for f in fields:
            column = action.get(f.name, None)
            if column is None:
                raise ValueError(
                    f"the action holds no {(GROUP, 'action', f.name)!r}: a {self.task.name!r} action has the fields "
                    f"{[g.name for g in fields]}"
                )
            columns.append(check_action_array(str((GROUP, "action", f.name)), _array(column, f.name), agents, f.discrete))
        return np.stack(columns, axis=-1)

    def _output(self, with_reward: bool) -> TensorDictBase:
        """The env's output after a reset or a step: the task family's observations and infos
        (`_agent_outputs`), then the mask, flags, rewards, state and record every core has."""
        core = self.core
        b, a = self.batch_size[0], self.n_agents
        present = core.agent_mask
        state = core.state()
        group = self._agent_outputs(state)
        if self.variable:
            group["mask"] = torch.from_numpy(present.copy())
        # The flags in numpy, whose small operations cost a fraction of torch's; each is a new array.
        terminated, truncated = core.terminated[:, None], core.truncated[:, None]
        done = terminated | truncated
        absent = ~present[..., None]
        # Agents absent from a row (masked) count as done, as in torchrl's PettingZooWrapper.
        for key, flag in (("terminated", terminated), ("truncated", truncated), ("done", done)):
            group[key] = torch.from_numpy(flag[:, None] | absent)
        if with_reward:
            offset = core.agent_offset
            group["reward"] = torch.from_numpy(np.ascontiguousarray(core.rewards[:, offset : core.n_max - offset, None], dtype=np.float32))
        out = TensorDict(
            {GROUP: TensorDict(group, batch_size=(b, a)), "state": torch.from_numpy(state), "done": torch.from_numpy(done),
             "terminated": torch.from_numpy(terminated.copy()), "truncated": torch.from_numpy(truncated.copy())},
            batch_size=(b,),
        )
        if self.record_robots:
            out.update(self._record(state))
        return out if self.device is None or self.device == torch.device("cpu") else out.to(self.device)

    def _agent_outputs(self, state: np.ndarray) -> dict[str, TensorDictBase]:
        """The agents' ``observation`` (0 for absent agents) and ``info`` (`_infos`) of every env slot."""
        core = self.core
        b, a = self.batch_size[0], self.n_agents
        present = core.agent_mask
        offset = core.agent_offset
        agents = slice(offset, core.n_max - offset)
        as_f = lambda x: torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
        # Agent slot j is robot j + offset, so in a shorter row the first absent slot is its end robot.
        full = bool(present.all())
        absent_slot = lambda x: x if full else np.where(present[..., None], x, 0.0)
        parts = {f.name: absent_slot(f.read(core)[:, agents]) for f in self.task.observation_fields}
        if self.flat_observation:
            observation = as_f(np.concatenate(list(parts.values()), axis=-1))
        else:
            observation = TensorDict({k: as_f(v) for k, v in parts.items()}, batch_size=(b, a))
        return {"observation": observation, "info": self._infos(state)}

    def _infos(self, state: np.ndarray) -> TensorDict:
        """The agents' infos (B, A) of every row: `INFO_KEYS` and the raw payloads received."""
        core = self.core
        b, a = self.batch_size[0], self.n_agents
        present = core.agent_mask
        agents = slice(1, core.n_max - 1)
        as_f = lambda x: torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
        full = bool(present.all())
        absent_slot = lambda x: x if full else np.where(present[..., None], x, 0.0)
        x = core.positions()[:, agents, 0]
        return TensorDict(
            {
                "index": as_f(np.where(present, np.arange(1, core.n_max - 1)[None, :], 0)),
                "position": as_f(np.where(present, x, 0.0)),
                "goal": as_f(core.goals[:, agents] if full else np.where(present, core.goals[:, agents], 0.0)),
                "distance_to_goal": as_f(core.distances[:, agents]),
                "goal_colour": as_f(np.where(present, core.goal_colours[:, agents], 0)),
                "colour": as_f(np.where(present, core.colours[:, agents], 0)),
                "messages_raw": as_f(absent_slot(core.messages[:, agents])),
            },
            batch_size=(b, a),
        )


def _check_device(device: str | torch.device) -> torch.device:
    """`device` as a torch.device that can hold the outputs, or a ValueError that says why not."""
    try:
        checked = torch.device(device)
        if checked.type == "meta":
            raise RuntimeError("a meta device holds no data")
        torch.empty(0, device=checked)
    except (RuntimeError, AssertionError, TypeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"device {str(device)!r} is not available here ({first}); the default is 'cpu'") from None
    return checked


def make_torchrl_env(task: str | type[Task], device: str = "cpu", batched_step: bool = True, **kwargs: Any) -> ThymioPettingZooWrapper:
    """A task's PettingZoo env (one row, or one arena) wrapped for torchrl; `kwargs` go to
    `ThymioRowEnv` (`ThymioArenaEnv` for a 2-D task).

    With a variable `n_robots` the absent agents are masked (``("thymio", "mask")``) and their
    actions ignored; the episode ends when all agents are done. ``batched_step=False`` steps with
    torchrl's own per-agent code instead (the same output, slower).
    """
    env = parallel_env(task, **kwargs)
    variable = env.n_robots_range[0] != env.n_robots_range[1]
    env.ignore_inactive_agent_actions = variable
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


def _array(value: Any, name: str) -> np.ndarray:
    """A tensor of an action as numpy, keeping its kind (bool, int, float, complex) for the checks."""
    if not isinstance(value, torch.Tensor):
        raise ValueError(f"the action {name!r} must be a tensor, got a {type(value).__name__}")  # noqa: TRY004
    value = value.detach().cpu()
    if value.dtype == torch.bool or value.is_complex():
        return value.numpy()
    return value.to(torch.float64 if value.is_floating_point() else torch.int64).numpy()


class VecControllerPolicy:
    """A controller of a task's table as a torchrl policy (``td -> td``) for `make_vec_env`, over all
    rows at once.

    It reads the agents' observations from the tensordict, and the privileged inputs (poses, goals,
    goal colours, N) from ``"state"``. Absent agents (variable N) get zero actions.

    Args:
        env: the vector env (its task, action format and row size).
        controller: the name of a controller in the task's table (``"omniscient"``, ``"manual"``).
        args, options: the controller's options (``sensing`` of the manual "distribute" one).
    """

    def __init__(self, env: ThymioVecEnv, controller: str = "omniscient", *args: Any, **options: Any) -> None:
        self.env = env
        self.name = controller
        self.controller = env.task.controller(controller)
        self.options = self.controller.bind(*args, **options)
        # The ends of a row broadcast `end_message`; the 2-D tasks have no ends.
        if hasattr(env.core, "end_message"):
            self.controller.check_end_message(env.core.end_message, f"{env.task.name!r} {controller!r}")

    def actions(self, td: TensorDictBase) -> np.ndarray:
        """The controller's actions (B, A, fields) for the rows of `td`, in the task's field order."""
        env = self.env
        present, privileged = self._privileged(td.get("state").detach().cpu().numpy())
        shape = present.shape
        observation = self._observations(td)
        inputs = {}
        for key in self.controller.reads:
            value = observation[key] if key in observation else privileged[key]()
            inputs[key] = value.reshape(-1, *value.shape[len(shape):])
        out = self.controller.fn(inputs, **self.options)
        values = np.stack([np.reshape(out[f.name], shape) for f in env.task.action_fields], axis=-1)
        return np.where(present[..., None], values, 0.0)

    def _privileged(self, state: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The agents present (..., A) bool in `state` vectors (..., S), and the privileged inputs
        (..., A, ...) of the agents, each made when a controller reads it."""
        state = split_state(state, self.env.core.n_max)
        present = state["present"][..., 1:-1] > 0
        shape = present.shape
        privileged = {
            "position": lambda: state["positions"][..., 1:-1, :],
            "angle": lambda: state["angles"][..., 1:-1],
            "goal": lambda: state["goals"][..., 1:-1],
            "goal_colour": lambda: state["goal_colours"][..., 1:-1],
            "n_robots": lambda: np.broadcast_to(state["present"].sum(-1, keepdims=True).astype(np.int64), shape),
        }
        return present, privileged

    def _observations(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        observation = td.get((GROUP, "observation"))
        if self.env.flat_observation:
            return self.env.task.split_observation(observation.detach().cpu().numpy())
        return {f.name: observation.get(f.name).detach().cpu().numpy() for f in self.env.task.observation_fields}

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        values = self.actions(td)
        env = self.env
        if env.flat_action:
            action = torch.as_tensor(values, dtype=torch.float32, device=td.device)
        else:
            action = TensorDict(
                {
                    f.name: torch.as_tensor(values[..., i], dtype=torch.int64 if f.discrete else torch.float32)
                    for i, f in enumerate(env.task.action_fields)
                },
                batch_size=values.shape[:-1],
            )
        td.set((GROUP, "action"), action)
        return td
