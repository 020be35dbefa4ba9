"""The tasks' controllers (each task's table, thymio_swarm_env/tasks) as torchrl policies
(`TensorDictModule`s) over the per-robot view of the vector env (`imitation.rollouts`), and what
the env's ends must send for them."""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.task import Controller, Task

CONTROLLERS = ("omniscient", "manual")


class _PerRobot(nn.Module):
    """A task's controller over every robot slot (B, M) of the per-robot view: the inputs it reads
    (flattened to one robot axis), its actions written back per robot, with each field's `none`
    value where no agent acts."""

    def __init__(self, task: type[Task], controller: Controller, options: dict[str, Any]) -> None:
        super().__init__()
        self.task, self.controller, self.options = task, controller, options

    def forward(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        *values, inner = tensors
        shape = inner.shape
        inputs = {}
        for key, value in zip(self.controller.reads, values):
            # N is per row: each robot slot gets its row's.
            value = value[..., None].expand(shape) if key == "n_robots" else value
            inputs[key] = value.reshape(-1, *value.shape[len(shape):]).numpy()
        out = self.controller.fn(inputs, **self.options)
        results = []
        for f in self.task.action_fields:
            value = torch.as_tensor(out[f.name]).reshape(shape)
            if f.discrete:
                results.append(torch.where(inner, value.to(torch.int64), torch.full(shape, int(f.none))))
            else:
                # Multiplied, not masked: a slot without an agent keeps the sign of its zero.
                results.append(value.to(torch.float32) * inner)
        return tuple(results)


def expert_policy(task: str, controller: str, *args: Any, **options: Any) -> TensorDictModule:
    """The controller `controller` of task `task`'s table as a per-robot policy module
    (`imitation.rollouts.RobotPolicy` runs it): docs/controllers.md. `args` / `options` are the
    controller's options (``sensing`` of the manual "distribute" one)."""
    task_cls = get_task(task)
    chosen = task_cls.controller(controller)
    module = _PerRobot(task_cls, chosen, chosen.bind(*args, **options))
    # The per-robot view names its inputs as the controllers do (tasks/task.py, PRIVILEGED_KEYS).
    in_keys = [*chosen.reads, "inner"]
    return TensorDictModule(module, in_keys=in_keys, out_keys=[f.name for f in task_cls.action_fields])


def omniscient_distribute() -> TensorDictModule:
    """The omniscient "distribute" expert (docs/controllers.md#omniscient-distribute)."""
    return expert_policy("distribute", "omniscient")


def end_payload(task: str, controller: str) -> int:
    """What the end robots transmit: what the controller needs (1 for the manual colour protocol,
    "informed"), else 0 (docs/tasks.md#end-robots)."""
    needed = get_task(task).controller(controller).end_message
    return 0 if needed is None else needed
