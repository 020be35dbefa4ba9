"""The 2-D grid's part of the report: per task, every controller's headline score at both N with its
interval, the paired claims of the communication network, the 2-D targets, and the plots.

A controller's figure in a seed is its mean headline score (`arena_evaluation.HEADLINE`) over that
seed's evaluation episodes. Over several seeds the interval is Student t over the seeds' figures and a
claim is the paired difference over seeds (`stats.beats`), as the thesis's grid's report gives them.
With one seed there is no interval over seeds; the report then gives, marked as such, the interval
over the seed's episodes and the difference paired by episode (every controller runs on the same
rows), which covers the rows' randomness but not the training's.

The report's plots of task T go to `root/experiments/T/` with a results.json of what they show:
`success_against_n.png` (every controller's headline score at both N with its interval),
`trajectories_N.png` / `trajectories_2N.png` (the first evaluation episode of the first seed, one arena
per controller) and `messages_N.png` / `messages_2N.png` (the payloads each robot sends, per controller).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from thymio_swarm_env import __version__

from .. import plots
from ..arena_evaluation import HEADLINE
from ..files import write_atomic
from .arena_run import expected_cost, recording
from .grid import ARENA_EXPERIMENTS, ARENA_SETTINGS, ArenaExperiment, Preset, arena_job
from .stats import LEVEL, beats, t_interval

#: How the report writes a task's headline score: (label, digits, scale, unit).
HEADLINE_TEXT = {
    "coverage_cm": ("coverage (cm, lower is better)", 2, 1.0, " cm"),
    "solved_at_end": ("runs solved at the end (%)", 1, 100.0, " %"),
    "final_reward": ("final reward per robot (right colours)", 3, 1.0, ""),
}
#: The paired claims of the communication network, each against one other controller: (against,
#: what it means). Against the expert on "spread", the claim is "within 10 %" (`WITHIN`).
CLAIMS = (("twin", "beats its no-communication twin"), ("hand-written", "beats the hand-written protocol"),
          ("mappo", "beats MAPPO"), ("expert", "against the omniscient expert"))  # fmt: skip
#: Spread's target: the communication network's coverage within this fraction of the expert's.
WITHIN = 0.10


def _part_of(controller: str) -> str:
    return "controllers" if controller in ("expert", "hand-written", "silent") else controller


def _episodes(by_seed: dict[int, dict[str, dict]], exp: ArenaExperiment, controller: str, setting: str) -> dict[int, list[float]]:
    """The headline score of every evaluation episode of `controller` at `setting`, by seed that ran it."""
    key, job = HEADLINE[exp.task][0], arena_job(exp.name, _part_of(controller))
    return {s: r[job]["scores"][controller][setting][key] for s, r in by_seed.items()
            if job in r and controller in r[job]["scores"]}  # fmt: skip


def _interval(per_seed: dict[int, list[float]]) -> dict:
    """Mean, interval and where it comes from: over seeds with two or more, else over episodes."""
    means = [float(np.mean(v)) for v in per_seed.values()]
    over = "seeds" if len(means) > 1 else "episodes"
    i = t_interval(means if over == "seeds" else next(iter(per_seed.values())))
    return {**i.to_json(), "mean": float(np.mean(means)), "over": over, "seeds": list(per_seed), "per_seed": means}


def aggregate(by_seed: dict[int, dict[str, dict]]) -> dict[str, dict]:
    """Per 2-D experiment that ran: per controller and setting, its headline score over the seeds
    (`_interval`), and the claims (`claims`)."""
    out: dict[str, dict] = {}
    for name, exp in ARENA_EXPERIMENTS.items():
        figures: dict[str, dict] = {}
        for controller in exp.controllers():
            cells = {s: _episodes(by_seed, exp, controller, s) for s in ARENA_SETTINGS}
            if any(cells.values()):
                figures[controller] = {s: _interval(v) for s, v in cells.items() if v}
        if figures:
            key, higher = HEADLINE[exp.task]
            layouts = exp.layouts()
            out[name] = {"task": exp.task, "description": exp.describe(), "headline": key, "higher_is_better": higher,
                         "n": {s: layouts[s].n_max for s in ARENA_SETTINGS}, "figures": figures,
                         "claims": claims(by_seed, exp)}  # fmt: skip
    return out


def claims(by_seed: dict[int, dict[str, dict]], exp: ArenaExperiment) -> list[dict]:
    """The communication network against each controller of `CLAIMS` at each setting: the paired
    difference (communication − other; over seeds, or with one seed over episodes) and its verdict
    (`stats.Claim`: "better", "worse", "within CI", "one seed"). On "spread" the expert's claim is
    "within 10 %": communication against 1.1 x the expert's coverage."""
    higher = HEADLINE[exp.task][1]
    out = []
    for against, meaning in CLAIMS:
        if against not in exp.controllers():
            continue
        for setting in ARENA_SETTINGS:
            comm, other = _episodes(by_seed, exp, "communication", setting), _episodes(by_seed, exp, against, setting)
            both = [s for s in comm if s in other]
            if not both:
                continue
            within = exp.task == "spread" and against == "expert"
            factor = 1 + WITHIN if within else 1.0
            if len(both) > 1:
                a, b, over = [factor * float(np.mean(other[s])) for s in both], [float(np.mean(comm[s])) for s in both], "seeds"
            else:
                a, b, over = [factor * v for v in other[both[0]]], list(comm[both[0]]), "episodes"
            claim = beats(a, b, higher_is_better=higher)
            out.append({"against": against, "setting": setting, "claim": "within 10 % of the expert" if within else meaning,
                        "seeds": both, "over": over, "difference": claim.difference.to_json(), "verdict": claim.verdict,
                        "holds": claim.holds})  # fmt: skip
    return out


