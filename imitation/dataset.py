"""Demonstration datasets: collected with a torchrl `Collector`, stored as memory-mapped tensordicts.

A dataset is a folder::

    <root>/<name>/
        meta.json      format version, configuration, seed, package version, split, checksum
        data/          TensorDict.memmap of batch shape (runs, steps): one entry per run and step

Per (run, step): `run_id`, `step`, `n_robots`, `valid` (the step was recorded: the thesis stopped a
"distribute" run once solved, SPEC 3.4; a step not recorded keeps the run's fixed fields, has
`solved` True and colour -1, and 0 elsewhere) and `solved`; per robot (runs, steps, n_max, ...):
`index`, `mask` (real robot, not padding), `inner` (agent), `position` (x, y), `angle`, `goal`,
`distance`, `prox_values` and `prox_comm` (raw readings, 7 each; `all_sensors` is their
concatenation, see `sensing`), `messages` (payloads received from behind and front), `speed`
(the expert's command, cm/s; 0 in task "colour"), `message` (payload sent), `colour` (shown, -1 none)
and `goal_colour` (SPEC 5.1).

Collection runs in chunks of `batch_rows` runs, each written atomically into `<name>.partial/`, so an
interrupted collection resumes where it stopped (it collects whichever chunks are missing); the
finished dataset is assembled in a temporary folder and renamed into place, so a dataset folder is
either complete or absent. Several processes (`workers`) can share the chunks: each chunk is seeded
from (seed, its first run, batch size) only, so the dataset is the same for any number of them.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import queue as queue_module
import shutil
import traceback
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from thymio_swarm_env import __version__

from .batched_env import DEFAULT_MAX_STEPS, TASKS, RowConfig, RowsEnv

#: Version 2: the steps of a run after it is solved are padded, not simulated (with stop_when_done);
#: version 1 held the simulated state there. Versions are not read across: collect again.
FORMAT_VERSION = 2
SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.6, 0.2, 0.2)
INPUTS = ("prox_values", "prox_comm", "all_sensors")
CONTROLLERS = ("omniscient", "manual")
#: `collect` uses at most this many processes unless told otherwise (the gain flattens beyond).
MAX_DEFAULT_WORKERS = 2
#: Networks read sensor values divided by this (SPEC 3.3).
SENSOR_SCALE = 1000.0
#: Networks read a payload p as p / MESSAGE_SCALE (SPEC 5.3).
MESSAGE_SCALE = 1024.0


class DatasetError(ValueError):
    """A dataset folder is missing, corrupt, or made for another task or configuration."""


@dataclass(frozen=True)
class DatasetConfig:
    """What to collect.

    Attributes:
        task: "distribute" or "colour".
        rows: how the initial rows are drawn.
        controller: the demonstrating expert, "omniscient" (SPEC 4.1, 4.2) or "manual" (4.3, 4.4).
        runs: number of runs (>= 3, so that each split gets one).
        seed: seeds the rows, the noise and the split.
        max_steps: steps per run (40 = 4 s at dt 0.1).
        stop_when_done: record a run only until it is solved, as the thesis did; by default for
            task "distribute" only (colour demonstrations run the full episode, SPEC 3.4).
        batch_rows: rows simulated together in one world (a chunk of the collection).
    """

    task: Literal["distribute", "colour"]
    rows: RowConfig = field(default_factory=RowConfig)
    controller: Literal["omniscient", "manual"] = "omniscient"
    runs: int = 1000
    seed: int = 0
    max_steps: int = DEFAULT_MAX_STEPS
    stop_when_done: bool | None = None
    batch_rows: int = 100

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if not isinstance(self.runs, int) or self.runs < 3:
            raise ValueError(f"runs must be an integer >= 3 (one run at least per split), got {self.runs!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 2:
            raise ValueError(f"max_steps must be an integer >= 2, got {self.max_steps!r}")
        if not isinstance(self.batch_rows, int) or self.batch_rows < 1:
            raise ValueError(f"batch_rows must be an integer >= 1, got {self.batch_rows!r}")
        if self.stop_when_done is None:
            object.__setattr__(self, "stop_when_done", self.task == "distribute")

    @property
    def name(self) -> str:
        """The dataset's folder name: every setting that changes the data is in it."""
        stop = (
            ""
            if self.stop_when_done == (self.task == "distribute")
            else ("_stop" if self.stop_when_done else "_full")
        )
        return (
            f"{self.task}_{self.controller}_{self.rows.label()}_runs{self.runs}_steps{self.max_steps}"
            f"_b{self.batch_rows}_seed{self.seed}{stop}_v{FORMAT_VERSION}"
        )

    def to_json(self) -> dict:
        """The configuration as JSON-able values (ranges as lists)."""
        d = asdict(self)
        d["rows"] = {k: list(v) if isinstance(v, tuple) else v for k, v in d["rows"].items()}
        return d

    @classmethod
    def from_json(cls, d: dict) -> DatasetConfig:
        """Inverse of `to_json`."""
        rows = RowConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["rows"].items()})
        return cls(**{**d, "rows": rows})


