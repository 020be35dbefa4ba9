"""The reproduction report: our figures beside the thesis's (docs/thesis-results.md), in Markdown."""

from __future__ import annotations

import json
import math
from pathlib import Path

from thymio_swarm_env import __version__

from ..files import write_atomic
from ..seeds import EVALUATION
from . import arena_report
from .grid import ARENA_JOBS, EXPERIMENTS, SCALING, Preset, order
from .rl_report import comparison_lines, comparison_rows
from .stats import LEVEL, beats, t_interval

#: What the thesis reports (docs/thesis-results.md).
THESIS = {
    "d1": "R² 0.59; reaches the goal in about 25 steps",
    "c1": "R² 0.85; reaches the goal in < 5 steps; manual ends about 1 cm away",
    "d6": "R² 0.55; ends about 5 cm away (as the manual controller)",
    "c6": "R² 0.85; reaches the goal in 11 steps (expert 7)",
    "d9": "R² 0.56; ends about 7 cm away (manual about 2 cm)",
    "c9": "R² 0.84; a couple of steps more than the expert",
    "d15": "R² 0.23; ends about 3.5 - 5 cm away",
    "c15": "R² 0.32; ends about 2 cm away (as the manual controller)",
    "d18": "R² 0.23; scaling: about 3 cm for N 5 - 10, up to 13 cm at N = 50",
    "c18": "R² 0.30; ends closer than manual and d18; scaling: about 1 cm for N 5 - 10, up to 10 cm at N = 50",
    "v3": "AUC 1.0; the goal colours in 2 steps",
    "v6": "AUC 0.87",
    "v9": "AUC 0.89; scaling: converges in about N/2 steps, about 1 % wrong at the end for N 5 - 10, 10 % at N = 50",
}


#: The thesis's figures as numbers, for the side-by-side table (docs/thesis-results.md; "about"
#: figures read off its plots): per experiment, the figures of `metrics`, and "n50" the scaling
#: study's final figure at N = 50 (distance in cm, or fraction of wrong colours).
THESIS_FIGURES: dict[str, dict[str, float]] = {
    "d1": {"thesis_r2": 0.59}, "c1": {"thesis_r2": 0.85},
    "d6": {"thesis_r2": 0.55, "final_distance": 5.0}, "c6": {"thesis_r2": 0.85},
    "d9": {"thesis_r2": 0.56, "final_distance": 7.0}, "c9": {"thesis_r2": 0.84},
    "d12": {"thesis_r2": 0.41, "final_distance": 2.0}, "c12": {"thesis_r2": 0.49, "final_distance": 1.0},
    "d15": {"thesis_r2": 0.23, "final_distance": 3.5}, "c15": {"thesis_r2": 0.32, "final_distance": 2.0},
    "d18": {"thesis_r2": 0.23, "final_distance": 3.0, "n50": 13.0},
    "c18": {"thesis_r2": 0.30, "final_distance": 1.0, "n50": 10.0},
    "v3": {"auc": 1.0}, "v6": {"auc": 0.87},
    "v9": {"auc": 0.89, "final_wrong_fraction": 0.01, "n50": 0.10},
}  # fmt: skip
#: The presets a report sets beside its own, read from sibling folders of its root (runs/<preset>).
COMPARED_WITH = {"beyond": ("thesis-fixed", "thesis")}


def _after(steps: int | None, what: str) -> str:
    return f"{what} after {steps} steps" if steps is not None else f"never {what}"


def summary_rows(results: dict[str, dict]) -> list[dict]:
    """One row per experiment for the report's table."""
    rows = []
    for name in order():
        r = results.get(name)
        if r is None:
            continue
        cl = r["closed_loop"]
        row = {"experiment": name, "description": r["description"], "thesis": THESIS.get(name, "")}
        if "thesis_r2" in r:
            model = cl[EXPERIMENTS[name].model]
            row["ours"] = (
                f"R² {r['thesis_r2']:.2f} (plain {r['plain_r2']:.2f}); final distance {model['final_distance_median']:.2f} cm, "
                f"{_after(model['steps_to_1cm'], 'within 1 cm')}; omniscient {cl['omniscient']['final_distance_median']:.2f} cm "
                f"({_after(cl['omniscient']['steps_to_1cm'], 'within 1 cm')}), manual {cl['manual']['final_distance_median']:.2f} cm"
            )
        else:
            model = cl["colour"]
            row["ours"] = (
                f"AUC {r['auc']:.2f}, accuracy {r['accuracy']:.2f}; {_after(model['steps_to_99pct_right'], '99 % right')}, "
                f"{100 * model['final_wrong_fraction']:.1f} % wrong at the end (manual {100 * cl['manual']['final_wrong_fraction']:.1f} %)"
            )
        if "scaling" in r:
            s = r["scaling"]
            key = EXPERIMENTS[name].model
            row["ours"] += "; scaling N " + ", ".join(f"{n}: {v:.2f}" for n, v in zip(s["n"], s[key]))
        rows.append(row)
    return rows


