"""The 2-D imitation figures: per task, the communication network and its no-communication twin
trained by behavioural cloning on the omniscient expert's demonstrations, against the expert and
the task's hand-written controllers, all scored by `imitation.arena_evaluation.evaluate`.

    python benchmarks/arena_imitation.py [--tasks majority majority_moving hops spread] [--seed 0]
        [--runs N] [--eval-runs 64] [--dagger-rounds K] [--root runs/arena_imitation]

Per task: demonstrations of `seeds.demonstrations(seed)` (`--runs`, or the task's default
`DEMONSTRATIONS`), the two networks with `ARENA_TRAINING[task]` (their CPU time, the training's
speed in robot-steps per CPU second), and every controller on the `seeds.evaluation(seed)` rows
(never used to choose anything), at the task's default layout. With `--dagger-rounds K` the
networks are trained by DAgger (`imitation.arena_dagger`, best round on
`seeds.dagger_validation(seed)` rows). Results go to benchmarks/results/arena_imitation.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch
from results_file import RESULTS_DIR, write_results

import thymio_swarm_env
from imitation import seeds
from imitation.arena_dagger import arena_dagger
from imitation.arena_evaluation import HEADLINE, controller, evaluate
from imitation.arena_models import load_arena_policy
from imitation.arena_training import ARENA_TRAINING, train_arena, twin
from imitation.collect import collect
from imitation.dagger import DaggerConfig
from imitation.dataset import DatasetConfig, load_dataset

#: Demonstration runs per task (chosen on the val split and DAgger's validation rows).
DEMONSTRATIONS = {"majority": 1000, "majority_moving": 600, "hops": 600, "spread": 300}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(DEMONSTRATIONS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--runs", type=int, default=None, help="demonstration runs (default: DEMONSTRATIONS[task])")
    parser.add_argument("--eval-runs", type=int, default=64)
    parser.add_argument("--dagger-rounds", type=int, default=0)
    parser.add_argument("--root", type=Path, default=Path("runs/arena_imitation"))
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "arena_imitation.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {}
    for task in args.tasks:
        runs = args.runs or DEMONSTRATIONS[task]
        t0 = time.process_time()
        ds = load_dataset(collect(DatasetConfig(task, runs=runs, seed=seeds.demonstrations(args.seed), batch_rows=50),
                                  args.root / "datasets", progress=False, workers=1))  # fmt: skip
        row = {"demonstrations": runs, "collect_cpu_s": time.process_time() - t0, "networks": {}, "controllers": {}}
        score, _ = HEADLINE[task]
        steps = ds.config.max_steps
        robot_steps = len(ds.meta["split"]["train"]) * steps * ds.meta["shape"][2]
        for config in (dataclasses.replace(ARENA_TRAINING[task], seed=args.seed), twin(dataclasses.replace(ARENA_TRAINING[task], seed=args.seed))):
            out = args.root / f"seed-{args.seed}" / task / (config.kind + (f"_dagger{args.dagger_rounds}" if args.dagger_rounds else ""))
            t0 = time.process_time()
            if args.dagger_rounds:
                plan = DaggerConfig(args.dagger_rounds, runs=max(3, runs // 4), batch_rows=50, select="best", validation_runs=64)
                result = arena_dagger(ds, config, plan, out, progress=False).result
            else:
                result = train_arena(ds, config, out, progress=False)
            cpu = time.process_time() - t0
            episodes = evaluate(task, load_arena_policy(result.model_path), runs=args.eval_runs, seed=seeds.evaluation(args.seed))
            per_epoch = sum(h["seconds"] for h in result.history) / len(result.history)
            row["networks"][config.kind] = {"config": config.to_json(), "train_cpu_s": cpu, "epoch_cpu_s": per_epoch,
                                            "robot_steps_per_cpu_s": robot_steps / per_epoch, "best_epoch": result.best_epoch,
                                            "best_val_loss": result.best_val_loss, "scores": episodes.summary()}  # fmt: skip
            print(f"{task:16s} {config.kind:13s} {score} {episodes.summary()[score]:.4g}  (train {cpu:.0f} s CPU, "
                  f"{per_epoch:.2f} s/epoch, {robot_steps / per_epoch:.0f} robot-steps/s)", flush=True)
        for name in thymio_swarm_env.TASKS[task].controllers:
            summary = evaluate(task, controller(name), runs=args.eval_runs, seed=seeds.evaluation(args.seed)).summary()
            row["controllers"][name] = summary
            print(f"{task:16s} {name:13s} {score} {summary[score]:.4g}", flush=True)
        results[task] = row
        write_results({"seed": args.seed, "eval_runs": args.eval_runs, "dagger_rounds": args.dagger_rounds,
                       "version": thymio_swarm_env.__version__, "results": results}, args.out)  # fmt: skip


if __name__ == "__main__":
    main()
