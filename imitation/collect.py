"""Collecting demonstration datasets (see `imitation.dataset` for the format) on `make_vec_env`.

Collection runs in chunks of `batch_rows` runs, each written atomically into `<name>.partial/` with a
record of what it holds (`CHUNK_MANIFEST`: configuration, chunk, run ids, shape, checksum), so an
interrupted collection resumes where it stopped: it checks every chunk it finds against the
request, collects again (and names) any that fails, and collects whichever are missing. The
finished dataset is assembled from chunks checked once more, in a temporary folder renamed into
place, so a dataset folder is either complete or absent. A folder already at the dataset's name
is reused only if its manifest holds the requested configuration. Several processes (`workers`) can share the chunks: each chunk is seeded
from (seed, its first run, batch size) only, so the dataset is the same for any number of them.

One process at a time collects into a dataset folder: it holds an exclusive lock (`flock`) on
`<name>.partial/lock`, which the kernel releases when the process and its workers are gone, however
they end. Workers die with the process that started them (on Linux the kernel kills them when it
dies; elsewhere they notice within a second), so no orphan writes into `.partial/` after a kill -9.
A full disk raises OSError (ENOSPC) before any memory map is written (see `imitation.files`), and
removes the unfinished chunk and the staging folder; finished chunks stay for resuming.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import multiprocessing as mp
import os
import queue as queue_module
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.sim.kernels import warm_up

from .arena_rollouts import arena_env, record_episode
from .dataset import FORMAT_VERSION, DatasetConfig, data_checksum, load_dataset, write_dataset
from .experts import end_payload, expert_policy
from .files import FolderLocked, removed_on_error, take_lock, write_atomic, write_memmap
from .rollouts import RobotPolicy, make_env, rollout_records

log = logging.getLogger(__name__)

#: `collect` uses at most this many processes unless told otherwise (the gain flattens beyond).
MAX_DEFAULT_WORKERS = 2
#: prctl(2) option: the signal the kernel sends a process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1


class CollectError(RuntimeError):
    """A collection could not finish: a worker failed or died, or another process holds the folder."""


class DatasetLocked(CollectError, FolderLocked):
    """Another process is collecting into the same dataset folder."""


class BadChunk(CollectError):
    """A chunk in `<name>.partial/` fails its check: the message says what fails."""


#: The file in a chunk's folder that records what the chunk holds (see `_write_chunk`).
CHUNK_MANIFEST = "chunk.json"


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

    A chunk's rows (or arenas) and noise depend only on (seed, its first run, batch size), so any
    split of the chunks over processes gives the same data. Consecutive chunks share one vector env,
    whose rows are the chunk's runs: each episode of the env (all rows reset at once) is one chunk. With
    `stop_when_done` a row terminates once solved and the episode ends once every row of the chunk
    has been; the steps it did not simulate are padded as not recorded.
    """
    size = min(config.batch_rows, config.runs)
    groups = np.split(np.asarray(chunks), np.flatnonzero(np.diff(chunks) != 1) + 1) if chunks else []
    for group in groups:
        episode = _episodes(config, size, int(group[0]) * size)
        for k in group.tolist():
            entries = episode()[: config.runs - k * size]
            tmp = partial / f"tmp_{k:05d}"
            _remove(tmp)
            with removed_on_error(tmp):
                _write_chunk(tmp, config, k, entries)
                tmp.rename(_chunk_path(partial, k))
            report(k, len(entries))


def _episodes(config: DatasetConfig, size: int, first_run: int) -> Callable[[], TensorDict]:
    """The source of a group of consecutive chunks: each call simulates the next chunk's runs (one
    episode of the env, whose rows or arenas are the chunk's runs) and returns its entries (runs,
    steps). Only the env and the record differ between row and 2-D tasks."""
    if config.arena:
        env = arena_env(config.task, config.rows, size, config.seed, first_run=first_run, max_steps=config.max_steps)
        controller = ArenaControllerPolicy(env, config.controller)
        return lambda: record_episode(env, controller, config.max_steps)
    env = make_env(
        config.task,
        config.rows,
        size,
        config.seed,
        first_run=first_run,
        max_steps=config.max_steps,
        end_payload=end_payload(config.task, config.controller),
        terminate_when_solved=config.stop_when_done,
    )
    policy = RobotPolicy(expert_policy(config.task, config.controller), env)

    def episode() -> TensorDict:
        states, _ = rollout_records(env, policy, config.max_steps, stop_when_solved=config.stop_when_done)
        return _record(states, config)

    return episode


def _chunk_path(partial: Path, k: int) -> Path:
    return partial / f"chunk_{k:05d}"


