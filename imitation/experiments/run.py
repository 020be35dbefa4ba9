"""Running experiments of the grid: collect, train, evaluate, plot; one at a time or in a pool of processes.

An experiment collects (or reuses) its dataset, trains its network, and evaluates it against the
omniscient and the manual controllers on the same closed-loop rows. Results go under `root`::

    datasets/<dataset name>/            the demonstrations (see imitation.dataset)
    experiments/<name>/model/           training outputs (see imitation.training)
    experiments/<name>/results.json     every figure of the report
    experiments/<name>/*.png, *.csv     the plots and the numbers behind them
    report.md                           the report

With several seeds (`reproduce(..., seeds=[0, 1, 2])`, `--seeds 0-2`) each seed has that layout
under `root/seed-<seed>/` (without its report.md), and `root/report.md` with `root/report.json`
give the mean and 95 % confidence interval over seeds and every seed's figures; an experiment's seeds
train together in one process (`run_experiment_seeds`), each seed's results those of running it
alone (docs/networks.md#training-seeds-together). An experiment whose
results.json records what this run would (`identity`: the preset's settings that apply to it,
its training, seed and package version) is not run again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import multiprocessing
import multiprocessing.context
import multiprocessing.popen_spawn_posix
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import spawn
from pathlib import Path

import torch
from tqdm.auto import tqdm

from thymio_swarm_env import __version__

from .. import plots
from ..collect import PR_SET_PDEATHSIG, collect, die_with_parent
from ..dagger import DaggerConfig, dagger_seeds
from ..dataset import Dataset, DatasetConfig, load_dataset
from ..evaluation import (
    auc,
    closed_loop,
    closed_loop_summary,
    colour_accuracy,
    make_controller,
    offline_predictions,
    plain_r2,
    roc_curve,
    thesis_r2,
)
from ..features import MESSAGE_SCALE
from ..files import locked, write_atomic
from ..models import load_model
from ..provenance import platform_record
from ..seeds import check_seed, evaluation
from ..training import OPTIONAL, TrainConfig, TrainResult, train_seeds
from . import arena_run, rl_baseline
from .grid import (
    ALL_2D,
    ARENA_EXPERIMENTS,
    ARENA_JOBS,
    ARENA_PARTS,
    EXPERIMENTS,
    SCALING,
    Experiment,
    Preset,
    arena_job,
    dataset_config,
    long_dataset_config,
    order,
    relevant,
    resolve,
)
from .probes import response_to_position, response_to_sensing, scaling
from .report import metrics, summary_rows, write_report, write_seeds_report
from .rl_baseline import ALL_RL, RL_EXPERIMENTS, run_rl_experiment, split_names


def run_experiment(
    name: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True
) -> dict:
    """Collect, train and evaluate experiment `name`; write its results and plots; return the
    results. One process at a time runs an experiment into its folder: it holds the folder's lock
    (`imitation.files.locked`), and another is refused with the holder's pid."""
    return run_experiment_seeds(name, preset, {seed: root}, progress=progress)[seed]


def run_experiment_seeds(
    name: str, preset: Preset, roots: dict[int, str | Path], *, progress: bool = True
) -> dict[int, dict]:
    """`run_experiment` for several seeds at once, seed s under `roots[s]`: the seeds' networks
    train together as one batched network (`imitation.training.train_seeds`, and DAgger's rounds
    by `imitation.dagger.dagger_seeds`), every other step runs seed by seed. Each seed's folder is
    locked and written as `run_experiment` writes it; returns the results by seed."""
    exp = EXPERIMENTS[resolve([name])[0]]
    seeds = [check_seed(s) for s in roots]
    roots_ = {s: Path(roots[s]) for s in seeds}
    outs = {s: roots_[s] / "experiments" / exp.name for s in seeds}
    with contextlib.ExitStack() as stack:
        for out in outs.values():
            out.mkdir(parents=True, exist_ok=True)
            stack.enter_context(locked(out, "running an experiment in"))
        return _run_experiment(exp, preset, roots_, outs, progress)


