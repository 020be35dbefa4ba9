"""Which robots of a colour row can know their half at all (docs/reproduction.md#what-the-colour-networks-get-wrong).

A robot hears its neighbour only up to a free gap of 47.75 cm, and not at all when it almost
touches the robot in front (the blind spot of docs/robot-model.md#communication). Rows of gap 5-24
have such gaps, so some robots' chain of messages to one end (or both) is cut. A controller that
knows N (the counting protocol) still finds its index from the other end; one that does not (the
colour networks, which read only messages) may not be able to tell its half.

This script probes every row's links (every robot sends 1 for 5 steps: a robot hears behind or in
front when its communication intensities, read as training reads them (`imitation.features.heard`),
show that side at every step after the first) and sorts the inner robots
by what can reach them: both ends, one end, neither. What a robot's messages can tell it is its
hop count to each end it hears, or to the cut, beyond which at least one more robot stands. For a
controller that knows only that N is uniform in `--n-range`, a robot whose information allows both
colours is right at best with the larger share of the (index, N) it allows: the sum of the smaller
shares is the number of wrong robots to expect of the best such controller, whatever it learnt.
Then it runs the hand-written counting protocol and each model given (a colour network's
`model.pt`) on the same rows and counts their wrong robots at the end by reach, and those in rows
where every link is heard. With two models or more it also counts the inner robots on which the
first two show different colours at the end, and those both get wrong: whether they share their
errors.

    python studies/colour_reach.py runs/beyond/experiments/v9/model/model.pt --seed 0
    python studies/colour_reach.py runs/beyond/experiments/v9/model_long/model.pt \\
        --n 50 --n-range 5 50 --runs 100 --seed 0
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np
import torch

from imitation.evaluation import closed_loop, make_controller
from imitation.experiments.grid import EXPERIMENTS, VARIABLE_GAP
from imitation.features import heard
from imitation.files import write_atomic
from imitation.models import load_model
from imitation.rollouts import make_env
from imitation.seeds import evaluation
from thymio_swarm_env.tasks.rows import RowSpec

PROBE_STEPS = 5
#: Where the results files go by default (not tracked).
RESULTS = Path(__file__).resolve().parent / "results"


def links(rows: RowSpec, runs: int, seed: int) -> np.ndarray:
    """(runs, agents, 2) whether each inner robot hears the robot behind and the robot in front."""
    env = make_env("colour", rows, runs, seed, end_payload=1)
    td = env.reset()
    agents = td["thymio", "observation", "messages"].shape[1]
    received = []
    for _ in range(PROBE_STEPS):
        td["thymio", "action", "colour"] = torch.zeros(runs, agents, dtype=torch.int64)
        td["thymio", "action", "message"] = torch.ones(runs, agents, dtype=torch.int64)
        td = env.step(td)
        received.append(heard(td["next", "thymio", "observation", "prox_comm"]).numpy() > 0)
        td = env.step_mdp(td)
    # The first observation holds what was sent before anyone chose a message.
    return np.stack(received[1:]).all(0)


def information(hear: np.ndarray, n: int, i: int) -> tuple[tuple, tuple]:
    """What robot i of a row of n can learn without knowing n: ("index", i) if the chain behind it
    reaches the back end, else ("index at least", hops to the cut + 1); the same for its distance
    to the front end. `hear` is the row's (agents, 2) links."""
    k = i
    while k >= 1 and hear[k - 1, 0]:
        k -= 1
    back = ("index", i) if k == 0 else ("index at least", i - k + 1)
    k = i
    while k <= n - 2 and hear[k - 1, 1]:
        k += 1
    front = ("to the front", n - 1 - i) if k == n - 1 else ("to the front at least", k - i + 1)
    return back, front