def _chunk_record(config: DatasetConfig, k: int) -> dict:
    """What chunk `k` of `config` must record, but for its shape's robot axis and its checksum."""
    size = min(config.batch_rows, config.runs)
    first = k * size
    return {"format_version": FORMAT_VERSION, "config": config.to_json(), "chunk": k,
            "run_ids": list(range(first, min(first + size, config.runs)))}  # fmt: skip


def _write_chunk(folder: Path, config: DatasetConfig, k: int, entries: TensorDict) -> None:
    """Write chunk `k` into the new folder `folder`: its data and `CHUNK_MANIFEST`, which records
    the configuration, the chunk, its run ids, its shape and the checksum of all of that and the data."""
    folder.mkdir()
    write_memmap(entries, folder / "data")
    record = {**_chunk_record(config, k), "run_ids": entries["run_id"][:, 0].tolist(),
              "shape": [*entries.batch_size, int(entries["mask"].shape[-1])]}  # fmt: skip
    record["checksum_sha256"] = data_checksum(folder / "data", record)
    write_atomic(folder / CHUNK_MANIFEST, json.dumps(record))


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _checked_chunk(folder: Path, config: DatasetConfig, k: int) -> TensorDict:
    """The data of chunk `k` in `folder`, once its manifest, checksum, shape and run ids have been
    checked against `config`; raises `BadChunk` saying what fails."""
    try:
        record = json.loads((folder / CHUNK_MANIFEST).read_bytes())
    except FileNotFoundError:
        raise BadChunk(f"it has no {CHUNK_MANIFEST}") from None
    except (OSError, ValueError, RecursionError) as err:
        raise BadChunk(f"its {CHUNK_MANIFEST} cannot be read ({type(err).__name__})") from None
    if not isinstance(record, dict):
        raise BadChunk(f"its {CHUNK_MANIFEST} is not a JSON object")
    for key, value in _chunk_record(config, k).items():
        if record.get(key) != value:
            raise BadChunk(f"it records {key} {_short(record.get(key))}, this collection's chunk has {_short(value)}")
    runs, shape = len(record["run_ids"]), record.get("shape")
    if not (
        isinstance(shape, list) and len(shape) == 3 and shape[:2] == [runs, config.max_steps]
        and isinstance(shape[2], int) and shape[2] >= config.rows.n_max
    ):  # fmt: skip
        raise BadChunk(f"it records shape {_short(shape)}, not [{runs}, {config.max_steps}, >= {config.rows.n_max}]")
    try:
        if data_checksum(folder / "data", record) != record.get("checksum_sha256"):
            raise BadChunk("its data do not match its checksum")
        data = TensorDict.load_memmap(folder / "data")
        found = [*data.batch_size, int(data["mask"].shape[-1])]
        ids = data["run_id"][:, 0].tolist()
    except BadChunk:
        raise
    except Exception as err:  # noqa: BLE001 (tensordict raises many kinds of errors for broken files)
        raise BadChunk(f"its data cannot be read ({type(err).__name__}: {err})") from None
    if found != shape or ids != record["run_ids"]:
        raise BadChunk(f"its data have shape {found} and runs {_short(ids)}, it records {shape} and {_short(record['run_ids'])}")
    return data


def _remove(path: Path) -> None:
    """Remove a file, a folder or a symbolic link (not what it points to), if there."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def die_with_parent(parent: int) -> None:
    """Make this process end when `parent` does, however the parent ends (kill -9 included)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    else:

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    # The parent may have died before the death signal was armed.
    if os.getppid() != parent:
        os._exit(1)


def _worker(config: DatasetConfig, partial: Path, chunks: list[int], queue: mp.Queue, parent: int) -> None:
    """A collecting process: its chunks, then ("done", None); ("oserror", (errno, strerror, filename))
    or ("error", (one line, traceback)) if one fails."""
    die_with_parent(parent)
    # A Ctrl-C reaches the whole process group: the parent answers it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One intra-op thread per process: the processes already use the cores, and a forked child must
    # not enter the OpenMP pool that its parent may have started.
    torch.set_num_threads(1)
    try:
        _collect_chunks(config, partial, chunks, lambda k, runs: queue.put(("chunk", runs)))
        queue.put(("done", None))
    except OSError as err:
        queue.put(("oserror", (err.errno, err.strerror, err.filename)))
    except Exception as err:  # noqa: BLE001 (any failure goes to the parent, which raises it)
        queue.put(("error", (f"{type(err).__name__}: {err}", traceback.format_exc())))


