"""DAgger against behavioural cloning on one setting of the grid: c18 (communication, all_sensors,
N 5-10, gap 5-24; `--experiment d18`: its distributed twin), closed loop on the grid's evaluation
rows (seed + 10000, never trained on).

Per seed: the `fast` preset's demonstrations and training (round 0 is exactly the `fast` model),
then K DAgger rounds; every round's model runs 40 steps on the same evaluation rows, and the model
DAgger returns (`--select`: the last round's, or the best on DAgger's own validation rows) is
reported with them. The control,
"bc_same_runs", is behavioural cloning with the same training settings on as many expert runs as
the last DAgger round trains on (1000 + K x runs per round), to tell on-policy data from more data
(`--no-control` leaves it out: it trains for about as long as the rounds do).
Prints the median final distance per round and seed, and the mean ± 95 % CI over seeds (Student t).
Every model also runs on held-out rows (seed + 10100, which no report of seeds 0 ... 99 uses), the
rows to choose settings on without tuning on the grid's.

    PYTHONPATH=$PWD python benchmarks/dagger_c18.py --seeds 0 1 --rounds 2 --runs-per-round 500
    PYTHONPATH=$PWD python benchmarks/dagger_c18.py --seeds 0 --rounds 4 --warm-start --round-epochs 20
    PYTHONPATH=$PWD python benchmarks/dagger_c18.py --seeds 0 1 2 --rounds 8 --warm-start --round-epochs 20 --select best
    PYTHONPATH=$PWD python benchmarks/dagger_c18.py --seeds 0 1 2 --rounds 8 --warm-start --round-epochs 40 --select best \
        --root /tmp/e40 --out /tmp/e40.json --against benchmarks/results/dagger_c18.json

`--against` names the results file of an earlier run of this script on the same seeds (another
schedule, on the same processor: across processors a seed is another draw,
docs/reproduction.md#the-same-seeds-on-another-machine) and prints this run's selected round minus
that run's, paired over the seeds, on both sets of rows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import torch
from results_file import write_results

from imitation.collect import collect
from imitation.dagger import SELECTIONS, DaggerConfig, dagger
from imitation.dataset import load_dataset
from imitation.evaluation import closed_loop, closed_loop_summary, make_controller
from imitation.experiments.grid import EXPERIMENTS, PRESETS, dataset_config, evaluation_seed
from imitation.experiments.stats import paired_difference, t_interval
from imitation.models import load_model
from imitation.training import TrainConfig, train

#: Held-out rows: the evaluation rows of seed + HELDOUT, which the reports of seeds below it never run.
HELDOUT = 100


def run_seed(seed: int, plan: DaggerConfig, hidden: int | None, root: Path, control: bool = True,
             experiment: str = "c18") -> dict:
    exp, preset = EXPERIMENTS[experiment], PRESETS["fast"]
    rounds, runs = plan.rounds, plan.runs
    t0 = time.perf_counter()
    demos = load_dataset(collect(dataset_config(exp, preset, seed), root / "datasets", progress=False))
    config = TrainConfig.preset(preset.train, exp.model, exp.input, seed=seed, hidden=hidden)
    result = dagger(demos, config, plan, root / f"seed-{seed}", progress=False)

    def final(path: Path, rows_seed: int = evaluation_seed(seed)) -> float:
        model = load_model(path)
        td = closed_loop(make_controller(exp.model, exp.task, model=model), exp.task, exp.rows,
                         preset.eval_runs, rows_seed)  # fmt: skip
        return closed_loop_summary(exp.model, td, exp.task)["final_distance_median"]

    heldout = evaluation_seed(seed + HELDOUT)
    out = {"seed": seed, "selected_round": result.selected, "validation": [r["validation"] for r in result.rounds],
           "final_distance_median": [final(r["model"]) for r in result.rounds],
           "heldout_final_distance_median": [final(r["model"], heldout) for r in result.rounds]}  # fmt: skip
    if control:
        more = dataclasses.replace(dataset_config(exp, preset, seed), runs=demos.config.runs + rounds * runs)
        # One folder per number of runs, so that a run with more rounds trains its own control.
        bc_root = root / f"seed-{seed}" / f"bc_runs{more.runs}"
        bc = train(load_dataset(collect(more, root / "datasets", progress=False)), config, bc_root,
                   resume=(bc_root / "checkpoint.pt").is_file(), progress=False)  # fmt: skip
        out.update(bc_same_runs=final(bc.model_path), heldout_bc_same_runs=final(bc.model_path, heldout))
    return out | {"seconds": time.perf_counter() - t0}


def kept(per_seed: list[dict], key: str) -> list[float]:
    """Each seed's figure `key` for the round its DAgger run selected."""
    return [p[key][p["selected_round"]] for p in per_seed]


