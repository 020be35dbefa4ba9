"""Evaluation (docs/evaluation.md): offline fit on the demonstrations, and closed-loop runs on the same rows.

Every controller of a comparison runs through `closed_loop` with the same seed and first run, so
each sees the same initial rows (docs/thesis-results.md#faults-of-the-original-code: the original code gave each controller its own rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arguments import check_int
from thymio_swarm_env.tasks.rows import RowSpec

from . import experts
from .experts import end_payload
from .models import ColourNet, DistributedNet, deploy, needs_random_start
from .rollouts import DEFAULT_MAX_STEPS, RobotPolicy, make_env, rollout_records
from .training import distributed_samples, sequence_samples

CONTROLLER_NAMES = ("omniscient", "manual", "distributed", "communication", "colour")
STATE_KEYS = (
    "position",
    "angle",
    "goal",
    "distance",
    "goal_colour",
    "inner",
    "mask",
    "n_robots",
    "run_id",
    "solved",
    "messages",
)
PERCENTILES = (10, 25, 50, 75, 90)


@dataclass(frozen=True)
class Controller:
    """A controller ready to run on the vector env: its per-robot policy (`imitation.rollouts`) and
    how the environment must start it."""

    name: str
    policy: TensorDictModule
    initial_message: str = "zero"
    end_payload: int = 0


def make_controller(
    name: str, task: str, *, model: torch.nn.Module | None = None, sensing: str = "all_sensors"
) -> Controller:
    """The controller `name` for `task`: an expert ("omniscient", "manual") or a trained `model`."""
    if name in ("omniscient", "manual"):
        # The task's controller table says which options a controller takes (`sensing`, say).
        options = {"sensing": sensing} if "sensing" in get_task(task).controller(name).options else {}
        return Controller(name, experts.expert_policy(task, name, **options), "zero", end_payload(task, name))
    if model is None:
        raise ValueError(
            f"controller must be one of {CONTROLLER_NAMES}; a learned controller ({name!r}) needs its model"
        )
    return Controller(name, deploy(model), "random" if needs_random_start(model) else "zero", model.end_message)


def closed_loop(
    controller: Controller,
    task: str,
    rows: RowSpec,
    runs: int,
    seed: int,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    batch_rows: int = 100,
) -> TensorDict:
    """Run `controller` on `runs` rows (the same rows for the same seed) for `max_steps` steps.

    Returns a TensorDict of batch (runs, max_steps + 1): the state at every step 0 ... max_steps
    (`STATE_KEYS`), and the action taken there (`speed` or `colour`, `message`, and `p_blue` for the
    colour network), 0 (colour -1) at the last state, which has no action.
    """
    runs, max_steps = check_int("runs", runs, 1), check_int("max_steps", max_steps, 1)
    chunk = min(batch_rows, runs)
    parts = []
    for first in range(0, runs, chunk):
        env = make_env(task, rows, chunk, seed, first_run=first, max_steps=max_steps,
                       end_payload=controller.end_payload, initial_message=controller.initial_message)  # fmt: skip
        td, after = rollout_records(env, RobotPolicy(controller.policy, env), max_steps)
        states = torch.cat([td.select(*STATE_KEYS), after.select(*STATE_KEYS)[:, -1:]], dim=1)
        action_keys = [k for k in ("speed", "colour", "message", "p_blue") if k in td.keys()]  # noqa: SIM118 (a TensorDict iterates its batch)
        for key in action_keys:
            last = torch.full_like(td[key][:, :1], -1 if key == "colour" else 0)
            states[key] = torch.cat([td[key], last], dim=1)
        parts.append(states[: runs - first])
    return torch.cat(parts, dim=0)


# ---------------------------------------------------------------------- closed-loop metrics
def run_distance(td: TensorDict) -> np.ndarray:
    """(runs, steps) the median |x - goal| over each run's agents (docs/evaluation.md#closed-loop-distance-from-goal)."""
    d = td["distance"].numpy().astype(float)
    d = np.where(td["inner"].numpy(), d, np.nan)
    return np.nanmedian(d, axis=-1)


def finish_step(td: TensorDict) -> np.ndarray:
    """(runs,) the first step at which a run was solved, -1 if never."""
    solved = td["solved"].numpy()
    return np.where(solved.any(1), solved.argmax(1), -1)


def distance_over_time(td: TensorDict, statistic: str = "honest") -> dict[str, list[float]]:
    """Per step, the median and the 10 / 25 / 75 / 90 % percentiles over runs of `run_distance`.

    statistic "honest": a finished run keeps its distance at the step it finished. "original" drops a
    run from the statistics after it finished, as the thesis's code did, so late steps describe only
    the runs still going (NaN once every run finished).
    """
    if statistic not in ("honest", "original"):
        raise ValueError(f"statistic must be 'honest' or 'original', got {statistic!r}")
    d = run_distance(td)
    fin = finish_step(td)
    steps = np.arange(d.shape[1])[None, :]
    after = (fin[:, None] >= 0) & (steps > fin[:, None])
    if statistic == "honest":
        at_finish = d[np.arange(len(d)), np.maximum(fin, 0)][:, None]
        d = np.where(after, at_finish, d)
    else:
        d = np.where(after, np.nan, d)
    out: dict[str, list[float]] = {}
    for p in PERCENTILES:
        with np.errstate(all="ignore"):
            values = np.full(d.shape[1], np.nan) if np.isnan(d).all() else _nanpercentile(d, p)
        out[f"p{p}"] = [float(v) for v in values]
    return out