def platforms(results: list[dict]) -> list[dict]:
    """The distinct platforms (`imitation.provenance.platform_record`) that made `results`, in order
    of first appearance; results recorded before the platform was are skipped."""
    seen: list[dict] = []
    for r in results:
        rec = r.get("platform")
        if isinstance(rec, dict) and rec not in seen:
            seen.append(rec)
    return seen


def platform_lines(records: list[dict]) -> list[str]:
    """The report's line on where its results were made, and a warning where they mix platforms."""
    if not records:
        return []
    described = "; ".join(
        f"{r.get('processor')} (PyTorch CPU capability {r.get('torch_cpu_capability')}), torch {r.get('torch')}, "
        f"numpy {r.get('numpy')}" for r in records
    )  # fmt: skip
    line = f"Made on {described}."
    if len(records) > 1:
        line += (" These results come from more than one platform: across processors trainings differ in their last "
                 "bits, and long ones end in other networks (docs/reproduction.md#the-same-seeds-on-another-machine).")  # fmt: skip
    return [line, ""]


def _split(results: dict[str, dict]) -> tuple[dict[str, dict], dict[str, dict]]:
    """The results of the thesis's grid and its MAPPO baselines, and those of the 2-D jobs."""
    return ({k: v for k, v in results.items() if k not in ARENA_JOBS}, {k: v for k, v in results.items() if k in ARENA_JOBS})


