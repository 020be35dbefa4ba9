"""Demonstration datasets: collected on the vector env (`imitation.collect`), stored as memory-mapped tensordicts.

A dataset is a folder::

    <root>/<name>/
        meta.json      the manifest: format version, name, configuration, seed, package version,
                       shape, split, and a checksum over the data and the rest of the manifest
        data/          TensorDict.memmap of batch shape (runs, steps): one entry per run and step

Per (run, step): `run_id`, `step`, `n_robots`, `valid` (the step was recorded: the thesis stopped a
"distribute" run once solved, docs/tasks.md#episode-length-and-success; a step not recorded keeps the run's fixed fields, has
`solved` True and colour -1, and 0 elsewhere) and `solved`; per robot (runs, steps, n_max, ...):
`index`, `mask` (real robot, not padding), `inner` (agent), `position` (x, y), `angle`, `goal`,
`distance`, `prox_values` and `prox_comm` (raw readings, 7 each; `all_sensors` is their
concatenation, see `imitation.features.sensing`), `messages` (payloads received from behind and front), `speed`
(the expert's command, cm/s; 0 in task "colour"), `message` (payload sent), `colour` (shown, -1 none)
and `goal_colour` (docs/networks.md#demonstrations).

The folders are written by `imitation.collect`; this module defines their format and reads them.
Loading checks every field of the manifest, and the checksum, so that an edited or damaged folder
is refused with a `DatasetError` that names what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from thymio_swarm_env import __version__
from thymio_swarm_env.tasks import TASKS as REGISTERED
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arena_core import ArenaTask
from thymio_swarm_env.tasks.arguments import check_int
from thymio_swarm_env.tasks.layouts import ArenaSpec
from thymio_swarm_env.tasks.rows import RowSpec

from .experts import CONTROLLERS
from .files import write_atomic, write_memmap
from .rollouts import DEFAULT_MAX_STEPS, TASKS

#: The 2-D tasks a dataset can hold (every registered `ArenaTask`).
ARENA_TASKS = tuple(name for name, cls in REGISTERED.items() if issubclass(cls, ArenaTask))

#: Version 3: the checksum covers the manifest as well as the data (version 2 covered the data only,
#: so an edited meta.json went unnoticed). Version 2: the steps of a run after it is solved are
#: padded, not simulated (with stop_when_done); version 1 held the simulated state there. Versions
#: are not read across: collect again.
FORMAT_VERSION = 3
#: Each 2-D task's version when dataset names did not carry it yet: a folder of a name without the
#: version holds that version's demonstrations.
UNVERSIONED = {"spread": 1, "majority": 0, "majority_moving": 0, "hops": 0}
#: The manifest's keys and the JSON types of their values.
MANIFEST_KEYS = {
    "format_version": int,
    "name": str,
    "config": dict,
    "seed": int,
    "package_version": str,
    "shape": list,
    "split": dict,
    "checksum_sha256": str,
}
SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.6, 0.2, 0.2)


class DatasetError(ValueError):
    """A dataset folder is missing, corrupt, or made for another task or configuration."""


@dataclass(frozen=True)
class DatasetConfig:
    """What to collect.

    Attributes:
        task: a row task ("distribute" or "colour") or a 2-D task ("majority", "majority_moving",
            "hops", "spread": any registered `ArenaTask`).
        rows: how the starts are drawn: a `RowSpec` for a row task, an `ArenaSpec` for a 2-D task;
            None takes `RowSpec()`, or the 2-D task's default layout.
        controller: the demonstrating controller: "omniscient" or "manual" for a row task
            (docs/controllers.md), a name of the 2-D task's table ("omniscient", "gossip", ...).
        runs: number of runs (>= 3, so that each split gets one).
        seed: seeds the rows, the noise and the split.
        max_steps: steps per run; None takes 40 (4 s at dt 0.1) for a row task, the 2-D task's
            `max_cycles` (its whole episode) for a 2-D task.
        stop_when_done: record a run only until it is solved, as the thesis did; by default for
            task "distribute" only (colour demonstrations run the full episode, docs/tasks.md#episode-length-and-success).
            A 2-D task is always recorded over whole episodes (False), as it is evaluated.
        batch_rows: rows (2-D: arenas) simulated together in one world (a chunk of the collection).
    """

    task: str
    rows: RowSpec | ArenaSpec | None = None
    controller: str = "omniscient"
    runs: int = 1000
    seed: int = 0
    max_steps: int | None = None
    stop_when_done: bool | None = None
    batch_rows: int = 100

    def __post_init__(self) -> None:
        arena = self.task in ARENA_TASKS
        if self.task not in TASKS and not arena:
            raise ValueError(f"task must be one of {TASKS + ARENA_TASKS}, got {self.task!r}")
        if arena:
            task = get_task(self.task)
            if self.rows is None:
                object.__setattr__(self, "rows", task.default_layout)
            if not isinstance(self.rows, ArenaSpec):
                raise ValueError(f"rows of the 2-D task {self.task!r} must be an ArenaSpec, got {type(self.rows).__name__}")
            if self.controller not in task.controllers:
                raise ValueError(f"controller of task {self.task!r} must be one of {tuple(task.controllers)}, got {self.controller!r}")
            if self.max_steps is None:
                object.__setattr__(self, "max_steps", task.max_cycles)
            if self.stop_when_done:
                raise ValueError(f"stop_when_done must be False for the 2-D task {self.task!r}: its runs are recorded whole, as they are evaluated")
            object.__setattr__(self, "stop_when_done", False)
        else:
            if self.rows is None:
                object.__setattr__(self, "rows", RowSpec())
            if not isinstance(self.rows, RowSpec):
                raise ValueError(f"rows of the row task {self.task!r} must be a RowSpec, got {type(self.rows).__name__}")
            if self.controller not in CONTROLLERS:
                raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
            if self.max_steps is None:
                object.__setattr__(self, "max_steps", DEFAULT_MAX_STEPS)
        if not isinstance(self.runs, int) or self.runs < 3:
            raise ValueError(f"runs must be an integer >= 3 (one run at least per split), got {self.runs!r}")
        # The core's rule, checked here so that a bad seed fails before the collection starts.
        check_int("seed", self.seed, 0)
        if not isinstance(self.max_steps, int) or self.max_steps < 2:
            raise ValueError(f"max_steps must be an integer >= 2, got {self.max_steps!r}")
        if not isinstance(self.batch_rows, int) or self.batch_rows < 1:
            raise ValueError(f"batch_rows must be an integer >= 1, got {self.batch_rows!r}")
        if self.stop_when_done is None:
            object.__setattr__(self, "stop_when_done", self.task == "distribute")

    @property
    def arena(self) -> bool:
        """Whether the task is a 2-D one (rows an `ArenaSpec`)."""
        return self.task in ARENA_TASKS

    @property
    def name(self) -> str:
        """The dataset's folder name: every setting that changes the data is in it, exactly, so that
        two configurations never share a folder (a gap of 10.1234561 cm is not one of 10.12345),
        and for a 2-D task its version (``spread-v2_omniscient_...``)."""
        return self._name(arena_label(self.rows) if self.arena else exact_label(self.rows))

    @property
    def legacy_name(self) -> str:
        """The name that earlier releases gave this configuration. A row task's: with the rows'
        `RowSpec.label`, whose 6 significant digits made different gaps (and robot counts >= 10**6)
        share a name. A 2-D task's: without the task's version, where the task is still at the
        version it had then (`UNVERSIONED`). A folder of that name still loads; `collect` writes
        only `name`."""
        if not self.arena:
            return self._name(self.rows.label())
        return self.unversioned_name if get_task(self.task).version == UNVERSIONED.get(self.task) else self.name

    @property
    def unversioned_name(self) -> str:
        """A 2-D configuration's name as releases before `UNVERSIONED` wrote it, whatever the version."""
        return self._name(arena_label(self.rows), versioned=False)

    def _name(self, rows: str, versioned: bool = True) -> str:
        stop = (
            ""
            if self.stop_when_done == (self.task == "distribute")
            else ("_stop" if self.stop_when_done else "_full")
        )
        # A 2-D task's version is in the name: demonstrations of another version's expert or rules
        # are another dataset, never reused.
        task = f"{self.task}-v{get_task(self.task).version}" if self.arena and versioned else self.task
        return (
            f"{task}_{self.controller}_{rows}_runs{self.runs}_steps{self.max_steps}"
            f"_b{self.batch_rows}_seed{self.seed}{stop}_v{FORMAT_VERSION}"
        )

    def differences(self, other: DatasetConfig) -> list[str]:
        """The settings in which `other` differs from this configuration, as "setting: this vs other"."""
        mine, theirs = self.to_json(), other.to_json()
        mine.update(mine.pop("rows"))
        theirs.update(theirs.pop("rows"))
        return [f"{k} {mine[k]!r}, not {theirs.get(k)!r}" for k in mine if mine[k] != theirs.get(k)]

    def to_json(self) -> dict:
        """The configuration as JSON-able values (ranges as lists)."""
        d = asdict(self)
        d["rows"] = {k: list(v) if isinstance(v, tuple) else v for k, v in d["rows"].items()}
        return d

    @classmethod
    def from_json(cls, d: dict) -> DatasetConfig:
        """Inverse of `to_json`."""
        spec = ArenaSpec if d.get("task") in ARENA_TASKS else RowSpec
        rows = spec(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["rows"].items()})
        return cls(**{**d, "rows": rows})


