"""How often can the robots of a majority run know the majority at all (docs/majority.md#what-messages-can-tell)?

In task "majority" the robots stand still, every robot broadcasts at every step, and a robot hears
on each of its 7 receivers only the neighbour heard strongest there. Which robot hears which is
therefore the same for every controller: it depends on the start and the noise, never on what is
sent. A robot's colour at the end can depend on the opinion of robot j only if a chain of messages,
hop by hop, one hop a step, led from j to it within the episode: j is in its *reach*. The rest of
the swarm's opinions are hidden from it, whatever the messages say and however many bits they have.

For each evaluation run this script records who heard whom at every step (the 2-D record's
``message_sender``) and then computes, for every robot, its reach, and from it:

* **determined**: whether the opinions in its reach fix the majority whatever the hidden ones are;
* **bound**: the best chance any controller has to show the majority, given that reach: the
  opinions are drawn as the task draws them (a minority of k, k uniform in 0 ... ceil(N/2) - 1, of a
  colour drawn, in a random order), and the best a robot can do is show the likelier colour given
  the opinions it can know. A run is solved only if every robot is right, so no controller solves a
  run more often than its least-informed robot is right: the mean over runs of that minimum is an
  upper bound on the share of runs any controller (the networks, gossip, anything) solves, because
  the reach does not depend on the controller.
* **flooding**: the share of runs solved by an ideal protocol that floods every opinion with its
  sender's identity (unlimited message size) and shows the likelier colour: what an unlimited
  channel achieves on these very runs.

In "majority_moving" who hears whom depends on how the robots drive, so the same figures hold only
for controllers that drive as the expert does (the networks imitate its wheels); a controller that
drove to meet its neighbours could do better.

    python studies/majority_reach.py                                   # seed 0, the 2-D grid's rows
    python studies/majority_reach.py --tasks majority --runs 200 --seed 0

The rows are those every controller of the 2-D grid is scored on (`seeds.evaluation(seed)`, the
grid's layouts at N and 2 N, noise on, 200 runs as the `fast` preset). Writes
studies/results/majority_reach.json (`--results`, `--name`).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from imitation.arena_evaluation import controller, make_env
from imitation.experiments.grid import ARENA_EXPERIMENTS, ARENA_SETTINGS
from imitation.experiments.stats import t_interval
from imitation.files import write_atomic
from imitation.seeds import evaluation
from thymio_swarm_env import __version__

#: Where the results file goes (not tracked; docs/results/ keeps the copy the docs read).
RESULTS = Path(__file__).resolve().parent / "results"
#: Largest swarm whose opinion vectors are enumerated exactly (2^N of them).
MAX_N = 20


def reach_of_runs(task: str, setting: str, runs: int, seed: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Each run's reach matrix (N, N) (row i: the robots whose opinion can have reached robot i by
    the end), its opinions (N,) and its majority, on the evaluation rows of `seed`, with the
    expert's motion."""
    layout = ARENA_EXPERIMENTS[task].layouts()[setting]
    env = make_env(task, layout, runs, evaluation(seed))
    act = controller("omniscient")(env)
    core = env.core
    n = core.n
    reach = np.zeros((runs, core.n_max, core.n_max), dtype=bool)
    reach[:, np.arange(core.n_max), np.arange(core.n_max)] = True
    td = env.reset()
    rows = np.arange(runs)[:, None, None]
    with torch.no_grad():
        for _ in range(core.max_cycles):
            td = env.step(act(td))["next"]
            heard = np.zeros_like(reach)
            sender = core.message_sender  # (B, M, 7): the slot heard strongest at each receiver, -1 none
            receiver = np.broadcast_to(np.arange(core.n_max)[None, :, None], sender.shape)
            ok = sender >= 0
            heard[np.broadcast_to(rows, sender.shape)[ok], receiver[ok], sender[ok]] = True
            reach = reach | (heard.astype(np.int32) @ reach.astype(np.int32) > 0)
    opinions = core.opinion[..., 0].copy()
    majority = core.majority[:, 0].copy()
    return [reach[b, : n[b], : n[b]] for b in range(runs)], opinions, majority


