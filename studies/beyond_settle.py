"""Where the distribute networks stop on their own rows, and why that is short of the goal
(docs/reproduction.md#what-limits-the-learned-controllers-measurements).

Each controller (trained `model.pt` files, and the hand-written one) runs 200 steps on rows of
c18's setting (N 5-10, gap 5-24, or `--n` robots), by default the held-out rows of seed 0 (seed
10100, `imitation.seeds.held_out`, which no report of seeds 0 ... 99 runs). Printed per controller:

* the median final distance after 10 ... 200 steps (median over runs of each run's median agent);
* the median |speed| of the agents after 40 and 100 steps, and the correlation of each agent's
  speed with its speed one step later over steps 100 ... 199: a row that has stopped, one that
  still moves, or one whose robots reverse at every step (near -1);
* after 40 steps, the median |imbalance| of the agents, imbalance = front gap - back gap (centre
  to centre): what a robot can see of its own error; and their median |offset| x - goal.

Why the imbalance: the goals space the row equally between its ends, so their second difference
is zero and an agent's imbalance is exactly the second difference of the offsets x - goal,
whose ends are 0. The offsets are the discrete Poisson integral of the imbalances,
offset = L⁻¹ imbalance with L the (N - 2) x (N - 2) second-difference matrix: an error that a
robot cannot see locally is the sum of its neighbours' small ones. The script checks that
identity on the rows it ran, and prints the gain of that integral for independent imbalances,
median |offset| / median |imbalance|, per N: how well the robots must balance their gaps to end
within a given distance.

    python studies/beyond_settle.py runs/beyond/experiments/c18/model/round_5/model/model.pt
    python studies/beyond_settle.py <model.pt> --n 50 --runs 100
    python studies/beyond_settle.py <model.pt> --speed-scale 0.5 1 2

`--speed-scale` multiplies a network's speed output (its last layer's speed row) by each factor:
the loop gain changed and nothing else, to tell a row held back by its gain (too high: it
overshoots; too low: it creeps) from one held back by where the network's speed crosses zero.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from imitation.evaluation import closed_loop, make_controller, run_distance
from imitation.experiments.grid import EXPERIMENTS, VARIABLE_GAP
from imitation.files import write_atomic
from imitation.models import load_model
from imitation.seeds import held_out
from thymio_swarm_env.tasks.rows import RowSpec

STEPS = (10, 20, 30, 40, 60, 100, 200)
#: Where the results files go by default (not tracked).
RESULTS = Path(__file__).resolve().parent / "results"
#: The step of the episodes the grid scores, at which the imbalances and offsets are read.
EPISODE = 40
#: From this step on the rows have had time to settle: speeds and their step-to-step correlation.
LATE = 100


def second_difference(n_agents: int) -> np.ndarray:
    """L, (n, n): (L o)_i = o_(i+1) - 2 o_i + o_(i-1), with the ends' offsets 0."""
    return np.diag(-2.0 * np.ones(n_agents)) + np.diag(np.ones(n_agents - 1), 1) + np.diag(np.ones(n_agents - 1), -1)