def _nanpercentile(d: np.ndarray, p: float) -> np.ndarray:
    col_all_nan = np.isnan(d).all(axis=0)
    filled = np.where(col_all_nan[None, :], 0.0, d)
    return np.where(col_all_nan, np.nan, np.nanpercentile(filled, p, axis=0))


def wrong_colours(td: TensorDict) -> np.ndarray:
    """(runs, steps) the number of agents not showing their goal colour (no colour counts as wrong)."""
    wrong = (td["colour"] != td["goal_colour"]) & td["inner"]
    return wrong.sum(-1).numpy()[:, :-1]


def _final(values: list[float]) -> float:
    return float(values[-1])


def _steps_to(values: list[float], threshold: float) -> int | None:
    below = [i for i, v in enumerate(values) if v <= threshold]
    return below[0] if below else None


def closed_loop_summary(name: str, td, task: str) -> dict:
    """The closed-loop figures of one controller: distance statistics over time (honest and
    original), final distance and steps to 1 cm; or wrong colours per step and the final fraction."""
    if task == "distribute":
        honest = distance_over_time(td, "honest")
        original = distance_over_time(td, "original")
        return {
            "controller": name,
            "honest": honest,
            "original": original,
            "final_distance_median": _final(honest["p50"]),
            "steps_to_1cm": _steps_to(honest["p50"], 1.0),
            "unfinished_runs": int((~td["solved"].any(1)).sum()),
        }
    wrong = wrong_colours(td)
    fraction = (wrong / td["inner"][:, 0].sum(-1).numpy()[:, None]).mean(0)
    return {
        "controller": name,
        "wrong_mean": wrong.mean(0).tolist(),
        "wrong_std": wrong.std(0).tolist(),
        "final_wrong_fraction": float(fraction[-1]),
        "steps_to_99pct_right": _steps_to(fraction.tolist(), 0.01),
        "unfinished_runs": int((wrong[:, -1] > 0).sum()),
    }


def distance_over_time_final(td) -> np.ndarray:
    """(runs,) each run's final median distance of its agents to their goals."""
    return run_distance(td)[:, -1]


# ---------------------------------------------------------------------- offline metrics
def offline_predictions(
    model: torch.nn.Module, td: TensorDict, seed: int = 0, links: str = "chain"
) -> tuple[np.ndarray, np.ndarray]:
    """(prediction, target) over every agent and every step of the runs in `td` that the thesis recorded.

    The distributed network predicts each sample; the communicating networks are unrolled over
    whole runs from random initial messages, as they run on the robots. Targets are the expert's
    speed, or the goal colour with the colour network predicting P(blue). For task "distribute" only
    the steps before a run is solved count, also in a dataset that recorded whole episodes, so that
    "R²" compares with the thesis's. `links` passes the messages as the network was trained to
    read them (`imitation.training.TrainConfig.links`).
    """
    td = td.to_tensordict()
    if not isinstance(model, ColourNet):
        td["valid"] = td["valid"] & ~(torch.cumsum(td["solved"].long(), dim=1) > 0)
    model.eval()
    with torch.no_grad():
        if isinstance(model, DistributedNet):
            samples = distributed_samples(td, model.input_name)
            return model(samples["observation"]).numpy(), samples["action"].numpy()
        samples = sequence_samples(td, model.input_name, None, links)
        generator = torch.Generator().manual_seed(seed)
        out, _ = model.unroll(
            samples.get("sensing", None), samples["inner"], samples["target"].shape[1], generator,
            links=samples.get("links", None),
        )
    keep = (samples["inner"][:, None, :] & samples["step_mask"][:, :, None]).numpy()
    return out.numpy()[keep], samples["target"].numpy()[keep]


def thesis_r2(prediction: np.ndarray, target: np.ndarray) -> float:
    """The thesis's "R²": the score of a linear regression of the prediction on the target, the
    squared correlation, blind to any offset or scale error."""
    if np.std(prediction) == 0 or np.std(target) == 0:
        return 0.0
    return float(stats.linregress(target, prediction).rvalue ** 2)


def plain_r2(prediction: np.ndarray, target: np.ndarray) -> float:
    """The coefficient of determination of the prediction against the identity line (can be < 0)."""
    ss_tot = float(((target - target.mean()) ** 2).sum())
    return 1.0 - float(((prediction - target) ** 2).sum()) / ss_tot if ss_tot > 0 else math.nan


def roc_curve(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """False- and true-positive rates of `scores` for binary `labels`, one point per distinct threshold."""
    labels = labels.astype(bool)
    order = np.argsort(-scores, kind="stable")
    s, y = scores[order], labels[order]
    distinct = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]
    tp = np.cumsum(y)[distinct]
    fp = np.cumsum(~y)[distinct]
    pos, neg = max(int(y.sum()), 1), max(int((~y).sum()), 1)
    return np.r_[0.0, fp / neg], np.r_[0.0, tp / pos]


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (the probability that a blue robot scores above a red one)."""
    fpr, tpr = roc_curve(scores, labels)
    return float(np.trapezoid(tpr, fpr))


def colour_accuracy(scores: np.ndarray, labels: np.ndarray) -> float:
    """Fraction of samples with (P(blue) > 0.5) == label."""
    return float(((scores > 0.5) == labels.astype(bool)).mean())