def targets(agg: dict[str, dict]) -> list[str]:
    """The 2-D targets, each with what was measured: majority ≥ 99 % solved at the training N and
    no worse than the hand-written protocol at 2 N; spread within 10 % of the expert; the third task's
    (hops) network beats its twin beyond the interval, and MAPPO, or by how much it falls short."""
    lines = []

    def claim(name: str, against: str, setting: str) -> dict | None:
        return next((c for c in agg[name]["claims"] if c["against"] == against and c["setting"] == setting), None)

    for name in ("majority", "majority_moving"):
        e = agg.get(name)
        if e is None or "communication" not in e["figures"]:
            continue
        f = e["figures"]["communication"]["N"]
        met = f["mean"] >= 0.99
        text = f"**{name}**: the communication network solves {_pct(f)} of the runs at N = {e['n']['N']} (target ≥ 99 %: {'met' if met else 'not met'})"
        c = claim(name, "hand-written", "2N")
        if c is not None:
            text += (f"; at N = {e['n']['2N']} against the hand-written protocol {_diff(c, 100.0, 1)} points "
                     f"({c['verdict']}; target: no worse: {'met' if c['verdict'] != 'worse' else 'not met'})")
        lines.append(text + ".")
    e = agg.get("spread")
    if e is not None:
        for setting in ARENA_SETTINGS:
            c = claim("spread", "expert", setting)
            if c is not None:
                comm, expert = e["figures"]["communication"][setting]["mean"], e["figures"]["expert"][setting]["mean"]
                ratio = comm / expert - 1 if expert else math.nan
                lines.append(f"**spread**, N = {e['n'][setting]}: the communication network's coverage is {comm:.2f} cm, "
                             f"the expert's {expert:.2f} cm ({100 * ratio:+.1f} %; target within +10 %: "
                             f"{'met beyond the interval' if c['holds'] else 'not shown' if c['verdict'] != 'worse' else 'not met'}).")  # fmt: skip
    e = agg.get("hops")
    if e is not None:
        for against in ("twin", "mappo"):
            c = claim("hops", against, "N")
            if c is not None:
                lines.append(f"**hops**, N = {e['n']['N']}: the communication network against {against}: "
                             f"{_diff(c, 1.0, 3)} final reward ({c['verdict']}; over {c['over']}).")  # fmt: skip
    return lines


def _pct(f: dict) -> str:
    half = "" if f["low"] is None else f" ± {100 * (f['high'] - f['low']) / 2:.1f}"
    return f"{100 * f['mean']:.1f}{half} %"