def arena_label(rows: ArenaSpec) -> str:
    """A 2-D layout's part of a dataset name, every value exact: 'n9_w100_h100_o0_cluster'."""

    def part(v: float | tuple) -> str:
        if isinstance(v, tuple):
            return "-".join(part(x) for x in v)
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        short = f"{v:g}"
        return short if float(short) == v else repr(float(v))

    return f"n{part(rows.n_robots)}_w{part(rows.width)}_h{part(rows.height)}_o{part(rows.obstacles)}_{rows.start}"


def exact_label(rows: RowSpec) -> str:
    """`RowSpec.label` with every value exact: 'n5_gap8', 'n5-10_gap5-24', 'n5_gap10.1234561'.

    A number is written as `:g` writes it where that reads back as the same number, else in full."""

    def part(v: float | tuple[int, int]) -> str:
        if isinstance(v, tuple):
            return f"{v[0]}-{v[1]}"
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        short = f"{v:g}"
        return short if float(short) == v else repr(float(v))

    return f"n{part(rows.n_robots)}_gap{part(rows.avg_gap)}"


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


def data_checksum(folder: Path, meta: dict) -> str:
    """SHA-256 of the data files (by relative path and content) and of the manifest without its checksum."""
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(folder)).encode())
        digest.update(path.read_bytes())
    manifest = {k: v for k, v in meta.items() if k != "checksum_sha256"}
    digest.update(json.dumps(manifest, sort_keys=True, separators=(",", ":")).encode())
    return digest.hexdigest()


