"""The thesis's plots (docs/evaluation.md), as PNG files, each with the numbers behind it in a CSV of the same name."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tensordict import TensorDict
from tqdm.auto import tqdm

from thymio_swarm_env.tasks.arena_core import LED_RGB

from .features import MESSAGE_SCALE
from .files import write_atomic


def _save(fig, path: Path, columns: dict[str, list | np.ndarray]) -> None:
    """Write the figure and a CSV with one column per entry of `columns` (padded with blanks), each
    atomically."""
    path = Path(path)
    fig.tight_layout()
    image = io.BytesIO()
    fig.savefig(image, dpi=110, format="png")
    plt.close(fig)
    names = list(columns)
    values = [list(np.asarray(v).ravel()) for v in columns.values()]
    length = max((len(v) for v in values), default=0)
    table = io.StringIO(newline="")
    writer = csv.writer(table)
    writer.writerow(names)
    for i in range(length):
        writer.writerow([v[i] if i < len(v) else "" for v in values])
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, image.getvalue())
    write_atomic(path.with_suffix(".csv"), table.getvalue())


def losses(history: list[dict], path: Path) -> None:
    """Training and validation loss per epoch."""
    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(epochs, [h["train_loss"] for h in history], label="train")
    ax.plot(epochs, [h["val_loss"] for h in history], label="validation")
    ax.set(xlabel="epoch", ylabel="loss", yscale="log")
    ax.legend()
    _save(
        fig,
        path,
        {
            "epoch": epochs,
            "train_loss": [h["train_loss"] for h in history],
            "val_loss": [h["val_loss"] for h in history],
        },
    )


def prediction_scatter(prediction: np.ndarray, target: np.ndarray, path: Path) -> None:
    """Predicted against expert speed on the validation runs."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.scatter(target, prediction, s=2, alpha=0.3)
    ax.plot([-16.6, 16.6], [-16.6, 16.6], "k--", lw=1)
    ax.set(xlabel="omniscient speed (cm/s)", ylabel="predicted speed (cm/s)")
    _save(fig, path, {"target": target, "prediction": prediction})


def roc(fpr: np.ndarray, tpr: np.ndarray, area: float, path: Path) -> None:
    """ROC curve of P(blue) on the validation runs."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot(fpr, tpr, label=f"AUC {area:.3f}")
    ax.plot([0, 1], [0, 1], "k--", lw=1)
    ax.set(xlabel="false positive rate", ylabel="true positive rate")
    ax.legend()
    _save(fig, path, {"fpr": fpr, "tpr": tpr})


#: Steps drawn per curve at most: a figure 660 pixels wide shows no more, and bands of millions of
#: points take minutes to draw. Longer curves are drawn at every k-th step (the CSV has every step).
MAX_DRAWN_STEPS = 2000


def _drawn_steps(length: int) -> tuple[np.ndarray, str]:
    """The steps of a curve of `length` steps that are drawn, and a note for the axis label."""
    stride = max(1, -(-(length - 1) // (MAX_DRAWN_STEPS - 1)))
    # The last step too: the final figure is the one the report quotes.
    steps = np.unique(np.append(np.arange(0, length, stride), max(length - 1, 0)))[:length]
    return steps, "" if stride == 1 else f" (1 step in {stride} drawn)"


def distance_over_time(stats: dict[str, dict[str, list[float]]], path: Path, statistic: str) -> None:
    """Median distance from goal per step with the 25 - 75 % and 10 - 90 % bands, per controller."""
    fig, ax = plt.subplots(figsize=(6, 4))
    columns: dict[str, list] = {}
    note = ""
    for i, (name, s) in enumerate(stats.items()):
        steps, note = _drawn_steps(len(s["p50"]))
        at = {k: np.asarray(s[k], dtype=float)[steps] for k in ("p10", "p25", "p50", "p75", "p90")}
        colour = f"C{i}"
        ax.plot(steps, at["p50"], color=colour, label=name)
        ax.fill_between(steps, at["p25"], at["p75"], color=colour, alpha=0.25)
        ax.fill_between(steps, at["p10"], at["p90"], color=colour, alpha=0.1)
        for key, values in s.items():
            columns[f"{name}_{key}"] = values
    ax.set(xlabel=f"step{note}", ylabel="distance from goal (cm)", title=f"closed loop ({statistic} statistic)")
    ax.legend()
    _save(fig, path, {"step": list(range(max(len(v) for v in columns.values()))), **columns})


def trajectories(td: TensorDict, path: Path, *, run: int = 0, colour_by_message: bool = False) -> None:
    """Position of every robot of one run over time (coloured by the message sent, for communication)."""
    x = td["position"][run, :, :, 0].numpy()
    mask = td["mask"][run, 0].numpy()
    goal = td["goal"][run, 0].numpy()
    msg = td["message"][run].numpy() / MESSAGE_SCALE
    fig, ax = plt.subplots(figsize=(6, 4))
    steps = np.arange(x.shape[0])
    columns: dict[str, np.ndarray] = {"step": steps}
    for i in np.flatnonzero(mask):
        ax.plot(steps, x[:, i], color="0.6", lw=1)
        ax.axhline(goal[i], color="k", ls=":", lw=0.5)
        columns[f"x_{i}"] = x[:, i]
        if colour_by_message:
            sc = ax.scatter(steps[:-1], x[:-1, i], c=msg[:-1, i], cmap="viridis", vmin=0, vmax=1, s=10)
            columns[f"message_{i}"] = msg[:, i]
    if colour_by_message:
        fig.colorbar(sc, ax=ax, label="message")
    ax.set(xlabel="step", ylabel="x (cm)", title=f"run {int(td['run_id'][run, 0])}")
    _save(fig, path, columns)


def per_agent_over_time(td: TensorDict, key: str, path: Path, *, ylabel: str, scale: float = 1.0, run: int = 0) -> None:
    """One field of one run per agent over time: the commanded `speed`, or the `message` sent
    (payloads, shown divided by `scale`)."""
    values = td[key][run].numpy()[:-1] / scale
    inner = td["inner"][run, 0].numpy()
    fig, ax = plt.subplots(figsize=(6, 4))
    columns: dict[str, np.ndarray] = {"step": np.arange(len(values))}
    for i in np.flatnonzero(inner):
        ax.plot(values[:, i], label=f"robot {i}")
        columns[f"{key}_{i}"] = values[:, i]
    ax.set(xlabel="step", ylabel=ylabel)
    ax.legend(fontsize=7)
    _save(fig, path, columns)


def response_to_sensing(x: np.ndarray, responses: dict[str, np.ndarray], path: Path) -> None:
    """The speed against a front or back reading x."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, y in responses.items():
        ax.plot(x, y, label=name)
    ax.set(xlabel="reading x", ylabel="speed (cm/s)")
    ax.legend()
    _save(fig, path, {"x": x, **responses})


