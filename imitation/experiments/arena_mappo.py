"""MAPPO on a 2-D task (`imitation.mappo`), trained and chosen as the row baselines are
(`imitation.experiments.rl_baseline`), for the 2-D grid.

For a task, a layout, a budget (`imitation.mappo.Budget`: a fixed number of env-steps, the row
baselines' rule) and a reproduction seed `seed`, `run_arena_mappo`

* trains for the budget on arenas of `seeds.rl_training(seed)`,
* keeps the weights that scored best (the task's headline score, `arena_evaluation.HEADLINE`) on
  `validation_runs` arenas of `seeds.rl_validation(seed)`, checked every `validate_every`
  iterations (the only choice made on data outside training),
* where asked (`eval_runs`), scores that policy with `arena_evaluation.evaluate` on the arenas of
  `seeds.evaluation(seed)`, at the training layout and any others (a larger N): the rows every
  controller of the 2-D grid is scored on.

Its outputs go to `out/`: `policy.pt` (`mappo.save_mappo`, with the layout and seed) and then
`results.json` (identity, seeds, curve, times, the policy's checksum, scores), each written
atomically, under the folder's lock. A results.json of the same identity whose policy is there,
unchanged, is reused; anything else (none, another budget, an interrupted run, a corrupt file) trains
again from the start.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from pathlib import Path

import torch

from thymio_swarm_env import __version__
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.layouts import ArenaSpec

from .. import seeds
from ..arena_evaluation import HEADLINE, evaluate, headline
from ..dagger import file_sha256
from ..files import locked, write_atomic
from ..mappo import ARENA_TASKS, Budget, make_mappo, make_training_env, mappo_policy, save_mappo, train_mappo

#: Results format of the 2-D MAPPO runs.
RESULTS_FORMAT = 1
#: The files a finished run leaves beside its results.json.
OUTPUTS = ("policy.pt",)


def _layouts(task: str, layout: ArenaSpec | None, eval_layouts: Mapping[str, ArenaSpec | None] | None) -> tuple[ArenaSpec, dict[str, ArenaSpec]]:
    """The training layout (the task's default for None) and the evaluation layouts by label
    (the training one, "train", unless given), checked."""
    if task not in ARENA_TASKS:
        raise ValueError(f"task must be a 2-D task ({', '.join(ARENA_TASKS)}), got {task!r}")
    default = get_task(task).default_layout
    if layout is not None and not isinstance(layout, ArenaSpec):
        raise ValueError(f"layout must be an ArenaSpec or None (the task's default), got {type(layout).__name__}")
    layout = layout or default
    if eval_layouts is None:
        eval_layouts = {"train": layout}
    if not isinstance(eval_layouts, Mapping) or not all(isinstance(k, str) and (v is None or isinstance(v, ArenaSpec)) for k, v in eval_layouts.items()):
        raise ValueError(f"eval_layouts must map labels (str) to ArenaSpec or None (the task's default), got {eval_layouts!r}")
    return layout, {label: lay or default for label, lay in eval_layouts.items()}


def arena_identity(
    task: str,
    budget: Budget,
    seed: int,
    *,
    layout: ArenaSpec | None = None,
    eval_runs: int = 0,
    eval_layouts: Mapping[str, ArenaSpec | None] | None = None,
) -> dict:
    """What the results.json of a run must record to be reused (as JSON reads it back)."""
    if not isinstance(budget, Budget):
        raise ValueError(f"budget must be a Budget (imitation.mappo), got {type(budget).__name__}")  # noqa: TRY004
    if isinstance(eval_runs, bool) or not isinstance(eval_runs, int) or eval_runs < 0:
        raise ValueError(f"eval_runs must be an integer >= 0 (0: no evaluation), got {eval_runs!r}")
    layout, evals = _layouts(task, layout, eval_layouts)
    record = {"task": task, "layout": asdict(layout), "seed": seeds.check_seed(seed), "package_version": __version__,
              "results_format": RESULTS_FORMAT, "ppo": asdict(budget.config(task)), "eval_runs": eval_runs,
              "eval_layouts": {k: asdict(v) for k, v in evals.items()} if eval_runs else {}}  # fmt: skip
    return json.loads(json.dumps(record))


def finished_arena_mappo(out: str | Path, identity: dict) -> dict | None:
    """The results under `out` if they record `identity` and their policy is there as it was
    written, else None (also for an unreadable results.json)."""
    out = Path(out)
    try:
        r = json.loads((out / "results.json").read_bytes())
        if not isinstance(r, dict) or any(r.get(k) != v for k, v in identity.items()):
            return None
        return r if file_sha256(out / "policy.pt") == r.get("policy_sha256") else None
    except (OSError, ValueError, RecursionError):
        return None


def run_arena_mappo(
    task: str,
    budget: Budget,
    seed: int,
    out: str | Path,
    *,
    layout: ArenaSpec | None = None,
    eval_runs: int = 0,
    eval_layouts: Mapping[str, ArenaSpec | None] | None = None,
    progress: bool = False,
) -> dict:
    """Train MAPPO on `task` (at `layout`, the task's default for None) for `budget` with the seeds
    of reproduction `seed`, write `out/policy.pt` and `out/results.json`, and return the results.

    With `eval_runs` > 0 the kept policy is scored on `eval_runs` arenas of `seeds.evaluation(seed)`
    at each of `eval_layouts` (label -> layout; default the training layout as "train"):
    ``results["evaluation"][label]`` holds the layout, the mean of every score, every episode's
    scores and the headline score. Finished results of the same identity are returned as they are.
    One process at a time runs into `out` (`imitation.files.locked`)."""
    identity = arena_identity(task, budget, seed, layout=layout, eval_runs=eval_runs, eval_layouts=eval_layouts)
    layout, evals = _layouts(task, layout, eval_layouts)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # The networks are tiny: intra-op threads only add synchronisation, many times slower on busy cores.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with locked(out, "training MAPPO in"):
            done = finished_arena_mappo(out, identity)
            if done is not None:
                return done
            # What is there is of another run or unfinished: it must not pass for this one's.
            (out / "results.json").unlink(missing_ok=True)
            return _run(identity, task, budget, seed, layout, evals if eval_runs else {}, out, progress)
    finally:
        torch.set_num_threads(threads)


def _run(identity: dict, task: str, budget: Budget, seed: int, layout: ArenaSpec, evals: dict[str, ArenaSpec], out: Path,
         progress: bool) -> dict:  # fmt: skip
    config = budget.config(task)
    t0, cpu0 = time.perf_counter(), time.process_time()
    torch.manual_seed(seed)
    env = make_training_env(config, layout, seeds.rl_training(seed))
    n_agents = env.n_agents
    mappo = make_mappo(config, n_agents)
    policy = mappo_policy(mappo, config)
    validation_seed = seeds.rl_validation(seed)
    score: Callable[[float], float] = (lambda v: -v) if HEADLINE[task][1] else (lambda v: v)

    def validate() -> float:
        # train_mappo keeps the lowest value.
        return score(headline(task, evaluate(task, policy, runs=config.validation_runs, seed=validation_seed, layout=layout)))

    try:
        curve = train_mappo(env, mappo, config, validate=validate, progress=progress)
    finally:
        env.close()
    for point in curve:
        if "validation" in point:
            point["validation"] = score(point["validation"])
    train_seconds, train_cpu_seconds = time.perf_counter() - t0, time.process_time() - cpu0
    save_mappo(mappo, config, n_agents, out / "policy.pt", seed=seed, layout=json.dumps(asdict(layout)))
    validated = [p["validation"] for p in curve if "validation" in p]
    results = {
        **identity,
        "headline": HEADLINE[task][0],
        "higher_is_better": HEADLINE[task][1],
        "training_seed": seeds.rl_training(seed),
        "validation_seed": validation_seed,
        "evaluation_seed": seeds.evaluation(seed),
        "frames": config.iterations * config.frames_per_batch,
        "n_agents": n_agents,
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "best_validation": (max if HEADLINE[task][1] else min)(validated) if validated else None,
        "curve": curve,
        "policy": str(out / "policy.pt"),
        "policy_sha256": file_sha256(out / "policy.pt"),
        "evaluation": {},
    }
    for label, lay in evals.items():
        episodes = evaluate(task, policy, runs=identity["eval_runs"], seed=seeds.evaluation(seed), layout=lay)
        results["evaluation"][label] = {"layout": asdict(lay), "summary": episodes.summary(),
                                        "scores": {k: v.tolist() for k, v in episodes.scores.items()},
                                        "headline": headline(task, episodes)}  # fmt: skip
    results["seconds"] = time.perf_counter() - t0
    results["cpu_seconds"] = time.process_time() - cpu0
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return json.loads(json.dumps(results))