def write_dataset(folder: Path, config: DatasetConfig, data: TensorDict, extra: dict | None = None) -> None:
    """Write `data`, batch shape (runs, steps), and its meta.json into the empty folder `folder`.

    `extra` adds keys to the manifest (e.g. a DAgger round's "dagger" record), covered by the checksum."""
    if extra and set(extra) & set(MANIFEST_KEYS):
        raise ValueError(f"extra manifest keys must not replace the manifest's own, got {sorted(set(extra) & set(MANIFEST_KEYS))}")
    write_memmap(data, folder / "data")
    split = split_runs(config.runs, config.seed)
    meta = {
        "format_version": FORMAT_VERSION,
        "name": config.name,
        "config": config.to_json(),
        "seed": config.seed,
        "package_version": __version__,
        "shape": list(data.batch_size) + [int(data["mask"].shape[-1])],
        "split": {s: v.tolist() for s, v in split.items()},
        **(extra or {}),
    }
    meta["checksum_sha256"] = data_checksum(folder / "data", meta)
    write_atomic(folder / "meta.json", json.dumps(meta, indent=1))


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
    """Load the dataset in folder `path`, checking its manifest, its checksum (unless `verify` is
    False) and, if given, its task."""
    path = Path(path)
    if not path.is_dir():
        raise DatasetError(f"no dataset at {path}: {_HINT}")
    meta_path = path / "meta.json"
    try:
        meta = json.loads(meta_path.read_bytes())
    except FileNotFoundError:
        raise DatasetError(f"{path} has no meta.json, so it is not a complete dataset: {_HINT}") from None
    except IsADirectoryError:
        raise DatasetError(f"{meta_path} is a folder, not a manifest: {_HINT}") from None
    except (ValueError, RecursionError) as err:  # JSON, encodings, numbers of too many digits, nesting
        raise DatasetError(f"{meta_path} is not valid JSON ({type(err).__name__}: {err}): {_HINT}") from None
    config = check_manifest(meta, meta_path)
    if task is not None and config.task != task:
        raise DatasetError(f"{path} holds task {config.task!r} demonstrations, expected task {task!r}")
    if verify and data_checksum(path / "data", meta) != meta["checksum_sha256"]:
        raise DatasetError(
            f"{path}: the data or meta.json do not match the checksum in meta.json, so the dataset is "
            f"corrupt or was edited: {_HINT}"
        )
    try:
        data = TensorDict.load_memmap(path / "data")
    except Exception as err:  # tensordict raises many kinds of errors for broken files
        raise DatasetError(f"cannot read {path}/data ({type(err).__name__}: {err}): {_HINT}") from err
    expected = tuple(meta["shape"][:2])
    if tuple(data.batch_size) != expected:
        raise DatasetError(
            f"{path}/data has shape {tuple(data.batch_size)}, meta.json says {expected}: {_HINT}"
        )
    return Dataset(path, meta, data)


