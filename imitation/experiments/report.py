"""The reproduction report: our figures beside the thesis's (SPEC 5.7), in Markdown."""

from __future__ import annotations

from pathlib import Path

from ..files import write_atomic
from .grid import EXPERIMENTS, Preset, order

#: SPEC 5.7, what the thesis reports.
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


def write_report(results: dict[str, dict], root: Path, preset: Preset, seconds: float) -> Path:
    """A Markdown report: our figures beside the thesis's (SPEC 5.7), with links to the plots."""
    lines = [
        f"# Reproduction report (preset `{preset.name}`)",
        "",
        (
            f"{len(results)} experiments, {preset.runs} demonstration runs each, {preset.eval_runs} closed-loop runs "
            f"per controller on the same rows; wall time {seconds:.0f} s."
        ),
        "",
        (
            "Distances are the closed-loop median over runs of each run's median |x - goal| over its agents, with "
            'finished runs kept at their final value (the honest statistic). "R²" is the thesis\'s score (squared '
            "correlation of predicted and expert speed on the validation runs); plain is the coefficient of "
            "determination."
        ),
        "",
        "| experiment | setting | ours | thesis (SPEC 5.7) |",
        "|---|---|---|---|",
    ]
    for row in summary_rows(results):
        lines.append(
            f"| [{row['experiment']}](experiments/{row['experiment']}/) | {row['description']} | {row['ours']} | {row['thesis']} |"
        )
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
    lines += ["", "## Figures", ""]
    for name in (n for n in order() if n in results):
        lines.append(f"### {name}: {results[name]['description']}")
        lines.append("")
        for png in sorted((root / "experiments" / name).glob("*.png")):
            lines.append(f"![{name} {png.stem}](experiments/{name}/{png.name})")
        lines.append("")
    path = root / "report.md"
    write_atomic(path, "\n".join(lines) + "\n")
    return path