def response_to_position(xs: np.ndarray, r: dict[str, np.ndarray], path: Path) -> None:
    """The middle robot's speed against its position, mean ± std over pose perturbations."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(xs, r["model_mean"], label="model")
    ax.fill_between(xs, r["model_mean"] - r["model_std"], r["model_mean"] + r["model_std"], alpha=0.3)
    ax.plot(xs, r["omniscient_mean"], "k--", label="omniscient")
    ax.set(xlabel="x of the middle robot (cm)", ylabel="speed (cm/s)")
    ax.legend()
    _save(fig, path, {"x": xs, **r})


def wrong_colours(stats: dict[str, tuple[list[float], list[float]]], path: Path) -> None:
    """Wrong colours per step, mean ± std over runs, per controller."""
    fig, ax = plt.subplots(figsize=(6, 4))
    columns: dict[str, list] = {}
    note = ""
    for name, (mean, std) in stats.items():
        mean, std = np.asarray(mean, dtype=float), np.asarray(std, dtype=float)
        steps, note = _drawn_steps(len(mean))
        ax.plot(steps, mean[steps], label=name)
        ax.fill_between(steps, (mean - std)[steps], (mean + std)[steps], alpha=0.2)
        columns[f"{name}_mean"], columns[f"{name}_std"] = mean, std
    ax.set(xlabel=f"step{note}", ylabel="wrong colours")
    ax.legend()
    _save(fig, path, {"step": np.arange(len(mean)), **columns})


def scaling(s: dict, task: str, path: Path) -> None:
    """Final figure of the model and the manual controller against N; dashed, after the longer runs
    of the scaling study where it has them (`at_steps`)."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    series = {k: v for k, v in s.items() if k != "n" and isinstance(v, list)}
    for name, values in series.items():
        ax.plot(s["n"], values, "o-", label=name)
    for steps, by_name in list(s.get("at_steps", {}).items())[1:]:
        for name, values in by_name.items():
            series[f"{name} after {steps} steps"] = values
            ax.plot(s["n"], values, "o--", label=f"{name}, {steps} steps")
    ax.set(xlabel="N", ylabel=s["metric"], title=f"scaling, task {task}")
    ax.legend()
    _save(fig, path, {"n": s["n"], **series})


