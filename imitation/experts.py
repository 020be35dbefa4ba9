"""Expert controllers as torchrl policies (`TensorDictModule`s) over `RowsEnv` observations."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from .batched_env import MAX_SPEED_CM_S

#: Gain of the omniscient controller (SPEC 4.1): full speed until 1.66 cm from the goal.
OMNISCIENT_GAIN = 10.0


class _OmniscientDistribute(nn.Module):
    def forward(self, position: torch.Tensor, angle: torch.Tensor, goal: torch.Tensor, inner: torch.Tensor):
        # Signed distance to the goal (goal_x, 0) along the heading (SPEC 4.1).
        along = (goal - position[..., 0]) * torch.cos(angle) - position[..., 1] * torch.sin(angle)
        speed = torch.clamp(OMNISCIENT_GAIN * along, -MAX_SPEED_CM_S, MAX_SPEED_CM_S) * inner
        return speed, torch.zeros_like(speed, dtype=torch.int64)


class _OmniscientColour(nn.Module):
    def forward(self, goal_colour: torch.Tensor, inner: torch.Tensor):
        return torch.where(inner, goal_colour, torch.full_like(goal_colour, -1)), torch.zeros_like(goal_colour)


def omniscient_distribute() -> TensorDictModule:
    """The omniscient "distribute" expert (SPEC 4.1): knows every position; sends message 0."""
    return TensorDictModule(
        _OmniscientDistribute(), in_keys=["position", "angle", "goal", "inner"], out_keys=["speed", "message"]
    )


def omniscient_colour() -> TensorDictModule:
    """The omniscient "colour" expert (SPEC 4.2): shows the goal colour from the first step; message 0."""
    return TensorDictModule(_OmniscientColour(), in_keys=["goal_colour", "inner"], out_keys=["colour", "message"])