def load_against(path: Path, seeds: list[int], experiment: str) -> dict:
    """The earlier run at `path`, checked to hold the same experiment and seeds in the same order."""
    try:
        earlier = json.loads(path.read_text())
        theirs = [p["seed"] for p in earlier["per_seed"]]
        # Files written before --experiment existed ran c18.
        their_experiment = earlier["args"].get("experiment", "c18")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise SystemExit(f"--against {path}: not a results file of this script ({e})") from None
    if their_experiment != experiment:
        raise SystemExit(f"--against {path}: it ran {their_experiment}, this run --experiment {experiment}")
    if theirs != seeds:
        raise SystemExit(f"--against {path}: it ran seeds {theirs}, this run --seeds {seeds}; pair the same seeds")
    return earlier


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiment", choices=("c18", "d18"), default="c18")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--runs-per-round", type=int, default=500)
    parser.add_argument("--warm-start", action="store_true", help="each round trains on from the previous round's model")
    parser.add_argument("--round-epochs", type=int, default=None, help="epochs of rounds 1 ... K (default: the preset's)")
    parser.add_argument("--select", choices=SELECTIONS, default=DaggerConfig.select,
                        help="which round's model is the result: also prints it per seed, with its figures")
    parser.add_argument("--hidden", type=int, default=None, help="hidden units (default: the preset's)")
    parser.add_argument("--no-control", action="store_true", help="leave out the control (behavioural cloning on as many runs)")
    parser.add_argument("--root", type=Path, default=Path("runs/dagger_c18"))
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--against", type=Path, default=None,
                        help="results JSON of an earlier run on the same seeds: the paired difference of the selected rounds")
    args = parser.parse_args()
    against = load_against(args.against, args.seeds, args.experiment) if args.against else None
    torch.set_num_threads(1)
    load = os.getloadavg()
    plan = DaggerConfig(args.rounds, args.runs_per_round, warm_start=args.warm_start, round_epochs=args.round_epochs,
                        select=args.select, validation_runs=PRESETS["fast"].eval_runs)
    per_seed = [run_seed(s, plan, args.hidden, args.root, control=not args.no_control, experiment=args.experiment)
                for s in args.seeds]
    data: dict = {"args": {k: str(v) for k, v in vars(args).items()}, "per_seed": per_seed}
    for rows, prefix in (("grid rows", ""), ("held-out rows", "heldout_")):
        rounds_key, control_key = f"{prefix}final_distance_median", f"{prefix}bc_same_runs"
        print(f"-- {rows}")
        for p in per_seed:
            rounds = [round(v, 3) for v in p[rounds_key]]
            control = f", control {p[control_key]:.3f} cm" if control_key in p else ""
            print(f"seed {p['seed']}: final distance per round {rounds} cm{control}, {p['seconds']:.0f} s")
        summary = {}
        for k in range(args.rounds + 1):
            ci = t_interval([p[rounds_key][k] for p in per_seed])
            summary[f"round_{k}"] = ci.to_json()
            print(f"round {k}: {ci.mean:.3f} cm, 95 % CI [{ci.low:.3f}, {ci.high:.3f}] over {ci.n} seeds")
        ci = t_interval(kept(per_seed, rounds_key))
        summary["selected"] = ci.to_json()
        picked = [p["selected_round"] for p in per_seed]
        print(f"selected ({args.select}, rounds {picked}): {ci.mean:.3f} cm, 95 % CI [{ci.low:.3f}, {ci.high:.3f}]")
        if not args.no_control:
            ci = t_interval([p[control_key] for p in per_seed])
            summary["bc_same_runs"] = ci.to_json()
            print(f"control, BC on as many expert runs: {ci.mean:.3f} cm, 95 % CI [{ci.low:.3f}, {ci.high:.3f}]")
            control = paired_difference([p[control_key] for p in per_seed], [p[rounds_key][-1] for p in per_seed])
            print(f"last round - control: {control.mean:+.3f} cm, 95 % CI [{control.low:.3f}, {control.high:.3f}]")
            data[f"{prefix}difference_last_minus_control"] = control.to_json()
        diff = paired_difference([p[rounds_key][0] for p in per_seed], [p[rounds_key][-1] for p in per_seed])
        print(f"last round - round 0: {diff.mean:+.3f} cm, 95 % CI [{diff.low:.3f}, {diff.high:.3f}]")
        data[f"{prefix}summary"] = summary
        data[f"{prefix}difference_last_minus_bc"] = diff.to_json()
        if against is not None:
            vs = paired_difference(kept(against["per_seed"], rounds_key), kept(per_seed, rounds_key))
            print(f"selected - {args.against}'s selected: {vs.mean:+.3f} cm, 95 % CI [{vs.low:.3f}, {vs.high:.3f}]")
            data[f"{prefix}difference_selected_minus_against"] = vs.to_json()
    data.update(load_before=load, load_after=os.getloadavg())
    print(write_results(data, args.out, f"dagger_{args.experiment}"))


if __name__ == "__main__":
    main()