def _diff(c: dict, scale: float, digits: int) -> str:
    d = c["difference"]
    if d["low"] is None:
        return f"{scale * d['mean']:+.{digits}f}"
    return f"{scale * d['mean']:+.{digits}f} [{scale * d['low']:+.{digits}f}, {scale * d['high']:+.{digits}f}]"


def _cell(f: dict, digits: int, scale: float) -> str:
    half = "" if f["low"] is None else f" ± {scale * (f['high'] - f['low']) / 2:.{digits}f}"
    return f"{scale * f['mean']:.{digits}f}{half}"


def lines(by_seed: dict[int, dict[str, dict]], root: Path, preset: Preset, where: dict[int, Path]) -> list[str]:
    """The Markdown section of the 2-D grid (empty when no 2-D job ran), after drawing its plots and
    writing each task's results.json under `root/experiments/<task>/`; seed s's jobs are under `where[s]`."""
    agg = aggregate(by_seed)
    if not agg:
        return []
    seeds = list(by_seed)
    one = len(seeds) == 1
    out = ["", "## The 2-D grid", "",
           (f"Per task, every controller on the same {preset.arena.eval_runs} evaluation episodes of each seed "
            "(seed + 10000), at the task's training layout (N) and at twice the robots on twice the area (2N; "
            "the hops chain twice as long), noise on, scored by `imitation.arena_evaluation`. Figures are means "
            + ("over the seed's episodes ± the half-width of their "
               f"{100 * LEVEL:.0f} % Student-t interval over episodes (one seed: the interval covers the rows, not "
               "the training); claims are paired by episode." if one else
               f"over seeds {', '.join(map(str, seeds))} ± the half-width of their {100 * LEVEL:.0f} % Student-t "
               "interval over seeds; claims are paired by seed."))]  # fmt: skip
    for name, e in agg.items():
        label, digits, scale, _ = HEADLINE_TEXT[e["headline"]]
        ns = e["n"]
        out += ["", f"### {name}: {e['description']}", "", f"Headline: {label}.", "",
                f"| controller | N = {ns['N']} | N = {ns['2N']} |", "|---|---|---|"]  # fmt: skip
        for controller, f in e["figures"].items():
            cells = [_cell(f[s], digits, scale) if s in f else "—" for s in ARENA_SETTINGS]
            out.append(f"| {controller} | {' | '.join(cells)} |")
        if e["claims"]:
            out += ["", "| the communication network ... | N | difference (comm − other) [CI] | verdict |", "|---|---|---|---|"]
            for c in e["claims"]:
                out.append(f"| {c['claim']} | {ns[c['setting']]} | {_diff(c, scale, digits)} | {c['verdict']} |")
        folder = root / "experiments" / name
        drawn = _plots(name, e, by_seed, folder, where)
        write_atomic(folder / "results.json", json.dumps({
            "experiment": name, "task": e["task"], "preset": preset.name, "seeds": seeds, "package_version": __version__,
            "sizes": _json(preset.arena), "layouts": {s: _json(lay) for s, lay in ARENA_EXPERIMENTS[name].layouts().items()},
            "level": LEVEL, **e, "plots": drawn}, indent=1))  # fmt: skip
        out += [""] + [f"![{name} {Path(png).stem}](experiments/{name}/{png})" for png in drawn]
    goals = targets(agg)
    if goals:
        out += ["", "### Targets", "", *[f"- {g}" for g in goals]]
    return out + cost_lines(by_seed)


def cost(by_seed: dict[int, dict[str, dict]]) -> dict | None:
    """What the 2-D jobs cost (the demonstrations' collection before them not included): their
    number, their CPU seconds in all and the longest's, and the minutes they take on two cores of
    their own in the pool's order (longest expected first, each job to the core that frees first).
    On a shared machine the wall time says little; the CPU time of each job (one process, one
    thread) says what it asks of a core. None when no job recorded its CPU time."""
    cpu = [(job, r["cpu_seconds"]) for results in by_seed.values() for job, r in results.items() if "cpu_seconds" in r]
    if not cpu:
        return None
    cores = [0.0, 0.0]
    for _, seconds in sorted(cpu, key=lambda j: expected_cost(j[0])):
        cores[cores.index(min(cores))] += seconds
    return {"jobs": len(cpu), "cpu_seconds": sum(s for _, s in cpu), "longest_cpu_seconds": max(s for _, s in cpu),
            "two_cores_minutes": max(cores) / 60}  # fmt: skip


