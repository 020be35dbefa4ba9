"""Running the 2-D grid's jobs (`grid.ARENA_JOBS`): each scores its controllers of one task at both N.

A 2-D experiment (`grid.ARENA_EXPERIMENTS`, named after its task) is four jobs, each with its own
folder `root/experiments/<task>/<part>/`, so that they run in parallel and are reused one by one:

| part            | trains                                                     | scores                         |
| --------------- | ---------------------------------------------------------- | ------------------------------ |
| `controllers`   | nothing                                                    | expert, hand-written, silent   |
| `communication` | the communication network: behavioural cloning, DAgger     | it                             |
| `twin`          | its no-communication twin on the same demonstrations       | it                             |
| `mappo`         | MAPPO from reward (the row baselines' budget rule)         | it                             |

Every score comes from `arena_evaluation.evaluate`, on the `eval_runs` episodes of
`seeds.evaluation(seed)` at each setting of `grid.ARENA_SETTINGS` (the task's default layout and
`grid.doubled` of it), noise on. A job writes `results.json` (its identity: experiment, part, preset,
seed, sizes, layouts, package version, results format; every episode's scores; timings) and
`recording.npz` (positions, colours and messages over time of the first `recorded` episodes of each
evaluation, for the plots), both atomically, under the folder's lock.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import json
import shutil
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from thymio_swarm_env import __version__
from thymio_swarm_env.tasks import get_task

from .. import arena_evaluation, seeds
from ..arena_dagger import arena_dagger
from ..arena_models import load_arena_policy
from ..arena_training import ARENA_TRAINING, ArenaTrainConfig, train_arena, twin
from ..collect import collect
from ..dagger import DaggerConfig
from ..dataset import DatasetConfig, load_dataset
from ..files import locked, write_atomic
from ..mappo import load_mappo_policy
from ..provenance import platform_record
from .arena_mappo import run_arena_mappo
from .grid import ARENA_JOBS, ARENA_SETTINGS, ArenaExperiment, Preset, split_job

#: Results format of the 2-D jobs.
RESULTS_FORMAT = 1
#: The files a finished job leaves beside its results.json.
OUTPUTS = ("recording.npz",)
#: What each part's results depend on among `ArenaSizes`' fields.
_SIZES = {
    "controllers": ("eval_runs", "recorded"),
    "communication": ("runs", "epochs", "dagger_rounds", "dagger_runs", "eval_runs", "recorded"),
    "twin": ("runs", "epochs", "dagger_rounds", "dagger_runs", "eval_runs", "recorded"),
    "mappo": ("rl", "eval_runs", "recorded"),
}


def identity(job: str, preset: Preset, seed: int) -> dict:
    """What a results.json of 2-D job `job` must record for a run of `preset` and `seed` to reuse
    it (`run.finished`): the sizes of `preset.arena` that its results depend on, its layouts, the
    seed, the package version, the results format, a network's whole training configuration, and
    the SHA-256 of the task's file (its rules and controllers: a changed controller is scored anew)."""
    exp, part = split_job(job)
    sizes = {**asdict(preset.arena), "dagger_rounds": preset.arena.rounds(exp.task)}
    record = {"experiment": exp.name, "part": part, "preset": preset.name, "seed": seed, "package_version": __version__,
              "results_format": RESULTS_FORMAT, "sizes": {k: sizes[k] for k in _SIZES[part]},
              "layouts": {s: asdict(lay) for s, lay in exp.layouts().items()},
              "task_source_sha256": hashlib.sha256(Path(inspect.getsourcefile(get_task(exp.task))).read_bytes()).hexdigest()}  # fmt: skip
    if part in ("communication", "twin"):
        # The task's own training settings may be chosen anew: results of others are redone.
        record["train_config"] = train_config(exp, part, preset, seed).to_json()
        if preset.arena.rounds(exp.task):
            record["dagger"] = asdict(dagger_plan(preset, exp.task))
    elif part == "mappo":
        record["ppo"] = asdict(preset.arena.rl.config(exp.task))
    return json.loads(json.dumps(record))


def run_arena_job(job: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True) -> dict:
    """Run 2-D job `job` (of `grid.ARENA_JOBS`) of the reproduction seeded `seed` under `root`; write
    and return its results. One process at a time runs a job into its folder (`imitation.files.locked`)."""
    if job not in ARENA_JOBS:
        raise ValueError(f"unknown 2-D job {job!r}: choose from {', '.join(ARENA_JOBS)}")
    seed = seeds.check_seed(seed)
    exp, part = split_job(job)
    out = Path(root) / "experiments" / job
    out.mkdir(parents=True, exist_ok=True)
    with locked(out, "running an experiment in"):
        _claim(out, identity(job, preset, seed))
        return _run(exp, part, preset, Path(root), out, seed, progress)


