"""The thesis's experiment grid (SPEC 5.6) and what each experiment measures.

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
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from . import plots
from .batched_env import ROW_STRIDE_Y_CM, RowConfig
from .dataset import INPUTS, DatasetConfig, collect, load_dataset, sensing
from .evaluation import (
    auc,
    closed_loop,
    colour_accuracy,
    distance_over_time,
    make_controller,
    offline_predictions,
    plain_r2,
    roc_curve,
    run_distance,
    thesis_r2,
    wrong_colours,
)
from .models import DistributedNet, load_model
from .training import TrainConfig, train

VARIABLE_N = (5, 10)
VARIABLE_GAP = (5, 24)
#: Closed-loop rows are drawn from another seed than the demonstrations'.
EVAL_SEED_OFFSET = 10_000


@dataclass(frozen=True)
class Experiment:
    """One cell of the grid: a network, its input and the rows of its dataset."""

    name: str
    model: str
    input: str
    rows: RowConfig

    @property
    def task(self) -> str:
        """The experiment's task."""
        return "colour" if self.model == "colour" else "distribute"

    def describe(self) -> str:
        """A one-line description, e.g. 'communication, prox_values, n5_gap8'."""
        return f"{self.model}, {self.input}, {self.rows.label()}"


def _grid() -> dict[str, Experiment]:
    grid: dict[str, Experiment] = {}
    # Table 1 of SPEC 5.6: N = 5, rows avg_gap 8 / 13 / 24, columns the inputs.
    for j, input_name in enumerate(INPUTS):
        for i, gap in enumerate((8, 13, 24)):
            k = 3 * j + i + 1
            for prefix, model in (("d", "distributed"), ("c", "communication")):
                grid[f"{prefix}{k}"] = Experiment(f"{prefix}{k}", model, input_name, RowConfig(5, float(gap)))
    # Table 2: all_sensors, rows avg_gap 8 / 20 / variable, columns N 5 / 8 / variable; colour v1 ... v9.
    for j, n in enumerate((5, 8, VARIABLE_N)):
        for i, gap in enumerate((8.0, 20.0, VARIABLE_GAP)):
            rows = RowConfig(n, gap)
            k = 3 * j + i
            grid[f"d{10 + k}"] = Experiment(f"d{10 + k}", "distributed", "all_sensors", rows)
            grid[f"c{10 + k}"] = Experiment(f"c{10 + k}", "communication", "all_sensors", rows)
            grid[f"v{1 + k}"] = Experiment(f"v{1 + k}", "colour", "messages", rows)
    return grid


EXPERIMENTS = _grid()
#: The experiments with variable N whose models also run the scaling study (SPEC 5.5).
SCALING = ("d18", "c18", "v9")

#: SPEC 5.7, what the thesis reports.
THESIS = {
    "d1": "R² 0.59; reaches the goal in about 25 steps",
    "c1": "R² 0.85; reaches the goal in < 5 steps; manual ends about 1 cm away",
    "d6": "R² 0.55; ends about 5 cm away (as the manual controller)",
    "c6": "R² 0.85; reaches the goal in 11 steps (expert 7)",
    "d9": "R² 0.56; ends about 7 cm away (manual about 2 cm)",
    "c9": "R² 0.84; a couple of steps more than the expert",
    "d15": "R² 0.23; ends about 3.5 - 5 cm away",
    "c15": "R² 0.32; ends about 2 cm away (as the manual controller)",
    "d18": "R² 0.23; scaling: about 3 cm for N 5 - 10, up to 13 cm at N = 50",
    "c18": "R² 0.30; ends closer than manual and d18; scaling: about 1 cm for N 5 - 10, up to 10 cm at N = 50",
    "v3": "AUC 1.0; the goal colours in 2 steps",
    "v6": "AUC 0.87",
    "v9": "AUC 0.89; scaling: converges in about N/2 steps, about 1 % wrong at the end for N 5 - 10, 10 % at N = 50",
}


