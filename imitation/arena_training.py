"""Behavioural cloning of a 2-D task's expert by the pooled-message network (`imitation.arena_models`).

Every batch is a set of whole recorded episodes, unrolled step by step through the recorded links
(`ArenaNet.unroll`): the messages are a latent variable, learnt by back-propagation through time
and across robots; the loss is the imitation of the expert's actions, the mean squared error
of the wheel targets (in units of the largest wheel speed) and the cross-entropy of the colour,
over the real robots and every step; with `agreement` > 0, a term for the colour agreement of
robots that hear each other is added (`agreement_loss`). The twin (`communicate=False`) trains on
the same data.

A run writes into its output folder, as the row networks' training does (`imitation.training`):

    train_config.json   the configuration, the dataset it was trained on, the package version
    losses.csv          epoch, train_loss, val_loss, seconds
    checkpoint.pt       the latest epoch (weights, optimiser, random state, history), to resume
    model.pt            the weights with the lowest loss on the dataset's val split so far

Every file is replaced atomically, under the folder's lock; the same configuration and data give
the same files, bit for bit; a run killed at any moment resumes from its last finished epoch.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Protocol

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm.auto import tqdm

from thymio_swarm_env import __version__
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S

from .arena_models import (
    ENCODER,
    HIDDEN,
    ArenaNet,
    arena_task,
    check_message_options,
    load_arena_model,
    make_arena_model,
    save_arena_model,
)
from .arena_rollouts import expert_key
from .files import locked, torch_bytes, write_atomic
from .models import state_dict_mismatch
from .training import CheckpointError, TrainResult

#: How the loss weighs the steps of an episode (`ArenaTrainConfig.weighting`).
WEIGHTINGS = ("uniform", "ramp")
#: How the learning rate goes over the epochs (`ArenaTrainConfig.schedule`, `learning_rate`).
SCHEDULES = ("constant", "cosine")
#: The fields a resumed run may change: it goes on to more epochs.
RESUMABLE = ("epochs",)


@dataclass(frozen=True)
class ArenaTrainConfig:
    """How to train one 2-D network.

    Attributes:
        task: the 2-D task ("majority", "majority_moving", "hops", "spread").
        communicate: False trains the no-communication twin.
        hidden, encoder, gated, averaging: the network's sizes and message update (`ArenaNet`);
            averaging False, the default, is left out of the written configuration, as for
            `agreement`.
        epochs: passes over the training episodes (1 ... 100000).
        batch_size: episodes per gradient step (1 ... 100000).
        lr: Adam's learning rate, in (0, 1): the rate throughout, or at the first epoch.
        schedule: "constant", or "cosine": the rate of epoch e is lr * (1 + cos(pi e / epochs)) / 2,
            from lr down to nearly 0 at the last epoch (`learning_rate`), so that the last epochs
            settle where a constant rate keeps jumping about. "constant" is left out of the
            written configuration, so that such runs' files stay what they were.
        seed: seeds the weights and the shuffling (an integer >= 0).
        bptt: None back-propagates through whole episodes; k cuts the messages' gradient every k
            steps (truncated back-propagation through time, 1 ... 100000).
        clip: the largest norm of a step's gradient (> 0), which keeps long unrolls stable.
        weighting: how the loss weighs the steps of an episode: "uniform", or "ramp", in proportion
            to t + 1, so that the end of an episode, where the score is taken and the expert's
            knowledge can have reached every robot, counts most.
        init: a model.pt of the same network whose weights start the training (DAgger's warm
            start); None starts from random weights.
        agreement: the weight (>= 0) of `agreement_loss`, added to the imitation loss (and to the
            val loss that picks the epoch); 0 trains on the imitation loss alone, as before the
            term existed (and leaves it out of the written configuration, so that such runs' files
            stay what they were).
    """

    task: str
    communicate: bool = True
    hidden: int = HIDDEN
    encoder: int = ENCODER
    gated: bool = False
    epochs: int = 40
    batch_size: int = 16
    lr: float = 3e-3
    seed: int = 0
    bptt: int | None = None
    clip: float = 1.0
    weighting: str = "uniform"
    init: str | None = None
    agreement: float = 0.0
    averaging: bool = False
    schedule: str = "constant"

    def __post_init__(self) -> None:
        check_message_options(self.task, self.communicate, self.gated, self.averaging)
        for name, low, high in (("hidden", 4, 1024), ("encoder", 1, 256), ("epochs", 1, 100_000), ("batch_size", 1, 100_000)):
            _integer(name, getattr(self, name), low, high)
        if self.bptt is not None:
            _integer("bptt", self.bptt, 1, 100_000)
        _integer("seed", self.seed, 0, 2**63 - 2)
        for name, high in (("lr", 1.0), ("clip", math.inf)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < high:
                raise ValueError(f"{name} must be a number in (0, {high:g}), got {value!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")
        if isinstance(self.agreement, bool) or not isinstance(self.agreement, (int, float)) or not 0 <= self.agreement < math.inf:
            raise ValueError(f"agreement must be a number >= 0 (the weight of the agreement term), got {self.agreement!r}")
        if self.agreement and not any(f.name == "colour" for f in arena_task(self.task).action_fields):
            raise ValueError(f"agreement must be 0 for task {self.task!r}, whose robots show no colour")
        if self.init is not None and not isinstance(self.init, str):
            raise ValueError(f"init must be the path of a model.pt (a str) or None, got {self.init!r}")

    @property
    def kind(self) -> str:
        """The network's kind: "arena-comm", or "arena-silent" for the twin."""
        return "arena-comm" if self.communicate else "arena-silent"

    def model(self) -> ArenaNet:
        """A new network of this configuration (weights from torch's generator)."""
        return make_arena_model(self.task, hidden=self.hidden, encoder=self.encoder, communicate=self.communicate, gated=self.gated,
                                averaging=self.averaging)  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for name in ("agreement", "averaging"):
            if not d[name]:
                del d[name]
        if d["schedule"] == "constant":
            del d["schedule"]
        return d

    @classmethod
    def from_json(cls, d: dict) -> ArenaTrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def learning_rate(config: ArenaTrainConfig, epoch: int) -> float:
    """Adam's learning rate in epoch `epoch` (0 ... epochs - 1) of `config`'s schedule."""
    if config.schedule == "cosine":
        return config.lr * (1 + math.cos(math.pi * epoch / config.epochs)) / 2
    return config.lr


