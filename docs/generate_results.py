"""Write the Results page (docs/results.md) and its figures from the results files in docs/results/.

    python docs/generate_results.py            # rewrite docs/results.md and docs/results/*.png
    python docs/generate_results.py --check    # exit 1, naming what differs, if they are out of date

Every number and figure on the page is read from one of the JSON files below, each written by the
command stated beside it; nothing on the page is typed by hand. To update a result, rerun its
command, copy the JSON it wrote into docs/results/ and run this script.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

DOCS = Path(__file__).resolve().parent
RESULTS = DOCS / "results"
PAGE = DOCS / "results.md"

#: The results files, and the command that wrote each (run from the repository's root).
SOURCES = {
    "reproduction_quick.json": "thymio-swarm reproduce all rl --quick --seeds 0 --root runs/quick "
    "&& cp runs/quick/report.json docs/results/reproduction_quick.json",
    "rl_mappo_distribute.json": "python examples/rl_mappo_distribute.py --out runs/rl "
    "&& cp runs/rl/rl_mappo_distribute.json docs/results/",
    "rl_mappo_colour.json": "python examples/rl_mappo_colour.py --out runs/rl "
    "&& cp runs/rl/rl_mappo_colour.json docs/results/",
}


def _mean(entry: dict) -> float | None:
    """The mean over seeds of one metric of the reproduction report (None if no seed reached it)."""
    return entry["interval"]["mean"] if entry["interval"] else None


def _num(value: float | None, digits: int = 2, scale: float = 1.0, never: str = "never") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return never
    return f"{scale * value:.{digits}f}"


def _metric(entry: dict, digits: int = 2, scale: float = 1.0) -> str:
    """A metric's mean with its confidence interval's half-width where there are several seeds."""
    text = _num(_mean(entry), digits, scale)
    i = entry["interval"]
    if i and i["low"] is not None and i["high"] is not None:
        text += f" ± {scale * (i['high'] - i['low']) / 2:.{digits}f}"
    if entry.get("never") and _mean(entry) is not None:
        text += f" ({entry['never']} never)"
    return text


def _source(name: str) -> list[str]:
    return [f"From [`results/{name}`](results/{name}), written by `{SOURCES[name]}`.", ""]


def _png(fig: plt.Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def reproduction(report: dict, figures: dict[str, bytes]) -> list[str]:
    """The experiment grid of one preset: tables of every experiment, the scaling study and the
    comparison with MAPPO, and a figure of the scaling study."""
    exps = report["experiments"]
    seeds = ", ".join(str(s) for s in report["seeds"])
    platform = report["platforms"][0] if report["platforms"] else {}
    lines = [
        f"## The experiment grid, preset `{report['preset']}`",
        "",
        *_source("reproduction_quick.json"),
        (
            f"{len(exps)} experiments ([the experiment grid](experiment-grid.md)), seed {seeds}, "
            f"{report['preset_config']['runs']} demonstration runs each and "
            f"{report['preset_config']['eval_runs']} closed-loop runs per controller on the same rows; "
            f"{report['seconds']:.0f} s wall time on {platform.get('processor', 'an unnamed processor')} "
            f"(torch {platform.get('torch', '?')}, package {report['package_version']}). "
            "The final distance is the median over runs of each run's median distance to goal at the "
            'end; "R²" is the thesis\'s score ([the evaluation](evaluation.md)); the thesis\'s own '
            "figures are in [what the thesis reports](thesis-results.md). The quick preset is small: "
            "[reproducing the thesis](reproduction.md) runs the full-size ones."
        ),
        "",
        "### Task distribute",
        "",
        '| experiment | setting | "R²" | final distance (cm) | steps to 1 cm | omniscient / manual final (cm) |',
        "|---|---|---|---|---|---|",
    ]
    for name, e in exps.items():
        if e["task"] != "distribute":
            continue
        m = e["metrics"]
        lines.append(
            f"| {name} | {e['description']} | {_metric(m['thesis_r2'])} | {_metric(m['final_distance'])} | "
            f"{_metric(m['steps_to_1cm'], 0)} | {_metric(m['omniscient_final_distance'])} / "
            f"{_metric(m['manual_final_distance'])} |"
        )
    lines += [
        "",
        "### Task colour",
        "",
        "| experiment | setting | AUC | wrong at the end (%) | steps to 99 % right | manual wrong at the end (%) |",
        "|---|---|---|---|---|---|",
    ]
    for name, e in exps.items():
        if e["task"] != "colour":
            continue
        m = e["metrics"]
        lines.append(
            f"| {name} | {e['description']} | {_metric(m['auc'], 3)} | {_metric(m['final_wrong_fraction'], 1, 100)} | "
            f"{_metric(m['steps_to_99pct_right'], 0)} | {_metric(m['manual_final_wrong_fraction'], 1, 100)} |"
        )
    scaled = [n for n, e in exps.items() if "scaling" in e]
    if scaled:
        fig, axes = plt.subplots(1, len(scaled), figsize=(4 * len(scaled), 3.2), squeeze=False)
        lines += ["", "### Scaling to longer rows", "",
                  "The networks trained on rows of 5 to 10 robots, run on longer rows (gaps 5 to 24 cm).", "",
                  "| experiment | controller | " + " | ".join(f"N = {n}" for n in exps[scaled[0]]["scaling"]["n"]) + " |",
                  "|---|---|" + "---|" * len(exps[scaled[0]]["scaling"]["n"])]  # fmt: skip
        for ax, name in zip(axes[0], scaled, strict=True):
            s = exps[name]["scaling"]
            colour = exps[name]["task"] == "colour"
            scale, unit = (100, "wrong colours at the end (%)") if colour else (1, "final distance (cm)")
            for ctrl in [k for k in s if k not in ("n", "metric")]:
                values = [_mean(e) for e in s[ctrl]]
                lines.append(f"| {name} | {ctrl} | " + " | ".join(_num(v, 1 if colour else 2, scale) for v in values) + " |")
                ax.plot(s["n"], [scale * v if v is not None else np.nan for v in values], marker="o", label=ctrl)
            ax.set(title=name, xlabel="N robots", ylabel=unit, xscale="log")
            ax.set_xticks(s["n"], [str(n) for n in s["n"]])
            ax.minorticks_off()
            ax.legend()
        fig.tight_layout()
        figures["scaling_quick.png"] = _png(fig)
        lines += ["", "![Scaling of the networks to longer rows](results/scaling_quick.png)", ""]
    rows = report.get("imitation_vs_rl") or []
    if rows:
        lines += ["### Imitation against MAPPO", "",
                  ("Each setting's controllers on the same closed-loop rows: the omniscient expert, the hand-written "
                  "controller, the imitation networks and MAPPO trained from reward ([imitation learning]"
                  "(imitation.md#imitation-against-reinforcement-learning))."), "",
                  "| setting | controller | from | final distance (cm) or wrong colours (%) | runs never solved |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for r in rows:
            v = r["values"]
            if "final_distance_median" in v:
                figure = _num(float(np.mean(v["final_distance_median"])))
            else:
                figure = _num(float(np.mean(v["final_wrong_fraction"])), 1, 100)
            never = _num(float(np.mean(v["unfinished_runs"])), 0)
            lines.append(f"| {r['setting']} | {r['controller']} | {r['from']} | {figure} | {never} |")
        lines.append("")
    return lines


def mappo_distribute(r: dict, figures: dict[str, bytes]) -> list[str]:
    a = r["args"]
    frames = a["frames_per_batch"] * a["iterations"]
    curve = [p for p in r["curve"] if "validation" in p]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot([p["frames"] for p in curve], [p["validation"] for p in curve], marker=".")
    ax.set(xlabel="frames (row-steps)", ylabel="median final distance (cm)", yscale="log",
           title=f"MAPPO, distribute, N = {r['env_kwargs']['n_robots']}: validation rows")  # fmt: skip
    fig.tight_layout()
    figures["rl_mappo_distribute.png"] = _png(fig)
    return [
        "## MAPPO on task distribute",
        "",
        *_source("rl_mappo_distribute.json"),
        (
            f"`examples/rl_mappo_distribute.py` ([a first MAPPO run](getting-started-mappo.md)): "
            f"{a['algorithm'].upper()}, N = {r['env_kwargs']['n_robots']}, average gap {r['env_kwargs']['avg_gap']} cm, "
            f"{a['iterations']} iterations of {a['frames_per_batch']:,} frames ({frames:,} in all), seed {a['seed']}, "
            f"package {r['version']}. Evaluation on {a['eval_rows']} rows of seed {a['eval_seed']}, which nothing "
            "was tuned on, with the policy's mean action; per row, the median distance to goal over its agents at "
            "the end of its first episode."
        ),
        "",
        "| median final distance (cm) | mean final distance (cm) | rows within 0.1 cm | training wall time (s) | frames/s |",
        "|---|---|---|---|---|",
        (f"| {r['eval_median_final_distance_cm']:.3f} | {r['eval_mean_final_distance_cm']:.3f} | "
        f"{100 * r['eval_solved_fraction']:.0f} % | {r['train_seconds']:.0f} | {r['frames_per_s']:,.0f} |"),
        "",
        "![MAPPO learning curve on task distribute](results/rl_mappo_distribute.png)",
        "",
    ]


def mappo_colour(r: dict, figures: dict[str, bytes]) -> list[str]:
    a = r["args"]
    wrong = r["eval_wrong_fraction"]
    curve = [p for p in r["curve"] if "validation" in p]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot([p["frames"] for p in curve], [100 * p["validation"] for p in curve], marker=".")
    ax.set(xlabel="frames (row-steps)", ylabel="wrong colours at the end (%)",
           title=f"MAPPO, colour, N = {r['env_kwargs']['n_robots']}: validation rows")  # fmt: skip
    fig.tight_layout()
    figures["rl_mappo_colour.png"] = _png(fig)
    lines = [
        "## MAPPO on task colour",
        "",
        *_source("rl_mappo_colour.json"),
        (
            f"`examples/rl_mappo_colour.py`: N = {r['env_kwargs']['n_robots']}, {a['iterations']} iterations, "
            f"seed {a['seed']}, package {r['version']}; wrong colours at the last step over {a['eval_rows']} "
            f"evaluation rows of seed {a['eval_seed']}, beside uniformly random colours and the hand-written "
            "counting protocol on the same rows. Blanking the payloads the robots receive shows how much the "
            "learned policy relies on its messages."
        ),
        "",
        "| controller | wrong colours at the end (%) |",
        "|---|---|",
    ]
    lines += [f"| {name} | {100 * value:.1f} |" for name, value in wrong.items()]
    return lines + ["", "![MAPPO learning curve on task colour](results/rl_mappo_colour.png)", ""]


def generate(results: Path = RESULTS) -> tuple[str, dict[str, bytes]]:
    """The page's Markdown and its figures (file name -> PNG bytes), from the results files in `results`."""
    load = {name: json.loads((results / name).read_text()) for name in SOURCES}
    figures: dict[str, bytes] = {}
    lines = [
        "# Results",
        "",
        "<!-- Written by docs/generate_results.py from docs/results/*.json: edit those, not this page. -->",
        "",
        ("What the package's controllers and learners get, each figure read from a results file kept in the "
        "repository and written by the command stated beside it. `python docs/generate_results.py` writes this "
        "page and its figures from those files; the test suite fails when they disagree. What changed between "
        "versions is in the [changelog](changelog.md)."),
        "",
    ]
    lines += reproduction(load["reproduction_quick.json"], figures)
    lines += mappo_distribute(load["rl_mappo_distribute.json"], figures)
    lines += mappo_colour(load["rl_mappo_colour.json"], figures)
    return "\n".join(lines).rstrip() + "\n", figures


def differences(page: str, figures: dict[str, bytes], docs: Path = DOCS) -> list[str]:
    """What differs between the generated page and figures and those under `docs`."""
    found = []
    written = docs / "results.md"
    if not written.exists() or written.read_text() != page:
        found.append(f"{written} differs from what its results files give")
    for name, png in figures.items():
        path = docs / "results" / name
        if not path.exists():
            found.append(f"{path} is missing")
            continue
        ours = plt.imread(io.BytesIO(png), format="png")
        theirs = plt.imread(path, format="png")
        if ours.shape != theirs.shape or not np.array_equal(ours, theirs):
            found.append(f"{path} differs from what its results file gives")
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="only check that the page and figures are up to date")
    args = parser.parse_args()
    page, figures = generate()
    if args.check:
        found = differences(page, figures)
        for line in found:
            print(line, file=sys.stderr)
        return 1 if found else 0
    PAGE.write_text(page)
    for name, png in figures.items():
        (RESULTS / name).write_bytes(png)
    print(f"wrote {PAGE} and {len(figures)} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