@dataclass(frozen=True)
class Preset:
    """Sizes of a reproduction: demonstration runs, training preset, closed-loop runs, scaling study.

    `full_episodes` records "distribute" demonstrations for the whole episode instead of stopping
    once solved as the thesis did: the networks then also see the expert hold the goal, which the
    thesis's data never shows them. "R²" is always computed on the steps the thesis recorded.
    """

    name: str
    runs: int
    train: str
    eval_runs: int
    scaling_ns: tuple[int, ...]
    scaling_runs: int
    full_episodes: bool = False
    response_samples: int = 100


PRESETS = {
    "thesis": Preset("thesis", 1000, "thesis", 200, (5, 8, 10, 15, 20, 30, 40, 50), 100),
    "thesis-bptt": Preset("thesis-bptt", 1000, "thesis-bptt", 200, (5, 8, 10, 15, 20, 30, 40, 50), 100),
    # The thesis's hyper-parameters with both faults of its recipe fixed: whole-run unrolls, and
    # demonstrations that show the expert hold the goal.
    "thesis-fixed": Preset(
        "thesis-fixed", 1000, "thesis-bptt", 200, (5, 8, 10, 15, 20, 30, 40, 50), 100, full_episodes=True
    ),
    "fast": Preset("fast", 1000, "fast", 200, (5, 8, 10, 15, 20, 30, 40, 50), 100, full_episodes=True),
    "quick": Preset("quick", 200, "quick", 50, (5, 10, 20, 50), 20, full_episodes=True, response_samples=20),
}


def resolve(names: list[str] | tuple[str, ...]) -> list[str]:
    """Expand "all" and check the names, keeping the grid's order."""
    if not names:
        raise ValueError("name at least one experiment (d1 ... d18, c1 ... c18, v1 ... v9) or 'all'")
    wanted: set[str] = set()
    for name in names:
        if name == "all":
            wanted.update(EXPERIMENTS)
        elif name in EXPERIMENTS:
            wanted.add(name)
        else:
            raise ValueError(
                f"unknown experiment {name!r}: choose from d1 ... d18, c1 ... c18, v1 ... v9, or 'all'"
            )
    return [n for n in _order() if n in wanted]


def _order() -> list[str]:
    return [f"{p}{k}" for p, top in (("d", 18), ("c", 18), ("v", 9)) for k in range(1, top + 1)]


def dataset_config(exp: Experiment, preset: Preset, seed: int) -> DatasetConfig:
    """The demonstrations an experiment trains on."""
    stop = False if preset.full_episodes else None
    return DatasetConfig(exp.task, exp.rows, runs=preset.runs, seed=seed, stop_when_done=stop)


def _final(values: list[float]) -> float:
    return float(values[-1])


def _steps_to(values: list[float], threshold: float) -> int | None:
    below = [i for i, v in enumerate(values) if v <= threshold]
    return below[0] if below else None


def closed_loop_summary(name: str, td, task: str) -> dict:
    """The closed-loop figures of one controller: distance statistics over time (honest and
    original), final distance and steps to 1 cm; or wrong colours per step and the final fraction."""
    if task == "distribute":
        honest = distance_over_time(td, "honest")
        original = distance_over_time(td, "original")
        return {
            "controller": name,
            "honest": honest,
            "original": original,
            "final_distance_median": _final(honest["p50"]),
            "steps_to_1cm": _steps_to(honest["p50"], 1.0),
            "unfinished_runs": int((~td["solved"].any(1)).sum()),
        }
    wrong = wrong_colours(td)
    fraction = (wrong / td["inner"][:, 0].sum(-1).numpy()[:, None]).mean(0)
    return {
        "controller": name,
        "wrong_mean": wrong.mean(0).tolist(),
        "wrong_std": wrong.std(0).tolist(),
        "final_wrong_fraction": float(fraction[-1]),
        "steps_to_99pct_right": _steps_to(fraction.tolist(), 0.01),
        "unfinished_runs": int((wrong[:, -1] > 0).sum()),
    }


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
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return results


