"""Running the experts and the networks on `thymio_swarm_env.make_vec_env`, and reading back what a
dataset or an evaluation keeps.

The controllers of this package are `TensorDictModule`s over a per-robot view of a batch of rows
(`robot_view`): per robot (B, M, ...) `prox_values`, `prox_comm`, `messages` (int payloads), `position`, `angle`, `goal`,
`distance`, `goal_colour`, `index`, `mask`, `inner`, for every robot slot, and per row (B,)
`n_robots`, `run_id`, `step`, `solved` (the env's privileged record, ``record_robots=True``). They
write per-robot actions: `speed` (cm/s) or `colour` (-1 where no agent), `message`, and `p_blue`
for the colour network. `RobotPolicy` runs such a module as the env's policy.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import step_mdp

from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.torchrl import GROUP, ThymioVecEnv
from thymio_swarm_env.tasks.rows import RowSpec

#: 4 s at dt = 0.1 (docs/tasks.md).
DEFAULT_MAX_STEPS = 40
TASKS = ("distribute", "colour")
ACTION_KEYS = ("speed", "colour", "message", "p_blue")


def make_env(
    task: Literal["distribute", "colour"],
    rows: RowSpec,
    num_envs: int,
    seed: int,
    *,
    first_run: int = 0,
    max_steps: int = DEFAULT_MAX_STEPS,
    end_payload: int = 0,
    initial_message: Literal["zero", "random"] = "zero",
    terminate_when_solved: bool = False,
    **kwargs: Any,
) -> ThymioVecEnv:
    """The vector env for demonstrations and evaluation: `num_envs` rows from run `first_run` on, with
    the privileged record, and actions clipped to their bounds (a network's speed can exceed
    ±16.6 cm/s; the robot's motors clip it anyway). `kwargs` go to `make_vec_env` (the noise, say)."""
    return make_vec_env(
        task,
        num_envs,
        seed=seed,
        first_run=first_run,
        n_robots=rows.n_robots,
        avg_gap=rows.avg_gap,
        max_cycles=max_steps,
        end_message=end_payload,
        initial_message=initial_message,
        terminate_when_solved=terminate_when_solved,
        clip_actions=True,
        record_robots=True,
        **kwargs,
    )


def robot_view(td: TensorDictBase) -> TensorDict:
    """The per-robot and per-row record of an env output (batch (B,) or (B, T)) as one flat TensorDict
    of the rows' batch, with the policy's actions where `td` holds them."""
    robots, row = td.get("robots"), td.get("row")
    return TensorDict({**robots.to_dict(), **row.to_dict()}, batch_size=row.batch_size)


class RobotPolicy:
    """A per-robot controller (`TensorDictModule`, see the module docstring) as the policy of a
    `ThymioVecEnv`: it reads the record, writes the agents' actions into ``("thymio", "action")``,
    and keeps its per-robot outputs in ``("robots", key)`` for the record."""

    def __init__(self, module: TensorDictModule, env: ThymioVecEnv) -> None:
        self.module = module
        self.fields = env.task.action_fields

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        view = self.module(robot_view(td))
        robots = td.get("robots")
        for key in ACTION_KEYS:
            if key in view.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
                robots.set(key, view.get(key))
        action: dict[str, Any] = {}
        for field in self.fields:
            value = view.get(field.name)[:, 1:-1]
            # The agent slots of a shorter row hold no agent (colour -1 there): the env ignores them.
            action[field.name] = value.long().clamp_min(0) if field.discrete else value.float()
        td.set((GROUP, "action"), TensorDict(action, batch_size=td.get((GROUP, "observation")).shape[:2]))
        return td


def rollout_records(
    env: ThymioVecEnv, policy: RobotPolicy, max_steps: int, *, stop_when_solved: bool = False
) -> tuple[TensorDict, TensorDict]:
    """One episode of every row from a reset of all rows: the per-robot views (rows, steps) of each
    observation S(t) with the action taken at it, and of the observation S(t + 1) after each step.

    The episode lasts `max_steps` steps, or with `stop_when_solved` (and an env that terminates a
    row when solved) until every row has been solved; a row solved earlier goes on being simulated
    and recorded, as rows of one world do.
    """
    steps = []
    with torch.no_grad():
        td = env.reset()
        ended = torch.zeros(env.batch_size, dtype=torch.bool)
        for _ in range(max_steps):
            td = env.step(policy(td))
            steps.append(td)
            ended |= td.get(("next", "done")).reshape(env.batch_size)
            if stop_when_solved and bool(ended.all()):
                break
            td = step_mdp(td, keep_other=False, exclude_action=True, reward_keys=env.reward_keys, done_keys=env.done_keys, action_keys=env.action_keys)
    td = torch.stack(steps, dim=1)
    return robot_view(td), robot_view(td.get("next"))