def poisson_gain(n_robots: int, samples: int = 20_000, seed: int = 0) -> float:
    """median |offset| / median |imbalance| for independent normal imbalances of the N - 2 agents."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((samples, n_robots - 2))
    offsets = np.linalg.solve(second_difference(n_robots - 2), e.T).T
    return float(np.median(np.abs(offsets)) / np.median(np.abs(e)))


def scaled(path: Path, factor: float) -> torch.nn.Module:
    """The network at `path` with its speed output multiplied by `factor`."""
    model = load_model(path)
    last = model.net[-1]
    with torch.no_grad():
        last.weight[0] *= factor
        last.bias[0] *= factor
    return model


def settle(ctrl, rows: RowSpec, runs: int, seed: int) -> dict:
    """The figures of one controller on `runs` rows seeded `seed` (see the module docstring)."""
    td = closed_loop(ctrl, "distribute", rows, runs, seed, max_steps=max(STEPS))
    d = run_distance(td)
    inner = td["inner"].numpy()
    speed_signed = td["speed"].numpy().astype(float)
    speed = np.abs(speed_signed)
    x = td["position"][..., 0].numpy().astype(float)
    goal = td["goal"].numpy().astype(float)
    # The last state has no action (speed 0), so the pairs end one step before it.
    moving = inner[:, LATE:-2]
    now, later = speed_signed[:, LATE:-2][moving], speed_signed[:, LATE + 1 : -1][moving]
    t = EPISODE
    imbalance, offset, worst_identity = [], [], 0.0
    for r in range(runs):
        agents = np.where(inner[r, t])[0]
        xs = x[r, t, agents[0] - 1 : agents[-1] + 2]
        e = xs[2:] - 2 * xs[1:-1] + xs[:-2]
        offsets = np.linalg.solve(second_difference(len(agents)), e)
        worst_identity = max(worst_identity, float(np.abs(offsets - (x[r, t, agents] - goal[r, t, agents])).max()))
        imbalance.extend(e)
        offset.extend(offsets)
    return {
        "final_distance_median": {s: float(np.median(d[:, s])) for s in STEPS},
        "speed_median": {s: float(np.median(speed[:, s][inner[:, s]])) for s in (EPISODE, LATE)},
        "speed_lag1_correlation": float(np.corrcoef(now, later)[0, 1]),
        "imbalance_median_40": float(np.median(np.abs(imbalance))),
        "offset_median_40": float(np.median(np.abs(offset))),
        "poisson_identity_max_error_cm": worst_identity,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="*", type=Path, help="trained distribute networks (model.pt)")
    parser.add_argument("--n", type=int, default=None, help="rows of N robots, gap 5-24 (default: c18's N 5-10)")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0, help="rows of imitation.seeds.held_out(seed)")
    parser.add_argument("--speed-scale", type=float, nargs="+", default=[1.0], help="factors on the networks' speed")
    parser.add_argument("--name", default=None, help="results file name (default: beyond_settle_seed<seed>[_n<n>])")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the results file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    t0, load = time.perf_counter(), os.getloadavg()
    rows_seed = held_out(args.seed)
    rows = EXPERIMENTS["c18"].rows if args.n is None else RowSpec(args.n, VARIABLE_GAP)
    out: dict = {"n": args.n, "runs": args.runs, "rows_seed": rows_seed, "load": load, "controllers": {}}
    n_range = range(5, 11) if args.n is None else [args.n]
    out["poisson_gain"] = {n: poisson_gain(n) for n in n_range}
    print("median |offset| / median |imbalance| for independent imbalances:",
          {n: round(g, 2) for n, g in out["poisson_gain"].items()})  # fmt: skip
    controllers = {"manual": make_controller("manual", "distribute")}
    for path in args.models:
        for factor in args.speed_scale:
            model = scaled(path, factor)
            label = str(path) if factor == 1.0 else f"{path} x {factor:g}"
            controllers[label] = make_controller(model.kind, "distribute", model=model)
    for label, ctrl in controllers.items():
        f = settle(ctrl, rows, args.runs, rows_seed)
        out["controllers"][label] = f
        print(label)
        print("  final distance:", {s: round(v, 2) for s, v in f["final_distance_median"].items()}, "cm")
        print("  median |speed|:", {s: round(v, 2) for s, v in f["speed_median"].items()}, "cm/s,",
              f"step-to-step correlation {f['speed_lag1_correlation']:+.2f};",
              f"after 40 steps median |imbalance| {f['imbalance_median_40']:.3f} cm, |offset| {f['offset_median_40']:.3f} cm",
              f"(identity holds to {f['poisson_identity_max_error_cm']:.1e} cm)", flush=True)  # fmt: skip
    out["seconds"] = time.perf_counter() - t0
    print(f"{out['seconds']:.0f} s, load {load[0]:.1f}")
    name = args.name or f"beyond_settle_seed{args.seed}" + ("" if args.n is None else f"_n{args.n}")
    args.results.mkdir(parents=True, exist_ok=True)
    print(write_atomic(args.results / f"{name}.json", json.dumps(out, indent=2)))


if __name__ == "__main__":
    main()