# ---------------------------------------------------------------------- 2-D arenas
#: Fill of a robot whose LED is off.
LED_OFF = "0.85"


def _led(code: int) -> tuple | str:
    """The matplotlib colour of a 2-D task's LED code (tasks/arena_core.py: -1 off, 0 red, 1 blue, 2 green)."""
    return LED_OFF if code < 0 else tuple(LED_RGB[code])


def arena_trajectories(panels: dict[str, dict], path: Path, *, title: str = "") -> None:
    """One arena per controller, side by side: its walls and obstacles, every robot's path from its
    start (a ring) to its end (a disc in its final LED colour).

    Args:
        panels: per controller, one recorded episode: `positions` (T + 1, M, 2) cm, `colours` (T, M)
            LED codes, `mask` (M,) the real robots, `size` (2,) the arena's sides (cm), and optionally
            `obstacles`, discs with x, y and radius.
    """
    n = len(panels)
    aspect = max(float(p["size"][1]) / float(p["size"][0]) for p in panels.values())
    # Long arenas (the hops chain) one above the other, the others side by side.
    if aspect < 0.5:
        fig, axes = plt.subplots(n, 1, figsize=(8.0, n * 8.0 * aspect + 1.2), squeeze=False)
    else:
        fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.2 * aspect + 1.0), squeeze=False)
    columns: dict[str, np.ndarray] = {}
    for ax, (name, p) in zip(axes.ravel(), panels.items()):
        width, height = (float(v) for v in p["size"])
        ax.add_patch(plt.Rectangle((0, 0), width, height, fill=False, edgecolor="black", linewidth=2))
        for o in p.get("obstacles", ()):
            ax.add_patch(plt.Circle((o.x, o.y), o.radius, facecolor="0.45", edgecolor="black"))
        xy = p["positions"]
        for i in np.flatnonzero(p["mask"]):
            line = ax.plot(xy[:, i, 0], xy[:, i, 1], linewidth=0.9, alpha=0.8)[0]
            ax.plot(*xy[0, i], "o", markerfacecolor="none", markeredgecolor=line.get_color(), markersize=4)
            ax.add_patch(plt.Circle(tuple(xy[-1, i]), 4.5, facecolor=_led(int(p["colours"][-1, i])), edgecolor="black",
                                    linewidth=0.7, zorder=3))  # fmt: skip
            columns[f"{name}_x{i}"] = xy[:, i, 0]
            columns[f"{name}_y{i}"] = xy[:, i, 1]
        ax.set_aspect("equal")
        ax.set_xlim(-5, width + 5)
        ax.set_ylim(-5, height + 5)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.supylabel("y (cm)", fontsize=9)
    fig.supxlabel("x (cm)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path, {"step": np.arange(max((len(v) for v in columns.values()), default=0)), **columns})


def arena_messages(panels: dict[str, dict], path: Path, *, title: str = "") -> None:
    """The payload each robot sends at each step, one heat map (robots x steps) per controller.

    Args:
        panels: per controller, one recorded episode: `messages` (T, M) payloads, `mask` (M,).
    """
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.1 + 1.3 * n), squeeze=False, sharex=True)
    columns: dict[str, np.ndarray] = {}
    for ax, (name, p) in zip(axes[:, 0], panels.items()):
        robots = np.flatnonzero(p["mask"])
        values = p["messages"][:, robots].T
        image = ax.imshow(values, aspect="auto", interpolation="nearest", cmap="viridis", origin="lower",
                          extent=(0.5, values.shape[1] + 0.5, -0.5, len(robots) - 0.5))  # fmt: skip
        fig.colorbar(image, ax=ax, label="payload", pad=0.01)
        ax.set_ylabel(f"{name}\nrobot", fontsize=8)
        ax.tick_params(labelsize=7)
        for i, row in zip(robots, values):
            columns[f"{name}_robot{i}"] = row
    axes[-1, 0].set_xlabel("step")
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path, {"step": np.arange(1, max((len(v) for v in columns.values()), default=0) + 1), **columns})


