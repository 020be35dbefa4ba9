"""DAgger for the 2-D networks: the rows' data aggregation (`imitation.dagger`) on the 2-D tasks.

    round 0: behavioural cloning on the demonstrations (`imitation.arena_training.train_arena`)
    round k = 1 ... K:
        run the model of round k - 1 on `make_vec_env`, each arena driven at each step by the
        expert with probability beta_k = beta0 * decay**(k - 1) (its wheels and colour), else by
        the network; the messages are always the network's. Record every state it visits with the
        omniscient expert's action there as the label, on the rows of `seeds.dagger_round(seed, k)`;
        train on the demonstrations and rounds 1 ... k (afresh, or with `warm_start` on from round
        k - 1 for `round_epochs` epochs).
    return the model of round K, or with select="best" the round whose model scores best in closed
    loop (`arena_evaluation.HEADLINE`) on the rows of `seeds.dagger_validation(seed)`.

The same `DaggerConfig` as the rows (`--dagger-rounds`, ...). The rounds' data are datasets in the
dataset format (`imitation.dataset`), the recorded links (`message_sender`) included, so the
network is unrolled over them as over the demonstrations. Outputs under `out`:

    round_0/model/        training outputs (imitation.arena_training)
    round_<k>/dataset/    round k's data; its meta.json also holds "dagger": round, beta, seed, the
                          policy (model file and SHA-256) and the demonstrations it joins
    round_<k>/model/      the model trained on the demonstrations and rounds 1 ... k
    dagger.json           the configuration, the package version, every round's figures, the selected round

A round is collected in chunks into `round_<k>/dataset.partial/` under its lock, and assembled into
place at the end; training resumes from its checkpoint: a stopped run resumes where it stopped.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from thymio_swarm_env import __version__
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.envs.torchrl import GROUP

from .arena_evaluation import HEADLINE, evaluate, headline
from .arena_models import ArenaPolicy, arena_policy, load_arena_model
from .arena_rollouts import arena_env, record_episode
from .arena_training import ArenaTrainConfig, train_arena
from .collect import _lock
from .dagger import AggregatedDataset, DaggerConfig, DaggerResult, _check_round, file_sha256, start_round
from .dataset import Dataset, DatasetConfig, load_dataset, write_dataset
from .files import removed_on_error, write_atomic, write_memmap
from .seeds import check_seed, dagger_round, dagger_validation
from .training import TrainResult

#: Stream of the expert/learner draws, apart from the simulator's use of the round seed (as the rows').
_MIX_STREAM = 1


class MixedArenaPolicy:
    """The env's policy in a 2-D DAgger round: per arena and step the expert's or the learner's
    wheels and colour, the learner's message always; `labels` holds the expert's actions at the
    last state, which the round records as its labels.

    Arena b of a chunk (run `first_run + b`) draws u ~ U(0, 1) per step from its own stream, seeded
    by (seed, run), so that the draws do not depend on the batch; the expert drives where u < beta.
    """

    def __init__(self, learner: ArenaPolicy, expert: ArenaControllerPolicy, beta_: float, seed: int, first_run: int, steps: int) -> None:
        self.learner, self.expert, self.beta = learner, expert, beta_
        arenas = learner.env.batch_size[0]
        self.draws = torch.as_tensor(np.stack([np.random.default_rng([seed, _MIX_STREAM, first_run + b]).random(steps) for b in range(arenas)]))
        self.labels: TensorDict | None = None

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        self.labels = self.expert(td.clone()).get((GROUP, "action")).clone()
        td = self.learner(td)
        step = td.get(("row", "step")).clamp(max=self.draws.shape[1] - 1)
        drove = self.draws[torch.arange(self.draws.shape[0]), step] < self.beta
        action = td.get((GROUP, "action"))
        for key in action.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
            if key != "message":
                mine = action.get(key)
                action.set(key, torch.where(drove.view(-1, *[1] * (mine.dim() - 1)), self.labels.get(key).to(mine.dtype), mine))
        return td


def round_dataset_config(demos: Dataset, runs: int, seed: int, batch_rows: int) -> DatasetConfig:
    """A 2-D DAgger round's dataset configuration: the demonstrations' task, layout and steps,
    labelled by the omniscient expert, from the round's seed."""
    c = demos.config
    return DatasetConfig(c.task, c.rows, "omniscient", runs, seed, c.max_steps, batch_rows=batch_rows)