def _claim(out: Path, wanted: dict) -> None:
    """Make `out` the folder of a job of identity `wanted`: what an interrupted run of the same
    identity left (a checkpoint, DAgger's rounds, MAPPO's run) resumes; what a run of another
    identity, or of none recorded, left is removed, since its training is another's."""
    stamp = out / "identity.json"
    try:
        left = json.loads(stamp.read_text())
    except (OSError, ValueError):
        left = None
    if left != wanted:
        for name in ("model", "policy"):
            shutil.rmtree(out / name, ignore_errors=True)
        write_atomic(stamp, json.dumps(wanted, indent=1))


def _run(exp: ArenaExperiment, part: str, preset: Preset, root: Path, out: Path, seed: int, progress: bool) -> dict:
    t0, cpu0 = time.perf_counter(), time.process_time()
    sizes = preset.arena
    results: dict = {**identity(f"{exp.name}/{part}", preset, seed), "task": exp.task, "description": exp.describe(),
                     "platform": platform_record(), "evaluation_seed": seeds.evaluation(seed)}  # fmt: skip
    if part == "controllers":
        policies = {row: arena_evaluation.controller(name) for row, name in exp.own_controllers().items()}
        results["controllers"] = exp.own_controllers()
    elif part in ("communication", "twin"):
        model_path, results["train"] = _train_network(exp, part, preset, root, out, seed, progress)
        policies = {part: load_arena_policy(model_path)}
    else:
        policy_path, results["train"] = _train_mappo(exp, preset, out, seed, progress)
        policies = {"mappo": load_mappo_policy(policy_path)}
    evaluated, recordings = {}, {}
    for row, policy in policies.items():
        evaluated[row] = {}
        for setting, layout in exp.layouts().items():
            episodes = arena_evaluation.evaluate(exp.task, policy, runs=sizes.eval_runs, seed=seeds.evaluation(seed),
                                                 layout=layout, record=True)  # fmt: skip
            evaluated[row][setting] = {k: v.tolist() for k, v in episodes.scores.items()}
            keep = slice(0, sizes.recorded)
            for key in ("positions", "colours", "messages", "mask", "size"):
                recordings[f"{row}/{setting}/{key}"] = getattr(episodes, key)[keep]
    results["scores"] = evaluated
    results["headline"] = {row: {s: float(np.mean(v[s][arena_evaluation.HEADLINE[exp.task][0]])) for s in ARENA_SETTINGS}
                           for row, v in evaluated.items()}  # fmt: skip
    # Wall time on a shared machine says little of the cost: the CPU time of this process says it.
    results["seconds"], results["cpu_seconds"] = time.perf_counter() - t0, time.process_time() - cpu0
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **recordings)
    write_atomic(out / "recording.npz", buffer.getvalue())
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return results


def recording(folder: Path) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """A job's recording.npz as {controller row: {setting: {positions, colours, messages, mask, size}}}."""
    out: dict = {}
    with np.load(folder / "recording.npz") as data:
        for key in data.files:
            row, setting, name = key.split("/")
            out.setdefault(row, {}).setdefault(setting, {})[name] = data[key]
    return out


def expected_cost(job: str) -> tuple:
    """A sort key of the 2-D jobs, longest first: MAPPO, the two networks, the controllers; within a
    part, the tasks of the most robot-steps per episode first."""
    exp, part = split_job(job)
    task = get_task(exp.task)
    return ("mappo", "communication", "twin", "controllers").index(part), -task.max_cycles * task.default_layout.n_max


def usable(results: dict, job: str) -> bool:
    """Whether the report and the plots can read the results of 2-D job `job`: every controller of
    its part has every score at both settings, one number per evaluation episode."""
    exp, part = split_job(job)
    rows = [c for c in exp.own_controllers()] if part == "controllers" else [part]
    scores = results.get("scores")
    if not isinstance(scores, dict) or set(scores) != set(rows):
        return False
    runs = results.get("sizes", {}).get("eval_runs")
    headline = arena_evaluation.HEADLINE[exp.task][0]
    for row in rows:
        by_setting = scores[row]
        if not isinstance(by_setting, dict) or set(by_setting) != set(ARENA_SETTINGS):
            return False
        for values in by_setting.values():
            v = values.get(headline) if isinstance(values, dict) else None
            if not isinstance(v, list) or len(v) != runs or not all(isinstance(x, (int, float)) and np.isfinite(x) for x in v):
                return False
    return True