_HINT = "collect it with `thymio-swarm collect` (add --force to replace a broken one)"


def check_manifest(meta: object, meta_path: Path) -> DatasetConfig:
    """Check every field of a dataset's manifest (meta.json) and return its configuration.

    Raises DatasetError naming the first field that is missing, of the wrong type or inconsistent
    with the others (the name against the configuration, the split against the number of runs).
    """

    def bad(what: str) -> DatasetError:
        return DatasetError(f"{meta_path}: {what}: {_HINT}")

    if not isinstance(meta, dict):
        raise bad(f"the manifest must be a JSON object, got {type(meta).__name__}")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise DatasetError(
            f"{meta_path.parent} has dataset format {version!r}, this version reads format "
            f"{FORMAT_VERSION}: {_HINT}"
        )
    for key, kind in MANIFEST_KEYS.items():
        if key not in meta:
            raise bad(f"the key {key!r} is missing")
        value = meta[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise bad(f"{key!r} must be a JSON {kind.__name__}, got {value!r}")
    try:
        config = DatasetConfig.from_json(meta["config"])
    except (TypeError, ValueError, KeyError, AttributeError) as err:
        raise bad(f"'config' is not a dataset configuration ({type(err).__name__}: {err})") from None
    if meta["name"] not in (config.name, config.legacy_name):
        if config.arena and meta["name"] == config.unversioned_name:
            raise bad(
                f"it holds demonstrations of {config.task} v{UNVERSIONED[config.task]} (its name carries no version), "
                f"and this package runs {config.task} v{get_task(config.task).version}, whose expert or rules differ"
            )
        raise bad(f"'name' is {meta['name']!r}, but its configuration is named {config.name!r}")
    if meta["seed"] != config.seed:
        raise bad(f"'seed' is {meta['seed']}, but its configuration has seed {config.seed}")
    shape = meta["shape"]
    if (
        len(shape) != 3
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in shape)
        or shape[:2] != [config.runs, config.max_steps]
        or shape[2] < config.rows.n_max
    ):
        raise bad(
            f"'shape' must be [runs {config.runs}, steps {config.max_steps}, robots >= "
            f"{config.rows.n_max}], got {shape!r}"
        )
    split = meta["split"]
    if sorted(split) != sorted(SPLITS):
        raise bad(f"'split' must have the keys {SPLITS}, got {sorted(split)}")
    seen: set[int] = set()
    for name in SPLITS:
        runs = split[name]
        if not isinstance(runs, list) or not runs:
            raise bad(f"split {name!r} must be a non-empty list of run indices, got {runs!r}")
        for run in runs:
            if not isinstance(run, int) or isinstance(run, bool) or not 0 <= run < config.runs:
                raise bad(f"split {name!r} holds {run!r}, not a run index in [0, {config.runs})")
            if run in seen:
                raise bad(f"run {run} is in more than one split")
            seen.add(run)
    if len(seen) != config.runs:
        raise bad(f"the splits hold {len(seen)} runs, the dataset has {config.runs}")
    if not re.fullmatch(r"[0-9a-f]{64}", meta["checksum_sha256"]):
        raise bad(f"'checksum_sha256' must be 64 hexadecimal digits, got {meta['checksum_sha256']!r}")
    return config