def collect_arena_round(
    model_path: str | Path, demos: Dataset, folder: str | Path, *, k: int, beta_: float, seed: int, runs: int, batch_rows: int = 100
) -> Dataset:
    """Collect 2-D DAgger round `k` into `folder` (or reuse it if it is this round): the model at
    `model_path` drives with probability 1 - beta_, the omniscient expert labels every state.
    Raises DaggerError if `folder` holds a round of another policy, schedule or seed."""
    folder = Path(folder)
    config = round_dataset_config(demos, runs, seed, batch_rows)
    record = {"round": k, "beta": beta_, "seed": seed, "policy": str(model_path), "policy_sha256": file_sha256(model_path),
              "labels": "omniscient", "demonstrations": demos.meta["name"], "demonstrations_sha256": demos.meta["checksum_sha256"]}  # fmt: skip
    if folder.exists():
        return _check_round(folder, config, record)
    partial = folder.with_name(folder.name + ".partial")
    fd = _lock(partial)
    try:
        start_round(partial, config, record)
        model = load_arena_model(model_path, task=config.task)
        size = min(batch_rows, runs)
        n_chunks = math.ceil(runs / size)
        for c in range(n_chunks):
            done = partial / f"chunk_{c:05d}"
            if done.is_dir():
                continue
            env = arena_env(config.task, config.rows, size, seed, first_run=c * size, max_steps=config.max_steps)
            policy = MixedArenaPolicy(ArenaPolicy(model, env), ArenaControllerPolicy(env, "omniscient"), beta_, seed, c * size, config.max_steps)
            entries = record_episode(env, policy, config.max_steps, labeller=lambda td, p=policy: p.labels)[: runs - c * size]
            tmp = partial / f"tmp_{c:05d}"
            shutil.rmtree(tmp, ignore_errors=True)
            with removed_on_error(tmp):
                write_memmap(entries, tmp)
                tmp.rename(done)
        data = torch.cat([TensorDict.load_memmap(partial / f"chunk_{c:05d}").to_tensordict() for c in range(n_chunks)])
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


def validate_arena(model_path: str | Path, demos: Dataset, config: ArenaTrainConfig, dagger_config: DaggerConfig) -> float:
    """The headline score (`arena_evaluation.HEADLINE`) of the model at `model_path` on the
    validation rows of a DAgger run of `config` on `demos`."""
    c = demos.config
    episodes = evaluate(c.task, arena_policy(load_arena_model(model_path, task=c.task)), runs=dagger_config.validation_runs,
                        seed=dagger_validation(config.seed), layout=c.rows)  # fmt: skip
    return headline(c.task, episodes)


def select_round(task: str, rounds: list[dict]) -> int:
    """The round whose validation score is best for the task (the earliest of equals)."""
    scores = [r["validation"] for r in rounds]
    return scores.index(max(scores) if HEADLINE[task][1] else min(scores))


def arena_dagger(
    demos: Dataset, config: ArenaTrainConfig, dagger_config: DaggerConfig, out_dir: str | Path, *, progress: bool = True
) -> DaggerResult:
    """Train `config`'s network by DAgger on `demos` (module docstring). A stopped run resumes."""
    check_seed(config.seed)
    if demos.task != config.task:
        raise ValueError(f"the {config.kind} network learns task {config.task!r}, but {demos.path} holds {demos.task!r} demonstrations")
    out = Path(out_dir)
    best = dagger_config.select == "best"

    def train(data: Dataset | AggregatedDataset, cfg: ArenaTrainConfig, folder: Path) -> TrainResult:
        return train_arena(data, cfg, folder, resume=(folder / "checkpoint.pt").is_file(), progress=progress)

    def summary(k: int, b: float, ds: Dataset | None, result: TrainResult) -> dict:
        return {"round": k, "beta": b, "dataset": None if ds is None else str(ds.path),
                "dataset_sha256": None if ds is None else ds.meta["checksum_sha256"], "model": str(result.model_path),
                "model_sha256": file_sha256(result.model_path), "best_epoch": result.best_epoch,
                "best_val_loss": result.best_val_loss,
                "validation": validate_arena(result.model_path, demos, config, dagger_config) if best else None}  # fmt: skip

    results = [train(demos, config, out / "round_0" / "model")]
    rounds = [summary(0, 1.0, None, results[0])]
    parts: list[Dataset] = [demos]
    for k in range(1, dagger_config.rounds + 1):
        b = dagger_config.beta(k)
        ds = collect_arena_round(results[-1].model_path, demos, out / f"round_{k}" / "dataset", k=k, beta_=b,
                                 seed=dagger_round(config.seed, k), runs=dagger_config.runs, batch_rows=dagger_config.batch_rows)  # fmt: skip
        parts.append(ds)
        epochs = config.epochs if dagger_config.round_epochs is None else dagger_config.round_epochs
        cfg = replace(config, epochs=epochs, init=str(results[-1].model_path) if dagger_config.warm_start else config.init)
        results.append(train(AggregatedDataset(parts), cfg, out / f"round_{k}" / "model"))
        rounds.append(summary(k, b, ds, results[-1]))
        selected = select_round(config.task, rounds) if best else k
        validation = ({"seed": dagger_validation(config.seed), "runs": dagger_config.validation_runs, "layout": demos.config.to_json()["rows"],
                       "score": HEADLINE[config.task][0]} if best else None)  # fmt: skip
        write_atomic(out / "dagger.json", json.dumps({"train": config.to_json(), "dagger": asdict(dagger_config), "demonstrations": demos.meta["name"],
                                                      "package_version": __version__, "validation": validation, "selected_round": selected,
                                                      "rounds": rounds}, indent=1))  # fmt: skip
    chosen = select_round(config.task, rounds) if best else dagger_config.rounds
    return DaggerResult(chosen, rounds, results[chosen])
