"""What a network sees: the choice of sensing and the scales of sensor values and message payloads."""

from __future__ import annotations

import torch
from tensordict import TensorDict

INPUTS = ("prox_values", "prox_comm", "all_sensors")
#: Networks read sensor values divided by this (docs/tasks.md#what-a-robot-observes).
SENSOR_SCALE = 1000.0
#: Networks read a payload p as p / MESSAGE_SCALE (docs/networks.md#deployment).
MESSAGE_SCALE = 1024.0


def sensing(td: TensorDict, input_name: str) -> torch.Tensor:
    """The network input `input_name` (docs/networks.md#distributed-network), divided by 1000: (..., 7) or (..., 14) for all_sensors."""
    if input_name == "prox_values":
        x = td["prox_values"]
    elif input_name == "prox_comm":
        x = td["prox_comm"]
    elif input_name == "all_sensors":
        x = torch.cat([td["prox_values"], td["prox_comm"]], dim=-1)
    else:
        raise ValueError(f"input must be one of {INPUTS}, got {input_name!r}")
    return x.float() / SENSOR_SCALE