def _run_experiment(
    exp: Experiment, preset: Preset, roots: dict[int, Path], outs: dict[int, Path], progress: bool
) -> dict[int, dict]:
    seeds = list(roots)
    datasets, collect_seconds = {}, {}
    for s in seeds:
        t0 = time.perf_counter()
        datasets[s] = load_dataset(collect(dataset_config(exp, preset, s), roots[s] / "datasets", progress=progress),
                                   task=exp.task)  # fmt: skip
        collect_seconds[s] = time.perf_counter() - t0
    configs = {s: preset.train_config(exp, s) for s in seeds}
    plan = preset.dagger_for(exp.name)
    t0 = time.perf_counter()
    fitted = fit_seeds([datasets[s] for s in seeds], [configs[s] for s in seeds], [outs[s] / "model" for s in seeds],
                       plan, progress)  # fmt: skip
    # A batched training's time is shared evenly among its seeds.
    train_seconds = (time.perf_counter() - t0) / len(seeds)
    long_rows: dict[int, tuple] = {}
    long_configs = {s: long_dataset_config(exp, preset, s) for s in seeds} if exp.name in SCALING else {}
    long_seeds = [s for s, c in long_configs.items() if c is not None]
    if long_seeds:
        # The grid cell keeps the network of its own rows; the scaling study runs one that saw long rows.
        long_ds = {s: load_dataset(collect(long_configs[s], roots[s] / "datasets", progress=progress), task=exp.task)
                   for s in long_seeds}  # fmt: skip
        t0 = time.perf_counter()
        long_train = [dataclasses.replace(configs[s], init=str(fitted[seeds.index(s)][0].model_path) if preset.long_init else None,
                                          epochs=preset.long_epochs or configs[s].epochs) for s in long_seeds]  # fmt: skip
        long_fitted = fit_seeds([long_ds[s] for s in long_seeds], long_train, [outs[s] / "model_long" for s in long_seeds],
                                None, progress, resume=True)  # fmt: skip
        seconds = (time.perf_counter() - t0) / len(long_seeds)
        long_rows = {s: (long_ds[s], long_configs[s], r, seconds) for s, (r, _) in zip(long_seeds, long_fitted)}
    return {s: _evaluate(exp, preset, outs[s], s, datasets[s], configs[s], plan, fitted[i], long_rows.get(s),
                         collect_seconds[s], train_seconds, len(seeds))
            for i, s in enumerate(seeds)}  # fmt: skip


