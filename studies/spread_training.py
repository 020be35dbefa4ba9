"""Spread's network trained another way, scored on the validation rows (docs/reproduction-2d.md#presets).

Trains seed `--seed`'s communication network of the 2-D grid's spread experiment on the grid's own
demonstrations (the preset's, of `seeds.demonstrations(seed)`, collected under `--root` or reused),
with the grid's own training settings (`imitation.experiments.arena_run.train_config`) but for
those given here, and scores it beside the expert on `--runs` episodes of
`seeds.dagger_validation(seed)` at N and at 2N, noise on. Those are the rows that DAgger picks its
round on: training choices are made there, never on the evaluation rows of the report. One
results file holds every variant and seed run, each run replacing its own record.

Coverage in cm, lower is better; each figure is the mean over the episodes with its 95 % interval,
and the network's paired difference from the expert (the same episodes). Training resumes from
`--root/seed-<seed>/<variant>/` where a killed run stopped, and a finished one is only scored
again; its CPU seconds are those of every epoch (`losses.csv`), whichever run trained them.

    python studies/spread_training.py --variant grid                       # the grid's own settings
    python studies/spread_training.py --variant cosine --schedule cosine
    python studies/spread_training.py --variant cosine-h128 --schedule cosine --hidden 128
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from imitation import seeds
from imitation.arena_evaluation import controller, evaluate
from imitation.arena_models import load_arena_policy
from imitation.arena_training import SCHEDULES, WEIGHTINGS, train_arena
from imitation.dataset import DatasetError, load_dataset
from imitation.experiments import arena_run
from imitation.experiments.grid import ARENA_EXPERIMENTS, PRESETS
from imitation.experiments.stats import paired_difference, t_interval
from imitation.files import locked, write_atomic
from imitation.training import CheckpointError
from thymio_swarm_env import __version__

#: Where the results file goes (not tracked; docs/results/ keeps the copies the docs read).
RESULTS = Path(__file__).resolve().parent / "results"
EXPERIMENT = ARENA_EXPERIMENTS["spread"]


def summary(values: np.ndarray) -> dict:
    interval = t_interval(values)
    return {"mean": interval.mean, "ci95": interval.half_width}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", required=True, help="a name for these settings: the training folder's and the results file's")
    parser.add_argument("--preset", default="fast", choices=sorted(PRESETS), help="the grid's preset whose data and settings start from")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, help="training epochs (default: the grid's)")
    parser.add_argument("--hidden", type=int, help="the network's hidden units (default: the grid's)")
    parser.add_argument("--lr", type=float, help="Adam's learning rate (default: the grid's)")
    parser.add_argument("--schedule", choices=SCHEDULES, help="the learning rate's schedule (default: the grid's)")
    parser.add_argument("--weighting", choices=WEIGHTINGS, help="how the loss weighs an episode's steps (default: the grid's)")
    parser.add_argument("--runs", type=int, default=200, help="validation episodes per N (default 200, the grid's)")
    parser.add_argument("--root", type=Path, default=Path("runs/spread-training"), help="folder of the data and the trained networks")
    parser.add_argument("--name", default="spread_training", help="the results file's name, without .json (default spread_training)")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the results file")
    args = parser.parse_args()
    if args.runs < 1:
        parser.error(f"--runs must be at least 1, got {args.runs}")
    torch.set_num_threads(1)
    preset = PRESETS[args.preset]
    changes = {k: getattr(args, k) for k in ("epochs", "hidden", "lr", "schedule", "weighting") if getattr(args, k) is not None}
    try:
        seed = seeds.check_seed(args.seed)
        config = replace(arena_run.train_config(EXPERIMENT, "communication", preset, seed), **changes)
    except ValueError as err:
        parser.error(str(err))
    out = args.root / f"seed-{seed}" / args.variant
    try:
        demos = load_dataset(arena_run.collect_dataset(arena_run.dataset("spread/communication", preset, seed), args.root))
        trained = train_arena(demos, config, out, resume=(out / "checkpoint.pt").is_file())
    except (CheckpointError, DatasetError) as err:
        parser.exit(2, f"spread_training: {err}\n")
    policies = {"expert": controller(EXPERIMENT.expert), "network": load_arena_policy(trained.model_path)}
    rows = seeds.dagger_validation(seed)
    record = {"variant": args.variant, "seed": seed, "rows_seed": rows,
              **{k: getattr(config, k) for k in ("epochs", "hidden", "lr", "schedule", "weighting")},
              "best_epoch": trained.best_epoch, "best_val_loss": trained.best_val_loss, "train_cpu_s": round(trained.seconds, 1)}  # fmt: skip
    for setting, layout in EXPERIMENT.layouts().items():
        coverage = {name: evaluate("spread", p, runs=args.runs, seed=rows, layout=layout).scores["coverage_cm"]
                    for name, p in policies.items()}  # fmt: skip
        gap = paired_difference(coverage["expert"], coverage["network"])
        ratio = float(coverage["network"].mean() / coverage["expert"].mean())
        record |= {f"network {setting}": summary(coverage["network"]), f"expert {setting}": summary(coverage["expert"]),
                   f"network / expert {setting}": ratio,
                   f"network - expert {setting}": {"mean": gap.mean, "low": gap.low, "high": gap.high}}  # fmt: skip
        print(f"{args.variant}, seed {seed}, {setting}: network {coverage['network'].mean():.2f} cm, expert "
              f"{coverage['expert'].mean():.2f} (x {ratio:.3f}; {gap.mean:+.2f} [{gap.low:+.2f}, {gap.high:+.2f}] cm)")  # fmt: skip
    args.results.mkdir(parents=True, exist_ok=True)
    path = args.results / f"{args.name}.json"
    # One file for every variant and seed: each run replaces its own record, under the folder's lock.
    with locked(args.results, "writing the spread training study into"):
        try:
            kept = [r for r in json.loads(path.read_text())["results"] if (r["variant"], r["seed"]) != (args.variant, seed)]
        except (OSError, ValueError, KeyError, TypeError):
            kept = []
        results = sorted([*kept, record], key=lambda r: (r["seed"], r["variant"]))
        file = {"preset": preset.name, "runs": args.runs, "noise": True, "package_version": __version__, "results": results}
        print("wrote", write_atomic(path, json.dumps(file, indent=2)))


if __name__ == "__main__":
    main()
