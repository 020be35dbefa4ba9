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
`seeds.dagger_validation(seed)` rows; each round adds a quarter of the demonstrations' runs and
trains on from the last round for a third of the epochs). A network already trained under the root is reused (its
training resumes from its checkpoint). Each score has its 95 % interval over the episodes, and the
paired differences (same rows) of the communication network against its twin and the expert.
Results go to benchmarks/results/arena_imitation.json.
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
from imitation.experiments.stats import beats, t_interval

#: Demonstration runs per task (chosen on the val split and DAgger's validation rows).
DEMONSTRATIONS = {"majority": 1000, "majority_moving": 600, "hops": 600, "spread": 300}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(DEMONSTRATIONS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--runs", type=int, default=None, help="demonstration runs (default: DEMONSTRATIONS[task])")
    parser.add_argument("--eval-runs", type=int, default=64)
    parser.add_argument("--dagger-rounds", type=int, default=0)
    parser.add_argument("--networks", nargs="+", choices=("arena-comm", "arena-silent"), default=["arena-comm", "arena-silent"])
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
        score, higher = HEADLINE[task]
        per_episode = {}
        steps = ds.config.max_steps
        robot_steps = len(ds.meta["split"]["train"]) * steps * ds.meta["shape"][2]
        chosen = dataclasses.replace(ARENA_TRAINING[task], seed=args.seed)
        for config in (c for c in (chosen, twin(chosen)) if c.kind in args.networks):
            out = args.root / f"seed-{args.seed}" / task / (config.kind + (f"_dagger{args.dagger_rounds}" if args.dagger_rounds else ""))
            t0 = time.process_time()
            if args.dagger_rounds:
                # Each round adds a quarter of the demonstrations' runs and trains on from the last
                # round's weights for a third of the epochs.
                plan = DaggerConfig(args.dagger_rounds, runs=max(3, runs // 4), batch_rows=50, select="best", validation_runs=64,
                                    warm_start=True, round_epochs=max(1, config.epochs // 3))  # fmt: skip
                result = arena_dagger(ds, config, plan, out, progress=False).result
            else:
                result = train_arena(ds, config, out, resume=(out / "checkpoint.pt").is_file(), progress=False)
            cpu = time.process_time() - t0
            episodes = evaluate(task, load_arena_policy(result.model_path), runs=args.eval_runs, seed=seeds.evaluation(args.seed))
            per_epoch = sum(h["seconds"] for h in result.history) / len(result.history)
            per_episode[config.kind] = episodes.scores[score]
            row["networks"][config.kind] = {"config": config.to_json(), "train_cpu_s": cpu, "epoch_cpu_s": per_epoch,
                                            "robot_steps_per_cpu_s": robot_steps / per_epoch, "best_epoch": result.best_epoch,
                                            "best_val_loss": result.best_val_loss, "scores": episodes.summary(),
                                            "interval": t_interval(episodes.scores[score]).to_json()}  # fmt: skip
            print(f"{task:16s} {config.kind:13s} {_shown(score, episodes.scores[score])}  (train {cpu:.0f} s CPU, "
                  f"{per_epoch:.2f} s/epoch, {robot_steps / per_epoch:.0f} robot-steps/s)", flush=True)
        for name in thymio_swarm_env.TASKS[task].controllers:
            episodes = evaluate(task, controller(name), runs=args.eval_runs, seed=seeds.evaluation(args.seed))
            per_episode[name] = episodes.scores[score]
            row["controllers"][name] = {**episodes.summary(), "interval": t_interval(episodes.scores[score]).to_json()}
            print(f"{task:16s} {name:13s} {_shown(score, episodes.scores[score])}", flush=True)
        row["claims"] = {}
        for other in (o for o in ("arena-silent", "omniscient") if o in per_episode and "arena-comm" in per_episode):
            claim = beats(per_episode[other], per_episode["arena-comm"], higher_is_better=higher)
            row["claims"][f"arena-comm vs {other}"] = {"difference": claim.difference.to_json(), "verdict": claim.verdict}
            d = claim.difference
            print(f"{task:16s} arena-comm - {other}: {d.mean:+.4g} [{d.low:+.4g}, {d.high:+.4g}] ({claim.verdict})", flush=True)
        results[task] = row
        write_results({"seed": args.seed, "eval_runs": args.eval_runs, "dagger_rounds": args.dagger_rounds,
                       "version": thymio_swarm_env.__version__, "results": results}, args.out)  # fmt: skip


def _shown(score: str, values) -> str:
    i = t_interval(values)
    return f"{score} {i.mean:.4g} [{i.low:.4g}, {i.high:.4g}]"


if __name__ == "__main__":
    main()