def _evaluate(
    exp: Experiment, preset: Preset, out: Path, seed: int, ds: Dataset, config: TrainConfig,
    plan: DaggerConfig | None, fitted: tuple[TrainResult, int | None], long_rows: tuple | None,
    t_collect: float, t_train: float, batched: int,
) -> dict:
    """Evaluate seed `seed`'s trained network of `exp` (and its long-row network), write its
    results.json and plots, and return the results."""
    t0 = time.perf_counter()
    result, selected = fitted
    model = load_model(result.model_path, kind=exp.model)
    pred, target = offline_predictions(model, ds.split("val"), seed, config.links)
    results: dict = {
        "experiment": exp.name,
        "description": exp.describe(),
        "task": exp.task,
        "preset": preset.name,
        "seed": seed,
        "package_version": __version__,
        "platform": platform_record(),
        "dataset": ds.meta["name"],
        "train": {**train_record(config),
                  "seconds": result.seconds, "best_epoch": result.best_epoch, "best_val_loss": result.best_val_loss},
        "collect_seconds": t_collect,
        **({"trained_with_seeds": batched} if batched > 1 else {}),
        "evaluation_seed": evaluation(seed),
        "preset_config": preset.record(),
    }  # fmt: skip
    if plan is not None:
        # Every DAgger round's training: result.seconds above is the last round's alone.
        results["train"].update(dagger_rounds=plan.rounds, dagger_runs=plan.runs, all_seconds=t_train)
        if plan.warm_start:
            results["train"]["dagger_warm_epochs"] = plan.round_epochs
        results["train"].update(dagger_select=plan.select, dagger_selected_round=selected)
    plots.losses(result.history, out / "losses.png")
    if exp.task == "distribute":
        results["thesis_r2"] = thesis_r2(pred, target)
        results["plain_r2"] = plain_r2(pred, target)
        plots.prediction_scatter(pred, target, out / "prediction.png")
    else:
        fpr, tpr = roc_curve(pred, target)
        results["auc"] = auc(pred, target)
        results["accuracy"] = colour_accuracy(pred, target)
        plots.roc(fpr, tpr, results["auc"], out / "roc.png")
    runs, eval_seed = preset.eval_runs, evaluation(seed)
    sensing_name = exp.input if exp.task == "distribute" else "all_sensors"
    tds = {
        "omniscient": closed_loop(
            make_controller("omniscient", exp.task), exp.task, exp.rows, runs, eval_seed
        ),
        "manual": closed_loop(
            make_controller("manual", exp.task, sensing=sensing_name), exp.task, exp.rows, runs, eval_seed
        ),
        exp.model: closed_loop(
            make_controller(exp.model, exp.task, model=model), exp.task, exp.rows, runs, eval_seed
        ),
    }
    results["closed_loop"] = {k: closed_loop_summary(k, td, exp.task) for k, td in tds.items()}
    if exp.task == "distribute":
        plots.distance_over_time(
            {k: v["honest"] for k, v in results["closed_loop"].items()}, out / "distance.png", "honest"
        )
        plots.distance_over_time(
            {k: v["original"] for k, v in results["closed_loop"].items()},
            out / "distance_original.png",
            "original",
        )
        td = tds[exp.model]
        plots.trajectories(td, out / "trajectories.png", colour_by_message=exp.model == "communication")
        plots.per_agent_over_time(td, "speed", out / "control.png", ylabel="speed (cm/s)")
        plots.response_to_sensing(*response_to_sensing(model), out / "response_sensing.png")
        plots.response_to_position(
            *response_to_position(model, seed=seed, samples=preset.response_samples),
            out / "response_position.png",
        )
    else:
        plots.wrong_colours(
            {k: (v["wrong_mean"], v["wrong_std"]) for k, v in results["closed_loop"].items()},
            out / "wrong_colours.png",
        )
        plots.per_agent_over_time(tds[exp.model], "message", out / "messages.png", ylabel="message", scale=MESSAGE_SCALE)
    if exp.name in SCALING:
        scaling_model = model
        if long_rows is not None:
            long_ds, long_config, long_result, long_seconds = long_rows
            scaling_model = load_model(long_result.model_path, kind=exp.model)
            results["long_rows"] = {
                "dataset": long_ds.meta["name"], "rows": long_config.rows.label(), "steps": long_config.max_steps,
                "best_epoch": long_result.best_epoch, "best_val_loss": long_result.best_val_loss,
                "seconds": long_seconds,
            }  # fmt: skip
        results["scaling"] = scaling(exp, scaling_model, preset, eval_seed)
        if long_rows is not None:
            results["scaling"]["trained_on"] = long_rows[1].rows.label()
        plots.scaling(results["scaling"], exp.task, out / "scaling.png")
    results["seconds"] = t_collect + t_train + (long_rows[3] if long_rows is not None else 0.0) + time.perf_counter() - t0
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return results