def write_report(results: dict[str, dict], root: Path, preset: Preset, seconds: float, ran: int) -> Path:
    """A Markdown report: our figures beside the thesis's (docs/thesis-results.md), with links to the
    plots, and the 2-D grid's section (`arena_report`) where 2-D jobs ran. `seconds` is the wall
    time of the command, which ran `ran` of the experiments and reused the others."""
    results, arena = _split(results)
    own = sum(r.get("seconds", 0.0) for r in [*results.values(), *arena.values()])
    if not results:
        lines = [f"# Reproduction report (preset `{preset.name}`)", "",
                 (f"{len(arena)} jobs of the 2-D grid. This command ran {ran} of them in {seconds:.0f} s wall time"
                  f"{' and reused the others' if ran < len(arena) else ''}; the jobs' own wall times add up to {own:.0f} s."),
                 "", *platform_lines(platforms(list(arena.values())))]  # fmt: skip
        lines += arena_report.lines({seed_of(arena): arena}, root, preset, {seed_of(arena): root})
        path = root / "report.md"
        write_atomic(path, "\n".join(lines) + "\n")
        return path
    lines = [
        f"# Reproduction report (preset `{preset.name}`)",
        "",
        (
            f"{len(results)} experiments, {preset.runs} demonstration runs each, {preset.eval_runs} closed-loop runs "
            f"per controller on the same rows. This command ran {ran} of them in {seconds:.0f} s wall time"
            f"{' and reused the others' if ran < len(results) else ''}; the experiments' own wall times add up to "
            f"{own:.0f} s."
        ),
        "",
        *platform_lines(platforms(list(results.values()))),
        (
            "Distances are the closed-loop median over runs of each run's median |x - goal| over its agents, with "
            'finished runs kept at their final value (the honest statistic). "R²" is the thesis\'s score (squared '
            "correlation of predicted and expert speed on the validation runs); plain is the coefficient of "
            "determination."
        ),
        "",
        "| experiment | setting | ours | thesis |",
        "|---|---|---|---|",
    ]
    for row in summary_rows(results):
        lines.append(
            f"| [{row['experiment']}](experiments/{row['experiment']}/) | {row['description']} | {row['ours']} | {row['thesis']} |"
        )
    lines += comparison(preset, compared_columns(preset, {seed_of(results): results}, root), root)
    pairs = [(f"d{k}", f"c{k}") for k in range(1, 19) if f"d{k}" in results and f"c{k}" in results]
    if pairs:
        lines += ["", "## Communication against its distributed twin", "",
                  "| pair | R² d → c | final distance d → c (cm) | communication better on both |", "|---|---|---|---|"]  # fmt: skip
        for d, c in pairs:
            rd, rc = results[d], results[c]
            fd = rd["closed_loop"]["distributed"]["final_distance_median"]
            fc = rc["closed_loop"]["communication"]["final_distance_median"]
            better = rc["thesis_r2"] > rd["thesis_r2"] and fc < fd
            lines.append(
                f"| {d} / {c} | {rd['thesis_r2']:.2f} → {rc['thesis_r2']:.2f} | {fd:.2f} → {fc:.2f} | {'yes' if better else 'no'} |"
            )
    lines += comparison_lines({0: results})
    lines += ["", "## Figures", ""]
    for name in (n for n in order() if n in results):
        lines.append(f"### {name}: {results[name]['description']}")
        lines.append("")
        for png in sorted((root / "experiments" / name).glob("*.png")):
            lines.append(f"![{name} {png.stem}](experiments/{name}/{png.name})")
        lines.append("")
    if arena:
        lines += arena_report.lines({seed_of(arena): arena}, root, preset, {seed_of(arena): root})
    path = root / "report.md"
    write_atomic(path, "\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------- several seeds
#: The figures of one experiment that the report gives over seeds: name -> (label, higher is better).
DISTRIBUTE_METRICS = {
    "thesis_r2": ('"R²"', True),
    "plain_r2": ("plain R²", True),
    "final_distance": ("final distance (cm)", False),
    "steps_to_1cm": ("steps to 1 cm", False),
    "omniscient_final_distance": ("omniscient final distance (cm)", False),
    "manual_final_distance": ("manual final distance (cm)", False),
}
COLOUR_METRICS = {
    "auc": ("AUC", True),
    "accuracy": ("accuracy", True),
    "final_wrong_fraction": ("wrong colours at the end", False),
    "steps_to_99pct_right": ("steps to 99 % right", False),
    "manual_final_wrong_fraction": ("manual wrong colours at the end", False),
}


def metrics(result: dict) -> dict[str, float | None]:
    """The report's figures of one experiment's results.json (None: a threshold never reached)."""
    cl = result["closed_loop"]
    if "thesis_r2" in result:
        model = cl[EXPERIMENTS[result["experiment"]].model]
        return {
            "thesis_r2": result["thesis_r2"],
            "plain_r2": result["plain_r2"],
            "final_distance": model["final_distance_median"],
            "steps_to_1cm": model["steps_to_1cm"],
            "omniscient_final_distance": cl["omniscient"]["final_distance_median"],
            "manual_final_distance": cl["manual"]["final_distance_median"],
        }
    return {
        "auc": result["auc"],
        "accuracy": result["accuracy"],
        "final_wrong_fraction": cl["colour"]["final_wrong_fraction"],
        "steps_to_99pct_right": cl["colour"]["steps_to_99pct_right"],
        "manual_final_wrong_fraction": cl["manual"]["final_wrong_fraction"],
    }


def _over_seeds(seeds: list[int], values: list[float | None]) -> dict:
    """Per-seed values and the interval over the seeds that have a value (a threshold reached)."""
    reached = [v for v in values if v is not None and math.isfinite(v)]
    return {
        "seeds": seeds,
        "values": values,
        "never": len(values) - len(reached),
        "interval": t_interval(reached).to_json() if reached else None,
    }


def _text(entry: dict, digits: int = 2, scale: float = 1.0) -> str:
    """'mean ± half' of an `_over_seeds` entry, with the seeds that never reached a threshold."""
    i = entry["interval"]
    n = len(entry["values"])
    if i is None:
        return "never"
    half = "" if i["n"] < 2 else f" ± {scale * (i['high'] - i['low']) / 2:.{digits}f}"
    never = f" (never in {entry['never']} / {n})" if entry["never"] else ""
    return f"{scale * i['mean']:.{digits}f}{half}{never}"


def aggregate(by_seed: dict[int, dict[str, dict]]) -> dict[str, dict]:
    """Per experiment: every figure of `metrics` and every scaling point over the seeds that ran it."""
    out: dict[str, dict] = {}
    for name in order():
        seeds = [s for s in by_seed if name in by_seed[s]]
        if not seeds:
            continue
        runs = [by_seed[s][name] for s in seeds]
        per_seed = [metrics(r) for r in runs]
        entry: dict = {
            "description": runs[0]["description"],
            "task": runs[0]["task"],
            "metrics": {k: _over_seeds(seeds, [m[k] for m in per_seed]) for k in per_seed[0]},
        }
        if all("scaling" in r for r in runs):
            s0 = runs[0]["scaling"]
            entry["scaling"] = {"n": s0["n"], "metric": s0["metric"]}
            for ctrl in (EXPERIMENTS[name].model, "manual"):
                entry["scaling"][ctrl] = [
                    _over_seeds(seeds, [r["scaling"][ctrl][i] for r in runs]) for i in range(len(s0["n"]))
                ]
        out[name] = entry
    return out


def pair_claims(by_seed: dict[int, dict[str, dict]]) -> dict[str, dict]:
    """Per pair dk / ck run with the same seeds: whether communication beats its distributed twin on
    "R²" and on final distance beyond the confidence interval of the paired difference (c - d)."""
    out: dict[str, dict] = {}
    for k in range(1, 19):
        d, c = f"d{k}", f"c{k}"
        seeds = [s for s in by_seed if d in by_seed[s] and c in by_seed[s]]
        if not seeds:
            continue
        md = [metrics(by_seed[s][d]) for s in seeds]
        mc = [metrics(by_seed[s][c]) for s in seeds]
        entry: dict = {"seeds": seeds}
        for key in ("thesis_r2", "final_distance"):
            # A seed without a finite figure for one twin (a constant prediction has no "R²") drops out.
            both = [(x[key], y[key]) for x, y in zip(md, mc) if math.isfinite(x[key]) and math.isfinite(y[key])]
            claim = beats([x for x, _ in both], [y for _, y in both], higher_is_better=DISTRIBUTE_METRICS[key][1])
            entry[key] = {"distributed": [m[key] for m in md], "communication": [m[key] for m in mc],
                          "difference": claim.difference.to_json(), "verdict": claim.verdict}  # fmt: skip
        entry["steps_to_1cm"] = {"distributed": [m["steps_to_1cm"] for m in md],
                                 "communication": [m["steps_to_1cm"] for m in mc]}  # fmt: skip
        entry["holds"] = all(entry[key]["verdict"] == "better" for key in ("thesis_r2", "final_distance"))
        out[f"{d}/{c}"] = entry
    return out


def _interval_text(i: dict, digits: int = 2, scale: float = 1.0) -> str:
    """'+mean [+low, +high]' of a difference's interval (its mean alone for one seed)."""
    if i["low"] is None:
        return f"{scale * i['mean']:+.{digits}f}"
    return f"{scale * i['mean']:+.{digits}f} [{scale * i['low']:+.{digits}f}, {scale * i['high']:+.{digits}f}]"


def write_seeds_report(
    by_seed: dict[int, dict[str, dict]], root: Path, preset: Preset, seconds: float, ran: int
) -> Path:
    """The report of a reproduction over several seeds: `root/report.md` with means and 95 %
    confidence intervals, and `root/report.json` with every seed's figures, the intervals and the
    claims. `seconds` is the wall time of the command, which ran `ran` (experiment, seed) pairs and
    reused the others."""
    seeds = list(by_seed)
    split = {s: _split(r) for s, r in by_seed.items()}
    arena = {s: a for s, (_, a) in split.items() if a}
    by_seed = {s: r for s, (r, _) in split.items()}
    agg, claims = aggregate(by_seed), pair_claims(by_seed)
    pairs = sum(len(v) for v in by_seed.values()) + sum(len(v) for v in arena.values())
    own = sum(r.get("seconds", 0.0) for v in [*by_seed.values(), *arena.values()] for r in v.values())
    seed_text = ", ".join(str(s) for s in seeds)
    made_on = platforms([r for v in [*by_seed.values(), *arena.values()] for r in v.values()])
    lines = [
        f"# Reproduction report (preset `{preset.name}`, seeds {seed_text})",
        "",
        (
            (f"{len(agg)} experiments over {len(seeds)} seeds, {preset.runs} demonstration runs each, {preset.eval_runs} "
             "closed-loop runs per controller on the same rows" if agg else
             f"{sum(len(v) for v in arena.values())} jobs of the 2-D grid over {len(seeds)} seeds")
            + f". This command ran {ran} of the {pairs} (experiment, "
            f"seed) pairs in {seconds:.0f} s wall time{' and reused the others' if ran < pairs else ''}; the "
            "experiments' own wall times add up "
            f"to {own:.0f} s. Each seed is a replicate "
            f"of the whole pipeline: its demonstrations, training and closed-loop rows (seed + {EVALUATION}); "
            "every seed's outputs are under `seed-<seed>/`."
        ),
        "",
        *platform_lines(made_on),
        *([] if not agg else [
            (f"Figures are the mean over seeds ± the half-width of its {100 * LEVEL:.0f} % confidence interval, "
            "Student t with n - 1 degrees of freedom (mean ± t · s / √n over the n seeds); a figure without ± "
            "comes from one seed. A threshold some seeds never reach is averaged over the others, with the count "
            "of those that never did. `report.json` holds every seed's values. Distances are the closed-loop "
            'median over runs of each run\'s median |x - goal| (the honest statistic); "R²" is the thesis\'s score.')
        ]),
    ]
    dist = [n for n in agg if agg[n]["task"] == "distribute"]
    colour = [n for n in agg if agg[n]["task"] == "colour"]
    if dist:
        lines += ["", "## Distribute", "",
                  '| experiment | setting | seeds | "R²" | plain R² | final distance (cm) | steps to 1 cm | omniscient / manual final (cm) | thesis |',
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name in dist:
            m = agg[name]["metrics"]
            lines.append(
                f"| {name} | {agg[name]['description']} | {len(m['thesis_r2']['values'])} | {_text(m['thesis_r2'])} | "
                f"{_text(m['plain_r2'])} | {_text(m['final_distance'])} | {_text(m['steps_to_1cm'], 1)} | "
                f"{_text(m['omniscient_final_distance'])} / {_text(m['manual_final_distance'])} | {THESIS.get(name, '')} |"
            )
    if colour:
        lines += ["", "## Colour", "",
                  "| experiment | setting | seeds | AUC | accuracy | wrong at the end (%) | steps to 99 % right | manual wrong at the end (%) | thesis |",
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name in colour:
            m = agg[name]["metrics"]
            lines.append(
                f"| {name} | {agg[name]['description']} | {len(m['auc']['values'])} | {_text(m['auc'], 3)} | "
                f"{_text(m['accuracy'], 3)} | {_text(m['final_wrong_fraction'], 1, 100)} | "
                f"{_text(m['steps_to_99pct_right'], 1)} | {_text(m['manual_final_wrong_fraction'], 1, 100)} | "
                f"{THESIS.get(name, '')} |"
            )
    scaled = [n for n in agg if "scaling" in agg[n]]
    for name in scaled:
        s = agg[name]["scaling"]
        colour_task = agg[name]["task"] == "colour"
        unit = "wrong colours at the end (%)" if colour_task else "final distance (cm)"
        lines += ["", f"### Scaling of {name}: {unit}, gap 5 - 24", "",
                  "| controller | " + " | ".join(f"N = {n}" for n in s["n"]) + " |",
                  "|---|" + "---|" * len(s["n"])]  # fmt: skip
        for ctrl in (EXPERIMENTS[name].model, "manual"):
            cells = [_text(e, 1, 100) if colour_task else _text(e) for e in s[ctrl]]
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
    if claims:
        held = [p for p, e in claims.items() if e["holds"]]
        lines += ["", "## Communication against its distributed twin, beyond the confidence interval", "",
                  (f"The paired difference c - d over the seeds both ran (the twins of a seed share their data and "
                  f"their closed-loop rows), its mean and {100 * LEVEL:.0f} % confidence interval. \"better\": the "
                  "interval excludes 0 on communication's side; \"worse\": on distributed's side; \"within CI\": it "
                  "holds 0."),
                  "",
                  (f"Communication beats its twin beyond the interval on both figures in {len(held)} / {len(claims)} "
                  f"pairs; on \"R²\" in {sum(e['thesis_r2']['verdict'] == 'better' for e in claims.values())}, on final "
                  f"distance in {sum(e['final_distance']['verdict'] == 'better' for e in claims.values())}."),
                  "",
                  '| pair | seeds | "R²" d → c | Δ "R²" | verdict | final distance d → c (cm) | Δ distance (cm) | verdict | steps to 1 cm d → c | beats on both |',
                  "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for pair, e in claims.items():
            d, c = pair.split("/")
            # The twins' figures over the seeds both ran, those of the paired difference.
            md, mc = ({k: _over_seeds(e["seeds"], e[k][side]) for k in ("thesis_r2", "final_distance", "steps_to_1cm")}
                      for side in ("distributed", "communication"))  # fmt: skip
            lines.append(
                f"| {d} / {c} | {len(e['seeds'])} | {_text(md['thesis_r2'])} → {_text(mc['thesis_r2'])} | "
                f"{_interval_text(e['thesis_r2']['difference'])} | {e['thesis_r2']['verdict']} | "
                f"{_text(md['final_distance'])} → {_text(mc['final_distance'])} | "
                f"{_interval_text(e['final_distance']['difference'])} | {e['final_distance']['verdict']} | "
                f"{_text(md['steps_to_1cm'], 1)} → {_text(mc['steps_to_1cm'], 1)} | {'yes' if e['holds'] else 'no'} |"
            )
    columns = compared_columns(preset, by_seed, root)
    lines += comparison(preset, columns, root)
    lines += comparison_lines(by_seed)
    if agg:
        lines += ["", f"## Figures (seed {seeds[0]})", ""]
    for name in agg:
        folder = f"seed-{seeds[0]}/experiments/{name}"
        lines += [f"### {name}: {agg[name]['description']}", ""]
        lines += [f"![{name} {png.stem}]({folder}/{png.name})" for png in sorted((root / folder).glob("*.png"))]
        lines.append("")
    if arena:
        lines += arena_report.lines(arena, root, preset, {s: root / f"seed-{s}" for s in arena})
    record = {"preset": preset.name, "preset_config": preset.record(), "package_version": __version__,
              "seeds": seeds, "platforms": made_on, "seconds": seconds, "ran": ran, "experiment_seconds": own, "level": LEVEL,
              "interval": "Student t over seeds: mean ± t(n - 1) · s / √n",
              "experiments": agg, "pairs": claims, "imitation_vs_rl": comparison_rows(by_seed),
              "side_by_side": side_by_side(preset, columns),
              **({"arena": arena_report.record(arena), "arena_sizes": arena_report.sizes(preset),
                  "arena_cost": arena_report.cost(arena)} if arena else {})}  # fmt: skip
    write_atomic(root / "report.json", json.dumps(record, indent=1))
    path = root / "report.md"
    write_atomic(path, "\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------- presets side by side
def seed_of(results: dict[str, dict]) -> int:
    """The seed of a single-seed reproduction's results (0 for none)."""
    return next((r.get("seed", 0) for r in results.values()), 0)


def sibling_results(folder: Path, preset_name: str, seeds: list[int]) -> dict[int, dict[str, dict]]:
    """The results of preset `preset_name` found in `folder` for each of `seeds`: a single-seed
    reproduction (folder/experiments/) or one over seeds (folder/seed-<seed>/experiments/).
    Results of another preset or seed, and unreadable files, are left out."""
    out: dict[int, dict[str, dict]] = {}
    for seed in seeds:
        found: dict[str, dict] = {}
        for base in (folder / f"seed-{seed}", folder):
            for name in order():
                if name in found:
                    continue
                try:
                    r = json.loads((base / "experiments" / name / "results.json").read_text())
                except (OSError, ValueError, RecursionError):
                    continue
                if isinstance(r, dict) and r.get("preset") == preset_name and r.get("seed", 0) == seed:
                    found[name] = r
        if found:
            out[seed] = found
    return out


def _mean_text(values: list[float | None], digits: int, scale: float = 1.0) -> str:
    """The mean of the figures that were run (None: not run, e.g. no N = 50 in the scaling study)."""
    ran = [v for v in values if v is not None and math.isfinite(v)]
    if not ran:
        return "—"
    text = f"{scale * sum(ran) / len(ran):.{digits}f}"
    return text if len(ran) == 1 else f"{text} ({len(ran)} seeds)"


def _n50(r: dict, steps: int | None = None) -> float | None:
    """The scaling study's N = 50 figure of the experiment's network, after `steps` (None: the
    table's, 40); None where it was not run."""
    s = r.get("scaling")
    if s is None or 50 not in s["n"]:
        return None
    model = EXPERIMENTS[r["experiment"]].model
    values = s.get(model) if steps is None else s.get("at_steps", {}).get(str(steps), {}).get(model)
    return None if values is None else values[s["n"].index(50)]


def _twin_wins(by_seed: dict[int, dict[str, dict]]) -> str:
    """The pairs in which communication beats its twin on "R²" and final distance: on the means over
    the seeds, and (with two seeds or more) beyond the confidence interval of the paired difference."""
    wins, total = 0, 0
    for k in range(1, 19):
        seeds = [s for s, r in by_seed.items() if f"d{k}" in r and f"c{k}" in r]
        if not seeds:
            continue
        d = [metrics(by_seed[s][f"d{k}"]) for s in seeds]
        c = [metrics(by_seed[s][f"c{k}"]) for s in seeds]
        total += 1
        mean = {key: [sum(m[key] for m in ms) / len(ms) for ms in (d, c)] for key in ("thesis_r2", "final_distance")}
        wins += mean["thesis_r2"][1] > mean["thesis_r2"][0] and mean["final_distance"][1] < mean["final_distance"][0]
    if not total:
        return "—"
    claims = pair_claims(by_seed)
    if all(len(e["seeds"]) < 2 for e in claims.values()):
        return f"{wins} / {total}"
    return f"{wins} / {total} on the means, {sum(e['holds'] for e in claims.values())} / {total} beyond the CI"


def _figures(preset: Preset, name: str) -> list[tuple[str, object, int, float, bool, float | None]]:
    """The figures of experiment `name` set side by side: (label, value of a results.json, digits,
    scale, higher is better, the thesis's figure or None)."""
    paper = THESIS_FIGURES.get(name, {})
    colour = EXPERIMENTS[name].task == "colour"
    if colour:
        out = [("AUC", lambda r: metrics(r)["auc"], 3, 1.0, True, paper.get("auc")),
               ("wrong at the end (%)", lambda r: metrics(r)["final_wrong_fraction"], 1, 100.0, False,
                paper.get("final_wrong_fraction"))]  # fmt: skip
    else:
        out = [('"R²"', lambda r: metrics(r)["thesis_r2"], 2, 1.0, True, paper.get("thesis_r2")),
               ("final distance (cm)", lambda r: metrics(r)["final_distance"], 2, 1.0, False,
                paper.get("final_distance"))]  # fmt: skip
    if name in SCALING:
        scale, digits, unit = (100.0, 1, "% wrong") if colour else (1.0, 2, "cm")
        for i, steps in enumerate(preset.scaling_steps):
            # The first is the scaling study's own figure, which every preset has; later ones only
            # where it was read after more steps.
            out.append((f"N = 50 after {steps} steps ({unit})", lambda r, s=steps if i else None: _n50(r, s), digits,
                        scale, False, paper.get("n50") if i == 0 else None))  # fmt: skip
    return out


def _finite(values: dict[int, float | None]) -> dict[int, float]:
    return {s: v for s, v in values.items() if v is not None and math.isfinite(v)}


def _cell(values: dict[int, float], digits: int, scale: float) -> str:
    """A preset's figure over the seeds that have it, with their count where more than one."""
    if not values:
        return "—"
    text = _text(_over_seeds(list(values), list(values.values())), digits, scale)
    return text if len(values) == 1 else f"{text} ({len(values)} seeds)"


def _against_thesis(
    values: dict[int, float], thesis: float | None, higher_is_better: bool, digits: int, scale: float
) -> str:
    """Whether a preset's figure over seeds is better or worse than the thesis's beyond its interval,
    at the precision the table shows (the thesis's figures are rounded: its AUC "1.0" is not beaten
    by an interval of 0.9996 - 0.9998)."""
    if thesis is None or not values:
        return ""
    i = t_interval(list(values.values()))
    if i.n < 2:
        return "one seed"
    low, high, paper = (round(scale * v, digits) for v in (i.low, i.high, thesis))
    if low <= paper <= high:
        return "within CI"
    return "better" if (i.mean * scale > paper) == higher_is_better else "worse"


def compared_columns(preset: Preset, by_seed: dict[int, dict[str, dict]], root: Path) -> dict[str, dict]:
    """This reproduction's results and those of the presets of `COMPARED_WITH` found in the sibling
    folders `root/../<preset>` for the same seeds, by preset; empty for a preset compared with none."""
    others = COMPARED_WITH.get(preset.name)
    if not others:
        return {}
    return {preset.name: by_seed} | {o: sibling_results(root.parent / o, o, list(by_seed)) for o in others}


def side_by_side(preset: Preset, columns: dict[str, dict]) -> list[dict]:
    """The rows of the presets side by side (`compared_columns`) with the thesis's figures: one per
    figure of each experiment, with every preset's value per seed, whether it is better or worse
    than the thesis's figure beyond its interval, and the paired difference of this preset against
    each other one over the seeds both ran (a seed gives both the same closed-loop rows)."""
    if not columns:
        return []
    by_seed, others = columns[preset.name], [c for c in columns if c != preset.name]
    rows = []
    for name in (n for n in order() if any(n in r for r in by_seed.values())):
        for label, value, digits, scale, higher, thesis in _figures(preset, name):
            per = {c: _finite({s: value(r[name]) for s, r in col.items() if name in r}) for c, col in columns.items()}
            row: dict = {"experiment": name, "figure": label, "digits": digits, "scale": scale,
                         "higher_is_better": higher, "thesis": thesis,
                         "values": {c: {str(s): v for s, v in vals.items()} for c, vals in per.items()},
                         "against_thesis": {c: _against_thesis(vals, thesis, higher, digits, scale)
                                            for c, vals in per.items()},
                         "difference": {}}  # fmt: skip
            for o in others:
                both = [s for s in per[preset.name] if s in per[o]]
                if both:
                    claim = beats([per[o][s] for s in both], [per[preset.name][s] for s in both], higher_is_better=higher)
                    row["difference"][o] = {"seeds": both, "difference": claim.difference.to_json(), "verdict": claim.verdict}
            rows.append(row)
    return rows


def _difference_text(entry: dict | None, digits: int, scale: float) -> str:
    if entry is None:
        return "—"
    return f"{_interval_text(entry['difference'], digits, scale)} ({entry['verdict']})"


def comparison(preset: Preset, columns: dict[str, dict], root: Path) -> list[str]:
    """Markdown lines of `side_by_side`: one column per preset of `columns` (`compared_columns`),
    the thesis's figure, and the paired difference against each other preset; empty for none."""
    if not columns:
        return []
    seeds, others = list(columns[preset.name]), [c for c in columns if c != preset.name]
    rows = side_by_side(preset, columns)
    found = [o for o in others if columns[o]]
    lines = ["", f"## `{preset.name}` beside {', '.join(f'`{o}`' for o in others)} and the thesis", "",
             (f"Each figure is the mean over the seeds each preset ran of seeds {', '.join(map(str, seeds))}, with "
              f"the half-width of its {100 * LEVEL:.0f} % confidence interval where there are two seeds or more. "
              f"\"better\" / \"worse\" after a figure: its interval excludes the thesis's figure on the better / "
              f"worse side (no mark: the interval holds it, or one seed). The last columns are the paired "
              f"difference `{preset.name}` minus the other preset over the seeds both ran, its interval and the same "
              f"verdict for `{preset.name}`. The other presets are read from "
              f"{', '.join(f'`{root.parent / o}`' for o in others)}: run `thymio-swarm reproduce ... --preset P` "
              f"with the default root (or `--root {root.parent}/P`) to fill their columns; — marks a figure not "
              f"run. The thesis column is its text or plots (docs/thesis-results.md)."
              + ("" if found else " No results of the other presets were found.")),
             "", f"| experiment | figure | {' | '.join(f'`{c}`' for c in columns)} | thesis | "
             + " | ".join(f"`{preset.name}` − `{o}`" for o in others) + " |",
             "|---|---|" + "---|" * (len(columns) + 1 + len(others))]  # fmt: skip
    for row in rows:
        digits, scale = row["digits"], row["scale"]
        cells = []
        for c in columns:
            text = _cell({int(s): v for s, v in row["values"][c].items()}, digits, scale)
            verdict = row["against_thesis"][c]
            cells.append(f"{text}; {verdict}" if verdict in ("better", "worse") else text)
        paper = "" if row["thesis"] is None else f"{scale * row['thesis']:.{digits}f}"
        diffs = [_difference_text(row["difference"].get(o), digits, scale) for o in others]
        lines.append(f"| {row['experiment']} | {row['figure']} | {' | '.join(cells)} | {paper} | {' | '.join(diffs)} |")
    lines.append(f"| d / c | communication beats its twin (\"R²\" and distance) | "
                 f"{' | '.join(_twin_wins(col) for col in columns.values())} | |" + " |" * len(others))  # fmt: skip
    return lines