def split_runs(runs: int, seed: int) -> dict[str, np.ndarray]:
    """Assign runs to train / val / test, 60 / 20 / 20 by run, for any runs >= 3 (each split non-empty)."""
    if runs < 3:
        raise ValueError(f"runs must be >= 3 to split into {SPLITS}, got {runs}")
    order = np.random.default_rng([seed, 7]).permutation(runs)
    n_val = max(1, round(SPLIT_FRACTIONS[1] * runs))
    n_test = max(1, round(SPLIT_FRACTIONS[2] * runs))
    n_train = runs - n_val - n_test
    bounds = np.cumsum([0, n_train, n_val, n_test])
    return {s: np.sort(order[bounds[i] : bounds[i + 1]]) for i, s in enumerate(SPLITS)}


def expert_policy(task: str, controller: str):
    """The expert as a torchrl policy module for `RowsEnv`."""
    from . import experts

    if controller == "omniscient":
        return experts.omniscient_distribute() if task == "distribute" else experts.omniscient_colour()
    return experts.manual_distribute() if task == "distribute" else experts.manual_colour()


def end_payload(task: str, controller: str) -> int:
    """What the end robots transmit: 1 for the manual colour protocol ("informed"), else 0 (SPEC 3.2)."""
    return 1 if (task, controller) == ("colour", "manual") else 0


#: Fields that stay the same over a run; the others are what was simulated.
_FIXED = ("run_id", "step", "n_robots", "index", "mask", "inner", "goal", "goal_colour")


def _record(batch: TensorDict, config: DatasetConfig) -> TensorDict:
    """Turn an episode (rows, steps) into dataset entries: observation S(t) with action V(t).

    With `stop_when_done` a run is recorded until it is solved, and the time axis is padded to
    `max_steps`. Later steps, simulated or not, have `valid` False, `solved` True, colour -1 (none)
    and the row's fixed fields (`_FIXED`); everything else there is 0.
    """
    keys = [
        "prox_values", "prox_comm", "messages", "position", "angle", "goal", "distance", "goal_colour",
        "index", "mask", "inner", "n_robots", "run_id", "step", "solved", "message",
    ]  # fmt: skip
    out = batch.select(*keys).clone()
    if "speed" in batch.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
        out["speed"] = batch["speed"].clone()
        out["colour"] = torch.full_like(out["goal_colour"], -1)
    else:
        out["speed"] = torch.zeros_like(out["goal"])
        out["colour"] = batch["colour"].clone()
    if not config.stop_when_done:
        out["valid"] = torch.ones_like(out["solved"])
        return out
    valid = ~(torch.cumsum(out["solved"].long(), dim=1) > 0)
    runs, steps = out.batch_size
    # The row and its goals are known without simulating; the rest of a step not recorded is "none".
    fixed = out[:, :1].expand(runs, config.max_steps).select(*_FIXED).clone()
    fixed["step"] = torch.arange(config.max_steps).expand(runs, -1).clone()
    padded = out.exclude(*_FIXED).new_zeros(runs, config.max_steps)
    padded["colour"].fill_(-1)
    padded["solved"].fill_(True)
    padded[:, :steps][valid] = out.exclude(*_FIXED)[valid]
    padded.update(fixed)
    padded["valid"] = torch.zeros(runs, config.max_steps, dtype=torch.bool)
    padded["valid"][:, :steps] = valid
    return padded