def fit(
    data: Dataset, config: TrainConfig, out: Path, plan: DaggerConfig | None, progress: bool, *, resume: bool = False
) -> tuple[TrainResult, int | None]:
    """Train `config` on `data` into `out`: behavioural cloning, or with a DAgger schedule `plan`
    (the experiment's `Preset.dagger_for`) DAgger for the networks of task "distribute" (whose
    rounds resume where a stopped run left them, `imitation.dagger`; see `Preset` for why not the
    colour network). Returns the training result of the model kept, and with DAgger the round it
    comes from (else None).

    With `resume`, behavioural cloning goes on from a checkpoint in `out`: the long-row network
    (`Preset.long_rows`) does, and trains by behavioural cloning only, since DAgger rounds of long
    rows would multiply the cost of the grid's longest trainings (docs/reproduction.md#the-beyond-preset).
    """
    return fit_seeds([data], [config], [out], plan, progress, resume=resume)[0]


def fit_seeds(
    data: list[Dataset], configs: list[TrainConfig], outs: list[Path], plan: DaggerConfig | None, progress: bool,
    *, resume: bool = False,
) -> list[tuple[TrainResult, int | None]]:
    """`fit` for several seeds, their networks trained together as one batched network."""
    if plan is None or configs[0].task == "colour":
        resumes = [resume and (out / "checkpoint.pt").is_file() for out in outs]
        return [(r, None) for r in train_seeds(data, configs, outs, resume=resumes, progress=progress)]
    return [(r.result, r.selected) for r in dagger_seeds(data, configs, plan, outs, progress=progress)]


class _DyingPopen(multiprocessing.popen_spawn_posix.Popen):
    """spawn's start of a process, whose first statements, before Python imports anything of the
    pool (torch: seconds, more on a busy machine), ask the kernel to kill it when this process dies
    (Linux `prctl(PR_SET_PDEATHSIG, SIGKILL)`), and end it if this process is already gone."""

    def _launch(self, process_obj: object) -> None:
        command_line = spawn.get_command_line
        # Until `_worker_init` gives it `_leave_quietly`, a Ctrl-C of the group is the parent's to report.
        arm = (f"import ctypes, os, signal; ctypes.CDLL(None).prctl({PR_SET_PDEATHSIG}, {int(signal.SIGKILL)}, 0, 0, 0); "
               f"os.getppid() == {os.getpid()} or os._exit(1); signal.signal(signal.SIGINT, signal.SIG_IGN); ")  # fmt: skip

        def armed(**kwargs: object) -> list[str]:
            line = command_line(**kwargs)
            at = line.index("-c") + 1
            return [*line[:at], arm + line[at], *line[at + 1 :]]

        # The pool starts its processes from this thread only: the swap is seen by no other start.
        spawn.get_command_line = armed
        try:
            super()._launch(process_obj)
        finally:
            spawn.get_command_line = command_line


class _DyingProcess(multiprocessing.context.SpawnProcess):
    @staticmethod
    def _Popen(process_obj: object) -> _DyingPopen:
        return _DyingPopen(process_obj)


class _DyingSpawnContext(multiprocessing.context.SpawnContext):
    """The spawn context, whose processes die with this one from their first statement (Linux)."""

    Process = _DyingProcess


def _pool_context() -> multiprocessing.context.BaseContext:
    return _DyingSpawnContext() if sys.platform.startswith("linux") else multiprocessing.get_context("spawn")


def _worker_init(parent: int) -> None:
    # A pool process must not outlive a reproduce killed with kill -9. The parent's pid comes from
    # the parent: a spawned worker imports torch for seconds before it gets here, and if the parent
    # died meanwhile, os.getppid() would already name init.
    die_with_parent(parent)
    signal.signal(signal.SIGINT, _leave_quietly)
    # Two processes on two cores: each keeps to one thread.
    torch.set_num_threads(1)


def _leave_quietly(*_: object) -> None:
    # A Ctrl-C reaches the whole process group, and the parent reports it in one line. SystemExit
    # unwinds the worker's job as an exception would (locks, temporary files, its own collecting
    # processes), then ends the worker without a traceback.
    raise SystemExit(128 + signal.SIGINT)