def prior(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every opinion vector of n robots (2^n, n) with its probability under the task's draw and its majority (1 blue)."""
    if n > MAX_N:
        raise ValueError(f"n must be at most {MAX_N} to enumerate its opinions, got {n}")
    vectors = ((np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1).astype(np.int8)
    blue = vectors.sum(1)
    minority = np.minimum(blue, n - blue)
    choices = (n + 1) // 2
    weight = np.array([0.5 / choices / math.comb(n, int(k)) if k < choices else 0.0 for k in minority])
    weight[(blue == 0) | (blue == n)] = 0.5 / choices  # unanimity: either colour, as the minority of 0
    return vectors, weight, (2 * blue > n).astype(np.int8)


def best_chance(members: np.ndarray, vectors: np.ndarray, weight: np.ndarray, majority: np.ndarray) -> float:
    """The chance that a robot which knows exactly the opinions of `members` (bool (n,)) shows the
    majority, when it shows the likelier colour given them."""
    key = vectors[:, members].astype(np.int64) @ (1 << np.arange(int(members.sum()), dtype=np.int64))
    size = 1 << int(members.sum())
    blue = np.bincount(key, weights=weight * majority, minlength=size)
    red = np.bincount(key, weights=weight * (1 - majority), minlength=size)
    return float(np.maximum(blue, red).sum())


def likelier(members: np.ndarray, seen: np.ndarray, vectors: np.ndarray, weight: np.ndarray, majority: np.ndarray) -> int:
    """The likelier majority (1 blue) given the opinions `seen` of `members`."""
    match = np.all(vectors[:, members] == seen[members], axis=1)
    return int((weight * match * majority).sum() > (weight * match * (1 - majority)).sum())


def study(task: str, setting: str, runs: int, seed: int) -> dict:
    reach, opinions, majority = reach_of_runs(task, setting, runs, seed)
    n = reach[0].shape[0]
    vectors, weight, maj = prior(n)
    chance: dict[bytes, float] = {}
    bound, determined, flooding, everyone = [], [], [], []
    for b in tqdm(range(runs), desc=f"{task} {setting}", leave=False):
        r, o = reach[b], opinions[b, :n]
        chances = []
        for i in range(n):
            key = r[i].tobytes()
            if key not in chance:
                chance[key] = best_chance(r[i], vectors, weight, maj)
            chances.append(chance[key])
        bound.append(min(chances))
        blue, known = (r * o[None]).sum(1), r.sum(1)
        determined.append(float(np.all(np.abs(2 * blue - known) > n - known)))
        flooding.append(float(all(likelier(r[i], o, vectors, weight, maj) == majority[b] for i in range(n))))
        everyone.append(float(r.all()))

    def summary(values: list[float]) -> dict:
        interval = t_interval(values)
        return {"mean": interval.mean, "ci95": interval.half_width}

    return {
        "task": task, "setting": setting, "n_robots": n, "runs": runs,
        "every_robot_reaches_every_robot": summary(everyone),
        "majority_determined_for_every_robot": summary(determined),
        "flooding_solved": summary(flooding),
        "bound_on_solved": summary(bound),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["majority", "majority_moving"], choices=["majority", "majority_moving"])
    parser.add_argument("--settings", nargs="+", default=list(ARENA_SETTINGS), choices=list(ARENA_SETTINGS))
    parser.add_argument("--runs", type=int, default=200, help="evaluation runs per task and setting (default 200, the fast preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--name", default="majority_reach", help="the results file's name, without .json")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the results file")
    args = parser.parse_args()
    if args.runs < 1:
        parser.error(f"--runs must be at least 1, got {args.runs}")
    torch.set_num_threads(1)
    start = time.process_time()
    results = [study(task, setting, args.runs, args.seed) for task in args.tasks for setting in args.settings]
    print(f"{'task':16} {'N':>3}  {'reach all':>10} {'determined':>11} {'flooding':>10} {'bound':>10}")
    for r in results:
        cells = [r[k] for k in ("every_robot_reaches_every_robot", "majority_determined_for_every_robot", "flooding_solved", "bound_on_solved")]
        print(f"{r['task']:16} {r['n_robots']:>3}  " + " ".join(f"{c['mean']:>6.3f}±{c['ci95']:.3f}" for c in cells))
    record = {
        "seed": args.seed, "rows_seed": evaluation(args.seed), "noise": True,
        "package_version": __version__, "cpu_s": round(time.process_time() - start, 1),
        "results": results,
    }  # fmt: skip
    args.results.mkdir(parents=True, exist_ok=True)
    print("wrote", write_atomic(args.results / f"{args.name}.json", json.dumps(record, indent=2)))


if __name__ == "__main__":
    main()