def _checksum(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(folder)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def default_workers() -> int:
    """Processes `collect` uses unless told: the cores that are idle (cores minus the load average
    of the last minute), at least 1 and at most 2. On a machine that other jobs keep busy, a second
    process only competes with them (measured: slower than one)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    idle = cores - (os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0)
    return max(1, min(MAX_DEFAULT_WORKERS, cores, round(idle)))


def _check_workers(workers: object) -> int:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1 (processes that collect chunks), got {workers!r}")
    return int(workers)


def _collect_chunks(
    config: DatasetConfig, partial: Path, chunks: list[int], report: Callable[[int, int], None]
) -> None:
    """Simulate and write the given chunks; `report(k, runs)` after each chunk is on disk.

    A chunk's rows and noise depend only on (seed, its first run, batch size), so any split of the
    chunks over processes gives the same data. Consecutive chunks share one environment and one
    torchrl `Collector`; each episode of the environment is one chunk. With `stop_when_done` the
    episode ends once every row of the chunk has been solved, and the steps it did not simulate are
    padded as not recorded.
    """
    from torchrl.collectors import Collector

    size = min(config.batch_rows, config.runs)
    groups = np.split(np.asarray(chunks), np.flatnonzero(np.diff(chunks) != 1) + 1) if chunks else []
    for group in groups:
        env = RowsEnv(
            config.task,
            config.rows,
            size,
            config.seed,
            first_run=int(group[0]) * size,
            max_steps=config.max_steps,
            end_payload=end_payload(config.task, config.controller),
            terminate_when_solved=config.stop_when_done,
        )
        # Episodes that may end early are polled a step at a time (measured: no slower per step).
        steps_per_batch = 1 if config.stop_when_done else config.max_steps
        collector = Collector(
            env,
            expert_policy(config.task, config.controller),
            frames_per_batch=size * steps_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
        try:
            episodes = _episodes(iter(collector))
            for k in group.tolist():
                entries = _record(next(episodes), config)[: config.runs - k * size]
                tmp = partial / f"tmp_{k:05d}"
                shutil.rmtree(tmp, ignore_errors=True)
                entries.memmap_(tmp)
                tmp.rename(partial / f"chunk_{k:05d}")
                report(k, len(entries))
        finally:
            collector.shutdown()


def _episodes(batches: Iterator[TensorDict]) -> Iterator[TensorDict]:
    """Join a collector's batches (rows, steps) into whole episodes of all rows, which end together."""
    parts: list[TensorDict] = []
    for batch in batches:
        parts.append(batch)
        if bool(batch["next", "done"][:, -1].all()):
            yield torch.cat(parts, dim=1) if len(parts) > 1 else batch
            parts = []


def _worker(config: DatasetConfig, partial: Path, chunks: list[int], queue: mp.Queue) -> None:
    """A collecting process: its chunks, then ("done", None); ("error", traceback) if one fails."""
    # One intra-op thread per process: the processes already use the cores, and a forked child must
    # not enter the OpenMP pool that its parent may have started.
    torch.set_num_threads(1)
    try:
        _collect_chunks(config, partial, chunks, lambda k, runs: queue.put(("chunk", runs)))
        queue.put(("done", None))
    except Exception:  # noqa: BLE001 (any failure goes to the parent, which raises it)
        queue.put(("error", traceback.format_exc()))


def _collect_in_processes(
    config: DatasetConfig, partial: Path, chunks: list[int], workers: int, bar: tqdm
) -> None:
    """Split `chunks` into `workers` consecutive shares, one process each, and wait for them."""
    # fork starts a worker in milliseconds; spawn re-imports torch (seconds) where fork is missing.
    context = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = context.Queue()
    shares = [s.tolist() for s in np.array_split(np.asarray(chunks), workers) if len(s)]
    processes = [
        context.Process(target=_worker, args=(config, partial, s, queue), daemon=True) for s in shares
    ]
    for process in processes:
        process.start()
    try:
        running = len(processes)
        while running:
            try:
                kind, value = queue.get(timeout=1.0)
            except queue_module.Empty:
                if any(p.exitcode not in (None, 0) for p in processes):
                    raise RuntimeError(
                        "a collecting process died without reporting; collect again to resume"
                    ) from None
                continue
            if kind == "chunk":
                bar.update(value)
            elif kind == "done":
                running -= 1
            else:
                raise RuntimeError(
                    f"a collecting process failed; finished chunks are kept for resuming:\n{value}"
                )
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
            process.join()


def collect(
    config: DatasetConfig,
    root: str | Path,
    *,
    force: bool = False,
    progress: bool = True,
    workers: int | None = None,
) -> Path:
    """Collect a dataset into `root/config.name` (or reuse a complete one there) and return its path.

    With `force`, an existing dataset is replaced. An interrupted collection resumes from its
    finished chunks. `workers` processes (default `default_workers()`) simulate the chunks; the
    dataset is the same for any number of them.
    """
    workers = default_workers() if workers is None else _check_workers(workers)
    root = Path(root)
    final = root / config.name
    if final.exists() and not force:
        load_dataset(final)  # raises if it is not a sound dataset
        return final
    partial = root / f"{config.name}.partial"
    partial.mkdir(parents=True, exist_ok=True)
    chunk = min(config.batch_rows, config.runs)
    n_chunks = math.ceil(config.runs / chunk)
    missing = [k for k in range(n_chunks) if not (partial / f"chunk_{k:05d}").is_dir()]
    if missing:
        done_runs = config.runs - sum(min(chunk, config.runs - k * chunk) for k in missing)
        bar = tqdm(total=config.runs, initial=done_runs, unit="run", disable=not progress,
                   desc=f"collect {config.name}")  # fmt: skip
        try:
            if workers == 1 or len(missing) == 1:
                _collect_chunks(config, partial, missing, lambda k, runs: bar.update(runs))
            else:
                _collect_in_processes(config, partial, missing, min(workers, len(missing)), bar)
        finally:
            bar.close()
    chunks = [TensorDict.load_memmap(partial / f"chunk_{k:05d}") for k in range(n_chunks)]
    data = torch.cat([c.to_tensordict() for c in chunks], dim=0)
    staging = root / f"{config.name}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    data.memmap_(staging / "data")
    split = split_runs(config.runs, config.seed)
    meta = {
        "format_version": FORMAT_VERSION,
        "name": config.name,
        "config": config.to_json(),
        "seed": config.seed,
        "package_version": __version__,
        "shape": list(data.batch_size) + [int(data["mask"].shape[-1])],
        "split": {s: v.tolist() for s, v in split.items()},
        "checksum_sha256": _checksum(staging / "data"),
    }
    (staging / "meta.json").write_text(json.dumps(meta, indent=1))
    if final.exists():
        shutil.rmtree(final)
    staging.rename(final)
    shutil.rmtree(partial)
    return final


class Dataset:
    """A loaded demonstration dataset.

    Attributes:
        path: its folder. meta: the contents of meta.json. config: its `DatasetConfig`.
        data: the memory-mapped TensorDict, batch shape (runs, steps).
    """

    def __init__(self, path: Path, meta: dict, data: TensorDict) -> None:
        self.path = path
        self.meta = meta
        self.config = DatasetConfig.from_json(meta["config"])
        self.data = data

    @property
    def task(self) -> str:
        """The dataset's task."""
        return self.config.task

    def split(self, name: str) -> TensorDict:
        """The runs of split `name` ("train", "val" or "test"), batch shape (runs, steps)."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        return self.data[torch.as_tensor(self.meta["split"][name])]


def load_dataset(path: str | Path, *, task: str | None = None, verify: bool = True) -> Dataset:
    """Load the dataset in folder `path`, checking its format, checksum and (if given) its task."""
    path = Path(path)
    hint = "collect it with `thymio-swarm collect` (add --force to replace a broken one)"
    if not path.is_dir():
        raise DatasetError(f"no dataset at {path}: {hint}")
    meta_path = path / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path} has no meta.json, so it is not a complete dataset: {hint}") from None
    except json.JSONDecodeError as err:
        raise DatasetError(f"{meta_path} is not valid JSON ({err}): {hint}") from None
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path} has dataset format {meta.get('format_version') if isinstance(meta, dict) else None!r}, "
            f"this version reads format {FORMAT_VERSION}: {hint}"
        )
    if task is not None and meta["config"]["task"] != task:
        raise DatasetError(
            f"{path} holds task {meta['config']['task']!r} demonstrations, expected task {task!r}"
        )
    if verify and _checksum(path / "data") != meta["checksum_sha256"]:
        raise DatasetError(f"{path}/data does not match the checksum in meta.json, so it is corrupt: {hint}")
    try:
        data = TensorDict.load_memmap(path / "data")
    except Exception as err:  # tensordict raises many kinds of errors for broken files
        raise DatasetError(f"cannot read {path}/data ({type(err).__name__}: {err}): {hint}") from err
    expected = tuple(meta["shape"][:2])
    if tuple(data.batch_size) != expected:
        raise DatasetError(
            f"{path}/data has shape {tuple(data.batch_size)}, meta.json says {expected}: {hint}"
        )
    return Dataset(path, meta, data)


def sensing(td: TensorDict, input_name: str) -> torch.Tensor:
    """The network input `input_name` (SPEC 5.2), divided by 1000: (..., 7) or (..., 14) for all_sensors."""
    if input_name == "prox_values":
        x = td["prox_values"]
    elif input_name == "prox_comm":
        x = td["prox_comm"]
    elif input_name == "all_sensors":
        x = torch.cat([td["prox_values"], td["prox_comm"]], dim=-1)
    else:
        raise ValueError(f"input must be one of {INPUTS}, got {input_name!r}")
    return x.float() / SENSOR_SCALE