def p_blue(back: tuple, front: tuple, n_range: tuple[int, int]) -> float:
    """The fraction of the (index, N) that the information allows, N uniform in `n_range`, in which
    the robot's goal is blue (index < ceil(N / 2), i.e. N > 2 index)."""
    blue = allowed = 0
    for n in range(n_range[0], n_range[1] + 1):
        for index in range(1, n - 1):
            to_front = n - 1 - index
            if (back[0] == "index" and index != back[1]) or index < back[1]:
                continue
            if (front[0] == "to the front" and to_front != front[1]) or to_front < front[1]:
                continue
            allowed += 1
            blue += n > 2 * index
    return blue / allowed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="*", help="colour networks' model.pt files")
    parser.add_argument("--experiment", default="v9", choices=[n for n, e in EXPERIMENTS.items() if e.task == "colour"])
    parser.add_argument("--n", type=int, default=None, help="rows of this N (gap 5-24), as the scaling study, instead of the experiment's")
    parser.add_argument("--n-range", type=int, nargs=2, default=None, help="the N a controller may assume (default: the rows')")
    parser.add_argument("--seed", type=int, default=0, help="the grid's seed: its evaluation rows (imitation.seeds.evaluation)")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--name", default=None)
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the results file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows = RowSpec(args.n, VARIABLE_GAP) if args.n else EXPERIMENTS[args.experiment].rows
    n_range = tuple(args.n_range) if args.n_range else (rows.n_min, rows.n_max)
    seed = evaluation(args.seed)
    hear = links(rows, args.runs, seed)
    runs = {"manual": closed_loop(make_controller("manual", "colour"), "colour", rows, args.runs, seed)}
    for path in args.models:
        model = load_model(path, kind="colour")
        runs[path] = closed_loop(make_controller("colour", "colour", model=model), "colour", rows, args.runs, seed)
    first = runs["manual"]
    n_robots = first["n_robots"][:, 0].numpy()
    goal = first["goal_colour"][:, -2].numpy()
    reach_of, expected, undecided = {}, 0.0, 0
    for r in range(args.runs):
        n = int(n_robots[r])
        for i in range(1, n - 1):
            back, front = information(hear[r], n, i)
            reach = ("back" if back[0] == "index" else "-") + " / " + ("front" if front[0] == "to the front" else "-")
            reach_of[r, i] = reach
            p = p_blue(back, front, n_range)
            undecided += 0 < p < 1
            expected += min(p, 1 - p)
    robots = collections.Counter(reach_of.values())
    total = len(reach_of)
    out: dict = {"rows": rows.label(), "n_range": list(n_range), "seed": seed, "runs": args.runs,
                 "inner_robots": total, "robots_by_reach": dict(robots),
                 "undecidable_without_n": undecided, "expected_wrong_without_n": expected, "controllers": {}}  # fmt: skip
    print(f"{rows.label()}, {args.runs} rows of seed {seed}: {total} inner robots; by what reaches them "
          f"(back end / front end): {dict(robots)}")  # fmt: skip
    print(f"knowing only that N is uniform in {n_range[0]} ... {n_range[1]}: {undecided} robots cannot tell "
          f"their half; the best guess gets {expected:.1f} ({expected / total:.1%}) wrong")  # fmt: skip
    whole = {r for r in range(args.runs) if hear[r, : int(n_robots[r]) - 2].all()}
    in_whole = sum(1 for (r, _) in reach_of if r in whole)
    out["rows_all_heard"], out["inner_robots_in_them"] = len(whole), in_whole
    print(f"{len(whole)} rows ({in_whole} inner robots) hear every link")
    for name, td in runs.items():
        wrong = (td["colour"][:, -2].numpy() != goal)
        by_reach = collections.Counter(reach_of[r, i] for (r, i) in reach_of if wrong[r, i])
        count = sum(by_reach.values())
        whole_wrong = sum(1 for (r, i) in reach_of if wrong[r, i] and r in whole)
        out["controllers"][name] = {"wrong": count, "wrong_by_reach": dict(by_reach), "wrong_in_rows_all_heard": whole_wrong}
        print(f"{name}: {count} ({count / total:.1%}) wrong at the end; by reach {dict(by_reach)}; "
              f"{whole_wrong} in the rows that hear every link")  # fmt: skip
    if len(args.models) > 1:
        a, b = (runs[path]["colour"][:, -2].numpy() for path in args.models[:2])
        out["models_differ_on"] = sum(1 for (r, i) in reach_of if a[r, i] != b[r, i])
        out["wrong_by_both"] = sum(1 for (r, i) in reach_of if a[r, i] != goal[r, i] and b[r, i] != goal[r, i])
        print(f"the first two models' colours differ on {out['models_differ_on']} inner robots; "
              f"both are wrong on {out['wrong_by_both']}")  # fmt: skip
    out["seconds"] = time.perf_counter() - t0
    args.results.mkdir(parents=True, exist_ok=True)
    name = args.name or f"colour_reach_{args.n or args.experiment}_seed{args.seed}"
    print(write_atomic(args.results / f"{name}.json", json.dumps(out, indent=2)))


if __name__ == "__main__":
    main()
