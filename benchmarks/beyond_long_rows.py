"""Does a network trained on long rows scale? One scaling experiment (d18, c18 or v9) trained on
rows of N robots drawn from --n-range (gap 5-24) instead of its grid cell's N 5-10, for --steps
demonstration steps, then run closed loop on rows of each --eval-n (and on the grid cell's own
rows) for 200 steps: median final distance (cm) or mean fraction of wrong colours after 40, 100
and 200 steps, on the evaluation rows of the seed (seed + 10000, never trained on).

    PYTHONPATH=$PWD python benchmarks/beyond_long_rows.py v9 --n-range 5 50 --eval-n 10 20 50
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import torch
from beyond_limits import STEPS
from results_file import write_results

from imitation.collect import collect
from imitation.dataset import load_dataset
from imitation.evaluation import closed_loop, make_controller, run_distance, wrong_colours
from imitation.experiments.grid import EXPERIMENTS, PRESETS, VARIABLE_GAP, dataset_config, evaluation_seed
from imitation.features import LINKS
from imitation.models import load_model
from imitation.training import TrainConfig, train
from thymio_swarm_env.tasks.rows import RowSpec


def evaluate(model: torch.nn.Module, task: str, rows: RowSpec, runs: int, seed: int) -> dict[int, float]:
    """The figure after each of STEPS on `runs` rows of `rows`."""
    ctrl = make_controller(model.kind, task, model=model)
    td = closed_loop(ctrl, task, rows, runs, seed, max_steps=max(STEPS))
    if task == "distribute":
        d = run_distance(td)
        return {s: float(np.median(d[:, s])) for s in STEPS}
    wrong = wrong_colours(td) / td["inner"][:, 0].sum(-1).numpy()[:, None]
    return {s: float(wrong[:, s - 1].mean()) for s in STEPS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("experiment", choices=("d18", "c18", "v9"))
    parser.add_argument("--n-range", type=int, nargs=2, default=[5, 50])
    parser.add_argument("--steps", type=int, default=40, help="demonstration steps per run")
    parser.add_argument("--runs", type=int, default=1000, help="demonstration runs")
    parser.add_argument("--preset", default="fast", help="the grid preset whose training settings are used")
    parser.add_argument("--hidden", type=int, default=None, help="hidden width (default the thesis's 10)")
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--init", default=None, help="a model.pt whose weights start the training (a curriculum)")
    parser.add_argument("--links", choices=LINKS, default=None, help="how training passes messages (default the preset's)")
    parser.add_argument("--end-message", type=int, default=None, help="the ends' payload (default the preset's)")
    parser.add_argument("--eval-n", type=int, nargs="+", default=[50])
    parser.add_argument("--eval-runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--root", type=Path, default=Path("runs/beyond_long_rows"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    exp, preset = EXPERIMENTS[args.experiment], PRESETS[args.preset]
    t0, load = time.perf_counter(), os.getloadavg()
    rows = RowSpec(tuple(args.n_range), VARIABLE_GAP)
    config = dataclasses.replace(dataset_config(exp, preset, args.seed), rows=rows, runs=args.runs, max_steps=args.steps)
    ds = load_dataset(collect(config, args.root / "datasets", progress=False, workers=1))
    t_collect = time.perf_counter() - t0
    extra = ({} if args.hidden is None else {"hidden": args.hidden}) | ({} if args.init is None else {"init": args.init})
    tc = TrainConfig.preset(preset.train, exp.model, exp.input, seed=args.seed, epochs=args.epochs, links=args.links,
                            end_message=args.end_message, **extra)  # fmt: skip
    links = ("" if tc.links == "chain" else f"_{tc.links}") + (f"_end{tc.end_message}" if tc.end_message else "")
    tag = f"{args.experiment}_n{args.n_range[0]}-{args.n_range[1]}_steps{args.steps}_runs{args.runs}_h{tc_hidden(tc)}_e{tc.epochs}{'_init' if args.init else ''}{links}_seed{args.seed}"
    result = train(ds, tc, args.root / tag, resume=(args.root / tag / "checkpoint.pt").is_file(), progress=False)
    t_train = time.perf_counter() - t0 - t_collect
    model = load_model(result.model_path)
    seed = evaluation_seed(args.seed)
    out: dict = {"experiment": args.experiment, "train_rows": rows.label(), "demo_steps": args.steps,
                 "runs": args.runs, "train": dataclasses.asdict(tc), "best_val_loss": result.best_val_loss,
                 "steps": list(STEPS), "eval_runs": args.eval_runs, "load": load}  # fmt: skip
    out[f"grid rows {exp.rows.label()}"] = evaluate(model, exp.task, exp.rows, args.eval_runs, seed)
    for n in args.eval_n:
        out[f"N={n}"] = evaluate(model, exp.task, RowSpec(n, VARIABLE_GAP), args.eval_runs, seed)
    out.update(collect_seconds=t_collect, train_seconds=t_train, seconds=time.perf_counter() - t0)
    for k, v in out.items():
        if isinstance(v, dict) and all(isinstance(s, int) for s in v):
            print(tag, k, {s: round(x, 4) for s, x in v.items()}, flush=True)
    print(f"{tag}: collect {t_collect:.0f} s, train {t_train:.0f} s, all {out['seconds']:.0f} s, load {load[0]:.1f}")
    write_results(out, name=f"beyond_long_rows_{tag}")


def tc_hidden(tc: TrainConfig) -> int:
    """The hidden width of `tc`."""
    return tc.hidden


if __name__ == "__main__":
    main()