def cost_lines(by_seed: dict[int, dict[str, dict]]) -> list[str]:
    """The report's section on what the 2-D jobs cost (`cost`), with each job's wall and CPU time."""
    total = cost(by_seed)
    if total is None:
        return []
    jobs = [(s, job, r) for s, results in by_seed.items() for job, r in results.items() if "cpu_seconds" in r]
    out = ["", "### Cost", "",
           (f"{total['jobs']} jobs, {total['cpu_seconds']:.0f} s of CPU time in all (the longest "
            f"{total['longest_cpu_seconds']:.0f} s). Run as `reproduce` runs them, longest expected first, on two cores of "
            f"their own they take {total['two_cores_minutes']:.1f} min, besides collecting the demonstrations. Wall times "
            "are those of this run, on a machine it may have shared."),
           "", "| seed | job | wall (s) | CPU (s) |", "|---|---|---|---|"]  # fmt: skip
    out += [f"| {s} | {job} | {r['seconds']:.0f} | {r['cpu_seconds']:.0f} |" for s, job, r in jobs]
    return out


def record(by_seed: dict[int, dict[str, dict]]) -> dict:
    """The 2-D grid's figures and claims for report.json."""
    return aggregate(by_seed)


def _json(value: object) -> object:
    from dataclasses import asdict

    return json.loads(json.dumps(asdict(value)))


def _plots(name: str, e: dict, by_seed: dict[int, dict[str, dict]], folder: Path, where: dict[int, Path]) -> list[str]:
    """Draw task `name`'s plots into `folder`; their file names."""
    exp = ARENA_EXPERIMENTS[name]
    label, _, scale, _ = HEADLINE_TEXT[e["headline"]]
    series = {c: [(e["n"][s], scale * f[s]["mean"], None if f[s]["low"] is None else scale * f[s]["low"],
                   None if f[s]["high"] is None else scale * f[s]["high"]) for s in ARENA_SETTINGS if s in f]
              for c, f in e["figures"].items()}  # fmt: skip
    over = next(iter(next(iter(e["figures"].values())).values()))["over"]
    plots.success_against_n(series, folder / "success_against_n.png", ylabel=label,
                            title=f"{name}: {100 * LEVEL:.0f} % interval over {over}")  # fmt: skip
    drawn = ["success_against_n.png"]
    seed = next(iter(by_seed))
    recorded: dict[str, dict] = {}
    for controller in exp.controllers():
        job = arena_job(name, _part_of(controller))
        if job in by_seed[seed]:
            recorded.update({c: r for c, r in recording(where[seed] / "experiments" / job).items() if c == controller})
    if not recorded:
        return drawn
    for setting in ARENA_SETTINGS:
        layout = exp.layouts()[setting]
        panels = {}
        for controller, by_setting in recorded.items():
            r = by_setting[setting]
            # The arena's obstacles, drawn again from the episode's (seed, run): run 0 of the evaluation rows.
            obstacles = layout.draw(by_seed[seed][arena_job(name, _part_of(controller))]["evaluation_seed"], 0).obstacles
            panels[controller] = {k: r[k][0] for k in ("positions", "colours", "messages", "mask", "size")} | {"obstacles": obstacles}
        n = e["n"][setting]
        plots.arena_trajectories(panels, folder / f"trajectories_{setting}.png",
                                 title=f"{name}, N = {n}: paths from start (ring) to end (disc in its final LED colour); seed {seed}, episode 0")  # fmt: skip
        talking = {c: p for c, p in panels.items() if np.any(p["messages"][:, p["mask"]])}
        drawn.append(f"trajectories_{setting}.png")
        if talking:
            plots.arena_messages(talking, folder / f"messages_{setting}.png",
                                 title=f"{name}, N = {n}: the payload each robot sends; seed {seed}, episode 0")  # fmt: skip
            drawn.append(f"messages_{setting}.png")
    return drawn



def sizes(preset: Preset) -> dict:
    """The preset's sizes of the 2-D grid, for report.json."""
    return _json(preset.arena)
