"""DAgger: closed-loop data aggregation for the distributed, communication and colour networks.

Behavioural cloning trains a network on the states the expert visits; deployed, the network drifts
into states the expert never showed it. DAgger (Ross, Gordon and Bagnell, 2011) runs the network,
labels the states it visits with the expert's action there, adds them to the data and retrains:

    round 0: train on the demonstrations (behavioural cloning, as `imitation.training.train`)
    round k = 1 ... K:
        run the model of round k - 1 on the vector env, every row driven at every step by the expert
        with probability beta_k = beta0 * decay**(k - 1), else by the network (one draw per row and step);
        record every state with the omniscient expert's action on it (its speed; the goal colour);
        train on the demonstrations and rounds 1 ... k: afresh, with the same configuration and
        seed, or (`warm_start`) on from the model of round k - 1 for `round_epochs` epochs.
    return the model of round K, or (`select="best"`) the round whose model does best in closed
    loop on validation rows: rows like the demonstrations', drawn from `seeds.dagger_validation(seed)`.

Ross, Gordon and Bagnell return the best of the rounds' policies on validation. Here too one
network's closed-loop result moves from round to round by more than late rounds improve it
(docs/imitation.md#dagger-closed-loop-data-aggregation), so the round kept is chosen on rows that
neither training nor any evaluation sees.

The messages stay the network's own whoever drives the speed (or colour), and stay latent: the
communicating networks are still unrolled over whole recorded runs and supervised on the expert's
speed (or the goal colour) only, so a round adds whole learner rollouts as sequences with expert
labels. A round's rows are drawn from the seed `imitation.seeds.dagger_round(seed, k)` and the
validation rows from `imitation.seeds.dagger_validation(seed)`, apart from every other purpose's.

Outputs, under `out`::

    round_0/model/           training outputs (imitation.training) on the demonstrations
    round_<k>/dataset/       round k's data: a dataset folder (imitation.dataset), whose meta.json
                             also holds "dagger": round, beta, seed, the policy that visited the
                             states (model file and its SHA-256) and the demonstrations it joins
    round_<k>/model/         the model trained on the demonstrations and rounds 1 ... k
    dagger.json              the configuration, the package version, every round's figures
                             (with select="best" its validation figure) and the selected round

A round's data is collected in chunks written atomically into `round_<k>/dataset.partial/` under a
lock, and assembled into place at the end; training resumes from its checkpoint. So a run that is
stopped resumes where it stopped, and the same call twice gives the same models, bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule

from thymio_swarm_env import __version__
from thymio_swarm_env.envs.torchrl import GROUP, ThymioVecEnv

from .collect import _lock, _record
from .dataset import SPLITS, Dataset, DatasetConfig, DatasetError, load_dataset, write_dataset
from .evaluation import closed_loop, closed_loop_summary, make_controller
from .experts import expert_policy
from .files import removed_on_error, write_atomic, write_memmap
from .models import deploy, load_model, needs_random_start
from .rollouts import make_env, robot_view, rollout_records
from .seeds import MAX_ROUNDS, check_seed, dagger_round, dagger_validation
from .training import TrainConfig, TrainResult, train_seeds

#: Stream of the expert/learner draws, apart from the simulator's use of the round seed.
_MIX_STREAM = 1


#: What each task's validation scores (lower is better): `closed_loop_summary`'s final figure.
VALIDATION_METRIC = {"distribute": "final_distance_median", "colour": "final_wrong_fraction"}
#: How to choose the returned round: the last, or the best on validation rows.
SELECTIONS = ("last", "best")


def beta(k: int, beta0: float, decay: float) -> float:
    """beta_k = beta0 * decay**(k - 1): the probability that the expert drives a row at a step in round k >= 1."""
    return float(beta0 * decay ** (k - 1))


@dataclass(frozen=True)
class DaggerConfig:
    """How to run DAgger.

    Attributes:
        rounds: K, the rounds of data aggregation after the behavioural-cloning round 0 (1 ... 99).
        runs: runs (rows) collected per round, >= 3 (one at least per split).
        beta0, decay: the schedule beta_k = beta0 * decay**(k - 1), each in [0, 1].
        batch_rows: rows simulated together in one world.
        warm_start: each round k >= 1 trains on from the model of round k - 1 instead of from
            random weights, so that a round costs `round_epochs` epochs over the aggregate rather
            than the whole schedule.
        round_epochs: the epochs of rounds k >= 1; None keeps the training configuration's.
        select: "last" returns round K's model; "best" the round (0 ... K) whose model scores
            lowest on `validation_runs` validation rows (`VALIDATION_METRIC`; ties go to the
            earlier round).
        validation_runs: rows of the validation with select="best", >= 1.
    """

    rounds: int = 3
    runs: int = 1000
    beta0: float = 0.5
    decay: float = 0.5
    batch_rows: int = 100
    warm_start: bool = False
    round_epochs: int | None = None
    select: str = "last"
    validation_runs: int = 100

    def __post_init__(self) -> None:
        if type(self.warm_start) is not bool:
            raise ValueError(f"warm_start must be True or False, got {self.warm_start!r}")
        if self.round_epochs is not None and (
            isinstance(self.round_epochs, bool) or not isinstance(self.round_epochs, int) or self.round_epochs < 1
        ):
            raise ValueError(f"round_epochs must be an integer >= 1 or None, got {self.round_epochs!r}")
        if self.select not in SELECTIONS:
            raise ValueError(f"select must be one of {SELECTIONS}, got {self.select!r}")
        for name, low, high in (("rounds", 1, MAX_ROUNDS - 1), ("runs", 3, None), ("batch_rows", 1, None),
                                ("validation_runs", 1, None)):  # fmt: skip
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < low
                or (high is not None and value > high)
            ):
                allowed = f"{low} ... {high}" if high is not None else f">= {low}"
                raise ValueError(f"{name} must be an integer {allowed}, got {value!r}")
        for name in ("beta0", "decay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
                raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")

    def beta(self, k: int) -> float:
        """beta_k of this schedule."""
        return beta(k, self.beta0, self.decay)

    def round_config(self, config: TrainConfig, previous: Path) -> TrainConfig:
        """The training configuration of a round k >= 1 whose round k - 1 model is at `previous`."""
        epochs = config.epochs if self.round_epochs is None else self.round_epochs
        return replace(config, epochs=epochs, init=str(previous) if self.warm_start else config.init)


class DaggerError(ValueError):
    """A DAgger output folder holds a round of another run (another policy, schedule or seed)."""


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (the model that visited a round's states)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class MixedPolicy:
    """The env's policy in a DAgger round: per row and step the expert's or the learner's speed (or
    colour), the learner's message always; records the expert's action as the label.

    Row b of a chunk (run `first_run + b`) draws u ~ U(0, 1) for each step from its own stream, seeded
    by (seed, run), so the draws do not depend on the batch; the expert drives where u < beta.

    In ``("robots", key)`` it keeps: `speed`, the expert's speed (the label; 0 in task "colour"),
    `colour` the colour shown, `message` the learner's, and `expert_drove` (rows) where the expert drove.
    """

    def __init__(
        self,
        learner: TensorDictModule,
        task: str,
        env: ThymioVecEnv,
        beta_: float,
        seed: int,
        first_run: int,
        max_steps: int,
    ) -> None:
        self.learner = learner
        self.expert = expert_policy(task, "omniscient")
        self.task = task
        self.beta = beta_
        draws = [
            np.random.default_rng([seed, _MIX_STREAM, first_run + b]).random(max_steps)
            for b in range(env.batch_size[0])
        ]
        self.draws = torch.as_tensor(np.stack(draws))

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        view = robot_view(td)
        learned = self.learner(view.clone())
        expert = self.expert(view.clone())
        rows = torch.arange(self.draws.shape[0])
        step = view["step"].clamp(max=self.draws.shape[1] - 1)
        drove = self.draws[rows, step] < self.beta
        robots = td.get("robots")
        robots.set("message", learned["message"])
        robots.set("expert_drove", drove[:, None].expand(robots.batch_size).clone())
        if self.task == "distribute":
            speed = torch.where(drove[:, None], expert["speed"], learned["speed"])
            robots.set("speed", expert["speed"])
            action = {"speed": speed[:, 1:-1].float()}
        else:
            colour = torch.where(drove[:, None], expert["colour"], learned["colour"])
            robots.set("colour", colour)
            action = {"colour": colour[:, 1:-1].long().clamp_min(0)}
        action["message"] = learned["message"][:, 1:-1].long()
        td.set((GROUP, "action"), TensorDict(action, batch_size=td.get((GROUP, "observation")).shape[:2]))
        return td


def round_dataset_config(demos: Dataset, runs: int, seed: int, batch_rows: int) -> DatasetConfig:
    """The dataset configuration of a DAgger round: the demonstrations' task, rows and steps, whole
    episodes, labelled by the omniscient expert, from the round's seed."""
    c = demos.config
    return DatasetConfig(
        c.task, c.rows, "omniscient", runs, seed, c.max_steps, stop_when_done=False, batch_rows=batch_rows
    )