def _integer(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in {low} ... {high}, got {value!r}")
    return value


#: The chosen settings per task (chosen on the datasets' val split and `seeds.dagger_validation`
#: rows, docs/dataset.md#2-d-networks-and-their-training); `dataclasses.replace` sets the seed, `twin` the twin.
ARENA_TRAINING: dict[str, ArenaTrainConfig] = {
    # A gated message and a loss weighed towards the end of the episode: the plain network settles
    # into fixed messages within 10 steps, its share of right robots on the val split stuck at 84 %
    # from step 10 on; the gated one's goes on growing (79 % at step 10, 87 % at the end; 300 runs).
    # And an agreement term of weight 10: on 200 episodes of `seeds.dagger_validation(0)` it solves
    # 70.0 % of majority's runs at N = 9 and 67.0 % at 18, against 61.0 % and 60.5 % without
    # (weights 1 and 3: 61.0 / 57.5 % and 66.5 / 68.0 %); the robots each right about as often,
    # they now are right or wrong together.
    # And the averaging message (`ArenaNet`), which can mix the mean heard into the robot's own:
    # a run's messages end closer together (their spread over the robots at the last step, 0.08
    # against 0.12 at N = 18), and the swarm agrees on the majority at some step from step 30 on in
    # 78.5 % of the runs at 18 (gossip's 78.5 %) against 70.5 %. On the same rows it solves 73.5 % at
    # N = 9 and 75.5 % at 18 (gossip: 71.0 and 78.5 %), +8.5 points [+4.1, +12.9] at 18 against the
    # plain message, paired.
    "majority": ArenaTrainConfig(
        "majority", gated=True, weighting="ramp", epochs=40, batch_size=16, lr=3e-3, agreement=10.0, averaging=True
    ),
    # The same two for the moving robots: on 200 episodes of `seeds.dagger_validation(0)` they solve
    # 64.5 % at N = 9 and 60.0 % at 18 against 50.5 % and 40.0 % without, +14.0 [+7.3, +20.7] and
    # +20.0 [+13.4, +26.6] points paired (gossip: 70.0 and 64.0 %).
    "majority_moving": ArenaTrainConfig(
        "majority_moving", gated=True, weighting="ramp", epochs=40, batch_size=16, lr=3e-3, agreement=10.0, averaging=True
    ),
    "hops": ArenaTrainConfig("hops", epochs=100, batch_size=16, lr=3e-3),
    # 100 epochs: on 200 episodes of `seeds.dagger_validation(0)` the network's coverage goes from
    # 18.41 cm after 30 epochs to 18.17 after 60 and 18.09 after 100 (the expert's: 16.48 cm; the
    # best epoch was still the last but a few). Not majority's gated message and ramp: they left
    # spread v1's network at 23.35 cm against the plain one's 21.97 cm (not measured again on v2).
    "spread": ArenaTrainConfig("spread", epochs=100, batch_size=16, lr=3e-3),
}


class Demonstrations(Protocol):
    """What training reads of a dataset (`imitation.dataset.Dataset` or an aggregate of DAgger's)."""

    meta: dict

    @property
    def task(self) -> str: ...

    def split(self, name: str) -> TensorDict: ...


# ---------------------------------------------------------------------- the loss
def columns(td: TensorDict, model: ArenaNet) -> dict[str, torch.Tensor]:
    """The columns of a split's entries (runs, steps, ...) that the unroll and the loss read."""
    keep = {"prox_values", "prox_comm", "message_intensity", "message_sender", "mask", *(n for n, _ in model.extras)}
    keep |= {expert_key(n) for n in model.action_names if n != "message"}
    missing = sorted(keep - set(td.keys()))
    if missing:
        raise ValueError(f"the dataset lacks {missing}: it is not a 2-D dataset of task {model.task!r}")
    return {k: torch.as_tensor(td.get(k)).clone() for k in sorted(keep)}


def step_weights(mask: torch.Tensor, weighting: str = "uniform") -> torch.Tensor:
    """The weight (B, T, M) of every robot and step in the loss: the real robots' `mask`, times
    (t + 1) * 2 / (T + 1) with "ramp" (mean 1 over the steps)."""
    mask = mask.float()
    if weighting == "ramp":
        steps = mask.shape[1]
        mask = mask * (torch.arange(1, steps + 1, dtype=torch.float32) * (2.0 / (steps + 1))).view(1, steps, 1)
    return mask


def imitation_loss(
    model: ArenaNet, batch: dict[str, torch.Tensor], bptt: int | None = None, weighting: str = "uniform", agreement: float = 0.0
) -> torch.Tensor:
    """The imitation loss of episodes `batch` (B, T, M, ...): the mean over real robots and steps
    (weighed by `weighting`) of the squared wheel error / MAX_WHEEL_SPEED^2 (both wheels) plus the
    colour's cross-entropy; plus `agreement` times `agreement_loss` where `agreement` > 0."""
    out = model.unroll(batch, quantise=True, bptt=bptt)
    mask = step_weights(batch["mask"], weighting)
    total = torch.zeros(())
    if model.has_wheels:
        target = torch.stack([batch[expert_key("left")], batch[expert_key("right")]], dim=-1).float()
        err = ((out["wheels"] - target) / MAX_WHEEL_SPEED_CM_S) ** 2
        total = total + (err.sum(-1) * mask).sum()
    if model.colours:
        logits = out["colour_logits"]
        target = batch[expert_key("colour")].long().clamp(0, model.colours - 1)
        ce = F.cross_entropy(logits.reshape(-1, model.colours), target.reshape(-1), reduction="none").view(mask.shape)
        total = total + (ce * mask).sum()
    loss = total / mask.sum().clamp(min=1.0)
    if agreement:
        loss = loss + agreement * agreement_loss(out["colour_logits"], batch["message_sender"], mask)
    return loss


def agreement_loss(colour_logits: torch.Tensor, sender: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """How much robots that hear each other disagree about the colour, in [0, 1].

    The per-robot imitation loss scores each robot alone: a swarm whose robots are each right 9
    times in 10, independently, scores as well as one whose robots are right or wrong together,
    though only the second solves most runs. This term rewards agreement itself: for every
    recorded link (robot i hears robot j = `sender[b, t, i, s]` at sensor s, -1 none), half the
    squared distance between their colour probabilities at step t, 0 when they agree and 1 when
    each is sure of another colour, averaged over the links with robot i's step weight `weights`
    (B, T, M), so that with "ramp" the later steps count most. A neighbour heard at several sensors
    counts at each. The gradient reaches both robots, and through the unroll their messages.

    Args:
        colour_logits: (B, T, M, C) the network's colour logits; sender: (B, T, M, 7) the links.
    """
    p = torch.softmax(colour_logits, dim=-1)
    b, steps, m, c = p.shape
    flat = (sender.clamp(min=0) + (torch.arange(b * steps) * m).view(b, steps, 1, 1)).reshape(-1)
    heard = p.reshape(-1, c)[flat].view(*sender.shape, c)
    gap = 0.5 * ((p[..., None, :] - heard) ** 2).sum(-1)
    w = weights[..., None] * (sender >= 0).float()
    return (gap * w).sum() / w.sum().clamp(min=1e-12)


# ---------------------------------------------------------------------- training
@dataclass
class ArenaTrainResult(TrainResult):
    """What a 2-D training run produced (`TrainResult`'s fields)."""


def train_arena(
    dataset: Demonstrations, config: ArenaTrainConfig, out_dir: str | Path, *, resume: bool = False, progress: bool = True
) -> ArenaTrainResult:
    """Train `config`'s network on the train split of `dataset`, keeping the weights of the lowest
    val-split loss (module docstring); with `resume`, go on from `out_dir/checkpoint.pt`."""
    if dataset.task != config.task:
        raise ValueError(f"the {config.kind} network learns task {config.task!r}, but the dataset holds {dataset.task!r} demonstrations")
    out = Path(out_dir)
    record = {"config": config.to_json(), "dataset": dataset.meta["name"], "dataset_checksum": dataset.meta["checksum_sha256"],
              "package_version": __version__}  # fmt: skip
    if config.init is not None:
        # The starting weights are part of the run: another file at the same path is another run.
        record["init_sha256"] = hashlib.sha256(Path(config.init).read_bytes()).hexdigest()
    ckpt = _load_checkpoint(out / "checkpoint.pt", record) if resume else None
    threads = torch.get_num_threads()
    # The networks are small: intra-op threads only add synchronisation on busy cores.
    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with locked(out, "training into"):
            return _train(dataset, config, out, record, ckpt, progress)
    finally:
        torch.set_num_threads(threads)


def _train(dataset: Demonstrations, config: ArenaTrainConfig, out: Path, record: dict, ckpt: dict | None, progress: bool) -> ArenaTrainResult:
    torch.manual_seed(config.seed)
    model = config.model()
    if config.init is not None:
        start_from = load_arena_model(config.init, task=config.task)
        mismatch = state_dict_mismatch(model, start_from.state_dict())
        if mismatch:
            raise ValueError(f"init {config.init} does not fit the {config.kind} network of {config.task!r}: {mismatch}")
        model.load_state_dict(start_from.state_dict())
    generator = torch.Generator().manual_seed(config.seed)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    history: list[dict] = []
    best, start = (math.inf, -1), 0
    if ckpt is not None:
        mismatch = state_dict_mismatch(model, ckpt["model"])
        if mismatch:
            raise CheckpointError(f"{out / 'checkpoint.pt'} does not match the {config.kind} network: {mismatch}; use a new output folder")
        model.load_state_dict(ckpt["model"])
        optimiser.load_state_dict(ckpt["optimiser"])
        generator.set_state(ckpt["generator"])
        history, best, start = ckpt["history"], tuple(ckpt["best"]), ckpt["epoch"] + 1
    else:
        for stale in ("checkpoint.pt", "model.pt", "losses.csv"):
            (out / stale).unlink(missing_ok=True)
    write_atomic(out / "train_config.json", json.dumps(record, indent=1))
    train_set = columns(dataset.split("train"), model)
    val_set = columns(dataset.split("val"), model)
    runs = len(train_set["mask"])
    bar = tqdm(range(start, config.epochs), total=config.epochs, initial=start, disable=not progress, unit="epoch",
               desc=f"train {config.kind} {config.task}")  # fmt: skip
    for epoch in bar:
        t0 = time.process_time()
        for group in optimiser.param_groups:
            group["lr"] = learning_rate(config, epoch)
        model.train()
        order = torch.randperm(runs, generator=generator)
        total = 0.0
        for first in range(0, runs, config.batch_size):
            picked = order[first : first + config.batch_size]
            loss = imitation_loss(model, {k: v[picked] for k, v in train_set.items()}, config.bptt, config.weighting, config.agreement)
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip)
            optimiser.step()
            total += loss.item() * len(picked)
        model.eval()
        with torch.no_grad():
            val = float(imitation_loss(model, val_set, weighting=config.weighting, agreement=config.agreement))
        row = {"epoch": epoch, "train_loss": total / runs, "val_loss": val, "seconds": time.process_time() - t0}
        history.append(row)
        if val < best[0]:
            best = (val, epoch)
            save_arena_model(model, out / "model.pt", {"train": record, "epoch": epoch, "val_loss": val})
        checkpoint = {"record": record, "model": model.state_dict(), "optimiser": optimiser.state_dict(),
                      "generator": generator.get_state(), "history": history, "best": list(best), "epoch": epoch}  # fmt: skip
        write_atomic(out / "checkpoint.pt", torch_bytes(checkpoint))
        _write_losses(out / "losses.csv", history)
        bar.set_postfix(train=f"{row['train_loss']:.4g}", val=f"{val:.4g}")
    bar.close()
    return ArenaTrainResult(out / "model.pt", best[1], best[0], history, sum(h["seconds"] for h in history))


def _load_checkpoint(path: Path, record: dict) -> dict:
    """The checkpoint at `path`, checked to be of this run (but for `RESUMABLE` settings)."""
    if not path.is_file():
        raise CheckpointError(f"nothing to resume: {path.parent} has no checkpoint.pt; train without --resume to start afresh")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        keys = {"record", "model", "optimiser", "generator", "history", "best", "epoch"}
        if not isinstance(ckpt, dict) or not keys <= set(ckpt):
            raise ValueError("it lacks " + str(sorted(keys - set(ckpt)) if isinstance(ckpt, dict) else keys))
    except Exception as err:  # noqa: BLE001 (torch raises many kinds of errors for broken files)
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(err).__name__}: {first}); delete it to train "
                              "afresh, or use a new output folder") from None  # fmt: skip
    old = ckpt["record"]
    # A schedule's rates follow the number of epochs: going on to more would change the past ones.
    resumable = RESUMABLE if "schedule" not in record["config"] else ()
    strip = lambda r: {**r, "config": {k: v for k, v in r.get("config", {}).items() if k not in resumable}, "package_version": None}
    if not isinstance(old, dict) or strip(old) != strip(record):
        changed = sorted(k for k in set(strip(old)["config"]) | set(strip(record)["config"])
                         if strip(old)["config"].get(k) != strip(record)["config"].get(k)) if isinstance(old, dict) else []  # fmt: skip
        what = f"its configuration differs ({', '.join(changed)})" if changed else "its dataset differs"
        raise CheckpointError(f"{path} is of another run: {what}; use a new output folder")
    return ckpt


def _write_losses(path: Path, history: list[dict]) -> None:
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=["epoch", "train_loss", "val_loss", "seconds"])
    writer.writeheader()
    writer.writerows(history)
    write_atomic(path, text.getvalue())


def twin(config: ArenaTrainConfig) -> ArenaTrainConfig:
    """The no-communication twin's configuration of `config`: it hears no message, so it has no
    mean heard to average either (`averaging` False)."""
    return replace(config, communicate=False, averaging=False)


__all__ = [
    "ARENA_TRAINING", "ArenaTrainConfig", "ArenaTrainResult", "agreement_loss", "imitation_loss", "learning_rate", "step_weights",
    "train_arena", "twin",
]  # fmt: skip
