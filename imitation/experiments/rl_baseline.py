"""Learning from reward beside imitation: the MAPPO baselines (`imitation.mappo`) trained on a grid
setting's rows and evaluated in closed loop on the grid's evaluation rows
(docs/imitation.md#imitation-against-reinforcement-learning).

A baseline experiment sits beside experiments of the grid (`RL_EXPERIMENTS`): r10 beside d10 / c10
(distribute, N = 5, gap 8), r18 beside d18 / c18 (distribute, N 5 - 10, gap 5 - 24) and rv9 beside v9
(colour, N 5 - 10, gap 5 - 24). For a reproduction seeded `seed` it

* trains for the preset's budget (`Preset.rl`) on rows of `seeds.rl_training(seed)`,
* keeps the weights that did best on `validation_runs` rows of `seeds.rl_validation(seed)`,
  checked every `validate_every` iterations (the only choice made on data outside training),
* runs that policy, the omniscient expert and the hand-written controller through `closed_loop` on
  the `preset.eval_runs` rows of `seeds.evaluation(seed)`: the very rows its grid neighbours are
  evaluated on, so `closed_loop_summary`'s figures compare one to one.

Its outputs go to `root/experiments/<name>/`: `results.json` (figures, budget, seeds, package
version, results format), `policy.pt` (`mappo.save_mappo`), both written atomically, and the
closed-loop plot of the three controllers (`distance.png` or `wrong_colours.png`).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from thymio_swarm_env import __version__
from thymio_swarm_env.tasks.rows import RowSpec

from .. import plots, seeds
from ..dagger import VALIDATION_METRIC
from ..evaluation import closed_loop, closed_loop_summary, make_controller
from ..files import locked, write_atomic
from ..mappo import (
    CONTROLLER,
    GROUP,
    make_mappo,
    make_training_env,
    mappo_controller,
    save_mappo,
    train_mappo,
)
from .grid import EXPERIMENTS, Preset

#: Results format of the baselines. 2: MAPPO trains on `seeds.rl_training(seed)` and validates on
#: `seeds.rl_validation(seed)` (format 1 trained on the demonstrations' seed and validated on
#: seed + 20,000, DAgger's block).
RESULTS_FORMAT = 2


@dataclass(frozen=True)
class RLExperiment:
    """A MAPPO baseline: the task and rows of the grid experiments it sits beside."""

    name: str
    beside: tuple[str, ...]

    @property
    def task(self) -> str:
        """The task of its grid neighbours."""
        return EXPERIMENTS[self.beside[0]].task

    @property
    def rows(self) -> RowSpec:
        """The rows of its grid neighbours."""
        return EXPERIMENTS[self.beside[0]].rows

    def describe(self) -> str:
        """A one-line description, e.g. 'MAPPO, distribute, n5_gap8'."""
        return f"MAPPO, {self.task}, {self.rows.label()}"


RL_EXPERIMENTS = {
    "r10": RLExperiment("r10", ("c10", "d10")),
    "r18": RLExperiment("r18", ("c18", "d18")),
    "rv9": RLExperiment("rv9", ("v9",)),
}
#: The name that stands for every baseline in `reproduce`'s list of experiments.
ALL_RL = "rl"
#: The files a finished baseline leaves beside its results.json.
OUTPUTS = ("policy.pt",)


def split_names(names: list[str] | tuple[str, ...]) -> tuple[list[str], list[str]]:
    """The grid experiments (for `grid.resolve`) and the MAPPO baselines (in `RL_EXPERIMENTS` order) among `names`."""
    grid: list[str] = []
    wanted: set[str] = set()
    for name in names:
        if name == ALL_RL:
            wanted.update(RL_EXPERIMENTS)
        elif name in RL_EXPERIMENTS:
            wanted.add(name)
        elif name == "all" or name in EXPERIMENTS:
            grid.append(name)
        else:
            raise ValueError(
                f"unknown experiment {name!r}: choose from d1 ... d18, c1 ... c18, v1 ... v9, 'all', "
                f"the MAPPO baselines {', '.join(RL_EXPERIMENTS)}, or {ALL_RL!r} for all of them"
            )
    return grid, [n for n in RL_EXPERIMENTS if n in wanted]


def identity(exp: RLExperiment, preset: Preset, seed: int) -> dict:
    """What a results.json of baseline `exp` must record to be reused (`run.finished`)."""
    return {"experiment": exp.name, "preset": preset.name, "seed": seed, "package_version": __version__,
            "results_format": RESULTS_FORMAT, "eval_runs": preset.eval_runs,
            "ppo": asdict(preset.rl.config(exp.task))}  # fmt: skip


def run_rl_experiment(name: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True) -> dict:
    """Train baseline `name` on its rows for the preset's budget, evaluate it beside the omniscient
    and the manual controllers on the grid's evaluation rows of `seed`, write its results and
    policy, return the results. One process at a time runs it into its folder (`imitation.files.locked`)."""
    if name not in RL_EXPERIMENTS:
        raise ValueError(f"unknown MAPPO baseline {name!r}: choose from {', '.join(RL_EXPERIMENTS)}")
    exp, seed = RL_EXPERIMENTS[name], seeds.check_seed(seed)
    out = Path(root) / "experiments" / name
    out.mkdir(parents=True, exist_ok=True)
    with locked(out, "running an experiment in"):
        return _run_rl_experiment(exp, preset, out, seed, progress)


def _run_rl_experiment(exp: RLExperiment, preset: Preset, out: Path, seed: int, progress: bool) -> dict:
    config = preset.rl.config(exp.task)
    t0, cpu0 = time.perf_counter(), time.process_time()
    torch.manual_seed(seed)
    env = make_training_env(config, exp.rows, seeds.rl_training(seed))
    n_agents = env.full_action_spec[GROUP, "action"].shape[-2]
    mappo = make_mappo(config, n_agents)
    controller = mappo_controller(mappo, config)
    validation_seed = seeds.rl_validation(seed)

    def validate() -> float:
        td = closed_loop(controller, exp.task, exp.rows, config.validation_runs, validation_seed)
        return float(closed_loop_summary(CONTROLLER, td, exp.task)[VALIDATION_METRIC[exp.task]])

    try:
        curve = train_mappo(env, mappo, config, validate=validate, progress=progress)
    finally:
        env.close()
    train_seconds = time.perf_counter() - t0
    train_cpu_seconds = time.process_time() - cpu0
    runs, eval_seed = preset.eval_runs, seeds.evaluation(seed)
    controllers = {
        "omniscient": make_controller("omniscient", exp.task),
        "manual": make_controller("manual", exp.task, sensing="all_sensors"),
        CONTROLLER: controller,
    }
    closed = {k: closed_loop_summary(k, closed_loop(c, exp.task, exp.rows, runs, eval_seed), exp.task)
              for k, c in controllers.items()}  # fmt: skip
    if exp.task == "distribute":
        plots.distance_over_time({k: v["honest"] for k, v in closed.items()}, out / "distance.png", "honest")
    else:
        plots.wrong_colours({k: (v["wrong_mean"], v["wrong_std"]) for k, v in closed.items()}, out / "wrong_colours.png")
    save_mappo(mappo, config, n_agents, out / "policy.pt", seed=seed)
    results = {
        **identity(exp, preset, seed),
        "description": exp.describe(),
        "task": exp.task,
        "rows": exp.rows.label(),
        "beside": list(exp.beside),
        "training_seed": seeds.rl_training(seed),
        "validation_seed": validation_seed,
        "evaluation_seed": eval_seed,
        "frames": config.iterations * config.frames_per_batch,
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "best_validation": min((p["validation"] for p in curve if "validation" in p), default=None),
        "curve": curve,
        "closed_loop": closed,
        "seconds": time.perf_counter() - t0,
    }
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return results