def dataset(job: str, preset: Preset, seed: int) -> DatasetConfig | None:
    """The demonstrations job `job` trains on (the two networks of a task share them), or None:
    the expert's whole episodes at the training layout, `ArenaSizes.runs` of them, drawn from
    `seeds.demonstrations(seed)`."""
    exp, part = split_job(job)
    if part not in ("communication", "twin"):
        return None
    return DatasetConfig(exp.task, runs=preset.arena.runs, seed=seeds.demonstrations(seed), stop_when_done=False)


def collect_dataset(config: DatasetConfig, root: Path) -> Path:
    """Collect (or reuse) a 2-D job's demonstrations `config` under the reproduction folder `root`."""
    return collect(config, root / "datasets", progress=False, workers=1)


def train_config(exp: ArenaExperiment, part: str, preset: Preset, seed: int) -> ArenaTrainConfig:
    """How the network of part `part` ("communication" or "twin") of `exp` trains: the task's own
    settings (`ARENA_TRAINING`), seeded `seed`, with the preset's epochs where it sets them."""
    config = replace(ARENA_TRAINING[exp.task], seed=seed)
    config = config if part == "communication" else twin(config)
    return config if preset.arena.epochs is None else replace(config, epochs=preset.arena.epochs)


def dagger_plan(preset: Preset, task: str) -> DaggerConfig:
    """The DAgger schedule of the preset's networks of 2-D task `task`: `ArenaSizes.rounds(task)` rounds of
    `dagger_runs` episodes, each training on from the last for `dagger_epochs` epochs, and the round
    whose network scores best on `eval_runs` episodes of `seeds.dagger_validation(seed)` kept."""
    sizes = preset.arena
    return DaggerConfig(rounds=sizes.rounds(task), runs=sizes.dagger_runs, warm_start=True, round_epochs=sizes.dagger_epochs,
                        select="best", validation_runs=sizes.eval_runs)  # fmt: skip


def _train_network(exp: ArenaExperiment, part: str, preset: Preset, root: Path, out: Path, seed: int,
                   progress: bool) -> tuple[Path, dict]:  # fmt: skip
    """Collect (or reuse) the task's demonstrations and train the network of `part` into
    `out/model/`: behavioural cloning, then the preset's DAgger rounds (the best round on
    `seeds.dagger_validation(seed)` rows). Resumes where a killed run stopped."""
    t0 = time.perf_counter()
    demos = load_dataset(collect_dataset(dataset(f"{exp.name}/{part}", preset, seed), root))
    config, sizes = train_config(exp, part, preset, seed), preset.arena
    record: dict = {"config": config.to_json(), "dataset": demos.meta["name"]}
    if sizes.rounds(exp.task):
        plan = dagger_plan(preset, exp.task)
        result = arena_dagger(demos, config, plan, out / "model", progress=progress)
        trained = result.result
        record["dagger"] = {**asdict(plan), "selected_round": result.selected,
                            "per_round": [{k: r[k] for k in ("round", "beta", "best_epoch", "best_val_loss", "validation")}
                                       for r in result.rounds]}  # fmt: skip
    else:
        trained = train_arena(demos, config, out / "model", resume=(out / "model" / "checkpoint.pt").is_file(),
                              progress=progress)  # fmt: skip
    record.update(best_epoch=trained.best_epoch, best_val_loss=trained.best_val_loss, history=trained.history,
                  seconds=time.perf_counter() - t0)  # fmt: skip
    return trained.model_path, record


def _train_mappo(exp: ArenaExperiment, preset: Preset, out: Path, seed: int, progress: bool) -> tuple[Path, dict]:
    """Train MAPPO for the preset's budget into `out/policy/` (`arena_mappo.run_arena_mappo`: trained
    on `seeds.rl_training(seed)`, its best weights kept on `seeds.rl_validation(seed)`, a finished run
    of the same identity reused); the grid scores it itself, as every controller."""
    r = run_arena_mappo(exp.task, preset.arena.rl, seed, out / "policy", progress=progress)
    keep = ("ppo", "frames", "train_seconds", "train_cpu_seconds", "best_validation", "curve", "training_seed",
            "validation_seed")  # fmt: skip
    return out / "policy" / "policy.pt", {k: r[k] for k in keep if k in r}
