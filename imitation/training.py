"""Behavioural cloning of the expert: the distributed, communication and colour networks.

A run writes into its output folder:

    train_config.json   the configuration and the dataset it was trained on
    losses.csv          epoch, train_loss, val_loss, seconds
    checkpoint.pt       the latest epoch (weights, optimiser, random state, history), to resume
    model.pt            the weights with the lowest validation loss so far

Each file is replaced atomically (`imitation.files.write_atomic`), so a run killed at any moment
resumes from its last finished epoch. One run at a time trains into a folder: it holds the lock
`.lock` there (`imitation.files.locked`), and a second is refused with the first one's pid. A resumed run may go on to more epochs than it first asked
for; any other change of the configuration or the dataset makes it another run, which is refused.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm.auto import tqdm

from thymio_swarm_env import __version__
from thymio_swarm_env.sim.robot import MAX_PAYLOAD

from .dataset import Dataset
from .features import INPUTS, LINKS, heard, sensing
from .files import locked, torch_bytes, write_atomic
from .models import (
    HIDDEN,
    MODEL_KINDS,
    check_end_message,
    check_hidden,
    load_model,
    make_model,
    save_model,
    state_dict_mismatch,
)

#: The fields of `TrainConfig` that a record holds only where they differ from these defaults.
OPTIONAL = {"hidden": HIDDEN, "init": None, "links": "chain", "end_message": 0}


@dataclass(frozen=True)
class TrainConfig:
    """How to train one network.

    Attributes:
        model: "distributed", "communication" or "colour".
        input: the sensing the network reads, "prox_values", "prox_comm" or "all_sensors"
            ("messages" for the colour network, which reads nothing else).
        epochs, batch_size, lr: Adam's schedule.
        seed: seeds the weights, the shuffling and the initial messages.
        unroll: steps per training sequence of the communicating networks (2 in the thesis, stride
            1); None unrolls over whole runs.
        quantise: quantise the messages in training as the robots do (int(m * 1024) / 1024, with a
            straight-through gradient). The thesis trained on exact messages.
        hidden: units in each of the two hidden layers (the thesis's 10).
        init: a model.pt of the same network whose weights start the training (a curriculum: e.g.
            a network of short rows goes on to learn long ones); None starts from random weights.
        links: how the communicating networks' unroll passes messages (`imitation.features.LINKS`):
            "chain" from every neighbour, as the thesis; "sensed" only where the demonstration's
            robot heard that neighbour at that step, as the simulator delivers them.
        end_message: the payload the end robots broadcast, in training and wherever the network
            runs (0 in the thesis, which a silent link also reads as).
    """

    model: str
    input: str = "all_sensors"
    epochs: int = 50
    batch_size: int = 100
    lr: float = 0.01
    seed: int = 0
    unroll: int | None = 2
    quantise: bool = False
    hidden: int = HIDDEN
    init: str | None = None
    links: str = "chain"
    end_message: int = 0

    def __post_init__(self) -> None:
        if self.model not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {self.model!r}")
        allowed = ("messages",) if self.model == "colour" else INPUTS
        if self.input not in allowed:
            raise ValueError(
                f"input for the {self.model} network must be one of {allowed}, got {self.input!r}"
            )
        for name in ("epochs", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (isinstance(self.lr, (int, float)) and 0 < self.lr < 10):
            raise ValueError(f"lr must be a number in (0, 10), got {self.lr!r}")
        if self.unroll is not None and (not isinstance(self.unroll, int) or self.unroll < 1):
            raise ValueError(f"unroll must be an integer >= 1 or None (whole runs), got {self.unroll!r}")
        check_hidden(self.hidden)
        if self.init is not None and not isinstance(self.init, str):
            raise ValueError(f"init must be the path of a model.pt (a str) or None, got {self.init!r}")
        if self.links not in LINKS:
            raise ValueError(f"links must be one of {LINKS}, got {self.links!r}")
        check_end_message(self.end_message)
        if self.model == "distributed" and self.end_message != 0:
            raise ValueError(f"the distributed network sends no messages: end_message must be 0, got {self.end_message!r}")

    def record(self) -> dict:
        """The configuration as training records it: every field, but those of `OPTIONAL` only where
        they are not at their defaults, so that the records (and resumes) of runs made before the
        options existed stay valid."""
        values = asdict(self)
        for name, default in OPTIONAL.items():
            if values[name] == default:
                del values[name]
        return values

    @property
    def task(self) -> str:
        """The task whose demonstrations train this network."""
        return "colour" if self.model == "colour" else "distribute"


@dataclass(frozen=True)
class TrainingPreset:
    """How one recipe trains each of the three networks: a `TrainConfig` per network, whose input
    and seed the experiment sets (`config`). `name` is what results record of it."""

    name: str
    distributed: TrainConfig
    communication: TrainConfig
    colour: TrainConfig

    def __post_init__(self) -> None:
        for model in MODEL_KINDS:
            config = getattr(self, model)
            if not isinstance(config, TrainConfig) or config.model != model:
                raise ValueError(f"{model} must be a TrainConfig of the {model} network, got {config!r}")

    def config(self, model: str, input: str, **overrides: object) -> TrainConfig:
        """The configuration of `model` reading `input`, with `overrides` (None: this preset's
        value; pass unroll=None for whole runs)."""
        if model not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {model!r}")
        changes = {k: v for k, v in overrides.items() if v is not None or k == "unroll"}
        return replace(getattr(self, model), input=input, **changes)


def _recipe(name: str, distributed: dict, communication: dict, colour: dict) -> TrainingPreset:
    return TrainingPreset(name, TrainConfig("distributed", **distributed), TrainConfig("communication", **communication),
                          TrainConfig("colour", "messages", **colour))  # fmt: skip


# The training presets (the grid's presets, imitation.experiments.grid.PRESETS, hold them).
# A 2-step window trains the first update from random messages and one update from the network's
# own, never the messages it settles into over an episode; deployed, those collapse to a code the
# training never saw, and the robots drift away from their goals (c1 ends 1 cm away, twelve times
# d1) or half the colours flip (v6).
_THESIS = {
    "distributed": {"lr": 0.01, "batch_size": 100, "epochs": 50},
    "communication": {"lr": 0.001, "batch_size": 10, "epochs": 500},
    "colour": {"lr": 0.001, "batch_size": 10, "epochs": 100},
}
_FAST = {
    "distributed": {"lr": 0.01, "batch_size": 100, "epochs": 50},
    "communication": {"lr": 0.003, "batch_size": 10, "epochs": 60, "quantise": True, "unroll": None},
    "colour": {"lr": 0.003, "batch_size": 10, "epochs": 20, "quantise": True, "unroll": None},
}
#: docs/networks.md#training-settings exactly, with the thesis's 2-step windows.
THESIS = _recipe("thesis", **_THESIS)
#: The thesis with the communicating networks unrolled over whole recorded runs (full
#: back-propagation through time), which fixes the colour network; the distribute data still stop
#: once solved, so some communication networks still drift after the goal.
THESIS_BPTT = _recipe("thesis-bptt", _THESIS["distributed"], {**_THESIS["communication"], "unroll": None},
                      {**_THESIS["colour"], "unroll": None})  # fmt: skip
#: Whole-run unrolls with batches of 10 at lr 0.003 for 60 or 20 epochs and the messages quantised
#: as on the robots (the grid's `fast` trains it on whole-episode demonstrations).
FAST = _recipe("fast", **_FAST)
#: `FAST` with a colour network of 32 hidden units, which its long-row curriculum needs, whose end
#: robots send MAX_PAYLOAD, above any payload a network sends (0 ... MESSAGE_SCALE - 1), so that a
#: silent link no longer reads as an end; the grid's `beyond` adds DAgger and long rows around it
#: (docs/reproduction.md#the-beyond-preset).
BEYOND = _recipe("beyond", _FAST["distributed"], _FAST["communication"],
                 {**_FAST["colour"], "hidden": 32, "end_message": MAX_PAYLOAD})  # fmt: skip
#: A smoke run of the whole grid in a few minutes: fewer epochs, and 2-step windows with batches of
#: 100 for the communication network.
QUICK = _recipe("quick", {"lr": 0.01, "batch_size": 100, "epochs": 15},
                {"lr": 0.01, "batch_size": 100, "epochs": 40, "quantise": True},
                {"lr": 0.003, "batch_size": 10, "epochs": 10, "quantise": True, "unroll": None})  # fmt: skip


@dataclass
class TrainResult:
    """What a training run produced."""

    model_path: Path
    best_epoch: int
    best_val_loss: float
    history: list[dict]
    seconds: float


# ---------------------------------------------------------------------- samples
def distributed_samples(td: TensorDict, input_name: str) -> TensorDict:
    """Every (agent, recorded step) as one sample: `observation` (K, S) and expert `action` (K,)."""
    keep = td["inner"] & td["valid"][..., None]
    return TensorDict(
        {"observation": sensing(td, input_name)[keep], "action": td["speed"][keep].float()},
        batch_size=[int(keep.sum())],
    )


def sequence_samples(td: TensorDict, input_name: str, unroll: int | None, links: str = "chain") -> TensorDict:
    """Sequences of `unroll` consecutive recorded steps (stride 1) of whole rows.

    A run with fewer recorded steps than `unroll` (or every run, with unroll None) gives one
    sequence from its start, with `step_mask` hiding the steps after its end.

    Returns a TensorDict of batch (K,) with `sensing` (K, L, M, S) (absent for the colour task),
    `target` (K, L, M) (the expert's speed, or the goal colour), `inner` (K, M), `step_mask` (K, L),
    and with links "sensed" `links` (K, L, M, 2), which neighbours each robot heard at each step.
    """
    runs, steps = td.batch_size
    length = steps if unroll is None else unroll
    valid = td["valid"]
    padded = (
        torch.cat([valid, torch.zeros(runs, length - 1, dtype=torch.bool)], dim=1) if length > 1 else valid
    )
    windows = padded.unfold(1, length, 1)[:, :steps]  # (R, T, L)
    start = torch.arange(steps)[None, :]
    keep = windows[..., 0] & (windows.all(-1) | (start == 0))
    run_idx, t0 = keep.nonzero(as_tuple=True)
    t = (t0[:, None] + torch.arange(length)[None, :]).clamp(max=steps - 1)
    r = run_idx[:, None]
    step_mask = padded[r, t0[:, None] + torch.arange(length)[None, :]]
    colour = input_name == "messages"
    out = {
        "inner": td["inner"][run_idx, 0],
        "step_mask": step_mask,
        "target": (td["goal_colour"] if colour else td["speed"])[r, t].float(),
    }
    if not colour:
        out["sensing"] = sensing(td, input_name)[r, t]
    if links == "sensed":
        out["links"] = heard(td["prox_comm"])[r, t]
    return TensorDict(out, batch_size=[len(run_idx)])


# ---------------------------------------------------------------------- losses
def sequence_loss(
    model: torch.nn.Module,
    batch: Mapping[str, torch.Tensor],
    generator: torch.Generator | None,
    quantise: bool = False,
) -> torch.Tensor:
    """Supervise output 0 at every step of the unrolled sequence; the message stays latent (docs/networks.md#communication-network).

    MSE on the speed for the communication network, BCE on P(blue) for the colour network, averaged
    over the agents and the recorded steps only (padding, ends and steps past a run's end are masked).
    """
    # Steps past every sequence's end cannot change the loss (the unroll is causal): skip them.
    step_mask = batch["step_mask"]
    length = max(int(step_mask.sum(1).max()), 1)
    step_mask, target = step_mask[:, :length], batch["target"][:, :length]
    sensing, links = batch.get("sensing", None), batch.get("links", None)
    if sensing is not None:
        sensing = sensing[:, :length]
    if links is not None:
        links = links[:, :length]
    out, _ = model.unroll(sensing, batch["inner"], length, generator, quantise, links)
    weight = (batch["inner"][:, None, :] & step_mask[:, :, None]).float()
    if model.kind == "colour":
        per = F.binary_cross_entropy(out.clamp(1e-6, 1 - 1e-6), target, reduction="none")
    else:
        per = (out - target) ** 2
    return (per * weight).sum() / weight.sum().clamp(min=1)


class _Objective:
    """The loss of one network: the mean squared error on the expert's speed for the distributed
    network, the masked sequence loss otherwise.

    The distributed loss is torchrl's BCLoss(loss_function="mse") written out (the same mean of
    F.mse_loss, so the same bits): BCLoss swaps the parameters into the actor and copies the batch
    at every call, which costs more than the network itself and made it a third slower to train.
    """

    def __init__(self, model: torch.nn.Module, quantise: bool = False) -> None:
        self.model = model
        self.quantise = quantise

    def parameters(self):
        return self.model.parameters()

    def __call__(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None) -> torch.Tensor:
        if self.model.kind == "distributed":
            return F.mse_loss(self.model(batch["observation"]), batch["action"], reduction="none").mean()
        return sequence_loss(self.model, batch, generator, self.quantise)


def _samples(dataset: Dataset, split: str, config: TrainConfig) -> TensorDict:
    td = dataset.split(split).to_tensordict()
    if config.model == "distributed":
        return distributed_samples(td, config.input)
    return sequence_samples(td, config.input, config.unroll, config.links)


#: Settings that a resumed run may change: it trains on to the new number of epochs.
RESUMABLE = ("epochs",)
#: Compared by what they hold, not where: the init by its SHA-256, so that a run moved with the
#: model it starts from (a DAgger round's, a curriculum's) resumes.
IDENTIFIED_BY_CONTENT = ("init",)


class CheckpointError(ValueError):
    """A checkpoint cannot be resumed: it is missing, unreadable, or of another run."""


def _load_checkpoint(path: Path, record: dict) -> dict:
    """The checkpoint at `path`, checked against this run's `record` (epochs may differ)."""
    if not path.is_file():
        raise CheckpointError(
            f"nothing to resume: {path.parent} has no checkpoint.pt; train without --resume to start afresh"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        keys = {"record", "model", "optimiser", "generator", "torch_rng", "history", "best", "epoch"}
        if not isinstance(ckpt, dict) or not keys <= set(ckpt):
            raise ValueError(f"it lacks {sorted(keys - set(ckpt)) if isinstance(ckpt, dict) else keys}")
    except Exception as err:  # noqa: BLE001 (torch raises many kinds of errors for broken files)
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise CheckpointError(
            f"{path} is not a readable checkpoint ({type(err).__name__}: {first}); delete it to train "
            "afresh, or use a new output folder"
        ) from None
    old = ckpt["record"]
    if not isinstance(old, dict) or not isinstance(old.get("config"), dict):
        raise CheckpointError(f"{path} does not record its configuration; use a new output folder")
    same = {k: v for k, v in old["config"].items() if k not in RESUMABLE + IDENTIFIED_BY_CONTENT}
    wanted = {k: v for k, v in record["config"].items() if k not in RESUMABLE + IDENTIFIED_BY_CONTENT}
    changed = [
        f"{k} {same.get(k)!r} -> {wanted.get(k)!r}"
        for k in sorted(set(same) | set(wanted))
        if same.get(k) != wanted.get(k)
    ]
    changed += [
        f"{k} {old.get(k)!r} -> {record.get(k)!r}"
        for k in ("dataset", "dataset_checksum", "init_sha256")
        if old.get(k) != record.get(k)
    ]
    if changed:
        raise CheckpointError(
            f"{path} belongs to another run ({'; '.join(changed)}); only --epochs may change on resume: "
            "use a new output folder"
        )
    if ckpt["epoch"] + 1 > record["config"]["epochs"]:
        raise CheckpointError(
            f"{path} has trained {ckpt['epoch'] + 1} epochs already, more than the {record['config']['epochs']} "
            "asked for; ask for at least as many to resume"
        )
    return ckpt


def train(
    dataset: Dataset,
    config: TrainConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
) -> TrainResult:
    """Train `config.model` on `dataset`'s train split, keeping the best model on its val split."""
    # The networks are tiny: intra-op threads only add synchronisation, up to 20x slower on 2 busy cores.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train(dataset, config, out_dir, resume=resume, progress=progress)
    finally:
        torch.set_num_threads(threads)


def _train(
    dataset: Dataset, config: TrainConfig, out_dir: str | Path, *, resume: bool, progress: bool
) -> TrainResult:
    if dataset.task != config.task:
        raise ValueError(
            f"the {config.model} network learns task {config.task!r}, but {dataset.path} holds {dataset.task!r} demonstrations"
        )
    out_dir = Path(out_dir)
    # A resume compares the configuration and the dataset only (see _load_checkpoint).
    record = {
        "config": config.record(),
        "dataset": dataset.meta["name"],
        "dataset_checksum": dataset.meta["checksum_sha256"],
        "package_version": __version__,
    }
    if config.init is not None:
        # The starting weights are part of the run: another file at the same path is another run.
        record["init_sha256"] = hashlib.sha256(Path(config.init).read_bytes()).hexdigest()
    ckpt_path = out_dir / "checkpoint.pt"
    # Checked before anything is written, so that a refused resume or init leaves the folder as it was.
    ckpt = _load_checkpoint(ckpt_path, record) if resume else None
    init = _init_weights(config)
    out_dir.mkdir(parents=True, exist_ok=True)
    with locked(out_dir, "training into"):
        return _epochs(dataset, config, out_dir, record, ckpt, init, progress)


def _init_weights(config: TrainConfig) -> dict | None:
    """The weights of `config.init`, checked to fit the network `config` trains, or None."""
    if config.init is None:
        return None
    state = load_model(config.init, kind=config.model).state_dict()
    mismatch = state_dict_mismatch(make_model(config.model, config.input, config.hidden, config.end_message), state)
    if mismatch:
        raise ValueError(
            f"init {config.init} does not fit the {config.model} network reading {config.input} "
            f"with hidden {config.hidden}: {mismatch}"
        )
    return state


def _epochs(
    dataset: Dataset, config: TrainConfig, out_dir: Path, record: dict, ckpt: dict | None, init: dict | None,
    progress: bool,
) -> TrainResult:
    """The training itself, from the weights `init` (None: drawn) or resumed from `ckpt`, with the
    lock of `out_dir` held."""
    ckpt_path = out_dir / "checkpoint.pt"
    torch.manual_seed(config.seed)
    model = make_model(config.model, config.input, config.hidden, config.end_message)
    if init is not None:
        model.load_state_dict(init)
    objective = _Objective(model, config.quantise)
    # One fused kernel for all parameters: Adam's per-tensor loop costs a third of a training step of
    # these small networks (about 0.4 ms against 0.15 ms fused).
    optimiser = torch.optim.Adam(objective.parameters(), lr=config.lr, fused=True)
    generator = torch.Generator().manual_seed(config.seed)
    train_set, val_set = _samples(dataset, "train", config), _samples(dataset, "val", config)
    history: list[dict] = []
    best = (float("inf"), -1)
    start = 0
    if ckpt is not None:
        mismatch = state_dict_mismatch(model, ckpt["model"])
        if mismatch:
            raise CheckpointError(
                f"{ckpt_path} does not match the {config.model} network reading {config.input}: {mismatch}; "
                "use a new output folder"
            )
        try:
            model.load_state_dict(ckpt["model"])
            optimiser.load_state_dict(ckpt["optimiser"])
            generator.set_state(ckpt["generator"])
            torch.set_rng_state(ckpt["torch_rng"])
        except (RuntimeError, ValueError, KeyError, TypeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise CheckpointError(
                f"{ckpt_path} does not match the {config.model} network reading {config.input} ({first}); "
                "use a new output folder"
            ) from None
        history, best, start = ckpt["history"], tuple(ckpt["best"]), ckpt["epoch"] + 1
    else:
        for stale in ("checkpoint.pt", "model.pt", "losses.csv"):
            (out_dir / stale).unlink(missing_ok=True)
    write_atomic(out_dir / "train_config.json", json.dumps(record, indent=1))
    t_start = time.perf_counter() - sum(h["seconds"] for h in history)
    bar = tqdm(range(start, config.epochs), total=config.epochs, initial=start, disable=not progress,
               desc=f"train {config.model}/{config.input}", unit="epoch")  # fmt: skip
    # The batches index each tensor itself: a TensorDict's indexing costs a tenth of a distributed
    # network's training step.
    columns = dict(train_set.items())
    for epoch in bar:
        t0 = time.perf_counter()
        model.train()
        order = torch.randperm(len(train_set), generator=generator)
        total = 0.0
        for first in range(0, len(order), config.batch_size):
            picked = order[first : first + config.batch_size]
            loss = objective({key: column[picked] for key, column in columns.items()}, generator)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(picked)
        val_loss = validation_loss(model, val_set, config.seed, config.quantise)
        row = {
            "epoch": epoch,
            "train_loss": total / len(train_set),
            "val_loss": val_loss,
            "seconds": time.perf_counter() - t0,
        }
        history.append(row)
        if val_loss < best[0]:
            best = (val_loss, epoch)
            save_model(model, out_dir / "model.pt", {"train": record, "epoch": epoch, "val_loss": val_loss})
        checkpoint = {
            "record": record, "model": model.state_dict(), "optimiser": optimiser.state_dict(),
            "generator": generator.get_state(), "torch_rng": torch.get_rng_state(),
            "history": history, "best": list(best), "epoch": epoch,
        }  # fmt: skip
        write_atomic(ckpt_path, torch_bytes(checkpoint))
        _write_losses(out_dir / "losses.csv", history)
        bar.set_postfix(train=f"{row['train_loss']:.4g}", val=f"{val_loss:.4g}")
    bar.close()
    return TrainResult(out_dir / "model.pt", best[1], best[0], history, time.perf_counter() - t_start)


def validation_loss(model: torch.nn.Module, samples: TensorDict, seed: int, quantise: bool = False) -> float:
    """The loss over `samples` at once, with fixed initial messages so that epochs compare."""
    model.eval()
    with torch.no_grad():
        return float(_Objective(model, quantise)(samples, torch.Generator().manual_seed(seed + 1)))


def _write_losses(path: Path, history: list[dict]) -> None:
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=["epoch", "train_loss", "val_loss", "seconds"])
    writer.writeheader()
    writer.writerows(history)
    write_atomic(path, text.getvalue())
