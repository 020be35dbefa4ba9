"""What limits the learned controllers on long rows (docs/reproduction.md#the-beyond-preset).

"experts": the omniscient and the hand-written controllers on rows of N robots (gap 5-24) for 200
steps: the median final distance after 40, 100 and 200 steps (distribute), and the fraction of
wrong colours (colour). The omniscient controller sees every goal, so its distance tells how far
the physics lets a row get in the time; the hand-written one, which reads only local sensing and
messages, how far local information gets.

"lightcone" (distribute only) is the omniscient controller held still until the information of
both ends can have reached the robot, one hop per step as the messages travel: robot i of N moves
from step max(i, N - 1 - i) on. No controller that learns its goal from messages can do better
than one that knows it as soon as it could, so what this one misses after 40 steps is missing
information, not a weak network (a learned one could still guess early, from local gaps).

"model": one trained model (a `model.pt`) on the same rows, with the same figures.

    python studies/beyond_limits.py experts --n 50 --runs 20
    python studies/beyond_limits.py model runs/x/model.pt --n 50 --runs 20
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from imitation.evaluation import Controller, closed_loop, make_controller, run_distance, wrong_colours
from imitation.experiments.grid import VARIABLE_GAP
from imitation.experts import omniscient_distribute
from imitation.files import write_atomic
from imitation.models import load_model
from imitation.seeds import evaluation
from thymio_swarm_env.tasks.rows import RowSpec

STEPS = (40, 100, 200)
#: Where the results files go by default (not tracked).
RESULTS = Path(__file__).resolve().parent / "results"


class _LightCone(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.expert = omniscient_distribute().module

    def forward(self, position, angle, goal, inner, index, n_robots, step):
        speed, message = self.expert(position, angle, goal, inner)
        far = torch.maximum(index, n_robots[:, None] - 1 - index)
        return speed * (step[:, None] >= far), message


def lightcone() -> Controller:
    """The omniscient controller, each robot moving only once both ends' information can have reached it."""
    keys = ["position", "angle", "goal", "inner", "index", "n_robots", "step"]
    return Controller("lightcone", TensorDictModule(_LightCone(), in_keys=keys, out_keys=["speed", "message"]))


def figures(ctrl, task: str, n: int, runs: int, seed: int) -> dict[int, float]:
    """Median final distance (cm) or mean fraction of wrong colours after each of STEPS."""
    td = closed_loop(ctrl, task, RowSpec(n, VARIABLE_GAP), runs, seed, max_steps=max(STEPS))
    if task == "distribute":
        d = run_distance(td)
        return {s: float(np.median(d[:, s])) for s in STEPS}
    wrong = wrong_colours(td) / (n - 2)
    # wrong_colours has one column per step with an action: column s - 1 is the colour shown at step s.
    return {s: float(wrong[:, s - 1].mean()) for s in STEPS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("experts", "model"))
    parser.add_argument("model", nargs="?", default=None)
    parser.add_argument("--n", type=int, nargs="+", default=[50])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=evaluation(0), help="the rows' seed (default: seed 0's evaluation rows)")
    parser.add_argument("--name", default=None)
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the results file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    t0, load = time.perf_counter(), os.getloadavg()
    out: dict = {"steps": list(STEPS), "runs": args.runs, "seed": args.seed, "load": load}
    if args.what == "experts":
        for task in ("distribute", "colour"):
            for name in ("omniscient", "manual", "lightcone") if task == "distribute" else ("omniscient", "manual"):
                for n in args.n:
                    ctrl = lightcone() if name == "lightcone" else make_controller(name, task)
                    f = figures(ctrl, task, n, args.runs, args.seed)
                    out[f"{task}/{name}/n{n}"] = f
                    print(task, name, f"N={n}", {s: round(v, 4) for s, v in f.items()}, flush=True)
    else:
        model = load_model(args.model)
        task = "colour" if model.kind == "colour" else "distribute"
        for n in args.n:
            f = figures(make_controller(model.kind, task, model=model), task, n, args.runs, args.seed)
            out[f"{task}/{args.model}/n{n}"] = f
            print(task, args.model, f"N={n}", {s: round(v, 4) for s, v in f.items()}, flush=True)
    out["seconds"] = time.perf_counter() - t0
    print(f"{out['seconds']:.0f} s, load {load[0]:.1f}")
    args.results.mkdir(parents=True, exist_ok=True)
    print(write_atomic(args.results / f"{args.name or f'beyond_limits_{args.what}'}.json", json.dumps(out, indent=2)))


if __name__ == "__main__":
    main()