def scaling(exp: Experiment, model: torch.nn.Module, preset: Preset, seed: int) -> dict:
    """Final closed-loop figures of the model and the manual controller for N = 5 ... 50 (gap 5 - 24)."""
    out: dict = {"n": list(preset.scaling_ns)}
    for name in (exp.model, "manual"):
        ctrl = make_controller(
            name, exp.task, model=model if name == exp.model else None, sensing="all_sensors"
        )
        finals = []
        for n in preset.scaling_ns:
            rows = RowConfig(n, VARIABLE_GAP)
            td = closed_loop(ctrl, exp.task, rows, preset.scaling_runs, seed)
            if exp.task == "distribute":
                finals.append(float(np.median(distance_over_time_final(td))))
            else:
                wrong = wrong_colours(td)
                finals.append(float((wrong[:, -1] / (n - 2)).mean()))
        out[name] = finals
    out["metric"] = (
        "final median distance (cm)" if exp.task == "distribute" else "final fraction of wrong colours"
    )
    return out


def distance_over_time_final(td) -> np.ndarray:
    """(runs,) each run's final median distance of its agents to their goals."""
    return run_distance(td)[:, -1]


# ---------------------------------------------------------------------- responses (SPEC 5.5)
RESPONSE_X = np.linspace(0.0, 4500.0, 46)


