"""Running experiments of the grid: collect, train, evaluate, plot; one at a time or in a pool of processes.

An experiment collects (or reuses) its dataset, trains its network, and evaluates it against the
omniscient and the manual controllers on the same closed-loop rows. Results go under `root`::

    datasets/<dataset name>/            the demonstrations (see imitation.dataset)
    experiments/<name>/model/           training outputs (see imitation.training)
    experiments/<name>/results.json     every figure of the report
    experiments/<name>/*.png, *.csv     the plots and the numbers behind them
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import torch
from tqdm.auto import tqdm

from thymio_swarm_env import __version__

from .. import plots
from ..collect import collect, die_with_parent
from ..dataset import DatasetConfig, load_dataset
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
from ..files import write_atomic
from ..models import load_model
from ..training import TrainConfig, train
from .grid import EVAL_SEED_OFFSET, EXPERIMENTS, SCALING, Preset, dataset_config, resolve
from .probes import response_to_position, response_to_sensing, scaling
from .report import write_report


def run_experiment(
    name: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True
) -> dict:
    """Collect, train and evaluate experiment `name`; write its results and plots; return the results."""
    exp = EXPERIMENTS[resolve([name])[0]]
    root = Path(root)
    out = root / "experiments" / exp.name
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ds = load_dataset(
        collect(dataset_config(exp, preset, seed), root / "datasets", progress=progress), task=exp.task
    )
    t_collect = time.perf_counter() - t0
    config = TrainConfig.preset(preset.train, exp.model, exp.input, seed=seed)
    result = train(ds, config, out / "model", progress=progress)
    model = load_model(result.model_path, kind=exp.model)
    pred, target = offline_predictions(model, ds.split("val"), seed)
    results: dict = {
        "experiment": exp.name,
        "description": exp.describe(),
        "task": exp.task,
        "preset": preset.name,
        "seed": seed,
        "package_version": __version__,
        "dataset": ds.meta["name"],
        "train": {"epochs": config.epochs, "batch_size": config.batch_size, "lr": config.lr, "unroll": config.unroll,
                  "seconds": result.seconds, "best_epoch": result.best_epoch, "best_val_loss": result.best_val_loss},
        "collect_seconds": t_collect,
    }  # fmt: skip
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
    runs, eval_seed = preset.eval_runs, seed + EVAL_SEED_OFFSET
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
        plots.per_agent_over_time(tds[exp.model], "message", out / "messages.png", ylabel="message", scale=1024.0)
    if exp.name in SCALING:
        results["scaling"] = scaling(exp, model, preset, eval_seed)
        plots.scaling(results["scaling"], exp.task, out / "scaling.png")
    results["seconds"] = time.perf_counter() - t0
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return results


def _worker_init() -> None:
    # A pool process must not outlive a reproduce killed with kill -9.
    die_with_parent(os.getppid())
    # Two processes on two cores: each keeps to one thread.
    torch.set_num_threads(1)


def _collect(config: DatasetConfig, root: Path) -> Path:
    return collect(config, root / "datasets", progress=False)


def reproduce(
    names: list[str] | tuple[str, ...],
    preset: Preset,
    root: str | Path,
    *,
    seed: int = 0,
    progress: bool = True,
    jobs: int = 1,
) -> Path:
    """Run the named experiments, `jobs` at a time, and write `root/report.md` (with earlier results of
    the same preset found under root)."""
    names = resolve(names)
    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    root = Path(root)
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    if jobs == 1:
        for name in names:
            results[name] = run_experiment(name, preset, root, seed=seed, progress=progress)
    else:
        # Datasets first, each once (experiments share them), so that no two workers write one dataset.
        configs = list(dict.fromkeys(dataset_config(EXPERIMENTS[n], preset, seed) for n in names))
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker_init) as pool:
            done = pool.map(_collect, configs, [root] * len(configs))
            for _ in tqdm(done, total=len(configs), desc="collect", unit="dataset", disable=not progress):
                pass
            futures = {
                pool.submit(run_experiment, n, preset, root, seed=seed, progress=False): n for n in names
            }
            for future in tqdm(
                as_completed(futures),
                total=len(futures),
                desc="experiments",
                unit="exp",
                disable=not progress,
            ):
                results[futures[future]] = future.result()
    for done_file in (root / "experiments").glob("*/results.json"):
        r = json.loads(done_file.read_text())
        if r.get("preset") == preset.name:
            results.setdefault(r["experiment"], r)
    return write_report(results, root, preset, time.perf_counter() - t0)