def collect_round(
    model_path: str | Path,
    demos: Dataset,
    folder: str | Path,
    *,
    k: int,
    beta_: float,
    seed: int,
    runs: int,
    batch_rows: int = 100,
) -> Dataset:
    """Collect DAgger round `k` into `folder` (or reuse it if it is this round): the model at
    `model_path` drives with probability 1 - beta_, and every state is labelled by the expert.

    Raises DaggerError if `folder` holds a round of another policy, schedule or seed.
    """
    folder = Path(folder)
    config = round_dataset_config(demos, runs, seed, batch_rows)
    record = {
        "round": k,
        "beta": beta_,
        "seed": seed,
        "policy": str(model_path),
        "policy_sha256": file_sha256(model_path),
        "labels": "omniscient",
        "demonstrations": demos.meta["name"],
        "demonstrations_sha256": demos.meta["checksum_sha256"],
    }
    if folder.exists():
        return _check_round(folder, config, record)
    partial = folder.with_name(folder.name + ".partial")
    fd = _lock(partial)
    try:
        start_round(partial, config, record)
        model = load_model(model_path)
        learner = deploy(model)
        size = min(batch_rows, runs)
        n_chunks = math.ceil(runs / size)
        for c in range(n_chunks):
            done = partial / f"chunk_{c:05d}"
            if done.is_dir():
                continue
            env = make_env(config.task, config.rows, size, seed, first_run=c * size, max_steps=config.max_steps,
                           end_payload=model.end_message,
                           initial_message="random" if needs_random_start(model) else "zero")  # fmt: skip
            policy = MixedPolicy(learner, config.task, env, beta_, seed, c * size, config.max_steps)
            states, _ = rollout_records(env, policy, config.max_steps)
            entries = _record(states, config)[: runs - c * size]
            tmp = partial / f"tmp_{c:05d}"
            shutil.rmtree(tmp, ignore_errors=True)
            with removed_on_error(tmp):
                write_memmap(entries, tmp)
                tmp.rename(done)
        data = torch.cat(
            [TensorDict.load_memmap(partial / f"chunk_{c:05d}").to_tensordict() for c in range(n_chunks)]
        )
        staging = folder.with_name(folder.name + ".tmp")
        shutil.rmtree(staging, ignore_errors=True)
        with removed_on_error(staging):
            staging.mkdir(parents=True)
            write_dataset(staging, config, data, extra={"dagger": record})
        staging.rename(folder)
        shutil.rmtree(partial)
    finally:
        os.close(fd)
    return load_dataset(folder, task=config.task)


