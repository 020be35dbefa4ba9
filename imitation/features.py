"""What a network sees: the choice of sensing and the scales of sensor values and message payloads."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from thymio_swarm_env.sim.robot import BACK_SENSORS
from thymio_swarm_env.tasks import rows

INPUTS = ("prox_values", "prox_comm", "all_sensors")
#: Networks read sensor values divided by this (docs/tasks.md#what-a-robot-observes).
SENSOR_SCALE = 1000.0
#: Networks read a payload p as p / MESSAGE_SCALE (docs/networks.md#deployment).
MESSAGE_SCALE = float(rows.MESSAGE_SCALE)


def sensing(td: TensorDict, input_name: str) -> torch.Tensor:
    """The network input `input_name` (docs/networks.md#distributed-network), divided by `SENSOR_SCALE`: (..., N_SENSORS), or (..., 2 N_SENSORS) for all_sensors."""
    if input_name == "prox_values":
        x = td["prox_values"]
    elif input_name == "prox_comm":
        x = td["prox_comm"]
    elif input_name == "all_sensors":
        x = torch.cat([td["prox_values"], td["prox_comm"]], dim=-1)
    else:
        raise ValueError(f"input must be one of {INPUTS}, got {input_name!r}")
    return x.float() / SENSOR_SCALE


#: How the communicating networks' training passes messages between neighbours: "chain", always
#: (the thesis), or "sensed", only where the robot heard its neighbour in the demonstration.
LINKS = ("chain", "sensed")


def heard(prox_comm: torch.Tensor) -> torch.Tensor:
    """(..., 2) 1.0 where a robot received a message from behind / from the front at that step, else 0.

    Read from its communication intensities (..., N_SENSORS) as the world sorts the messages
    (docs/robot-model.md#communication): a message with intensity on a back sensor comes from
    behind, any other from the front. A free gap beyond the reach of communication, or the blind
    spot of a robot almost touching the one in front, leaves a side silent.
    """
    back = torch.zeros(prox_comm.shape[-1], dtype=torch.bool)
    back[list(BACK_SENSORS)] = True
    behind = prox_comm[..., back].amax(-1) > 0
    front = prox_comm[..., ~back].amax(-1) > 0
    return torch.stack([behind, front], dim=-1).float()