@contextlib.contextmanager
def _cancelled_on_interrupt(pool: ProcessPoolExecutor) -> Iterator[None]:
    """On a Ctrl-C, cancel the experiments not started, so that the workers, whose jobs end on the
    same SIGINT, get no new ones and the pool shuts down at once."""
    try:
        yield
    except KeyboardInterrupt:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    except SystemExit as stop:
        # A worker's job that ended on the same Ctrl-C (`_leave_quietly`) can reach this process
        # before its own KeyboardInterrupt does: it is the same interrupt.
        if stop.code != 128 + signal.SIGINT:
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        raise KeyboardInterrupt from None


def collect_dataset(config: object, root: Path) -> Path:
    """Collect (or reuse) the dataset `config` (of the thesis's grid, or of a 2-D job:
    `job_dataset`) under the reproduction folder `root`."""
    if isinstance(config, DatasetConfig):
        return collect(config, root / "datasets", progress=False)
    return arena_run.collect_dataset(config, root)


def job_dataset(name: str, preset: Preset, seed: int) -> object | None:
    """The dataset that job `name` (an experiment of the thesis's grid or a 2-D job) trains on, to
    collect before it (several jobs share one, and no two processes may collect one at once); None
    for a job without demonstrations."""
    if name in ARENA_JOBS:
        return arena_run.dataset(name, preset, seed)
    return dataset_config(EXPERIMENTS[name], preset, seed)


def run_job(name: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True) -> dict:
    """Run job `name`: an experiment of the thesis's grid (`run_experiment`) or a 2-D job
    (`arena_run.run_arena_job`)."""
    if name in ARENA_JOBS:
        return arena_run.run_arena_job(name, preset, root, seed=seed, progress=progress)
    return run_experiment(name, preset, root, seed=seed, progress=progress)


def resolve_names(names: list[str] | tuple[str, ...]) -> list[str]:
    """Every job that `names` stand for, checked, in order: the thesis's grid (d1 ... d18, c1 ... c18,
    v1 ... v9, or all), the MAPPO baselines (r10, r18, rv9, or rl) and the 2-D jobs (a task's name for
    its four, such as hops; one of them as hops/twin; all-2d for every one). "all" is the thesis's
    grid alone: the 2-D grid is another study, with its own sizes (`Preset.arena`) and hour."""
    if not names:
        raise ValueError(f"name at least one experiment (d1 ... d18, c1 ... c18, v1 ... v9, 'all', "
                         f"{', '.join(RL_EXPERIMENTS)}, {ALL_RL!r}, {', '.join(ARENA_EXPERIMENTS)} or {ALL_2D!r})")  # fmt: skip
    rows: list[str] = []
    arena: set[str] = set()
    for name in names:
        if name == ALL_2D:
            arena.update(ARENA_JOBS)
        elif name in ARENA_EXPERIMENTS:
            arena.update(arena_job(name, part) for part in ARENA_PARTS)
        elif name in ARENA_JOBS:
            arena.add(name)
        elif name in ("all", ALL_RL) or name in EXPERIMENTS or name in RL_EXPERIMENTS:
            rows.append(name)
        else:
            raise ValueError(
                f"unknown experiment {name!r}: choose from d1 ... d18, c1 ... c18, v1 ... v9, 'all', the MAPPO "
                f"baselines {', '.join(RL_EXPERIMENTS)} or {ALL_RL!r}, the 2-D experiments "
                f"{', '.join(ARENA_EXPERIMENTS)} (or one part, e.g. 'hops/twin') or {ALL_2D!r}"
            )
    grid, rl = split_names(rows)
    return [*(resolve(grid) if grid else []), *rl, *(j for j in ARENA_JOBS if j in arena)]


def seed_root(root: str | Path, seed: int) -> Path:
    """The folder of seed `seed` in a reproduction over several seeds."""
    return Path(root) / f"seed-{seed}"


