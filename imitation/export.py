"""ONNX export of a trained network's per-robot module, as the thesis ran it on the real robots.

The exported graph is one robot's control step: input `x` (batch, S) for the distributed network,
(batch, S + 2) [sensing / 1000, message from behind, message from front] for the communication
network, (batch, 2) [messages] for the colour network; outputs `speed` (or `p_blue`) and, for the
communicating networks, `message` in (0, 1) (send int(message * 1024)).
"""

from __future__ import annotations

import io
import logging
import warnings
from pathlib import Path

import torch
from torch import nn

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
    outputs = (
        ["speed"]
        if isinstance(model, DistributedNet)
        else (["p_blue", "message"] if model.kind == "colour" else ["speed", "message"])
    )
    example = torch.zeros(1, step_input_size(model))
    # The exporter logs a warning for every torchvision operator it cannot register; none is used here.
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            # torch's exporter warns about its own use of a deprecated pytree class.
            warnings.simplefilter("ignore", FutureWarning)
            program = torch.onnx.export(
                _Step(model).eval(),
                (example,),
                input_names=["x"],
                output_names=outputs,
                dynamic_shapes=({0: torch.export.Dim("batch")},),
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
