"""Running a reproduction's experiments as Ray tasks: on a local Ray instance or on a cluster.

`RayRunner` takes the place of the local process pool in `run.reproduce`. Each dataset is one
Ray task, collected once; each experiment is one task that depends on its dataset's, so the twins
of a pair (d<k> and c<k>, same seed) share one dataset as they do locally. Ray retries a task whose
worker process dies (`retries` times); the retry reuses the finished dataset, or resumes its
collection from the finished chunks, and trains afresh, which gives the same figures because
every experiment is deterministic on its own.

Storage: the tasks write into the reproduction's root themselves, so every node must see that
folder at the same path (a shared filesystem: NFS, Lustre, ...). This is checked twice: a task
refuses to start unless it sees the marker `ray/run.json` that the driver wrote there for this
run, and the driver reads back every results.json that a task reports written.

Ray is an optional dependency (`pip install "thymio-swarm[ray]"`): it is imported only when a
runner runs.
"""

from __future__ import annotations

import json
import os
import socket
import uuid
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm.auto import tqdm

from thymio_swarm_env.sim.kernels import warm_up

from ..files import write_atomic
from .grid import Preset
from .run import collect_dataset, job_dataset, run_job

#: Attempts after the first that Ray makes when a task's worker process dies.
RETRIES = 3
_MARKER = Path("ray") / "run.json"
_ATTEMPTS = Path("ray") / "attempts"


class RayBackendError(RuntimeError):
    """The Ray backend cannot run or finish: Ray missing, no cluster at the address, a root that the
    nodes do not share, or experiments that failed on every attempt."""


def require_ray():
    """The `ray` module, or RayBackendError naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise RayBackendError('--backend ray needs Ray: pip install "thymio-swarm[ray]"') from None
    return ray


def _check_shared(root: str, run_id: str) -> None:
    """Raise unless this node sees the driver's marker of run `run_id` under `root`."""
    try:
        seen = json.loads((Path(root) / _MARKER).read_text()).get("run")
    except (OSError, ValueError):
        seen = None
    if seen != run_id:
        raise RayBackendError(
            f"node {socket.gethostname()} does not see the driver's {Path(root) / _MARKER} of this run: "
            "--backend ray needs a root folder that every node shares at the same path (docs/cluster.md)"
        )


def _collect_task(config: object, root: str, run_id: str) -> str:
    _check_shared(root, run_id)
    torch.set_num_threads(1)
    return str(collect_dataset(config, Path(root)))


def _experiment_task(
    name: str, preset: Preset, root: str, seed: int, run_id: str, dataset: str | None
) -> tuple[str, dict]:
    # `dataset` is the result of the collection task (None for a job without one): passing it makes
    # Ray start this one after it.
    _check_shared(root, run_id)
    attempts = Path(root) / _ATTEMPTS
    attempts.mkdir(parents=True, exist_ok=True)
    host = socket.gethostname()
    write_atomic(attempts / f"{name.replace('/', '_')}.{host}.{os.getpid()}.json",
                 json.dumps({"experiment": name, "seed": seed, "host": host, "pid": os.getpid()}))  # fmt: skip
    torch.set_num_threads(1)
    return host, run_job(name, preset, root, seed=seed, progress=False)


def _cause(err: Exception) -> str:
    """One line for a failed task: the exception it raised, or what happened to its worker."""
    ray = require_ray()
    if isinstance(err, ray.exceptions.RayTaskError) and err.cause is not None:
        err = err.cause
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:300]}"


