"""The learned controllers of the 2-D tasks: a per-robot network that pools the messages it hears.

Every robot runs the same weights (decentralised). At step t a robot reads:

* its own observation: `prox_values` / PROX_MAX, `prox_comm` / COMM_MAX, the task's own fields
  (`opinion` of "majority", `source` of "hops") and, where the task observes it, its own last
  message `sent`, decoded;
* per receiving sensor s = 0 ... 6: the message heard there (decoded to [0, 1]), its intensity /
  COMM_MAX, a heard flag and the direction of the sensor (cos, sin of its axis). These go
  through a small shared encoder and are pooled by a masked mean and a masked max over the
  sensors that heard something, so that any number of neighbours fits.

An MLP (two tanh layers of `hidden` units) maps the own inputs and the pooled messages to the
task's actions: wheel targets (cm/s) where the task has wheels, colour logits where it has a colour,
and the message to send, sigmoid in (0, 1), broadcast as the payload `encode_message(m)` =
1 + round(m * 1024): payload 0 is what a robot sends before its first step (nothing said), and
`decode_message` reads both back, 0 for payload 0.
With `gated`, the message is an update of the robot's own last one; with `averaging` as well, the
update can mix in the mean of the messages heard (`ArenaNet`).

The no-communication twin (`communicate=False`) is the same network with every received message
and `sent` held at 0: it still senses its neighbours' presence (intensities), never what they say.

Training (`imitation.arena_training`) unrolls whole recorded episodes through the recorded links
(`ArenaNet.unroll`): the message a robot hears at sensor s at step t is the one its recorded sender
`message_sender[t, i, s]` produced at step t - 1, quantised with a straight-through gradient, as
deployment (`ArenaPolicy`) quantises it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from thymio_swarm_env.envs.arena_torchrl import ArenaVecEnv
from thymio_swarm_env.envs.torchrl import GROUP
from thymio_swarm_env.sim.robot import (
    COMM_MAX,
    MAX_PAYLOAD,
    MAX_WHEEL_SPEED_CM_S,
    N_SENSORS,
    PROX_MAX,
    SENSOR_AXIS_RAD,
)
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arena_core import ARENA_SENSING, ArenaTask
from thymio_swarm_env.tasks.rows import MESSAGE_SCALE

from .files import torch_bytes, write_atomic

#: Version 1: first version. A file of another version is refused.
ARENA_MODEL_FORMAT_VERSION = 1
#: The kinds of 2-D networks: with communication and its no-communication twin.
ARENA_KINDS = ("arena-comm", "arena-silent")
HIDDEN, ENCODER = 64, 16
#: Per-receiver inputs: message, intensity, heard, cos and sin of the sensor's axis.
RECEIVER_INPUTS = 5
_SENSING = {f.name for f in ARENA_SENSING}


def encode_message(m: torch.Tensor) -> torch.Tensor:
    """The payload (int64) of messages m in [0, 1]: 1 + round(m * 1024), so that 0 stays "nothing said"."""
    return 1 + torch.round(m.clamp(0.0, 1.0) * MESSAGE_SCALE).to(torch.int64)


def decode_message(payload: torch.Tensor) -> torch.Tensor:
    """Messages in [0, 1] of payloads (any dtype): (p - 1) / 1024, and 0 for payload 0."""
    p = payload.to(torch.float32)
    return torch.where(p > 0, ((p - 1.0) / MESSAGE_SCALE).clamp(0.0, 1.0), torch.zeros_like(p))


def quantise_straight_through(m: torch.Tensor) -> torch.Tensor:
    """m as its receiver decodes it, round(m * 1024) / 1024, with the gradient of the identity."""
    held = m.detach()
    return m + (torch.round(held * MESSAGE_SCALE) / MESSAGE_SCALE - held)


def _check_size(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in {low} ... {high}, got {value!r}")
    return value


def check_message_options(task: str, communicate: object, gated: object, averaging: object) -> None:
    """ValueError naming the option, unless `communicate`, `gated` and `averaging` are booleans that
    fit together and fit task `task` (`ArenaNet`): a gated message needs a task whose robots observe
    what they sent, and averaging needs a gated message that hears others."""
    observed = arena_task(task).observation_fields
    for name, value in (("communicate", communicate), ("gated", gated), ("averaging", averaging)):
        if type(value) is not bool:
            raise ValueError(f"{name} must be True or False, got {value!r}")
    if gated and not any(f.name == "sent" for f in observed):
        raise ValueError(f"gated must be False for task {task!r}, whose robots do not observe the message they sent")
    if averaging and not gated:
        raise ValueError("averaging must be False unless gated is True: the mean heard enters the gated update of the message")
    if averaging and not communicate:
        raise ValueError("averaging must be False for the no-communication twin (communicate=False), which hears no message")


def arena_task(task: str) -> type[ArenaTask]:
    """The class of the 2-D task `task`; ValueError naming the 2-D tasks for any other name."""
    from .dataset import ARENA_TASKS

    if task not in ARENA_TASKS:
        raise ValueError(f"task must be a 2-D task, one of {ARENA_TASKS}, got {task!r}")
    return get_task(task)


class ArenaNet(nn.Module):
    """The pooled-message network of a 2-D task (module docstring).

    Args:
        task: a 2-D task's name (its observation and action fields shape the network).
        hidden: units of each of the two hidden layers (4 ... 1024).
        encoder: units of the per-receiver encoder (1 ... 256).
        communicate: False makes the no-communication twin.
        gated: the message is a gated update of the robot's own last one (`sent`), m = z sent +
            (1 - z) c, with the gate z and the candidate c in (0, 1) from the network, so that
            holding and averaging a value across steps is easy to learn; only for tasks that
            observe `sent`.
        averaging: (gated only) the candidate mixes in the mean of the messages heard
            (`heard_mean`), c = a mean + (1 - a) c', with a and c' in (0, 1) from the network: the
            update can then be an exact convex combination of the robot's own message and its
            neighbours', as a gossip average is.
    """

    def __init__(
        self, task: str, hidden: int = HIDDEN, encoder: int = ENCODER, communicate: bool = True, gated: bool = False, averaging: bool = False
    ) -> None:
        super().__init__()
        cls = arena_task(task)
        self.task = task
        self.hidden = _check_size("hidden", hidden, 4, 1024)
        self.encoder = _check_size("encoder", encoder, 1, 256)
        check_message_options(task, communicate, gated, averaging)
        self.communicate, self.gated, self.averaging = communicate, gated, averaging
        observed = list(cls.observation_fields)
        #: The task's own observation fields beside the sensing and `sent` (their widths).
        self.extras = tuple((f.name, f.width) for f in observed if f.name not in _SENSING and f.name != "sent")
        self.has_sent = any(f.name == "sent" for f in observed)
        names = [f.name for f in cls.action_fields]
        self.has_wheels = "left" in names
        colour = next((f for f in cls.action_fields if f.name == "colour"), None)
        self.colours = 0 if colour is None else int(colour.high) + 1
        self.action_names = tuple(names)
        n_own = 2 * N_SENSORS + sum(w for _, w in self.extras) + int(self.has_sent)
        self.n_own = n_own
        self.receiver = nn.Linear(RECEIVER_INPUTS, encoder)
        self.layer1 = nn.Linear(n_own + 2 * encoder, hidden)
        self.layer2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, 2 * int(self.has_wheels) + self.colours + 1 + int(gated) + int(averaging))
        angles = torch.as_tensor(SENSOR_AXIS_RAD, dtype=torch.float32)
        self.register_buffer("directions", torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1), persistent=False)

    @property
    def kind(self) -> str:
        """"arena-comm" or, for the twin, "arena-silent"."""
        return ARENA_KINDS[0] if self.communicate else ARENA_KINDS[1]

    def settings(self) -> dict[str, Any]:
        """What `make_arena_model` needs to build this network again."""
        settings = {"task": self.task, "hidden": self.hidden, "encoder": self.encoder, "communicate": self.communicate, "gated": self.gated}
        # Only where it is on: a plain network's file stays byte for byte what it was before the option.
        return settings | {"averaging": True} if self.averaging else settings

    # ------------------------------------------------------------------ inputs
    def own_inputs(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The own inputs (..., n_own) that do not depend on messages, from the observation fields
        (..., width); `sent` is appended by `forward`."""
        parts = [obs["prox_values"].float() / PROX_MAX, obs["prox_comm"].float() / COMM_MAX]
        parts += [obs[name].float().reshape(*obs[name].shape[: obs["prox_values"].dim() - 1], width) for name, width in self.extras]
        return torch.cat(parts, dim=-1)

    def receiver_inputs(self, intensity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per receiving sensor, the inputs but the message (..., 7, 4) and the heard flag (..., 7),
        from the intensities `message_intensity` (..., 7)."""
        heard = intensity > 0
        x = torch.cat([(intensity.float() / COMM_MAX)[..., None], heard.float()[..., None],
                       self.directions.expand(*intensity.shape, 2)], dim=-1)  # fmt: skip
        return x, heard

    # ------------------------------------------------------------------ the network
    def _pooled(self, encoded: torch.Tensor, heard: torch.Tensor) -> torch.Tensor:
        """Masked mean and max (..., 2 E) of the encoded receivers (..., 7, E) that heard something."""
        w = heard.float()[..., None]
        count = w.sum(-2)
        mean = (encoded * w).sum(-2) / count.clamp(min=1.0)
        # tanh lies in (-1, 1): -1 marks a silent sensor, and no sensor heard pools to 0.
        top = torch.where(heard[..., None], encoded, torch.full_like(encoded, -1.0)).amax(-2)
        top = torch.where(count > 0, top, torch.zeros_like(top))
        return torch.cat([mean, top], dim=-1)

    def forward(
        self, own: torch.Tensor, receivers: torch.Tensor, heard: torch.Tensor, received: torch.Tensor, sent: torch.Tensor
    ) -> torch.Tensor:
        """Raw outputs (..., wheels + colours + 1) of one step.

        Args:
            own: (..., n_own) `own_inputs`; receivers, heard: `receiver_inputs`; received: (..., 7)
                the decoded messages heard per sensor; sent: (...) the robot's own last message, decoded.
        """
        if not self.communicate:
            received, sent = torch.zeros_like(received), torch.zeros_like(sent)
        enc = torch.tanh(self.receiver(torch.cat([(received * heard)[..., None], receivers], dim=-1)))
        x = [own, self._pooled(enc, heard)]
        if self.has_sent:
            x.insert(1, sent[..., None])
        h = torch.tanh(self.layer1(torch.cat(x, dim=-1)))
        return self.out(torch.tanh(self.layer2(h)))

    def heard_mean(self, received: torch.Tensor, heard: torch.Tensor, sent: torch.Tensor) -> torch.Tensor:
        """The mean (...) of the decoded messages `received` (..., 7) over the sensors that `heard`
        one (..., 7), or the robot's own last message `sent` (...) where none did: what an
        averaging network's message mixes in (a neighbour heard at several sensors counts at each)."""
        w = heard.float()
        count = w.sum(-1)
        return torch.where(count > 0, (received * w).sum(-1) / count.clamp(min=1.0), sent)

    def message_of(self, raw: torch.Tensor, sent: torch.Tensor, heard_mean: torch.Tensor | None = None) -> torch.Tensor:
        """The message (...) in (0, 1) of raw outputs (..., K) at a step whose `sent` is `sent` (...)
        and, for an averaging network, whose `heard_mean` is `heard_mean` (...)."""
        m = torch.sigmoid(raw[..., -1])
        if self.averaging:
            if heard_mean is None:
                raise ValueError("an averaging network's message needs the mean of the messages heard (heard_mean)")
            a = torch.sigmoid(raw[..., -3])
            m = a * heard_mean + (1.0 - a) * m
        if self.gated:
            z = torch.sigmoid(raw[..., -2])
            m = z * sent + (1.0 - z) * m
        return m if self.communicate else torch.zeros_like(m)

    def heads(self, raw: torch.Tensor, sent: torch.Tensor, heard_mean: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The named outputs of raw outputs (..., K) at steps whose `sent` is `sent` (...) (and
        `heard_mean`, `message_of`): `wheels` (..., 2) cm/s, `colour_logits` (..., C), `message`
        (...) in (0, 1) (the twin's is 0)."""
        out: dict[str, torch.Tensor] = {}
        i = 0
        if self.has_wheels:
            out["wheels"] = raw[..., :2] * MAX_WHEEL_SPEED_CM_S
            i = 2
        if self.colours:
            out["colour_logits"] = raw[..., i : i + self.colours]
        out["message"] = self.message_of(raw, sent, heard_mean)
        return out

    def observe(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One step from the raw observation fields (..., width), payloads as received: `heads`."""
        receivers, heard = self.receiver_inputs(obs["message_intensity"])
        received = decode_message(obs["message_payload"])
        sent = decode_message(obs["sent"][..., 0]) if self.has_sent else torch.zeros(heard.shape[:-1])
        mean = self.heard_mean(received, heard, sent) if self.averaging else None
        return self.heads(self(self.own_inputs(obs), receivers, heard, received, sent), sent, mean)

    def unroll(self, episodes: Mapping[str, torch.Tensor], quantise: bool = True, bptt: int | None = None) -> dict[str, torch.Tensor]:
        """The outputs (`heads`, (B, T, M, ...)) over recorded episodes (B, T, M, ...), messages
        passed through the recorded links `message_sender`: at step t robot i hears at sensor s the
        message that robot `message_sender[:, t, i, s]` produced at t - 1 (0 at t = 0, the initial
        payloads), quantised (straight-through) as deployed; its `sent` is its own message of t - 1.
        With `bptt`, the messages' gradient is cut every `bptt` steps (truncated back-propagation)."""
        own = self.own_inputs(episodes)
        receivers, heard = self.receiver_inputs(episodes["message_intensity"])
        b, steps, m = heard.shape[:3]
        if not self.communicate:
            zero = torch.zeros(heard.shape, dtype=torch.float32)
            return self.heads(self(own, receivers, heard, zero, zero[..., 0]), zero[..., 0], zero[..., 0])
        sender = episodes["message_sender"]
        # Flat indices of the senders in (B * M), so that one gather per step serves every arena.
        flat = (sender.clamp(min=0) + (torch.arange(b) * m).view(b, 1, 1, 1)).reshape(b, steps, -1)
        mask = episodes["mask"].float()
        message = torch.zeros(b, m)
        raws, sents, means = [], [], []
        for t in range(steps):
            if bptt is not None and t % bptt == 0:
                message = message.detach()
            received = message.reshape(-1)[flat[:, t]].view(b, m, N_SENSORS)
            raw = self(own[:, t], receivers[:, t], heard[:, t], received, message)
            mean = self.heard_mean(received, heard[:, t], message) if self.averaging else None
            raws.append(raw)
            sents.append(message)
            means.append(mean)
            new = self.message_of(raw, message, mean)
            message = (quantise_straight_through(new) if quantise else new) * mask[:, t]
        return self.heads(torch.stack(raws, dim=1), torch.stack(sents, dim=1), torch.stack(means, dim=1) if self.averaging else None)


def make_arena_model(
    task: str, *, hidden: int = HIDDEN, encoder: int = ENCODER, communicate: bool = True, gated: bool = False, averaging: bool = False
) -> ArenaNet:
    """A new network of task `task` (the twin with communicate=False), weights from torch's generator."""
    return ArenaNet(task, hidden, encoder, communicate, gated, averaging)


def save_arena_model(model: ArenaNet, path: str | Path, extra: dict | None = None) -> None:
    """Write the weights with the format version, the task (and its version) and the sizes, atomically."""
    payload = {
        "format_version": ARENA_MODEL_FORMAT_VERSION,
        "kind": model.kind,
        "task_version": int(get_task(model.task).version),
        **model.settings(),
        "state_dict": model.state_dict(),
        **(extra or {}),
    }
    write_atomic(path, torch_bytes(payload))


def is_arena_model_file(payload: object) -> bool:
    """Whether a loaded model file's contents are those of a 2-D network."""
    return isinstance(payload, dict) and payload.get("kind") in ARENA_KINDS


def arena_model_from_payload(payload: dict, path: str | Path, task: str | None = None) -> ArenaNet:
    """The network of a model file's contents (`torch.load`ed), checked: format, task, sizes, weights."""
    if payload.get("format_version") != ARENA_MODEL_FORMAT_VERSION:
        raise ValueError(f"{path} is a 2-D model of format {payload.get('format_version')!r}, this version reads format "
                         f"{ARENA_MODEL_FORMAT_VERSION}: train it again")  # fmt: skip
    missing = [k for k in ("task", "task_version", "hidden", "encoder", "communicate", "gated", "state_dict") if k not in payload]
    if missing:
        raise ValueError(f"{path} is not a 2-D model file: it lacks {missing}")
    if task is not None and payload["task"] != task:
        raise ValueError(f"{path} holds a network of task {payload['task']!r}, expected task {task!r}")
    try:
        # Files from before the averaging message have no "averaging": theirs is the plain one.
        model = ArenaNet(payload["task"], payload["hidden"], payload["encoder"], payload["communicate"], payload["gated"],
                         payload.get("averaging", False))  # fmt: skip
    except ValueError as err:
        raise ValueError(f"{path} names no 2-D network of this package: {err}") from None
    version = int(get_task(model.task).version)
    if payload["task_version"] != version:
        raise ValueError(f"{path} was trained on {model.task!r} v{payload['task_version']}, this package has v{version}: train it again")
    from .models import state_dict_mismatch

    mismatch = state_dict_mismatch(model, payload["state_dict"])
    if mismatch:
        raise ValueError(f"{path} does not match the {model.kind} network of task {model.task!r}: {mismatch}")
    model.load_state_dict(payload["state_dict"])
    return model


def load_arena_model(path: str | Path, *, task: str | None = None) -> ArenaNet:
    """Load a network saved by `save_arena_model`, checking its format, task (and `task` if given),
    sizes and weights; ValueError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}: train one with `thymio-swarm train`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 (torch raises several kinds of errors for files that are not checkpoints)
        text = str(err).strip()
        raise ValueError(f"{path} is not a model file ({type(err).__name__}: {text.splitlines()[0] if text else 'unreadable'})") from None
    if not is_arena_model_file(payload):
        raise ValueError(f"{path} is not a 2-D model file (its kind is not one of {ARENA_KINDS})")
    return arena_model_from_payload(payload, path, task)


# ---------------------------------------------------------------------- deployment
class ArenaPolicy:
    """A 2-D network as the policy (``td -> td``) of an `ArenaVecEnv`: every robot runs it on its own
    observation; wheels as output (the env clips them), colour the argmax of the logits, message
    the payload `encode_message(m)` (0 for the twin, which says nothing)."""

    def __init__(self, model: ArenaNet, env: ArenaVecEnv) -> None:
        if env.task.name != model.task:
            raise ValueError(f"the network is of task {model.task!r}, the env runs task {env.task.name!r}")
        self.model = model.eval()
        self.env = env

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get((GROUP, "observation"))
        shape = obs.batch_size
        mask = td.get((GROUP, "mask")) if (GROUP, "mask") in td.keys(include_nested=True) else torch.ones(shape, dtype=torch.bool)
        with torch.no_grad():
            out = self.model.observe({k: obs.get(k) for k in obs.keys()})  # noqa: SIM118 (a TensorDict iterates its batch)
        action: dict[str, torch.Tensor] = {}
        if self.model.has_wheels:
            wheels = out["wheels"] * mask[..., None]
            action["left"], action["right"] = wheels[..., 0].contiguous(), wheels[..., 1].contiguous()
        if self.model.colours:
            action["colour"] = out["colour_logits"].argmax(-1) * mask
        payload = encode_message(out["message"]) if self.model.communicate else torch.zeros(shape, dtype=torch.int64)
        action["message"] = payload.clamp(max=MAX_PAYLOAD) * mask
        td.set((GROUP, "action"), TensorDict({k: action[k] for k in self.model.action_names}, batch_size=shape))
        return td


def arena_policy(model: ArenaNet) -> Any:
    """The policy factory (`imitation.arena_evaluation.PolicyFactory`) of a trained network."""
    return lambda env: ArenaPolicy(model, env)


def load_arena_policy(path: str | Path, *, task: str | None = None) -> Any:
    """The policy factory of the network saved at `path`."""
    return arena_policy(load_arena_model(path, task=task))


__all__ = [
    "ARENA_KINDS", "ARENA_MODEL_FORMAT_VERSION", "ArenaNet", "ArenaPolicy", "arena_policy", "decode_message",
    "encode_message", "load_arena_model", "load_arena_policy", "make_arena_model", "save_arena_model",
]
