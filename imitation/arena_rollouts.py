"""Recording episodes of a 2-D task on `make_vec_env`: what a 2-D dataset keeps per (run, step).

The row tasks' counterpart is `imitation.rollouts`. An entry of a 2-D dataset is the observation
S(t) of every robot (the env's record "robots", `ArenaVecEnv`), with the expert's action at S(t),
batch (runs, steps):

| key                                   | shape         | meaning                                            |
| ------------------------------------- | ------------- | -------------------------------------------------- |
| every observation field of the task   | (M, width)    | `prox_values`, `prox_comm`, `message_payload`, `message_intensity`, the task's (`opinion`, `source`, `sent`) |
| `message_sender`                      | (M, 7) int64  | slot of the robot heard strongest at each receiving sensor, -1 none |
| every state field of the task         | (M, ...)      | `positions`, `angles`, `colours`, `messages` (the payloads broadcast in the step before), the task's (`goals`, `majority`, `hops`, ...) |
| `arena`                               | (M, 2)        | the arena's (width, height), cm                    |
| `index`, `mask`, `inner`              | (M,)          | slot, real robot, agent (every robot is one)       |
| `expert_<field>`                      | (M,)          | the demonstrating controller's action at S(t), one per action field (`expert_left`, `expert_right` cm/s, `expert_colour`, `expert_message`) |
| `n_robots`, `run_id`, `step`          | ()  int64     | the run's N, its run, the step t                   |
| `solved`, `valid`                     | ()  bool      | the task's test at S(t); every step is recorded (True) |

The expert's actions are prefixed so that they are not read as the state's `colours` and
`messages` (what the robots showed and sent at the step before).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import step_mdp

from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaVecEnv
from thymio_swarm_env.envs.torchrl import GROUP
from thymio_swarm_env.tasks.arena_core import ArenaConfig
from thymio_swarm_env.tasks.layouts import ArenaSpec

#: The prefix of the expert's action fields in an entry.
EXPERT_PREFIX = "expert_"


def expert_key(field: str) -> str:
    """The entry key of the expert's action field `field` ('colour' -> 'expert_colour')."""
    return EXPERT_PREFIX + field


def arena_env(
    task: str, layout: ArenaSpec, num_envs: int, seed: int, *, first_run: int = 0, max_steps: int | None = None, noise: bool = True
) -> ArenaVecEnv:
    """The env of a 2-D collection: `num_envs` arenas of (seed, runs first_run, first_run + 1, ...),
    with the record, never terminated when solved, actions clipped to their bounds."""
    config = ArenaConfig(layout=layout, max_cycles=max_steps, sensor_noise=noise, motor_noise=noise, first_run=first_run,
                         terminate_when_solved=False, clip_actions=True)  # fmt: skip
    return make_vec_env(task, num_envs, seed=seed, config=config, record_robots=True)


def entry(td: TensorDictBase, labels: TensorDictBase) -> TensorDict:
    """One step's entries (B,) from an env output `td` (S(t), with its record) and the expert's
    actions `labels` (B, M) at it."""
    robots, row = td.get("robots"), td.get("row")
    out = {k: v.clone() for k, v in robots.items() if k != "n_robots"}
    out.update({expert_key(k): v.clone() for k, v in labels.items()})
    out.update({k: row.get(k).clone() for k in ("n_robots", "run_id", "step", "solved")})
    out["valid"] = torch.ones(row.batch_size, dtype=torch.bool)
    return TensorDict(out, batch_size=row.batch_size)


def record_episode(env: ArenaVecEnv, policy: Any, steps: int, labeller: Any | None = None) -> TensorDict:
    """One episode of every arena from a reset of all: the entries (arenas, steps) of each S(t).

    `policy` (``td -> td``) acts; the labels are the actions it writes at ``("thymio", "action")``,
    unless `labeller` (``td -> TensorDict`` of the expert's actions (B, M)) gives them (DAgger,
    where the learner acts and the expert labels)."""
    out = []
    with torch.no_grad():
        td = env.reset()
        for _ in range(steps):
            td = policy(td)
            labels = labeller(td) if labeller is not None else td.get((GROUP, "action"))
            out.append(entry(td, labels))
            td = env.step(td)
            td = step_mdp(td, keep_other=False, exclude_action=True, reward_keys=env.reward_keys, done_keys=env.done_keys,
                          action_keys=env.action_keys)  # fmt: skip
    return torch.stack(out, dim=1)