def _collect_in_processes(
    config: DatasetConfig, partial: Path, chunks: list[int], workers: int, bar: tqdm
) -> None:
    """Split `chunks` into `workers` consecutive shares, one process each, and wait for them."""
    # fork starts a worker in milliseconds; spawn re-imports torch (seconds) where fork is missing.
    context = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    # The kernels, compiled or loaded here once: the workers inherit them (fork) or load them
    # from the cache (spawn) rather than each compiling them at once on a first run.
    warm_up()
    queue = context.Queue()
    shares = [s.tolist() for s in np.array_split(np.asarray(chunks), workers) if len(s)]
    processes = [
        context.Process(target=_worker, args=(config, partial, s, queue, os.getpid()), daemon=True)
        for s in shares
    ]
    for process in processes:
        process.start()
    try:
        running = len(processes)
        while running:
            try:
                kind, value = queue.get(timeout=0.5)
            except queue_module.Empty:
                kind = value = None
            # Checked at every message too: the others' progress must not hide a dead worker.
            dead = [p for p in processes if p.exitcode not in (None, 0)]
            if dead:
                raise CollectError(
                    f"a collecting process (pid {dead[0].pid}) died with exit code {dead[0].exitcode} "
                    f"without reporting; finished chunks are kept in {partial}: collect again to resume"
                )
            if kind == "chunk":
                bar.update(value)
            elif kind == "done":
                running -= 1
            elif kind == "oserror":
                raise OSError(*value)
            elif kind == "error":
                error = CollectError(
                    f"a collecting process failed ({value[0]}); finished chunks are kept in {partial} "
                    "for resuming"
                )
                error.details = value[1]
                raise error
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
            process.join()


def _lock(partial: Path) -> int:
    """Take the lock `partial/lock` of a collection folder (`take_lock`); raises DatasetLocked if
    another process holds it."""
    return take_lock(partial / "lock", "collecting into", DatasetLocked)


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
    dataset is the same for any number of them. Raises DatasetLocked if another process is
    collecting the same dataset, OSError if the disk refuses a write (nothing half-written stays).
    """
    workers = default_workers() if workers is None else _check_workers(workers)
    root = Path(root)
    final = root / config.name
    partial = root / f"{config.name}.partial"
    for path in (final, partial) if force or not final.exists() else (partial,):
        if path.is_symlink():
            raise CollectError(f"{path} is a symbolic link, not a folder that collect made: remove it, or collect into another --root")
    if final.exists() and not force:
        return _reused(final, config)
    fd = _lock(partial)
    try:
        if final.exists() and not force:  # another process finished it while we waited
            _reused(final, config)
            shutil.rmtree(partial)
            return final
        try:
            _collect_missing(config, partial, workers, progress)
        except BaseException:
            if not any(partial.glob("chunk_*")):
                shutil.rmtree(partial, ignore_errors=True)
            raise
        chunk = min(config.batch_rows, config.runs)
        chunks = []
        for k in range(math.ceil(config.runs / chunk)):
            try:
                chunks.append(_checked_chunk(_chunk_path(partial, k), config, k).to_tensordict())
            except BadChunk as err:
                raise CollectError(
                    f"{_chunk_path(partial, k)} fails its check after collection ({err}); collect again to collect it anew"
                ) from None
        data = torch.cat(chunks, dim=0)
        staging = root / f"{config.name}.tmp"
        _remove(staging)
        with removed_on_error(staging):
            staging.mkdir(parents=True)
            write_dataset(staging, config, data)
        _remove(final)
        staging.rename(final)
        shutil.rmtree(partial)
    finally:
        os.close(fd)
    return final


def _reused(final: Path, config: DatasetConfig) -> Path:
    """`final`, checked to be a sound dataset of exactly `config` (else DatasetError, CollectError)."""
    found = load_dataset(final).config
    if found != config:
        raise CollectError(
            f"{final} holds another configuration than the one requested ({'; '.join(found.differences(config))}): "
            "move it away, or replace it with --force"
        )
    return final


def _collect_missing(config: DatasetConfig, partial: Path, workers: int, progress: bool) -> None:
    """Collect the chunks that `partial` does not hold yet."""
    chunk = min(config.batch_rows, config.runs)
    n_chunks = math.ceil(config.runs / chunk)
    missing = []
    for k in range(n_chunks):
        path = _chunk_path(partial, k)
        if not os.path.lexists(path):
            missing.append(k)
            continue
        try:
            if path.is_symlink() or not path.is_dir():
                raise BadChunk("it is not a folder")
            _checked_chunk(path, config, k)
        except BadChunk as err:
            # Resumed data are data this process did not write: whatever fails is collected again.
            log.warning(f"collect: {path} fails its check ({err}); collecting it again")
            _remove(path)
            missing.append(k)
    if not missing:
        return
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