def start_round(partial: Path, config: DatasetConfig, record: dict) -> None:
    """Mark `partial` as the staging folder of the round `record` of `config`: chunks left there by a
    stopped collection are reused only if they are of this very round, else removed."""
    wanted = json.dumps({"config": config.to_json(), **record, "policy": None}, sort_keys=True)
    started = partial / "round.json"
    if not started.is_file() or started.read_text() != wanted:
        for old in partial.glob("chunk_*"):
            shutil.rmtree(old)
        write_atomic(started, wanted)


def _check_round(folder: Path, config: DatasetConfig, record: dict) -> Dataset:
    ds = load_dataset(folder, task=config.task)
    old = ds.meta.get("dagger")
    if (
        ds.config != config
        or not isinstance(old, dict)
        or {k: v for k, v in old.items() if k != "policy"}
        != {k: v for k, v in record.items() if k != "policy"}
    ):
        raise DaggerError(
            f"{folder} holds a DAgger round of another run (its policy, schedule, seed or demonstrations differ); "
            "use a new output folder, or delete the rounds from this one on"
        )
    return ds


class AggregatedDataset:
    """Several datasets of one task, rows and steps, trained on as one: each split is the
    concatenation of theirs. Its name and checksum, which training records, are those of its parts."""

    def __init__(self, parts: list[Dataset]) -> None:
        first = parts[0].config
        for ds in parts[1:]:
            c = ds.config
            if (c.task, c.rows, c.max_steps) != (first.task, first.rows, first.max_steps):
                raise DatasetError(
                    f"{ds.path} ({c.task}, {c.rows.label()}, {c.max_steps} steps) cannot join {parts[0].path} "
                    f"({first.task}, {first.rows.label()}, {first.max_steps} steps)"
                )
        self.parts = parts
        self.path = parts[0].path
        self.config = first
        digest = hashlib.sha256("".join(ds.meta["checksum_sha256"] for ds in parts).encode()).hexdigest()
        self.meta = {"name": "+".join(ds.meta["name"] for ds in parts), "checksum_sha256": digest}

    @property
    def task(self) -> str:
        """The datasets' task."""
        return self.config.task

    def split(self, name: str) -> TensorDict:
        """The runs of split `name` of every part, one after the other."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        parts = [ds.split(name).to_tensordict() for ds in self.parts]
        width = max(p["mask"].shape[-1] for p in parts)
        if any(p["mask"].shape[-1] != width for p in parts):
            raise DatasetError(
                "the datasets pad their rows to different sizes; collect them with the same rows"
            )
        return torch.cat(parts, dim=0)


@dataclass
class DaggerResult:
    """What a DAgger run produced: the returned model and its round (`selected`: K, or the best
    on validation), per round its training result and data, and the selected round's training
    result in full (its history of losses)."""

    selected: int
    rounds: list[dict]
    result: TrainResult

    @property
    def model_path(self) -> Path:
        """The returned model's file."""
        return self.result.model_path


