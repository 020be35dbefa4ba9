"""MAPPO on the 2-D tasks at a budget: its headline score against the task's expert and hand-written
controller, and its CPU time (`imitation.experiments.arena_mappo`, the 2-D grid's MAPPO run).

For each task at its default layout and reproduction seed `--seed`, MAPPO trains for `--iterations`
iterations of the default `Budget` (64 arenas x 40 steps), keeps its best weights on the validation
arenas, and is scored with `arena_evaluation.evaluate` on `--eval-runs` arenas of
`seeds.evaluation(seed)`, beside the task's omniscient expert and its hand-written protocol on the same
arenas. One process, one thread (as a grid worker runs); training CPU seconds exclude validation.

    python benchmarks/arena_mappo.py --iterations 200
    python benchmarks/arena_mappo.py --iterations 600 --tasks hops

Prints a table and writes ``benchmarks/results/arena_mappo_<iterations>.json`` (the runs' folders go
to ``--out``, and a finished run there is reused).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from results_file import write_results

from imitation import seeds
from imitation.arena_evaluation import HEADLINE, controller, evaluate, headline
from imitation.experiments.arena_mappo import run_arena_mappo
from imitation.mappo import ARENA_TASKS, Budget

#: Each task's hand-written protocol (its table's decentralised controller).
PROTOCOL = {"spread": "repel", "majority": "gossip", "majority_moving": "gossip", "hops": "relay"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--tasks", nargs="+", default=list(ARENA_TASKS), choices=ARENA_TASKS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-runs", type=int, default=100)
    parser.add_argument("--out", default="outputs/arena_mappo")
    args = parser.parse_args()
    torch.set_num_threads(1)
    budget = Budget(iterations=args.iterations)
    rows = []
    for task in args.tasks:
        out = Path(args.out) / f"{task}-it{args.iterations}-seed{args.seed}"
        r = run_arena_mappo(task, budget, args.seed, out, eval_runs=args.eval_runs, progress=True)
        scores = {"mappo": r["evaluation"]["train"]["headline"]}
        for name in ("omniscient", PROTOCOL[task]):
            t = time.process_time()
            scores[name] = headline(task, evaluate(task, controller(name), runs=args.eval_runs, seed=seeds.evaluation(args.seed)))
            print(f"{task}: {name} evaluated in {time.process_time() - t:.1f} CPU s", flush=True)
        rows.append({"task": task, "score": HEADLINE[task][0], "higher_is_better": HEADLINE[task][1], "frames": r["frames"],
                     "train_cpu_seconds": r["train_cpu_seconds"], "cpu_seconds": r["cpu_seconds"], "seconds": r["seconds"],
                     "best_validation": r["best_validation"], "scores": scores,
                     "curve": [(p["iteration"], p["validation"]) for p in r["curve"] if "validation" in p]})  # fmt: skip
    print(f"\nMAPPO, {args.iterations} iterations of 2,560 arena-steps, seed {args.seed}, {args.eval_runs} evaluation arenas")
    print("| task | score | MAPPO | omniscient | protocol | training CPU s | run CPU s (with validation, evaluation) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for row in rows:
        s = row["scores"]
        protocol = PROTOCOL[row["task"]]
        print(f"| {row['task']} | {row['score']} | {s['mappo']:.3f} | {s['omniscient']:.3f} | {s[protocol]:.3f} ({protocol}) "
              f"| {row['train_cpu_seconds']:.0f} | {row['cpu_seconds']:.0f} |")  # fmt: skip
    path = write_results({"iterations": args.iterations, "seed": args.seed, "eval_runs": args.eval_runs, "rows": rows},
                         name=f"arena_mappo_{args.iterations}")  # fmt: skip
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
