"""ONNX export of a trained network's per-robot module, as the thesis ran it on the real robots.

The exported graph is one robot's control step: input `x` (batch, S) for the distributed network,
(batch, S + 2) [sensing / 1000, message from behind, message from front] for the communication
network, (batch, 2) [messages] for the colour network; outputs `speed` (or `p_blue`) and, for the
communicating networks, `message` in (0, 1) (send int(message * 1024)).

A 2-D network (`imitation.arena_models.ArenaNet`) exports its step from the robot's observation
fields as the env gives them (`step_input_names`: `prox_values`, `prox_comm`, `message_payload`,
`message_intensity` (batch, 7) each, then the task's fields such as `opinion` or `source` and
`sent` (batch, 1)), payloads as received; its outputs are `wheels` (batch, 2) cm/s where the task
has wheels, `colour_logits` (batch, C) where it has a colour (show the argmax), and `message`
(batch,) in (0, 1) (send 1 + round(message * 1024); the twin's is 0).
"""

from __future__ import annotations

import io
import logging
import warnings
from pathlib import Path

import torch
from torch import nn

from thymio_swarm_env.sim.robot import N_SENSORS

from .arena_models import ArenaNet
from .files import check_writable, write_atomic
from .models import DistributedNet, input_size


class _Step(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor):
        if isinstance(self.model, DistributedNet):
            return self.model(x)
        out = self.model.net(x)
        return self.model.output(out[..., 0]), torch.sigmoid(out[..., 1])


class _ArenaStep(nn.Module):
    def __init__(self, model: ArenaNet) -> None:
        super().__init__()
        self.model = model
        self.names = step_input_names(model)

    def forward(self, *fields: torch.Tensor):
        out = self.model.observe(dict(zip(self.names, fields)))
        return tuple(out[k] for k in step_output_names(self.model))


def step_input_names(model: ArenaNet) -> list[str]:
    """The inputs of a 2-D network's exported step, in order: the observation fields it reads."""
    return ["prox_values", "prox_comm", "message_payload", "message_intensity", *(n for n, _ in model.extras),
            *(["sent"] if model.has_sent else [])]  # fmt: skip


def step_output_names(model: ArenaNet) -> list[str]:
    """The outputs of a 2-D network's exported step, in order."""
    return [*(["wheels"] if model.has_wheels else []), *(["colour_logits"] if model.colours else []), "message"]


def step_example(model: ArenaNet, batch: int = 1) -> tuple[torch.Tensor, ...]:
    """Zero inputs (batch, width) of a 2-D network's exported step."""
    widths = {"sent": 1, **dict(model.extras)}
    return tuple(torch.zeros(batch, widths.get(name, N_SENSORS)) for name in step_input_names(model))


def step_input_size(model: nn.Module) -> int:
    """Width of the exported graph's input."""
    if isinstance(model, DistributedNet):
        return input_size(model.input_name)
    return 2 if model.kind == "colour" else input_size(model.input_name) + 2


def check_finite(model: nn.Module, source: str | Path = "the model") -> nn.Module:
    """`model` if every weight is finite; else ValueError naming the first weight with NaN or inf.

    A diverged training or an edited file can hold one; the network would run on to NaN speeds and
    messages, which the simulator refuses as actions, and an exported graph would compute NaN."""
    for name, tensor in model.state_dict().items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{source} holds weights that are not finite (NaN or inf) in {name!r}: train it again")
    return model


def export_onnx(model: nn.Module, path: str | Path) -> Path:
    """Write the network's per-robot step to `path` (ONNX), atomically, and check the file. A model
    with weights that are not finite is refused (ValueError) before anything is written."""
    import onnx

    path = Path(path)
    check_finite(model)
    if path.is_dir():
        raise ValueError(f"{path} is a folder: give the path of the .onnx file to write")
    check_writable(path)  # in milliseconds, not after seconds of export
    if isinstance(model, ArenaNet):
        step, inputs, outputs, example = _ArenaStep(model), step_input_names(model), step_output_names(model), step_example(model)
        # forward(*fields): one parameter, whose shapes are a tuple of the fields'.
        shapes = lambda dim: (tuple({0: dim} for _ in example),)
    else:
        outputs = (
            ["speed"]
            if isinstance(model, DistributedNet)
            else (["p_blue", "message"] if model.kind == "colour" else ["speed", "message"])
        )
        step, inputs, example = _Step(model), ["x"], (torch.zeros(1, step_input_size(model)),)
        shapes = lambda dim: ({0: dim},)
    batch = torch.export.Dim("batch")
    # The exporter logs a warning for every torchvision operator it cannot register; none is used here.
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            # torch's exporter warns about its own use of a deprecated pytree class.
            warnings.simplefilter("ignore", FutureWarning)
            # Every input of a 2-D step shares the batch axis, which the exporter names once.
            warnings.filterwarnings("ignore", message=".*axis name.*shares the same shape constraints", category=UserWarning)
            program = torch.onnx.export(
                step.eval(),
                example,
                input_names=inputs,
                output_names=outputs,
                dynamic_shapes=shapes(batch),
                dynamo=True,
                verbose=False,
            )
    finally:
        onnx_logger.setLevel(level)
    # Built and checked in memory, so that only a sound file is written.
    buffer = io.BytesIO()
    program.save(buffer)
    onnx.checker.check_model(onnx.load_from_string(buffer.getvalue()))
    return write_atomic(path, buffer.getvalue())