def dagger(
    demos: Dataset,
    config: TrainConfig,
    dagger_config: DaggerConfig,
    out_dir: str | Path,
    *,
    progress: bool = True,
) -> DaggerResult:
    """Train `config.model` by DAgger on `demos` (see the module docstring); return round K's
    model, or with `dagger_config.select == "best"` the best round's on the validation rows.

    Every round trains with `config` (weights, shuffling and initial messages seeded by
    `config.seed`, which also seeds the rounds' rows through `seeds.dagger_round`), afresh or, with
    `dagger_config.warm_start`, from the previous round's model. A stopped run resumes:
    finished rounds' data are reused (checked against their manifest), training resumes from its
    checkpoint.
    """
    return dagger_seeds([demos], [config], dagger_config, [out_dir], progress=progress)[0]


def dagger_seeds(
    demos: Sequence[Dataset],
    configs: Sequence[TrainConfig],
    dagger_config: DaggerConfig,
    out_dirs: Sequence[str | Path],
    *,
    progress: bool = True,
) -> list[DaggerResult]:
    """`dagger` for K seeds at once, seed k's run of `configs[k]` on `demos[k]` into `out_dirs[k]`:
    each round collects every seed's data, then trains the K networks as one
    (`imitation.training.train_seeds`), so each seed's files are those `dagger` writes for it."""
    if not (len(demos) == len(configs) == len(out_dirs) >= 1):
        raise ValueError(f"dagger_seeds needs as many demonstrations and out_dirs as configs (>= 1), got "
                         f"{len(demos)}, {len(out_dirs)} and {len(configs)}")  # fmt: skip
    outs = [Path(d) for d in out_dirs]
    for ds, config in zip(demos, configs):
        # The rounds' rows come from the seed plan, which has room for seeds 0 ... SEEDS - 1:
        # checked before round 0 trains.
        check_seed(config.seed)
        if ds.task != config.task:
            raise ValueError(
                f"the {config.model} network learns task {config.task!r}, but {ds.path} holds {ds.task!r} demonstrations"
            )
    parts: list[list[Dataset]] = [[ds] for ds in demos]
    rounds: list[list[dict]] = [[] for _ in demos]
    results = [[r] for r in _train_round(list(demos), list(configs), [o / "round_0" / "model" for o in outs], progress)]
    best = dagger_config.select == "best"

    def score(r: TrainResult, i: int) -> float | None:
        return validate(r.model_path, demos[i], configs[i], dagger_config) if best else None

    for i, rs in enumerate(results):
        rounds[i].append(_summary(0, 1.0, None, rs[0], score(rs[0], i)))
    for k in range(1, dagger_config.rounds + 1):
        b = dagger_config.beta(k)
        datasets = []
        for i, config in enumerate(configs):
            ds = collect_round(results[i][-1].model_path, demos[i], outs[i] / f"round_{k}" / "dataset", k=k, beta_=b,
                               seed=dagger_round(config.seed, k), runs=dagger_config.runs,
                               batch_rows=dagger_config.batch_rows)  # fmt: skip
            parts[i].append(ds)
            datasets.append(ds)
        trained = _train_round([AggregatedDataset(p) for p in parts],
                               [dagger_config.round_config(c, results[i][-1].model_path) for i, c in enumerate(configs)],
                               [o / f"round_{k}" / "model" for o in outs], progress)  # fmt: skip
        for i, result in enumerate(trained):
            results[i].append(result)
            rounds[i].append(_summary(k, b, datasets[i], result, score(result, i)))
            # Until round K is done, the selection is of the rounds so far.
            selected = select(rounds[i]) if best else k
            write_atomic(outs[i] / "dagger.json", json.dumps({"train": asdict(configs[i]), "dagger": asdict(dagger_config),
                                                               "demonstrations": demos[i].meta["name"], "package_version": __version__,
                                                               "validation": _validation_record(demos[i], configs[i], dagger_config) if best else None,
                                                               "selected_round": selected, "rounds": rounds[i]}, indent=1))  # fmt: skip
    chosen = [select(r) if best else dagger_config.rounds for r in rounds]
    return [DaggerResult(c, r, res[c]) for c, r, res in zip(chosen, rounds, results)]


