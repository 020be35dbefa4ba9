"""Which robots the colour networks get wrong at the end, and whether two networks share them
(docs/reproduction.md#thesis-fixed-over-3-seeds-and-beyond-against-it).

Runs each model (a colour network's `model.pt`) and the hand-written counting protocol in closed
loop on an experiment's rows (the grid's evaluation rows of `--seed`: seed + 10000) and prints,
pooled over the inner robots of all runs: how many each gets wrong at the last step, how many of
those the counting protocol had not yet informed (it sends 0 until it has heard from an end), on
how many robots the models' colours differ, and the (N, index) of the first model's wrong robots.

    PYTHONPATH=$PWD python benchmarks/colour_errors.py runs/beyond/experiments/v9/model/model.pt \\
        runs/thesis-fixed/experiments/v9/model/model.pt --experiment v9 --seed 0
"""

from __future__ import annotations

import argparse
import collections
import time

import torch
from results_file import write_results

from imitation.evaluation import closed_loop, make_controller
from imitation.experiments.grid import EVAL_SEED_OFFSET, EXPERIMENTS
from imitation.models import load_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", help="colour networks' model.pt files")
    parser.add_argument("--experiment", default="v9", choices=[n for n, e in EXPERIMENTS.items() if e.task == "colour"])
    parser.add_argument("--seed", type=int, default=0, help="the grid's seed: its evaluation rows are seed + 10000")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--name", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows, seed = EXPERIMENTS[args.experiment].rows, args.seed + EVAL_SEED_OFFSET
    runs = {"manual": closed_loop(make_controller("manual", "colour"), "colour", rows, args.runs, seed)}
    for path in args.models:
        runs[path] = closed_loop(make_controller("colour", "colour", model=load_model(path, kind="colour")),
                                 "colour", rows, args.runs, seed)  # fmt: skip
    last = runs["manual"]
    # Column -2 is the last step with an action (the final state has none).
    inner = last["inner"][:, -2]
    informed = last["message"][:, -2] > 0
    n_robots = last["mask"][:, 0].sum(-1)
    out: dict = {"experiment": args.experiment, "seed": seed, "runs": args.runs, "inner_robots": int(inner.sum()),
                 "uninformed": int((inner & ~informed).sum()), "controllers": {}}  # fmt: skip
    wrong = {}
    for name, td in runs.items():
        wrong[name] = (td["colour"][:, -2] != td["goal_colour"][:, -2]) & inner
        out["controllers"][name] = {"wrong": int(wrong[name].sum()),
                                    "wrong_uninformed": int((wrong[name] & ~informed).sum())}  # fmt: skip
        print(f"{name}: {int(wrong[name].sum())} of {out['inner_robots']} inner robots wrong at the end, "
              f"{int((wrong[name] & ~informed).sum())} of them uninformed")  # fmt: skip
    if len(args.models) > 1:
        a, b = (runs[p]["colour"][:, -2] for p in args.models[:2])
        out["models_differ_on"] = int(((a != b) & inner).sum())
        out["wrong_by_both"] = int((wrong[args.models[0]] & wrong[args.models[1]]).sum())
        print(f"the first two models' colours differ on {out['models_differ_on']} robots; "
              f"both wrong on {out['wrong_by_both']}")  # fmt: skip
    where = collections.Counter(
        (int(n_robots[r]), int(i)) for r, i in zip(*torch.nonzero(wrong[args.models[0]], as_tuple=True), strict=True)
    )
    out["first_model_wrong_at"] = [{"n": n, "index": i, "count": c} for (n, i), c in sorted(where.items())]
    print("first model's wrong robots (N, index): count", dict(sorted(where.items())))
    out["seconds"] = time.perf_counter() - t0
    write_results(out, name=args.name or f"colour_errors_{args.experiment}_seed{args.seed}")


if __name__ == "__main__":
    main()
