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

`train_seeds` trains the networks of several seeds in one process as one batched network, each
into its own folder, each seed's files the same bits as `train` writes for it alone
(docs/networks.md#training-seeds-together); an epoch's `seconds` are then the batched epoch's
time shared evenly among the seeds that trained in it.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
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
    StackedNets,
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
def _masked_loss(
    kind: str, out: torch.Tensor, target: torch.Tensor, inner: torch.Tensor, step_mask: torch.Tensor
) -> torch.Tensor:
    """MSE on the speed, or BCE on P(blue) for the colour network, of outputs (B, L, M), averaged
    over the agents and the recorded steps only."""
    weight = (inner[:, None, :] & step_mask[:, :, None]).float()
    if kind == "colour":
        per = F.binary_cross_entropy(out.clamp(1e-6, 1 - 1e-6), target, reduction="none")
    else:
        per = (out - target) ** 2
    return (per * weight).sum() / weight.sum().clamp(min=1)


def seed_losses(
    nets: StackedNets,
    batch: Mapping[str, torch.Tensor],
    generators: Sequence[torch.Generator | None],
    quantise: bool = False,
) -> list[torch.Tensor]:
    """The loss of each of K networks on its own batch, every tensor of `batch` (K, B, ...) with
    seed k's samples in slice k, and seed k's initial messages drawn from `generators[k]`.

    The distributed network's loss is the mean squared error on the expert's speed: torchrl's
    BCLoss(loss_function="mse") written out (the same mean of F.mse_loss, so the same bits), as
    BCLoss swaps the parameters into the actor and copies the batch at every call, which costs more
    than the network itself. The communicating networks supervise output 0 at every step of the
    unrolled sequence, and the message stays latent (docs/networks.md#communication-network).
    """
    if nets.kind == "distributed":
        out = nets.forward(batch["observation"])
        return [F.mse_loss(o, a, reduction="none").mean() for o, a in zip(out, batch["action"])]
    # Steps past every sequence's end cannot change the loss (the unroll is causal): each seed's
    # loss stops at its batch's longest run, and the unroll at the longest of all.
    step_mask, inner = batch["step_mask"], batch["inner"]
    lengths = step_mask.sum(-1).amax(-1).clamp(min=1).tolist()
    length = max(lengths)
    sensing, links = batch.get("sensing", None), batch.get("links", None)
    if sensing is not None:
        sensing = sensing[:, :, :length]
    if links is not None:
        links = links[:, :, :length]
    initial = torch.stack([torch.rand(inner.shape[1:], generator=g) for g in generators])
    out, _ = nets.unroll(sensing, inner, length, initial, quantise, links)
    return [_masked_loss(nets.kind, o[:, :n], t[:, :n], i, m[:, :n])
            for o, t, i, m, n in zip(out, batch["target"], inner, step_mask, lengths)]  # fmt: skip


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
    return seed_losses(StackedNets([model]), {k: v.unsqueeze(0) for k, v in batch.items()}, [generator], quantise)[0]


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
    return train_seeds([dataset], [config], [out_dir], resume=resume, progress=progress)[0]


def train_seeds(
    datasets: Sequence[Dataset],
    configs: Sequence[TrainConfig],
    out_dirs: Sequence[str | Path],
    *,
    resume: bool | Sequence[bool] = False,
    progress: bool = True,
) -> list[TrainResult]:
    """Train K networks at once, network k by `configs[k]` on `datasets[k]` into `out_dirs[k]`,
    each folder as `train` writes it, and return their results.

    The configurations may differ in `seed` and `init` only. Each network keeps its own data order,
    initial messages, validation and kept weights; the K networks run as one batched network
    (`imitation.models.StackedNets`) whose every product is the one that network computes alone,
    so each network's files are those of `train` with its configuration, bit for bit. `resume`
    (one flag, or one per network) resumes each from its own checkpoint.
    """
    k = len(configs)
    if k == 0 or len(datasets) != k or len(out_dirs) != k:
        raise ValueError(f"train_seeds needs as many datasets and out_dirs as configs (>= 1), got "
                         f"{len(datasets)}, {len(out_dirs)} and {len(configs)}")  # fmt: skip
    shared = {replace(c, seed=0, init=None) for c in configs}
    if len(shared) != 1:
        raise ValueError(f"the configs of train_seeds may differ only in seed and init, got {list(configs)!r}")
    dirs = [Path(d) for d in out_dirs]
    if len({d.resolve() for d in dirs}) != k:
        raise ValueError(f"out_dirs must be {k} different folders, got {[str(d) for d in dirs]}")
    resumes = [resume] * k if isinstance(resume, bool) else list(resume)
    # The networks are tiny: intra-op threads only add synchronisation, up to 20x slower on 2 busy cores.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        # Everything is checked before anything is written, so that a refused resume or init
        # leaves every folder as it was.
        runs = [_prepare(ds, c, d, r) for ds, c, d, r in zip(datasets, configs, dirs, resumes, strict=True)]
        with contextlib.ExitStack() as stack:
            for run in runs:
                run.out_dir.mkdir(parents=True, exist_ok=True)
                stack.enter_context(locked(run.out_dir, "training into"))
            return _epochs(runs, progress)
    finally:
        torch.set_num_threads(threads)


@dataclass
class _Run:
    """One network of a (batched) training: what it trains on, and where it stands."""

    dataset: Dataset
    config: TrainConfig
    out_dir: Path
    record: dict
    ckpt: dict | None
    init: dict | None
    model: torch.nn.Module | None = None
    generator: torch.Generator | None = None
    torch_rng: torch.Tensor | None = None
    train_set: dict | None = None
    val_set: dict | None = None
    history: list = field(default_factory=list)
    best: tuple = (float("inf"), -1)
    start: int = 0


def _prepare(dataset: Dataset, config: TrainConfig, out_dir: Path, resume: bool) -> _Run:
    """Check one network's run (task, checkpoint, init) and return it, writing nothing."""
    if dataset.task != config.task:
        raise ValueError(
            f"the {config.model} network learns task {config.task!r}, but {dataset.path} holds {dataset.task!r} demonstrations"
        )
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
    ckpt = _load_checkpoint(out_dir / "checkpoint.pt", record) if resume else None
    return _Run(dataset, config, out_dir, record, ckpt, _init_weights(config))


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


def _start(run: _Run) -> None:
    """Draw (or load) the network of `run`, its samples and its stream, with the lock of its folder held."""
    config, ckpt_path = run.config, run.out_dir / "checkpoint.pt"
    torch.manual_seed(config.seed)
    run.model = make_model(config.model, config.input, config.hidden, config.end_message)
    if run.init is not None:
        run.model.load_state_dict(run.init)
    run.torch_rng = torch.get_rng_state()
    run.generator = torch.Generator().manual_seed(config.seed)
    run.train_set = dict(_samples(run.dataset, "train", config).items())
    run.val_set = dict(_samples(run.dataset, "val", config).items())
    ckpt = run.ckpt
    if ckpt is not None:
        mismatch = state_dict_mismatch(run.model, ckpt["model"])
        if mismatch:
            raise CheckpointError(
                f"{ckpt_path} does not match the {config.model} network reading {config.input}: {mismatch}; "
                "use a new output folder"
            )
        try:
            run.model.load_state_dict(ckpt["model"])
            run.generator.set_state(ckpt["generator"])
            run.torch_rng = ckpt["torch_rng"]
        except (RuntimeError, ValueError, KeyError, TypeError) as err:
            raise _mismatch(ckpt_path, config, err) from None
        run.history, run.best, run.start = ckpt["history"], tuple(ckpt["best"]), ckpt["epoch"] + 1
    else:
        for stale in ("checkpoint.pt", "model.pt", "losses.csv"):
            (run.out_dir / stale).unlink(missing_ok=True)
    write_atomic(run.out_dir / "train_config.json", json.dumps(run.record, indent=1))


def _mismatch(path: Path, config: TrainConfig, err: Exception) -> CheckpointError:
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return CheckpointError(
        f"{path} does not match the {config.model} network reading {config.input} ({first}); use a new output folder"
    )


class _Optimiser:
    """One fused Adam over the parameters of every network, with each network's state as that
    network's own Adam would hold it (its checkpoint's "optimiser").

    Adam's update is per parameter tensor, so one optimiser over all K networks updates each as
    its own would; a network without a batch at a step has no gradients, and Adam leaves it (and
    its step count) as it is.
    """

    def __init__(self, runs: list[_Run]) -> None:
        self.params = [list(run.model.parameters()) for run in runs]
        # One fused kernel for all parameters: Adam's per-tensor loop costs a third of a training
        # step of these small networks (about 0.4 ms against 0.15 ms fused).
        self.adam = torch.optim.Adam([p for ps in self.params for p in ps], lr=runs[0].config.lr, fused=True)
        saved = [(i, run.ckpt["optimiser"]) for i, run in enumerate(runs) if run.ckpt is not None]
        if saved:
            try:
                state = {self._index(i, j): v for i, sd in saved for j, v in sd["state"].items()}
                group = {key: v for key, v in saved[0][1]["param_groups"][0].items() if key != "params"}
                self.adam.load_state_dict({"state": state, "param_groups": [{**group, "params": list(range(self._count))}]})
            except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as err:
                raise _mismatch(runs[saved[0][0]].out_dir / "checkpoint.pt", runs[0].config, err) from None

    @property
    def _count(self) -> int:
        return sum(len(ps) for ps in self.params)

    def _index(self, run: int, j: int) -> int:
        if not 0 <= int(j) < len(self.params[run]):
            raise IndexError(f"parameter {j} of {len(self.params[run])}")
        return sum(len(ps) for ps in self.params[:run]) + int(j)

    def step(self, loss: torch.Tensor) -> None:
        self.adam.zero_grad()
        loss.backward()
        self.adam.step()

    def state_dict(self, run: int) -> dict:
        """Network `run`'s Adam state, as its own optimiser's state_dict."""
        full = self.adam.state_dict()
        first = self._index(run, 0)
        n = len(self.params[run])
        group = {key: v for key, v in full["param_groups"][0].items() if key != "params"}
        return {"state": {j: full["state"][first + j] for j in range(n) if first + j in full["state"]},
                "param_groups": [{**group, "params": list(range(n))}]}  # fmt: skip


def _groups(runs: list[_Run], split: str) -> list[list[_Run]]:
    """The networks whose samples of `split` stack: samples of the same shapes, and for the val
    split (one batch each) as many."""
    groups: dict[tuple, list[_Run]] = {}
    for run in runs:
        columns = run.train_set if split == "train" else run.val_set
        key = tuple((name, tuple(c.shape[1 if split == "train" else 0 :]), c.dtype) for name, c in columns.items())
        groups.setdefault(key, []).append(run)
    return list(groups.values())


def _epochs(runs: list[_Run], progress: bool) -> list[TrainResult]:
    """The training itself of `runs` (each from the weights of its init, drawn, or resumed from its
    checkpoint), with the locks of their folders held."""
    for run in runs:
        _start(run)
    config = runs[0].config
    optimiser = _Optimiser(runs)
    train_groups, val_groups = _groups(runs, "train"), _groups(runs, "val")
    first_epoch = min(run.start for run in runs)
    desc = f"train {config.model}/{config.input}" + (f" x{len(runs)} seeds" if len(runs) > 1 else "")
    bar = tqdm(range(first_epoch, config.epochs), total=config.epochs, initial=first_epoch, disable=not progress,
               desc=desc, unit="epoch")  # fmt: skip
    for epoch in bar:
        t0 = time.perf_counter()
        active = [run for run in runs if run.start <= epoch]
        for run in active:
            run.model.train()
        # One gather per network and epoch, into one tensor per group; each batch is then a view.
        shuffled = []
        for group in train_groups:
            members = [run for run in group if run.start <= epoch]
            if members:
                orders = [torch.randperm(_size(run.train_set), generator=run.generator) for run in members]
                shuffled.append((members, _shuffled(members, orders), [len(o) for o in orders]))
        totals = {id(run): 0.0 for run in active}
        size = config.batch_size
        for first in range(0, max(max(n) for _, _, n in shuffled), size):
            losses, owners = [], []
            for members, columns, sizes in shuffled:
                # The networks with a batch at this step, by its size: a network's last batch may
                # be smaller than the others', and a network of fewer samples has none left.
                by_size: dict[int, list[int]] = {}
                for k, n in enumerate(sizes):
                    if first < n:
                        by_size.setdefault(min(size, n - first), []).append(k)
                for picked, ks in by_size.items():
                    batch = {name: c[:, first : first + picked] for name, c in columns.items()}
                    if len(ks) < len(members):
                        index = torch.tensor(ks)
                        batch = {name: c.index_select(0, index) for name, c in batch.items()}
                    nets = [members[k] for k in ks]
                    losses += seed_losses(StackedNets([run.model for run in nets]), batch,
                                          [run.generator for run in nets], config.quantise)  # fmt: skip
                    owners += [(run, picked) for run in nets]
            optimiser.step(losses[0] if len(losses) == 1 else torch.stack(losses).sum())
            for (run, picked), value in zip(owners, torch.stack(losses).detach().tolist()):
                totals[id(run)] += value * picked
        val_losses = _validation_losses([[run for run in group if run.start <= epoch] for group in val_groups])
        seconds = (time.perf_counter() - t0) / len(active)
        for run in active:
            _end_epoch(run, epoch, totals[id(run)] / _size(run.train_set), val_losses[id(run)], seconds, optimiser,
                       runs.index(run))  # fmt: skip
        if len(active) == 1:
            bar.set_postfix(train=f"{active[0].history[-1]['train_loss']:.4g}", val=f"{val_losses[id(active[0])]:.4g}")
        else:
            bar.set_postfix(val=" ".join(f"{val_losses[id(run)]:.4g}" for run in active))
    bar.close()
    return [TrainResult(run.out_dir / "model.pt", run.best[1], run.best[0], run.history,
                        sum(h["seconds"] for h in run.history)) for run in runs]  # fmt: skip


def _shuffled(members: list[_Run], orders: list[torch.Tensor]) -> dict[str, torch.Tensor]:
    """Each column of the members' train samples in their orders, one tensor (K, largest, ...)."""
    if len(members) == 1:
        return {name: c[orders[0]].unsqueeze(0) for name, c in members[0].train_set.items()}
    out = {}
    for name, c in members[0].train_set.items():
        out[name] = torch.empty((len(members), max(len(o) for o in orders), *c.shape[1:]), dtype=c.dtype)
        for k, (run, order) in enumerate(zip(members, orders)):
            torch.index_select(run.train_set[name], 0, order, out=out[name][k, : len(order)])
    return out


def _stack(tensors: list[torch.Tensor]) -> torch.Tensor:
    return tensors[0].unsqueeze(0) if len(tensors) == 1 else torch.stack(tensors)


def _size(columns: dict) -> int:
    return len(next(iter(columns.values())))


def _validation_losses(groups: list[list[_Run]]) -> dict[int, float]:
    """Each network's loss over its val split at once, with fixed initial messages so that epochs compare."""
    out: dict[int, float] = {}
    with torch.no_grad():
        for members in groups:
            if not members:
                continue
            for run in members:
                run.model.eval()
            batch = {name: _stack([run.val_set[name] for run in members]) for name in members[0].val_set}
            generators = [torch.Generator().manual_seed(run.config.seed + 1) for run in members]
            losses = seed_losses(StackedNets([run.model for run in members]), batch, generators, members[0].config.quantise)
            out.update({id(run): float(loss) for run, loss in zip(members, losses)})
    return out


def _end_epoch(
    run: _Run, epoch: int, train_loss: float, val_loss: float, seconds: float, optimiser: _Optimiser, index: int
) -> None:
    """Record one network's epoch: its losses, its best model, its checkpoint."""
    row = {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "seconds": seconds}
    run.history.append(row)
    if val_loss < run.best[0]:
        run.best = (val_loss, epoch)
        save_model(run.model, run.out_dir / "model.pt", {"train": run.record, "epoch": epoch, "val_loss": val_loss})
    checkpoint = {
        "record": run.record, "model": run.model.state_dict(), "optimiser": optimiser.state_dict(index),
        "generator": run.generator.get_state(), "torch_rng": run.torch_rng,
        "history": run.history, "best": list(run.best), "epoch": epoch,
    }  # fmt: skip
    write_atomic(run.out_dir / "checkpoint.pt", torch_bytes(checkpoint))
    _write_losses(run.out_dir / "losses.csv", run.history)


def _write_losses(path: Path, history: list[dict]) -> None:
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=["epoch", "train_loss", "val_loss", "seconds"])
    writer.writeheader()
    writer.writerows(history)
    write_atomic(path, text.getvalue())