def identity(name: str, preset: Preset, seed: int) -> dict:
    """What a results.json of experiment `name` (of the grid or a MAPPO baseline) must record for a
    run of `preset` and `seed` to reuse it: for the grid, the preset's settings that apply to it
    (`grid.relevant`), its training settings (`train_record`), its dataset (whose name holds the
    seed) and the package version."""
    if name in RL_EXPERIMENTS:
        return rl_baseline.identity(RL_EXPERIMENTS[name], preset, seed)
    if name in ARENA_JOBS:
        return arena_run.identity(name, preset, seed)
    exp = EXPERIMENTS[name]
    return _as_json({"experiment": name, "preset": preset.name, "dataset": dataset_config(exp, preset, seed).name,
                     "package_version": __version__, "preset_config": relevant(preset.record(), exp),
                     "train": train_record(preset.train_config(exp, seed))})  # fmt: skip


def _recorded(results: dict, key: str, wanted: object, name: str) -> object:
    """What `results` records of identity field `key`, read as `identity` states it: a grid
    result's preset less what does not apply to `name`, and its training settings with the
    optional ones (`training.OPTIONAL`) at their defaults where not recorded. Results written before
    a field was recorded (a preset, training settings or a version) stand for `wanted`."""
    if key not in results:
        return wanted if key in ("preset_config", "train", "package_version") else None
    value = results[key]
    if key == "preset_config" and isinstance(value, dict):
        return relevant(value, EXPERIMENTS[name])
    if key == "train" and isinstance(value, dict) and isinstance(wanted, dict):
        if set(value) & (set(OPTIONAL) - set(wanted)):
            return None
        return {k: value.get(k, OPTIONAL.get(k)) for k in wanted}
    return value