def validate(model_path: str | Path, demos: Dataset, config: TrainConfig, dagger_config: DaggerConfig) -> float:
    """The closed-loop score (`VALIDATION_METRIC`, lower is better) of the model at `model_path`
    on the validation rows of a DAgger run of `config` on `demos`."""
    c = demos.config
    model = load_model(model_path, kind=config.model)
    td = closed_loop(make_controller(config.model, c.task, model=model), c.task, c.rows, dagger_config.validation_runs,
                     dagger_validation(config.seed), max_steps=c.max_steps, batch_rows=dagger_config.batch_rows)  # fmt: skip
    return float(closed_loop_summary(config.model, td, c.task)[VALIDATION_METRIC[c.task]])


def select(rounds: list[dict]) -> int:
    """The round with the lowest validation score (the earliest of equals)."""
    scores = [r["validation"] for r in rounds]
    return scores.index(min(scores))


def _validation_record(demos: Dataset, config: TrainConfig, dagger_config: DaggerConfig) -> dict:
    return {"seed": dagger_validation(config.seed), "runs": dagger_config.validation_runs,
            "rows": demos.config.to_json()["rows"], "steps": demos.config.max_steps,
            "metric": VALIDATION_METRIC[demos.config.task]}  # fmt: skip


def _train_round(
    data: list[Dataset | AggregatedDataset], configs: list[TrainConfig], outs: list[Path], progress: bool
) -> list[TrainResult]:
    return train_seeds(data, configs, outs, resume=[(o / "checkpoint.pt").is_file() for o in outs], progress=progress)


def _summary(k: int, b: float, ds: Dataset | None, result: TrainResult, validation: float | None) -> dict:
    return {
        "round": k,
        "beta": b,
        "dataset": None if ds is None else str(ds.path),
        "dataset_sha256": None if ds is None else ds.meta["checksum_sha256"],
        "model": str(result.model_path),
        "model_sha256": file_sha256(result.model_path),
        "best_epoch": result.best_epoch,
        "best_val_loss": result.best_val_loss,
        "validation": validation,
    }