def success_against_n(series: dict[str, list[tuple[int, float, float | None, float | None]]], path: Path, *,
                      ylabel: str, title: str = "") -> None:  # fmt: skip
    """The headline score of every controller against N, with its confidence interval as error bars.

    Args:
        series: per controller, (N, mean, low, high) at each N (low, high None: no interval).
    """
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    columns: dict[str, list] = {}
    ns = sorted({n for points in series.values() for n, *_ in points})
    spread = 0.04 * (max(ns) - min(ns) or 1)
    for k, (name, points) in enumerate(series.items()):
        shift = (k - (len(series) - 1) / 2) * spread / max(1, len(series) - 1) * 2
        x = np.array([n for n, *_ in points], dtype=float) + shift
        mean = np.array([m for _, m, _, _ in points], dtype=float)
        low = np.array([m if lo is None else lo for _, m, lo, _ in points], dtype=float)
        high = np.array([m if hi is None else hi for _, m, _, hi in points], dtype=float)
        ax.errorbar(x, mean, yerr=[mean - low, high - mean], marker="o", capsize=3, label=name)
        columns[f"{name}_n"] = [n for n, *_ in points]
        columns[f"{name}_mean"], columns[f"{name}_low"], columns[f"{name}_high"] = list(mean), list(low), list(high)
    ax.set_xticks(ns)
    ax.set(xlabel="N (robots)", ylabel=ylabel, title=title)
    ax.legend(fontsize=8)
    _save(fig, path, columns)


# ---------------------------------------------------------------------- results.json
_PERCENTILE_KEYS = ("p10", "p25", "p50", "p75", "p90")


def _numbers(values: object, length: int | None = None) -> bool:
    """Whether `values` is a list of numbers (NaN included, as json writes it), of `length` if given."""
    return (
        isinstance(values, list)
        and (length is None or len(values) == length)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    )


def results_problem(results: object) -> str | None:
    """What keeps `results` from being plotted by `plot_results`, or None: the shape of the
    results.json that `evaluate` and `reproduce` write."""
    if not isinstance(results, dict):
        return f"it holds a JSON {type(results).__name__}, not an object"
    cl = results.get("closed_loop")
    if not isinstance(cl, dict) or not cl or not all(isinstance(v, dict) for v in cl.values()):
        return "it has no 'closed_loop' object of controllers"
    kinds = {"honest" in v for v in cl.values()}
    if len(kinds) != 1:
        return "its controllers mix distances and colours"
    for name, v in cl.items():
        if kinds == {True}:
            for statistic in ("honest", "original"):
                stats = v.get(statistic)
                if not isinstance(stats, dict) or not all(k in stats for k in _PERCENTILE_KEYS):
                    return f"controller {name!r} lacks {statistic!r} percentiles {_PERCENTILE_KEYS}"
                if not _numbers(stats["p50"]) or not all(_numbers(stats[k], len(stats["p50"])) for k in _PERCENTILE_KEYS):
                    return f"the {statistic!r} percentiles of {name!r} are not lists of numbers of one length"
                if not all(_numbers(values) for values in stats.values()):
                    return f"the {statistic!r} statistics of {name!r} are not all lists of numbers"
        elif not _numbers(v.get("wrong_mean")) or not _numbers(v.get("wrong_std"), len(v["wrong_mean"])):
            return f"controller {name!r} has neither distance percentiles nor 'wrong_mean' and 'wrong_std'"
    scaling = results.get("scaling")
    if scaling is not None:
        if not isinstance(scaling, dict) or not _numbers(scaling.get("n")) or not isinstance(scaling.get("metric"), str):
            return "its 'scaling' lacks 'n' (a list of numbers) or 'metric'"
        n = len(scaling["n"])
        for name, values in scaling.items():
            if isinstance(values, list) and name != "n" and not _numbers(values, n):
                return f"scaling of {name!r} is not a list of {n} numbers"
        at_steps = scaling.get("at_steps", {})
        if not isinstance(at_steps, dict) or not all(
            isinstance(by_name, dict) and all(_numbers(values, n) for values in by_name.values())
            for by_name in at_steps.values()
        ):
            return f"scaling's 'at_steps' is not an object of steps, each of controllers' lists of {n} numbers"
    return None


def plot_results(results: dict, out: Path, *, progress: bool | None = False) -> None:
    """Draw the plots of a results.json (checked by `results_problem`) into `out`, with a progress
    bar over the plots (`progress` None: only on a terminal)."""
    cl = results["closed_loop"]
    jobs = []
    if "honest" in next(iter(cl.values())):
        for statistic, name in (("honest", "distance.png"), ("original", "distance_original.png")):
            jobs.append((distance_over_time, ({k: v[statistic] for k, v in cl.items()}, out / name, statistic)))
    else:
        jobs.append((wrong_colours, ({k: (v["wrong_mean"], v["wrong_std"]) for k, v in cl.items()}, out / "wrong_colours.png")))
    if results.get("scaling") is not None:
        jobs.append((scaling, (results["scaling"], str(results.get("task", "")), out / "scaling.png")))
    for draw, args in tqdm(jobs, desc="plot", unit="plot", disable=None if progress is None else not progress):
        draw(*args)
