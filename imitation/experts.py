"""Expert controllers as torchrl policies (`TensorDictModule`s) over the per-robot view of the vector
env (`imitation.rollouts`), and the choice of expert for a task."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from thymio_swarm_env.tasks.colour import counting_protocol
from thymio_swarm_env.tasks.distribute import manual_distribute_speed, omniscient_distribute_speed

CONTROLLERS = ("omniscient", "manual")


class _OmniscientDistribute(nn.Module):
    def forward(self, position: torch.Tensor, angle: torch.Tensor, goal: torch.Tensor, inner: torch.Tensor):
        speed = omniscient_distribute_speed(position.reshape(-1, 2).double().numpy(), angle.reshape(-1).double().numpy(),
                                            goal.reshape(-1).double().numpy())  # fmt: skip
        speed = torch.as_tensor(speed, dtype=torch.float32).reshape(inner.shape) * inner
        return speed, torch.zeros(inner.shape, dtype=torch.int64)


class _OmniscientColour(nn.Module):
    def forward(self, goal_colour: torch.Tensor, inner: torch.Tensor):
        return torch.where(inner, goal_colour, torch.full_like(goal_colour, -1)), torch.zeros_like(
            goal_colour
        )


def omniscient_distribute() -> TensorDictModule:
    """The omniscient "distribute" expert (docs/controllers.md#omniscient-distribute): knows every position; sends message 0."""
    return TensorDictModule(
        _OmniscientDistribute(), in_keys=["position", "angle", "goal", "inner"], out_keys=["speed", "message"]
    )


def omniscient_colour() -> TensorDictModule:
    """The omniscient "colour" expert (docs/controllers.md#omniscient-colour): shows the goal colour from the first step; message 0."""
    return TensorDictModule(
        _OmniscientColour(), in_keys=["goal_colour", "inner"], out_keys=["colour", "message"]
    )


class _ManualDistribute(nn.Module):
    def __init__(self, sensing: str) -> None:
        super().__init__()
        self.sensing = sensing

    def forward(self, prox_values: torch.Tensor, prox_comm: torch.Tensor, inner: torch.Tensor):
        shape = inner.shape
        speed = manual_distribute_speed(
            prox_values.reshape(-1, 7).numpy(), prox_comm.reshape(-1, 7).numpy(), self.sensing
        )
        speed = torch.as_tensor(speed, dtype=torch.float32).reshape(shape) * inner
        return speed, torch.zeros(shape, dtype=torch.int64)


class _ManualColour(nn.Module):
    def forward(self, messages: torch.Tensor, n_robots: torch.Tensor, inner: torch.Tensor):
        n = n_robots[..., None].expand(inner.shape)
        colour, sent = counting_protocol(messages[..., 0].numpy(), messages[..., 1].numpy(), n.numpy())
        colour = torch.where(inner, torch.as_tensor(colour), torch.full(inner.shape, -1))
        return colour, torch.as_tensor(sent) * inner


def manual_distribute(sensing: str = "all_sensors") -> TensorDictModule:
    """The hand-written proportional controller (docs/controllers.md#manual-distribute) reading `sensing`; message 0."""
    return TensorDictModule(
        _ManualDistribute(sensing),
        in_keys=["prox_values", "prox_comm", "inner"],
        out_keys=["speed", "message"],
    )


def manual_colour() -> TensorDictModule:
    """The counting protocol (docs/controllers.md#counting-protocol); the environment's ends must transmit 1."""
    return TensorDictModule(
        _ManualColour(), in_keys=["messages", "n_robots", "inner"], out_keys=["colour", "message"]
    )


def expert_policy(task: str, controller: str):
    """The expert as a per-robot policy module (`imitation.rollouts.RobotPolicy` runs it)."""
    if controller == "omniscient":
        return omniscient_distribute() if task == "distribute" else omniscient_colour()
    return manual_distribute() if task == "distribute" else manual_colour()


def end_payload(task: str, controller: str) -> int:
    """What the end robots transmit: 1 for the manual colour protocol ("informed"), else 0 (docs/tasks.md#end-robots)."""
    return 1 if (task, controller) == ("colour", "manual") else 0