@dataclass(frozen=True)
class RayRunner:
    """Runs (experiment, seed) pairs as Ray tasks, at most `jobs` experiments at a time.

    Without `address` it starts a local Ray instance with `jobs * cpus_per_task` CPUs (and stops it
    at the end); with one it joins that cluster ("auto": the cluster this machine is part of). A
    driver that has already called `ray.init` keeps its connection. Every task asks Ray for
    `cpus_per_task` CPUs.
    """

    address: str | None = None
    cpus_per_task: int = 1
    retries: int = RETRIES

    def __post_init__(self) -> None:
        if (
            isinstance(self.cpus_per_task, bool)
            or not isinstance(self.cpus_per_task, int)
            or self.cpus_per_task < 1
        ):
            raise ValueError(f"cpus_per_task must be an integer >= 1, got {self.cpus_per_task!r}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {self.retries!r}")

    def __call__(
        self,
        todo: list[tuple[str, int]],
        preset: Preset,
        where: dict[int, Path],
        *,
        jobs: int | None,
        progress: bool,
    ) -> dict[tuple[str, int], dict]:
        """Run every (experiment, seed) of `todo` with its outputs under `where[seed]`; return the results.

        `jobs` None: as many experiments at once as the Ray instance has CPUs for."""
        ray = require_ray()
        if self.address is not None:
            _check_listening(self.address)
        started = not ray.is_initialized()
        if started:
            self._init(ray, jobs or os.cpu_count() or 1)
        try:
            if jobs is None:
                jobs = max(1, int(ray.cluster_resources().get("CPU", 1)) // self.cpus_per_task)
            return self._run(
                ray, todo, preset, {s: Path(w).resolve() for s, w in where.items()}, jobs, progress
            )
        finally:
            if started:
                ray.shutdown()

    def _run(
        self,
        ray,
        todo: list[tuple[str, int]],
        preset: Preset,
        where: dict[int, Path],
        jobs: int,
        progress: bool,
    ) -> dict[tuple[str, int], dict]:
        run_id = uuid.uuid4().hex
        for w in where.values():
            (w / _MARKER.parent).mkdir(parents=True, exist_ok=True)
            write_atomic(w / _MARKER, json.dumps({"run": run_id, "driver": socket.gethostname()}))
        options = {"num_cpus": self.cpus_per_task, "max_retries": self.retries}
        # The kernels, compiled here once if they are not cached yet: the workers on this host
        # load them from the cache rather than each compiling them at once.
        warm_up()
        collect_remote = ray.remote(**options)(_collect_task)
        experiment_remote = ray.remote(**options)(_experiment_task)
        pending = list(todo)
        running: dict = {}
        datasets: dict = {}
        results: dict[tuple[str, int], dict] = {}
        failed: dict[tuple[str, int], str] = {}
        bar = tqdm(total=len(todo), desc="experiments", unit="exp", disable=not progress)
        try:
            while pending or running:
                # Ray's pattern for a limit on pending tasks: submit up to `jobs`, wait for one.
                while pending and len(running) < jobs:
                    name, seed = pending.pop(0)
                    config = job_dataset(name, preset, seed)
                    key = (config, where[seed])
                    if config is not None and key not in datasets:
                        datasets[key] = collect_remote.remote(config, str(where[seed]), run_id)
                    ref = experiment_remote.remote(
                        name, preset, str(where[seed]), seed, run_id, datasets.get(key)
                    )
                    running[ref] = (name, seed)
                bar.set_postfix(running=len(running), failed=len(failed))
                ready, _ = ray.wait(list(running), num_returns=1)
                name, seed = running.pop(ready[0])
                try:
                    host, result = ray.get(ready[0])
                except ray.exceptions.RayError as err:
                    failed[(name, seed)] = _cause(err)
                else:
                    _check_written(result, where[seed], name, seed, host)
                    results[(name, seed)] = result
                bar.update(1)
                bar.set_postfix(running=len(running), failed=len(failed))
        finally:
            bar.close()
            for ref in running:
                ray.cancel(ref, force=True)
        if failed:
            lines = "; ".join(f"{n} (seed {s}): {why}" for (n, s), why in failed.items())
            raise RayBackendError(
                f"{len(failed)} of {len(todo)} experiments failed ({lines}); the finished ones are kept: "
                "run the same command again to retry the others"
            )
        return results

    def _init(self, ray, jobs: int) -> None:
        import logging

        kwargs = {"log_to_driver": False, "logging_level": logging.WARNING}
        if self.address is None:
            # "local": a new instance, never one that a `ray start` on this machine left running.
            kwargs.update(address="local", num_cpus=jobs * self.cpus_per_task, include_dashboard=False)
        else:
            kwargs.update(address=self.address)
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as err:
            where = f"the Ray cluster at {self.address}" if self.address else "a local Ray instance"
            raise RayBackendError(f"cannot start or join {where}: {' '.join(str(err).split())}") from None


def _check_listening(address: str) -> None:
    """Raise unless something listens at a HOST:PORT address: Ray itself waits minutes for a head
    that is not there."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        if address == "auto":
            return
        raise ValueError(f"--address must be HOST:PORT of a Ray head node (or auto), got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as err:
        raise RayBackendError(f"no Ray cluster answers at {address} ({err.strerror or err}): start one with "
                              "`ray start --head` (docs/cluster.md)") from None  # fmt: skip


def _check_written(result: dict, root: Path, name: str, seed: int, host: str) -> None:
    """Raise unless the results.json that the task on `host` wrote is the one the driver reads."""
    path = root / "experiments" / name / "results.json"
    try:
        same = path.read_text() == json.dumps(result, indent=1)
    except OSError:
        same = False
    if not same:
        raise RayBackendError(
            f"experiment {name} (seed {seed}) finished on {host}, but the driver does not find its results "
            f"at {path}: --backend ray needs a root folder that every node shares at the same path (docs/cluster.md)"
        )