def _speed_from_inputs(model: torch.nn.Module, x: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        if isinstance(model, DistributedNet):
            return model(x).numpy()
        out, _ = model.cell(x, torch.zeros(*x.shape[:-1], 2))
        return out.numpy()


def response_to_sensing(model: torch.nn.Module) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The speed for the inputs [0,0,x,0,0,0,0] (front) and [0,0,0,0,0,x,x] (back), x = 0 ... 4500.

    With all_sensors the pattern is applied to the proximity readings (communication inputs 0); a
    communicating network reads the messages 0.
    """
    size = 14 if model.input_name == "all_sensors" else 7
    front, back = torch.zeros(len(RESPONSE_X), size), torch.zeros(len(RESPONSE_X), size)
    x = torch.as_tensor(RESPONSE_X, dtype=torch.float32) / 1000.0
    front[:, 2] = x
    back[:, 5] = back[:, 6] = x
    return RESPONSE_X, {
        "front [0,0,x,0,0,0,0]": _speed_from_inputs(model, front),
        "back [0,0,0,0,0,x,x]": _speed_from_inputs(model, back),
    }


def response_to_position(
    model: torch.nn.Module, *, seed: int = 0, samples: int = 100, points: int = 40
) -> tuple[np.ndarray, dict]:
    """The middle robot of three (ends at 0 and 69.8 cm, avg_gap 24) swept over the gap; mean and std
    of the output over `samples` pose perturbations U(-0.5, 0.5) on x, y and heading."""
    rng = np.random.default_rng(seed)
    xs = np.linspace(11.0, 69.8 - 11.0, points)
    from thymio_swarm_env.sim import World

    world = World(seed=seed)
    base = np.repeat(xs, samples)
    rows = len(base)
    y0 = np.arange(rows) * ROW_STRIDE_Y_CM
    poses = np.zeros((rows, 3, 3))
    poses[:, 0, 0], poses[:, 1, 0], poses[:, 2, 0] = 0.0, base, 69.8
    poses[:, :, 1] = y0[:, None]
    poses += rng.uniform(-0.5, 0.5, poses.shape)
    world.add_robots(
        poses[..., :2].reshape(-1, 2), poses[..., 2].reshape(-1), fixed=np.tile([True, False, True], rows)
    )
    world.comm_enabled[:] = True
    world.sense()
    middle = np.arange(rows) * 3 + 1
    td = {"prox_values": torch.as_tensor(world.prox_values[middle], dtype=torch.float32),
          "prox_comm": torch.as_tensor(world.prox_comm[middle], dtype=torch.float32)}  # fmt: skip
    speed = _speed_from_inputs(model, sensing(td, model.input_name)).reshape(points, samples)
    goal = 34.9
    expert = np.clip(10 * (goal - poses[:, 1, 0]), -16.6, 16.6).reshape(points, samples)
    return xs, {"model_mean": speed.mean(1), "model_std": speed.std(1), "omniscient_mean": expert.mean(1)}


def _after(steps: int | None, what: str) -> str:
    return f"{what} after {steps} steps" if steps is not None else f"never {what}"


def summary_rows(results: dict[str, dict]) -> list[dict]:
    """One row per experiment for the report's table."""
    rows = []
    for name in _order():
        r = results.get(name)
        if r is None:
            continue
        cl = r["closed_loop"]
        row = {"experiment": name, "description": r["description"], "thesis": THESIS.get(name, "")}
        if "thesis_r2" in r:
            model = cl[EXPERIMENTS[name].model]
            row["ours"] = (
                f"R² {r['thesis_r2']:.2f} (plain {r['plain_r2']:.2f}); final distance {model['final_distance_median']:.2f} cm, "
                f"{_after(model['steps_to_1cm'], 'within 1 cm')}; omniscient {cl['omniscient']['final_distance_median']:.2f} cm "
                f"({_after(cl['omniscient']['steps_to_1cm'], 'within 1 cm')}), manual {cl['manual']['final_distance_median']:.2f} cm"
            )
        else:
            model = cl["colour"]
            row["ours"] = (
                f"AUC {r['auc']:.2f}, accuracy {r['accuracy']:.2f}; {_after(model['steps_to_99pct_right'], '99 % right')}, "
                f"{100 * model['final_wrong_fraction']:.1f} % wrong at the end (manual {100 * cl['manual']['final_wrong_fraction']:.1f} %)"
            )
        if "scaling" in r:
            s = r["scaling"]
            key = EXPERIMENTS[name].model
            row["ours"] += "; scaling N " + ", ".join(f"{n}: {v:.2f}" for n, v in zip(s["n"], s[key]))
        rows.append(row)
    return rows


def write_report(results: dict[str, dict], root: Path, preset: Preset, seconds: float) -> Path:
    """A Markdown report: our figures beside the thesis's (SPEC 5.7), with links to the plots."""
    lines = [
        f"# Reproduction report (preset `{preset.name}`)",
        "",
        (
            f"{len(results)} experiments, {preset.runs} demonstration runs each, {preset.eval_runs} closed-loop runs "
            f"per controller on the same rows; wall time {seconds:.0f} s."
        ),
        "",
        (
            "Distances are the closed-loop median over runs of each run's median |x - goal| over its agents, with "
            'finished runs kept at their final value (the honest statistic). "R²" is the thesis\'s score (squared '
            "correlation of predicted and expert speed on the validation runs); plain is the coefficient of "
            "determination."
        ),
        "",
        "| experiment | setting | ours | thesis (SPEC 5.7) |",
        "|---|---|---|---|",
    ]
    for row in summary_rows(results):
        lines.append(
            f"| [{row['experiment']}](experiments/{row['experiment']}/) | {row['description']} | {row['ours']} | {row['thesis']} |"
        )
    pairs = [(f"d{k}", f"c{k}") for k in range(1, 19) if f"d{k}" in results and f"c{k}" in results]
    if pairs:
        lines += ["", "## Communication against its distributed twin", "",
                  "| pair | R² d → c | final distance d → c (cm) | communication better on both |", "|---|---|---|---|"]  # fmt: skip
        for d, c in pairs:
            rd, rc = results[d], results[c]
            fd = rd["closed_loop"]["distributed"]["final_distance_median"]
            fc = rc["closed_loop"]["communication"]["final_distance_median"]
            better = rc["thesis_r2"] > rd["thesis_r2"] and fc < fd
            lines.append(
                f"| {d} / {c} | {rd['thesis_r2']:.2f} → {rc['thesis_r2']:.2f} | {fd:.2f} → {fc:.2f} | {'yes' if better else 'no'} |"
            )
    lines += ["", "## Figures", ""]
    for name in (n for n in _order() if n in results):
        lines.append(f"### {name}: {results[name]['description']}")
        lines.append("")
        for png in sorted((root / "experiments" / name).glob("*.png")):
            lines.append(f"![{name} {png.stem}](experiments/{name}/{png.name})")
        lines.append("")
    path = root / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _worker_init() -> None:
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
