"""The thesis's networks (docs/networks.md) and their deployment as torchrl policies.

Tensors are laid out (batch, [time,] robot, features), with the robot axis padded to the largest row
and masks marking the agents (`inner`): the ends and the padding never produce a speed, a colour or
a message, and carry the fixed message slot 0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn import functional as F

from thymio_swarm_env.sim.robot import MAX_PAYLOAD, N_SENSORS

from .features import INPUTS, MESSAGE_SCALE, sensing
from .files import torch_bytes, write_atomic

MODEL_KINDS = ("distributed", "communication", "colour")
MODEL_FORMAT_VERSION = 1
HIDDEN = 10
#: The widest hidden layers a network may have.
MAX_HIDDEN = 1024


def check_hidden(hidden: int) -> int:
    """`hidden` if it is a width of the hidden layers: an integer in 1 ... MAX_HIDDEN."""
    if isinstance(hidden, bool) or not isinstance(hidden, int) or not 1 <= hidden <= MAX_HIDDEN:
        raise ValueError(f"hidden must be an integer in 1 ... {MAX_HIDDEN} (the thesis's is {HIDDEN}), got {hidden!r}")
    return hidden


def check_end_message(end_message: int) -> int:
    """`end_message` if it is a payload the end robots can broadcast: an integer in 0 ... MAX_PAYLOAD."""
    if isinstance(end_message, bool) or not isinstance(end_message, int) or not 0 <= end_message <= MAX_PAYLOAD:
        raise ValueError(f"end_message must be an integer payload in 0 ... {MAX_PAYLOAD} (the thesis's is 0), got {end_message!r}")
    return end_message


def _mlp(n_in: int, n_out: int, hidden: int = HIDDEN) -> nn.Sequential:
    check_hidden(hidden)
    return nn.Sequential(
        nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, n_out)
    )


def input_size(input_name: str) -> int:
    """Number of sensing inputs: N_SENSORS for prox_values or prox_comm, twice as many for all_sensors."""
    if input_name not in INPUTS:
        raise ValueError(f"input must be one of {INPUTS}, got {input_name!r}")
    return 2 * N_SENSORS if input_name == "all_sensors" else N_SENSORS


class DistributedNet(nn.Module):
    """Per-robot speed from local sensing only (docs/networks.md#distributed-network): Linear(S,10)-Tanh-Linear(10,10)-Tanh-Linear(10,1).

    `forward(x)` maps sensing (..., S), already divided by SENSOR_SCALE, to the speed (...) in cm/s.
    """

    kind = "distributed"
    #: What the end robots send where it runs: it reads no messages, so the thesis's 0.
    end_message = 0

    def __init__(self, input_name: str = "all_sensors", hidden: int = HIDDEN) -> None:
        super().__init__()
        self.input_name = input_name
        self.hidden = hidden
        self.net = _mlp(input_size(input_name), 1, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Without the modules' calls, each of which costs as much as its op.
        return _Unrolled(self.net)(x).squeeze(-1)


class _RowRecurrentNet(nn.Module):
    """A per-robot module shared by all robots and unrolled over the row and over time (docs/networks.md#communication-network).

    At every step each agent reads [its inputs, message of the robot behind, message of the robot
    in front] from the previous step and outputs (output 0, message); all agents update together.
    The end robots broadcast the fixed payload `end_message` (0 in the thesis).
    """

    end_message: int = 0

    def cell_inputs(self, sensing: torch.Tensor | None, incoming: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def cell(
        self, sensing: torch.Tensor | None, incoming: torch.Tensor, net: nn.Module | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step for every robot: (output 0 (..., M), message in (0, 1) (..., M)); `net` stands in
        for `self.net` (the unroll passes it prepared once for all its steps)."""
        raw, message = (self.net if net is None else net)(self.cell_inputs(sensing, incoming)).unbind(-1)
        return self.output(raw), torch.sigmoid(message)

    def output(self, raw: torch.Tensor) -> torch.Tensor:
        return raw

    def unroll(
        self,
        sensing: torch.Tensor | None,
        inner: torch.Tensor,
        steps: int,
        generator: torch.Generator | None = None,
        quantise: bool = False,
        links: torch.Tensor | None = None,
        *,
        net: Callable[[torch.Tensor], torch.Tensor] | None = None,
        initial: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Unroll over `steps` steps of sequences of rows.

        Args:
            sensing: (B, L, M, S) inputs per step (None for the colour network).
            inner: (B, M) bool, the agents. The ends and padding send the fixed message 0.
            steps: L.
            generator: draws the agents' initial messages from U(0, 1).
            quantise: pass every message through the robots' payload, int(m * 1024) / 1024, with
                a straight-through gradient, so that training sees what deployment does.
            links: (B, L, M, 2) 1 where a robot hears its neighbour behind / in front at a step, 0
                where that message does not arrive (`imitation.features.heard`); None: every
                neighbour is heard, as in a chain.
            net: what stands in for `self.net`: `StackedNets.net` unrolls K networks of this kind
                at once, every tensor then with a leading seed axis (K, B, ...).
            initial: the initial draws (B, M) from U(0, 1), in place of the generator's.

        Returns:
            (outputs, messages), each (B, L, M): output 0 and the message sent at every step
            (0 outside the agents).
        """
        net = _Unrolled(self.net) if net is None else net
        hearing = _hearing(inner.shape[-1], inner.device)
        mask = inner.float()
        # Adding a zero would be exact, but it is one op more per step, forward and backward.
        ends = self.end_message / MESSAGE_SCALE * _ends(inner) if self.end_message else None
        messages = (torch.rand(inner.shape, generator=generator) if initial is None else initial) * mask
        if quantise:
            messages = quantise_straight_through(messages)
        if ends is not None:
            messages = messages + ends
        inputs = [None] * steps if sensing is None else sensing.unbind(-3)
        outputs, sent = [], []
        for t in range(steps):
            incoming = torch.mm(messages.reshape(-1, messages.shape[-1]), hearing).view(*messages.shape, 2)
            if links is not None:
                incoming = incoming * links.select(-3, t)
            out, messages = self.cell(inputs[t], incoming, net)
            messages = messages * mask
            if quantise:
                messages = quantise_straight_through(messages)
            if ends is not None:
                messages = messages + ends
            outputs.append(out)
            sent.append(messages)
        # Masked once for all steps: output t feeds nothing later, so the mask can wait.
        return torch.stack(outputs, dim=-2) * mask.unsqueeze(-2), torch.stack(sent, dim=-2)


def _hearing(robots: int, device: torch.device | None = None) -> torch.Tensor:
    """(M, 2M) 0/1 matrix: messages (B, M) @ it, viewed (B, M, 2), are what each robot receives from
    behind (i - 1) and in front (i + 1), 0 past the row.

    For finite messages and float32 products at full precision (PyTorch's default), every entry of
    the product is one message times 1 plus zeros, and every entry of its gradient the sum of two,
    so both are exact: the same bits as padding, slicing and stacking, in one op forward and one
    backward instead of four each.
    """
    hearing = torch.zeros(robots, robots, 2, device=device)
    i = torch.arange(robots)
    hearing[i[:-1], i[1:], 0] = 1.0
    hearing[i[1:], i[:-1], 1] = 1.0
    return hearing.view(robots, 2 * robots)


def _ends(inner: torch.Tensor) -> torch.Tensor:
    """(B, M) 1.0 at each row's two end robots: the robots next to an agent that are not agents."""
    padded = F.pad(inner, (1, 1))
    return ((padded[..., :-2] | padded[..., 2:]) & ~inner).float()


class _Unrolled:
    """`net` (Linear and elementwise layers) applied to (..., F) as one (rows x robots, F) matrix,
    with each weight transposed once for as many calls as it is kept (a whole unroll).

    This is the arithmetic of nn.Linear on a contiguous input (the addmm of the flattened rows), so
    the results and gradients are the same bit for bit; for layers this small the per-step
    transposes and reshapes it skips cost about a third of a training step, and the modules' own
    calls cost as much as their ops.
    """

    def __init__(self, net: nn.Sequential) -> None:
        self.layers: list = []
        for m in net:
            if isinstance(m, nn.Linear):
                self.layers.append((m.bias, m.weight.t()))
            elif isinstance(m, nn.Tanh):
                # torch.tanh itself: calling the nn.Tanh module costs twice the op.
                self.layers.append(torch.tanh)
            else:
                self.layers.append(m)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for layer in self.layers:
            x = torch.addmm(layer[0], x, layer[1]) if isinstance(layer, tuple) else layer(x)
        return x.view(*shape, x.shape[-1])


#: Below this many multiply-adds per seed (rows x inputs x outputs), PyTorch's batched product
#: runs its own loop instead of the BLAS product that nn.Linear runs.
_SMALL_PRODUCT = 400
#: MKL's matrix product rounds by the alignment of its operands: each seed's slice starts on this
#: many floats (64 bytes, where PyTorch's allocator puts every tensor), as it would alone.
_ALIGN = 16


def _aligned_empty(k: int, rows: int, cols: int) -> torch.Tensor:
    """(K, R, F) whose every seed's (R, F) slice is contiguous and starts on a 64-byte boundary,
    as a tensor of its own would."""
    # At least one float of padding: a batch that is contiguous as a whole takes MKL's batched
    # product, which rounds otherwise than the product of each seed alone.
    return torch.empty_strided((k, rows, cols), ((rows * cols // _ALIGN + 1) * _ALIGN, cols, 1))


def _aligned(x: torch.Tensor) -> torch.Tensor:
    """`x` (K, R, F), or a copy of it, laid out as `_aligned_empty`."""
    k, rows, cols = x.shape
    stride = x.stride()
    if stride[1:] == (cols, 1) and stride[0] % _ALIGN == 0 and stride[0] > rows * cols and x.data_ptr() % (4 * _ALIGN) == 0:
        return x
    return _aligned_empty(k, rows, cols).copy_(x)


def _product(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a @ b per seed, (K, R, N) @ (K, N, F), into an output laid out as `_aligned_empty` (MKL
    rounds by the alignment of its output too; with beta 0 the output's contents are ignored)."""
    return _aligned_empty(a.shape[0], a.shape[1], b.shape[2]).baddbmm_(a, b, beta=0)


class _StackedLinear(torch.autograd.Function):
    """K linear layers at once, each optionally followed by tanh: x (K, R, F), weight (K, H, F) and
    bias (K, H) -> (K, R, H).

    Each seed's slice is computed by the very kernels that nn.Linear's `addmm` and tanh run on it
    alone, on operands laid out and aligned as its own (forward x W^T + b, gradients g W, g^T x and
    the sum of g over rows), so a seed's results are the same bits as training it alone.
    Autograd's own `baddbmm` backward would form the weight's gradient as x^T g, and elementwise
    kernels over K seeds at once split vector and scalar lanes elsewhere, which round differently.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, tanh: bool) -> torch.Tensor:
        x = _aligned(x)
        k, rows, _ = x.shape
        out = _aligned_empty(k, rows, weight.shape[1]).copy_(bias.unsqueeze(1).expand(-1, rows, -1))
        out.baddbmm_(x, weight.transpose(1, 2))
        if tanh:
            out.tanh_()
        ctx.tanh = tanh
        ctx.save_for_backward(x, weight, out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple:
        x, weight, out = ctx.saved_tensors
        # The gradient's reductions and products round by its alignment too.
        if ctx.tanh:
            grad = torch.ops.aten.tanh_backward.grad_input(grad, out, grad_input=_aligned_empty(*out.shape))
        else:
            grad = _aligned(grad)
        grad_x = _product(grad, weight) if ctx.needs_input_grad[0] else None
        return grad_x, _product(grad.transpose(1, 2), x), grad.sum(1), None


class _StackedUnrolled:
    """K networks of one architecture applied to (K, ..., F), seed k's rows by network k: the
    stacked counterpart of `_Unrolled`, its weights stacked once for as many calls as it is kept."""

    def __init__(self, nets: Sequence[nn.Sequential]) -> None:
        self.layers: list[list] = []
        for layers in zip(*nets):
            first = layers[0]
            if isinstance(first, nn.Linear):
                weights, biases = [m.weight for m in layers], [m.bias for m in layers]
                self.layers.append([weights, biases, _aligned(torch.stack(weights)), torch.stack(biases), False])
            elif isinstance(first, nn.Tanh) and self.layers and not self.layers[-1][4]:
                self.layers[-1][4] = True
            else:
                raise TypeError(f"cannot stack a {type(first).__name__} layer here")

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape[:-1]
        x = x.reshape(shape[0], -1, x.shape[-1])
        rows = x.shape[1]
        for weights, biases, weight, bias, tanh in self.layers:
            if rows == 1 or rows * weights[0].numel() < _SMALL_PRODUCT:
                # The batched product computes these (a last batch of one sample, an output layer
                # of a few rows) by another kernel, which rounds differently from nn.Linear's:
                # they go seed by seed.
                x = torch.stack([_seed_layer(r, w, b, tanh) for r, w, b in zip(x, weights, biases)])
            else:
                x = _StackedLinear.apply(x, weight, bias, tanh)
        return x.view(*shape, x.shape[-1])


class _OneUnrolled(_Unrolled):
    """`_Unrolled` of one network on (1, ..., F): its own calls, which cost less than the stacked
    function's, on an input aligned as a tensor of its own (MKL rounds by alignment)."""

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if not x.is_contiguous() or x.data_ptr() % (4 * _ALIGN):
            x = x.contiguous() if not x.is_contiguous() else x.clone()
        return super().__call__(x)


def _seed_layer(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, tanh: bool) -> torch.Tensor:
    out = torch.addmm(bias, x.clone(), weight.t())
    return torch.tanh(out) if tanh else out


class StackedNets:
    """K networks of one kind, input, width and end message, run as one: every tensor carries a
    leading seed axis K, and seed k's slice is what network k computes alone, bit for bit."""

    def __init__(self, models: Sequence[nn.Module]) -> None:
        first = models[0]
        signature = (first.kind, first.input_name, first.hidden, first.end_message)
        for m in models[1:]:
            if (m.kind, m.input_name, m.hidden, m.end_message) != signature:
                raise ValueError(f"networks stack only with one kind, input, hidden and end_message; got {signature} and "
                                 f"{(m.kind, m.input_name, m.hidden, m.end_message)}")
        self.models = list(models)
        self.kind = first.kind

    def net(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """The stacked MLP, with the networks' current weights (prepare it again after a step)."""
        if len(self.models) == 1:
            return _OneUnrolled(self.models[0].net)
        return _StackedUnrolled([m.net for m in self.models])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The distributed networks' speeds (K, ...) from sensing (K, ..., S)."""
        return self.net()(x).squeeze(-1)

    def unroll(
        self, sensing: torch.Tensor | None, inner: torch.Tensor, steps: int, initial: torch.Tensor,
        quantise: bool = False, links: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`_RowRecurrentNet.unroll` of the K communicating networks, each tensor (K, B, ...), with
        the initial draws `initial` (K, B, M)."""
        return self.models[0].unroll(sensing, inner, steps, quantise=quantise, links=links, net=self.net(),
                                     initial=initial)  # fmt: skip


class CommunicationNet(_RowRecurrentNet):
    """Speed and a latent message per robot (docs/networks.md#communication-network): Linear(S+2,10)-Tanh-Linear(10,10)-Tanh-Linear(10,2).

    Output 0 is the speed (cm/s, linear); output 1 through a sigmoid is the message in (0, 1).
    """

    kind = "communication"

    def __init__(self, input_name: str = "all_sensors", hidden: int = HIDDEN, end_message: int = 0) -> None:
        super().__init__()
        self.input_name = input_name
        self.hidden = hidden
        self.end_message = check_end_message(end_message)
        self.net = _mlp(input_size(input_name) + 2, 2, hidden)

    def cell_inputs(self, sensing: torch.Tensor | None, incoming: torch.Tensor) -> torch.Tensor:
        return torch.cat([sensing, incoming], dim=-1)


class ColourNet(_RowRecurrentNet):
    """P(blue) and a latent message from the two received messages only (docs/networks.md#colour-network).

    Linear(2,10)-Tanh-Linear(10,10)-Tanh-Linear(10,2)-Sigmoid: output 0 is P(blue), output 1 the message.
    """

    kind = "colour"
    input_name = "messages"

    def __init__(self, input_name: str = "messages", hidden: int = HIDDEN, end_message: int = 0) -> None:
        super().__init__()
        if input_name != "messages":
            raise ValueError(
                f"the colour network reads only the messages; input must be 'messages', got {input_name!r}"
            )
        self.hidden = hidden
        self.end_message = check_end_message(end_message)
        self.net = _mlp(2, 2, hidden)

    def cell_inputs(self, sensing: torch.Tensor | None, incoming: torch.Tensor) -> torch.Tensor:
        return incoming

    def output(self, raw: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(raw)


NETWORKS: dict[str, type[nn.Module]] = {
    "distributed": DistributedNet,
    "communication": CommunicationNet,
    "colour": ColourNet,
}


def make_model(kind: str, input_name: str, hidden: int = HIDDEN, end_message: int = 0) -> nn.Module:
    """A fresh network of `kind` ("distributed", "communication" or "colour") reading `input_name`,
    with `hidden` units in each of its two hidden layers (the thesis's 10 by default); a
    communicating network also takes the payload `end_message` that the end robots broadcast."""
    if kind not in NETWORKS:
        raise ValueError(f"model must be one of {MODEL_KINDS}, got {kind!r}")
    if kind == "distributed":
        if end_message != 0:
            raise ValueError(f"the distributed network sends no messages: end_message must be 0, got {end_message!r}")
        return DistributedNet(input_name, hidden)
    return NETWORKS[kind](input_name, hidden, end_message)


def save_model(model: nn.Module, path: str | Path, extra: dict | None = None) -> None:
    """Save weights with the network's kind, input and (if not the thesis's) hidden width,
    atomically (temporary file, then rename)."""
    payload = {
        "format_version": MODEL_FORMAT_VERSION,
        "kind": model.kind,
        "input": model.input_name,
        "state_dict": model.state_dict(),
        # Only a width or end message other than the thesis's is written, so that a thesis network's
        # file stays as it was.
        **({"hidden": model.hidden} if model.hidden != HIDDEN else {}),
        **({"end_message": model.end_message} if model.end_message else {}),
        **(extra or {}),
    }
    write_atomic(path, torch_bytes(payload))


def load_model(path: str | Path, *, kind: str | None = None) -> nn.Module:
    """Load a model saved by `save_model`, checking that it matches its network (and `kind` if given)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}: train one with `thymio-swarm train`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several kinds of errors for files that are not checkpoints
        text = str(err).strip()
        if "weights_only" in text:
            # Not torch's advice to load it unrestricted, which would run whatever code the file holds.
            detail = "it holds Python objects other than tensors and plain data, which no model file of this package does"
        else:
            detail = f"{type(err).__name__}: {text.splitlines()[0] if text else 'unreadable'}"
        raise ValueError(f"{path} is not a model file ({detail})") from err
    if not isinstance(payload, dict) or payload.get("format_version") != MODEL_FORMAT_VERSION:
        raise ValueError(f"{path} is not a model file of format {MODEL_FORMAT_VERSION}")
    missing = [k for k in ("kind", "input", "state_dict") if k not in payload]
    if missing:
        raise ValueError(f"{path} is not a model file: it lacks {missing}")
    if kind is not None and payload["kind"] != kind:
        raise ValueError(f"{path} holds a {payload['kind']!r} network, expected {kind!r}")
    try:
        model = make_model(payload["kind"], payload["input"], payload.get("hidden", HIDDEN), payload.get("end_message", 0))
    except ValueError as err:
        raise ValueError(f"{path} names no network of this package: {err}") from None
    mismatch = state_dict_mismatch(model, payload["state_dict"])
    if mismatch:
        raise ValueError(f"{path} does not match the {payload['kind']} network reading {payload['input']}: {mismatch}")
    model.load_state_dict(payload["state_dict"])
    return model


def state_dict_mismatch(model: nn.Module, state: object) -> str | None:
    """What keeps `state` from loading into `model`, in a few words, or None if it fits."""
    if not isinstance(state, dict):
        return f"its weights are a {type(state).__name__}, not a state dict"
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    if missing or unexpected:
        parts = ([f"{len(missing)} missing (first {missing[0]})"] if missing else []) + (
            [f"{len(unexpected)} unexpected (first {unexpected[0]})"] if unexpected else []
        )
        return f"weights {', '.join(parts)}"
    for k, v in expected.items():
        got = state[k]
        if not isinstance(got, torch.Tensor) or got.shape != v.shape:
            shape = tuple(got.shape) if isinstance(got, torch.Tensor) else type(got).__name__
            return f"{k} is {shape} in the file, the network needs {tuple(v.shape)}"
    return None


# ---------------------------------------------------------------------- deployment
def quantise(message: torch.Tensor) -> torch.Tensor:
    """A message in [0, 1] as the payload the robot sends, int(m * 1024) (docs/networks.md#deployment)."""
    return torch.clamp((message * MESSAGE_SCALE).to(torch.int64), 0, MAX_PAYLOAD)


def quantise_straight_through(message: torch.Tensor) -> torch.Tensor:
    """The message as the receiver reads it, payload / 1024, with the gradient of the identity."""
    # Equal to quantise(message) / 1024 bit for bit: floor and the int conversion differ only below
    # 0, which the clamp sends to 0 either way. Staying in float saves two casts per unrolled step,
    # and rounding a detached view keeps it out of the backward graph.
    sent = message.detach()
    return message + (torch.floor(sent * MESSAGE_SCALE).clamp_(0, MAX_PAYLOAD) / MESSAGE_SCALE - sent)


class _Deployed(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, prox_values, prox_comm, messages, inner):
        td = {"prox_values": prox_values, "prox_comm": prox_comm}
        incoming = messages.float() / MESSAGE_SCALE
        with torch.no_grad():
            if isinstance(self.model, DistributedNet):
                out, message = (
                    self.model(sensing(td, self.model.input_name)),
                    torch.zeros_like(inner, dtype=torch.float32),
                )
            else:
                x = None if isinstance(self.model, ColourNet) else sensing(td, self.model.input_name)
                out, message = self.model.cell(x, incoming)
        message = quantise(message) * inner
        if isinstance(self.model, ColourNet):
            colour = torch.where(inner, (out > 0.5).long(), torch.full_like(message, -1))
            return colour, message, out * inner
        return out * inner, message


def deploy(model: nn.Module) -> TensorDictModule:
    """The network as a per-robot policy (`imitation.rollouts.RobotPolicy` runs it on the vector env):
    reads the sensing and the received payloads (/1024),
    writes `speed` (or `colour` and `p_blue`) and the quantised `message` for the agents."""
    in_keys = ["prox_values", "prox_comm", "messages", "inner"]
    out_keys = ["colour", "message", "p_blue"] if isinstance(model, ColourNet) else ["speed", "message"]
    return TensorDictModule(_Deployed(model), in_keys=in_keys, out_keys=out_keys)


def needs_random_start(model: nn.Module) -> bool:
    """Whether the network's agents start from random messages (the communicating networks, docs/networks.md#deployment)."""
    return isinstance(model, _RowRecurrentNet)