def finished(name: str, preset: Preset, root: str | Path, seed: int) -> dict | None:
    """The results of experiment `name` (of the grid or a MAPPO baseline) under `root` if they
    record this run's `identity` and their outputs are there, else None (also for an unreadable
    results.json: the run is redone). A baseline of an older results format is redone, and says so."""
    out = Path(root) / "experiments" / name
    try:
        r = json.loads((out / "results.json").read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(r, dict):
        return None
    if name in RL_EXPERIMENTS and r.get("results_format", 1) < rl_baseline.RESULTS_FORMAT:
        tqdm.write(f"{out / 'results.json'} is of results format {r.get('results_format', 1)}: MAPPO's training and "
                   f"validation rows moved in format {rl_baseline.RESULTS_FORMAT} (docs/reproduction.md#the-seed-plan); {name} runs again",
                   file=sys.stderr)  # fmt: skip
        return None
    wanted = identity(name, preset, seed)
    try:
        if name in ARENA_JOBS:
            # A 2-D job records its identity whole, as it states it.
            if any(r.get(key) != value for key, value in wanted.items()):
                return None
        elif any(_recorded(r, key, value, name) != value for key, value in wanted.items()):
            return None
    except (TypeError, KeyError, AttributeError, IndexError, ValueError, RecursionError):
        return None
    outputs = rl_baseline.OUTPUTS if name in RL_EXPERIMENTS else arena_run.OUTPUTS if name in ARENA_JOBS else ()
    return r if all((out / f).is_file() for f in outputs) else None


def reusable(name: str, preset: Preset, root: str | Path, seed: int) -> dict | None:
    """`finished`'s results of `name` if the report (its figures and its table) and the plots can
    use them too, else None: `reproduce` runs the experiment again and replaces its results.json."""
    r = finished(name, preset, root, seed)
    if r is None or name in RL_EXPERIMENTS:
        return r
    if name in ARENA_JOBS:
        return r if arena_run.usable(r, name) else None
    try:
        return r if _usable(r, name, seed) else None
    except (ValueError, TypeError, KeyError, AttributeError, IndexError):
        return None


def _usable(r: dict, name: str, seed: int) -> bool:
    """Whether the report (its figures and its table) and the plots can read results `r` of `name`
    and `seed`; raises, or returns False, where they could not."""

    def number(v: object) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    figures = metrics(r)
    summary_rows({name: r})
    scalars = r.get("seed", seed) == seed and number(r.get("seconds", 0.0)) and isinstance(r.get("description"), str)
    return scalars and all(v is None or number(v) for v in figures.values()) and plots.results_problem(r) is None


def train_record(config: TrainConfig) -> dict:
    """What results.json's "train" records of the grid cell's training configuration: the settings
    its figures depend on, those of `training.OPTIONAL` only where not at their defaults."""
    optional = {k: v for k, v in config.record().items() if k in OPTIONAL and k != "init"}
    return {"epochs": config.epochs, "batch_size": config.batch_size, "lr": config.lr, "unroll": config.unroll, **optional}


def _as_json(value: object) -> object:
    return json.loads(json.dumps(value))


#: Runs (experiment, seed) pairs with their outputs under `where[seed]` and returns their results:
#: runner(todo, preset, where, jobs=..., progress=...) -> {(name, seed): results}.
Runner = Callable[..., dict[tuple[str, int], dict]]


def _run_seeds(name: str, preset: Preset, roots: dict[int, Path], progress: bool) -> dict[int, dict]:
    """Job `name` for the seeds of `roots`: an experiment's together (`run_experiment_seeds`), a 2-D job's one by one."""
    if name in ARENA_JOBS:
        return {s: arena_run.run_arena_job(name, preset, root, seed=s, progress=progress) for s, root in roots.items()}
    return run_experiment_seeds(name, preset, roots, progress=progress)


def _expected_cost(name: str, preset: Preset) -> tuple:
    """A sort key, longest first: the experiments with the most DAgger rounds first, and among
    those with as many, the communication networks, which train longest, then the colour ones (with
    DAgger, they come last: they train without it); the scaling studies and the longer rows add to
    both training and evaluation. The 2-D jobs come first, in `arena_run.expected_cost`'s order."""
    if name in ARENA_JOBS:
        return (-math.inf, *arena_run.expected_cost(name))
    exp = EXPERIMENTS[name]
    return (-preset.rounds_for(name), {"communication": 0, "colour": 1}.get(exp.model, 2), name not in SCALING,
            -exp.rows.n_max)  # fmt: skip


def run_local(
    todo: list[tuple[str, int]], preset: Preset, where: dict[int, Path], *, jobs: int | None, progress: bool,
    batch_seeds: bool = True,
) -> dict[tuple[str, int], dict]:
    """Run every (experiment, seed) of `todo` here: in this process, or in `jobs` processes (None: one
    per core). With `batch_seeds`, an experiment's seeds are one job, whose networks train together
    (`run_experiment_seeds`); else each (experiment, seed) is a job of its own."""
    jobs = jobs or os.cpu_count() or 1
    groups: dict[str, list[int]] = {}
    for name, s in todo:
        groups.setdefault(name, []).append(s)
    # A 2-D job trains one network (or none) per seed: its seeds run one by one.
    tasks = [(n, ss) for n, seeds in groups.items()
             for ss in ([seeds] if batch_seeds and n not in ARENA_JOBS else [[s] for s in seeds])]  # fmt: skip
    results: dict[tuple[str, int], dict] = {}
    if jobs == 1:
        for name, seeds in tasks:
            for s, r in _run_seeds(name, preset, {s: where[s] for s in seeds}, progress).items():
                results[(name, s)] = r
    else:
        # Datasets first, each once (experiments share them), so that no two workers write one dataset.
        configs = list(dict.fromkeys((c, where[s]) for n, s in todo if (c := job_dataset(n, preset, s)) is not None))
        context = _pool_context()
        with ProcessPoolExecutor(
            jobs, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
        ) as pool, _cancelled_on_interrupt(pool):
            done = pool.map(collect_dataset, [c for c, _ in configs], [w for _, w in configs])
            for _ in tqdm(done, total=len(configs), desc="collect", unit="dataset", disable=not progress or not configs):
                pass
            # Longest first, so that the grid does not end on one long job beside idle workers.
            futures = {
                pool.submit(_run_seeds, n, preset, {s: where[s] for s in seeds}, False): n
                for n, seeds in sorted(tasks, key=lambda job: _expected_cost(job[0], preset))
            }
            # Closed on an interrupt too, so that the one line the command ends with stands on its own.
            with tqdm(total=len(todo), desc="experiments", unit="exp", disable=not progress) as bar:
                for future in as_completed(futures):
                    for s, r in future.result().items():
                        results[(futures[future], s)] = r
                        bar.update()
    return results


def reproduce(
    names: list[str] | tuple[str, ...],
    preset: Preset,
    root: str | Path,
    *,
    seed: int = 0,
    seeds: list[int] | tuple[int, ...] | None = None,
    progress: bool = True,
    jobs: int | None = 1,
    force: bool = False,
    runner: Runner | None = None,
    batch_seeds: bool = True,
) -> Path:
    """Run the named experiments, `jobs` at a time, and write `root/report.md` (with earlier results of
    the same preset and seed found under root).

    With `seeds`, every experiment runs once per seed under `root/seed-<seed>/` and the report gives
    means and confidence intervals over the seeds. Finished (experiment, seed) pairs are not run
    again unless `force`. `runner` runs the others (default `run_local`, processes on this machine;
    `ray_backend.RayRunner` runs them on Ray); `jobs` None lets it use every CPU it has. The MAPPO
    baselines among `names` (r10, r18, rv9, or "rl": `rl_baseline.RL_EXPERIMENTS`) run in this
    process after the grid's experiments. With `batch_seeds` (the default) and the local runner,
    an experiment's seeds train together in one process (`run_experiment_seeds`), each seed's
    results the same as alone (docs/networks.md#training-seeds-together); False runs each
    (experiment, seed) on its own.
    """
    every = resolve_names(names)
    arena_names = [n for n in every if n in ARENA_JOBS]
    names = [n for n in every if n in EXPERIMENTS]
    rl_names = [n for n in every if n in RL_EXPERIMENTS]
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    if seeds is not None and (len(seeds) == 0 or seed != 0):
        raise ValueError(f"seeds must hold at least one seed, and comes without seed; got seeds={seeds!r}, seed={seed!r}")
    seed_list = list(dict.fromkeys(check_seed(s) for s in ([seed] if seeds is None else seeds)))
    root = Path(root)
    where = {s: root if seeds is None else seed_root(root, s) for s in seed_list}
    t0 = time.perf_counter()
    results: dict[int, dict[str, dict]] = {s: {} for s in seed_list}
    todo = [(n, s) for s in seed_list for n in [*names, *arena_names] if force or reusable(n, preset, where[s], s) is None]
    rl_todo = [(n, s) for s in seed_list for n in rl_names if force or reusable(n, preset, where[s], s) is None]
    runner = functools.partial(run_local, batch_seeds=batch_seeds) if runner is None else runner
    for (name, s), r in (runner(todo, preset, where, jobs=jobs, progress=progress) if todo else {}).items():
        results[s][name] = r
    # The MAPPO baselines (rl_baseline.py) train here, one after another, after the grid.
    for name, s in rl_todo:
        results[s][name] = run_rl_experiment(name, preset, where[s], seed=s, progress=progress)
    for s in seed_list:
        for name in [*order(), *RL_EXPERIMENTS, *ARENA_JOBS]:
            if name not in results[s] and (r := reusable(name, preset, where[s], s)) is not None:
                results[s][name] = r
    seconds = time.perf_counter() - t0
    if seeds is None:
        return write_report(results[seed], root, preset, seconds, len(todo) + len(rl_todo))
    return write_seeds_report(results, root, preset, seconds, len(todo) + len(rl_todo))
