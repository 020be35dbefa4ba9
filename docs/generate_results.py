"""Write the Results page (docs/results.md) and its figures from the results files in docs/results/.

    python docs/generate_results.py            # rewrite docs/results.md and docs/results/*.png
    python docs/generate_results.py --check    # exit 1, naming what differs, if they are out of date

Every number and figure on the page is read from one of the JSON files below, each written by the
command stated beside it (`SOURCES`); nothing on the page is typed by hand. To update a result, or
to add one that is marked not measured, rerun its command, copy the JSON it wrote into
docs/results/ under the name `SOURCES` gives it and run this script. The files are read by name,
and a field the generator does not know is kept (a benchmark's new figure becomes a column), so
results files of a newer version of a script need no change here.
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

#: The reproduction reports, by preset: the command that writes each one's report.json (run from
#: the repository's root), copied to docs/results/reproduction_<preset>.json. A preset whose file is
#: not here is listed on the page as not measured.
REPORTS = {
    "quick": "thymio-swarm reproduce all rl --quick --seeds 0 --root runs/quick",
    "fast": "thymio-swarm reproduce all rl --preset fast --seeds 0 --root runs/fast",
    "thesis-fixed": "thymio-swarm reproduce all --preset thesis-fixed --seeds 0 --root runs/thesis-fixed",
    "thesis-bptt": "thymio-swarm reproduce all --preset thesis-bptt --seeds 0 --root runs/thesis-bptt",
    "thesis": "thymio-swarm reproduce all --preset thesis --seeds 0 --root runs/thesis",
    "beyond": "thymio-swarm reproduce all --preset beyond --seeds 0 1 2 --root runs/beyond",
}

#: The 2-D grid's reports, by file: the section's title and the command that writes its report.json.
ARENA_REPORTS = {
    "reproduction_2d_fast.json": ("The 2-D grid, preset `fast`, seeds 0, 1, 2",
                                  ("thymio-swarm reproduce all-2d --seeds 0 1 2 --root runs/fast-2d "
                                  "&& cp runs/fast-2d/report.json docs/results/reproduction_2d_fast.json")),
}

#: The MAPPO baselines of the `fast` preset, seed 0: each experiment's own results.json.
BASELINES = {
    name: f"thymio-swarm reproduce r10 r18 rv9 --preset fast --root runs/fast "
    f"&& cp runs/fast/experiments/{name}/results.json docs/results/mappo_fast_{name}.json"
    for name in ("r10", "r18", "rv9")
}

#: The benchmarks (benchmarks/*.py), by the results file each writes to benchmarks/results/ and is
#: copied from: a title and the command. A file's tables are whatever rows it holds, so a benchmark
#: that records a new figure shows it without a change here.
BENCHMARKS = {
    "sim_speed.json": ("Simulator speed", "python benchmarks/sim_speed.py --repeats 5 --seconds 0.3 --sizes 5 10 50 200"),
    "arena_speed.json": ("Simulator speed in an arena", "python benchmarks/arena_speed.py --repeats 7 --baseline-src <an older tree>"),
    "arena_env_speed.json": ("The batched 2-D env on the arena scene", "python benchmarks/arena_env_speed.py"),
    "arena_controllers.json": ("The 2-D tasks' controllers", "python benchmarks/arena_controllers.py"),
    "first_step.json": ("The first step", "python benchmarks/first_step.py --repeats 3 --workers 2 --baseline-src <an older tree>"),
    "vs_vmas.json": ("Batched env against VMAS", "python benchmarks/vs_vmas.py --repeats 5 --steps 50 --breakdown"),
    "vs_vmas_16.json": ("Batched env against VMAS at 16 agents",
                        ("python benchmarks/vs_vmas.py --repeats 7 --steps 30 --envs 256 --sizes 18 --rows 256 "
                         "--out benchmarks/results/vs_vmas_16.json")),
    "env_speed.json": ("Environment speed", "python benchmarks/env_speed.py --repeats 5 --steps 400"),
    "collect_speed.json": ("Collection speed", "python benchmarks/collect_speed.py --quick --repeats 5"),
    "train_speed.json": ("Training speed", "python benchmarks/train_speed.py"),
    "train_speed_seeds.json": ("Seeds trained together",
                               "python benchmarks/train_speed.py --seeds 3 --runs 1000 --epochs 2 --repeats 3"),
    "rl_speed.json": ("Reinforcement learning speed", "python benchmarks/rl_speed.py --repeats 3 --iterations 4"),
    "soak.json": ("Memory soak", ("python benchmarks/soak.py --targets world arena batched --steps 1000000 "
                  "--seconds 100 --warmup 50000 --every 50000")),
    "ray_quick_grid.json": ("The quick grid on Ray", "python benchmarks/ray_quick_grid.py"),
}  # fmt: skip

#: The runs of studies/spread_training.py behind docs/reproduction-2d.md's table: variant and settings.
SPREAD_VARIANTS = (
    "grid", "cosine --schedule cosine", "h128 --hidden 128", "cosine-h128 --schedule cosine --hidden 128",
    "grid --seed 1", "cosine-h128 --schedule cosine --hidden 128 --seed 1",
    "grid --seed 2", "cosine-h128 --schedule cosine --hidden 128 --seed 2",
)  # fmt: skip

#: The research scripts (studies/*.py) whose results file the page shows, by that file (written to
#: studies/results/ and copied from there): a title and the command.
STUDIES = {
    "majority_reach.json": ("What messages can tell in majority ([majority](majority.md#what-messages-can-tell))",
                            "python studies/majority_reach.py"),
    "spread_training.json": ("Spread's training on the validation rows ([2-D reproduction](reproduction-2d.md#presets))",
                             " && ".join(f"python studies/spread_training.py --variant {v}" for v in SPREAD_VARIANTS)),
}  # fmt: skip

#: Every results file the page can read, and the command that wrote it. Only those present are read.
SOURCES = {
    **{f"reproduction_{preset}.json": f"{command} && cp {command.split('--root ')[1]}/report.json "
       f"docs/results/reproduction_{preset}.json" for preset, command in REPORTS.items()},
    **{f"mappo_fast_{name}.json": command for name, command in BASELINES.items()},
    **{name: command for name, (_, command) in ARENA_REPORTS.items()},
    "rl_mappo_distribute.json": "python examples/rl_mappo_distribute.py --out runs/rl "
    "&& cp runs/rl/rl_mappo_distribute.json docs/results/",
    "rl_mappo_colour.json": "python examples/rl_mappo_colour.py --out runs/rl "
    "&& cp runs/rl/rl_mappo_colour.json docs/results/",
    **{name: f"{command} && cp benchmarks/results/{name} docs/results/" for name, (_, command) in BENCHMARKS.items()},
    **{name: f"{command} && cp studies/results/{name} docs/results/" for name, (_, command) in STUDIES.items()},
}  # fmt: skip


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


def _not_measured(name: str, what: str) -> list[str]:
    return [f"Not measured: {what} has no results file in the repository. `{SOURCES[name]}` writes it.", ""]


def _pairs(report: dict) -> list[str]:
    """Each pair of twins: communication minus its distributed twin, on "R²" and final distance."""
    pairs = report.get("pairs") or {}
    if not pairs:
        return []
    several = len(report["seeds"]) > 1
    lines = ["### Communication against its distributed twin", "",
             ('Per pair, the communication network minus its distributed twin, on "R²" (higher is better) and on '
              "final distance (lower is better)" + (
                  ", with the 95 % Student-t interval of the difference paired over the seeds and its verdict "
                  '("better": communication\'s side of 0; "within CI": the interval holds 0).' if several else
                  "; one seed, so no interval.")), "",
             ('| pair | "R²" c − d | verdict | final distance c − d (cm) | verdict |' if several else
              '| pair | "R²" c − d | final distance c − d (cm) |'),
             "|---|---|---|---|---|" if several else "|---|---|---|"]  # fmt: skip
    won = beyond = 0
    for name, pair in pairs.items():
        r2, dist = pair["thesis_r2"], pair["final_distance"]
        cells = []
        for figure in (r2, dist):
            d = figure["difference"]
            text = f"{d['mean']:+.2f}"
            if d.get("low") is not None and d.get("high") is not None:
                text += f" [{d['low']:+.2f}, {d['high']:+.2f}]"
            cells += [text, figure.get("verdict", "")] if several else [text]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        won += r2["difference"]["mean"] > 0 and dist["difference"]["mean"] < 0
        beyond += bool(pair.get("holds"))
    lines += ["", (f"On the means, communication has the higher \"R²\" and ends closer in {won} of {len(pairs)} pairs"
                   + (f"; beyond the interval on both in {beyond}." if several else "."))]  # fmt: skip
    return lines + [""]


def reproduction(name: str, report: dict, figures: dict[str, bytes]) -> list[str]:
    """The experiment grid of one preset: tables of every experiment, the pairs, the scaling study
    and the comparison with MAPPO, and a figure of the scaling study."""
    exps = report["experiments"]
    preset = report["preset"]
    seeds = ", ".join(str(s) for s in report["seeds"])
    platform = report["platforms"][0] if report["platforms"] else {}
    config = report["preset_config"]
    lines = [
        f"## The experiment grid, preset `{preset}`",
        "",
        *_source(name),
        (
            f"{len(exps)} experiments ([the experiment grid](experiment-grid.md)), seed{'s' if len(report['seeds']) > 1 else ''} "
            f"{seeds}, {config['runs']} demonstration runs each and "
            f"{config['eval_runs']} closed-loop runs per controller on the same rows; "
            f"{report['seconds']:.0f} s wall time for the experiments it ran ({report['experiment_seconds']:.0f} s "
            f"of experiments' own wall time; torch {platform.get('torch', '?')}, package {report['package_version']}). "
            "The final distance is the median over runs of each run's median distance to goal at the "
            "end; \"R²\" is the thesis's score ([the evaluation](evaluation.md)); the thesis's own "
            "figures are in [what the thesis reports](thesis-results.md)."
            + (
                " Over several seeds a figure is the mean ± the half-width of its 95 % Student-t interval."
                if len(report["seeds"]) > 1
                else ""
            )
        ),
        "",
        "### Task distribute",
        "",
        '| experiment | setting | "R²" | final distance (cm) | steps to 1 cm | omniscient / manual final (cm) |',
        "|---|---|---|---|---|---|",
    ]
    for exp, e in exps.items():
        if e["task"] != "distribute":
            continue
        m = e["metrics"]
        lines.append(
            f"| {exp} | {e['description']} | {_metric(m['thesis_r2'])} | {_metric(m['final_distance'])} | "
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
    for exp, e in exps.items():
        if e["task"] != "colour":
            continue
        m = e["metrics"]
        lines.append(
            f"| {exp} | {e['description']} | {_metric(m['auc'], 3)} | {_metric(m['final_wrong_fraction'], 1, 100)} | "
            f"{_metric(m['steps_to_99pct_right'], 0)} | {_metric(m['manual_final_wrong_fraction'], 1, 100)} |"
        )
    lines += ["", *_pairs(report), *side_by_side(report)]
    scaled = [n for n, e in exps.items() if "scaling" in e]
    if scaled:
        figure = f"scaling_{preset}.png"
        fig, axes = plt.subplots(1, len(scaled), figsize=(4 * len(scaled), 3.2), squeeze=False)
        ns = exps[scaled[0]]["scaling"]["n"]
        lines += ["### Scaling to longer rows", "",
                  ("The networks trained on rows of 5 to 10 robots, run on longer rows (gaps 5 to 24 cm), beside "
                  "the hand-written controllers: final distance (cm) for d18 and c18, wrong colours at the end (%) "
                  "for v9."), "",
                  "| experiment | controller | " + " | ".join(f"N = {n}" for n in ns) + " |",
                  "|---|---|" + "---|" * len(ns)]  # fmt: skip
        for ax, exp in zip(axes[0], scaled, strict=True):
            s = exps[exp]["scaling"]
            colour = exps[exp]["task"] == "colour"
            scale, unit = (100, "wrong colours at the end (%)") if colour else (1, "final distance (cm)")
            for ctrl in [k for k in s if k not in ("n", "metric") and isinstance(s[k], list)]:
                values = [_mean(e) for e in s[ctrl]]
                lines.append(
                    f"| {exp} | {ctrl} | "
                    + " | ".join(_num(v, 1 if colour else 2, scale) for v in values)
                    + " |"
                )
                ax.plot(
                    s["n"], [scale * v if v is not None else np.nan for v in values], marker="o", label=ctrl
                )
            ax.set(title=exp, xlabel="N robots", ylabel=unit, xscale="log")
            ax.set_xticks(s["n"], [str(n) for n in s["n"]])
            ax.minorticks_off()
            ax.legend()
        fig.tight_layout()
        figures[figure] = _png(fig)
        lines += ["", f"![Scaling of the networks to longer rows](results/{figure})", ""]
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


def side_by_side(report: dict) -> list[str]:
    """A `beyond` report's figures beside the other presets' (read from their sibling runs) and the
    thesis's, with the paired differences where both presets ran a seed."""
    rows = report.get("side_by_side") or []
    if not rows:
        return []
    presets = list(dict.fromkeys(c for r in rows for c in r["values"]))
    others = list(dict.fromkeys(o for r in rows for o in r.get("difference", {})))
    lines = [f"### `{report['preset']}` beside the other presets and the thesis", "",
             ("Per experiment and figure, the mean over the seeds of each preset that ran it (\"—\": not run there; "
              '"better" / "worse": beyond its interval against the thesis\'s figure), and the paired difference of '
              f"`{report['preset']}` minus each other preset with its 95 % interval and verdict."), "",
             "| experiment | figure | thesis | " + " | ".join(f"`{c}`" for c in presets)
             + "".join(f" | `{report['preset']}` − `{o}`" for o in others) + " |",
             "|---|---|---|" + "---|" * (len(presets) + len(others))]  # fmt: skip
    for r in rows:
        digits, scale = r.get("digits", 2), r.get("scale", 1.0)
        cells = [_num(r.get("thesis"), digits, scale, never="—")]
        for c in presets:
            values = [v for v in r["values"].get(c, {}).values() if v is not None]
            text = _num(float(np.mean(values)), digits, scale) if values else "—"
            verdict = r.get("against_thesis", {}).get(c, "")
            cells.append(f"{text} {verdict}" if verdict in ("better", "worse") else text)
        for o in others:
            d = r.get("difference", {}).get(o)
            if d is None:
                cells.append("")
                continue
            diff = d["difference"]
            text = f"{scale * diff['mean']:+.{digits}f}"
            if diff.get("low") is not None and diff.get("high") is not None:
                text += f" [{scale * diff['low']:+.{digits}f}, {scale * diff['high']:+.{digits}f}]"
            cells.append(f"{text}, {d.get('verdict', '')}")
        lines.append(f"| {r['experiment']} | {r['figure']} | " + " | ".join(cells) + " |")
    return lines + [""]


def baselines(load: dict[str, dict]) -> list[str]:
    """The `fast` preset's MAPPO baselines, seed 0, beside the experts on the same rows."""
    lines = ["## MAPPO baselines, preset `fast`", ""]
    present = [name for name in BASELINES if f"mappo_fast_{name}.json" in load]
    if not present:
        return lines + _not_measured("mappo_fast_r10.json", "the `fast` preset's MAPPO baselines")
    lines += [f"- {_source(f'mappo_fast_{name}.json')[0]}" for name in present]
    first = load[f"mappo_fast_{present[0]}.json"]
    lines += ["", (f"The baselines of the experiment grid ([imitation learning](imitation.md#imitation-against-"
                   f"reinforcement-learning)), seed {first['seed']}, results format {first['results_format']}, "
                   f"package {first['package_version']}: MAPPO trained from reward, and the omniscient and "
                   f"hand-written controllers on the same {first['eval_runs']} closed-loop rows (seed "
                   f"{first['evaluation_seed']}), those the imitation networks beside them are scored on."), "",
              "| baseline | setting | controller | final distance (cm) or wrong colours (%) | steps to 1 cm or to 99 % right | runs never solved | MAPPO's training, CPU s |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in present:
        r = load[f"mappo_fast_{name}.json"]
        for ctrl, c in r["closed_loop"].items():
            if "final_distance_median" in c:
                figure, steps = _num(c["final_distance_median"], 3), _num(c["steps_to_1cm"], 0)
            else:
                figure, steps = _num(c["final_wrong_fraction"], 1, 100), _num(c["steps_to_99pct_right"], 0)
            cpu = f"{r['train_cpu_seconds']:.0f}" if ctrl == "mappo" else ""
            lines.append(f"| {name} | {r['description'].split(', ', 1)[1]} | {ctrl} | {figure} | {steps} | "
                         f"{c['unfinished_runs']} | {cpu} |")  # fmt: skip
    missing = [name for name in BASELINES if name not in present]
    if missing:
        lines += ["", *_not_measured(f"mappo_fast_{missing[0]}.json", ", ".join(missing))]
    return lines + [""]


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
        (
            f"| {r['eval_median_final_distance_cm']:.3f} | {r['eval_mean_final_distance_cm']:.3f} | "
            f"{100 * r['eval_solved_fraction']:.0f} % | {r['train_seconds']:.0f} | {r['frames_per_s']:,.0f} |"
        ),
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


def _cell(value: object) -> str | None:
    """A scalar as a table cell; None for a list or a mapping, which a cell does not show."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "–"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    if isinstance(value, str):
        return value.replace("|", "\\|")
    return None


def _flat(row: dict) -> dict[str, str]:
    """A row's scalar fields as cells, a mean with its interval ({"mean", "ci95"}) as "mean ± ci95", and
    a mapping's other fields one level down as "key.field"."""
    out = {}
    for key, value in row.items():
        if isinstance(value, dict) and set(value) == {"mean", "ci95"} and _cell(value["mean"]) and _cell(value["ci95"]):
            out[key] = f"{_cell(value['mean'])} ± {_cell(value['ci95'])}"
        elif isinstance(value, dict):
            out.update({f"{key}.{k}": c for k, v in value.items() if (c := _cell(v)) is not None})
        elif (c := _cell(value)) is not None:
            out[key] = c
    return out


def _table(rows: list[dict]) -> list[str]:
    """Rows of (flattened) fields as a Markdown table, one column per field any row has."""
    flat = [_flat(r) for r in rows]
    columns = list(dict.fromkeys(k for r in flat for k in r))
    if not columns:
        return []
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns),
            *("| " + " | ".join(r.get(c, "") for c in columns) + " |" for r in flat), ""]  # fmt: skip


def _is_record(value: object) -> bool:
    return isinstance(value, dict) and any(_cell(v) is not None for v in value.values())


def _records(value: object, names: tuple[str, ...] = ()) -> list[dict] | None:
    """A list of records, or records under one or more levels of names (a name column per level,
    headed blank), as table rows; None for anything else."""
    keys = {" " * i: name for i, name in enumerate(names)}
    if _is_record(value):
        return [{**keys, **value}]
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return [{**keys, **v} for v in value]
    if isinstance(value, dict) and value and all(isinstance(v, dict | list) for v in value.values()):
        rows = []
        for name, inner in value.items():
            found = _records(inner, (*names, str(name)))
            if found is None:
                return None
            rows += found
        return rows
    return None


def benchmark(data: object) -> list[str]:
    """A benchmark's results file as tables: each list or mapping of records a table (the results'
    own first, unlabelled), and the file's scalar settings in one line. Unknown fields become columns."""
    if isinstance(data, list):
        data = {"results": data}
    settings, tables = {}, []
    for key, value in data.items():
        if key == "out":
            continue
        rows = None if _is_record(value) else _records(value)
        if rows:
            tables += ([] if key == "results" else [f"`{key}`:", ""]) + _table(rows)
        elif isinstance(value, dict):
            for k, v in value.items():
                if k == "out":
                    continue
                if (c := _cell(v)) is not None:
                    settings[k] = c
                elif isinstance(v, list) and v and all(_cell(x) is not None for x in v):
                    settings[k] = ", ".join(_cell(x) for x in v)
        elif (c := _cell(value)) is not None:
            settings[key] = c
        elif isinstance(value, list) and value and all(_cell(x) is not None for x in value):
            settings[key] = ", ".join(_cell(x) for x in value)
    head = (
        ["Recorded with " + "; ".join(f"{k} = {v}" for k, v in settings.items()) + ".", ""]
        if settings
        else []
    )
    return head + tables


def benchmarks(load: dict[str, object]) -> list[str]:
    """Every benchmark's latest figures, or a line saying that its results file is not here."""
    lines = ["## Benchmarks", "",
             ("The latest figures of each benchmark of [benchmarks](benchmarks.md), as its results file holds them "
             "(speeds are CPU-time figures; on a shared machine compare figures of the same file only)."), ""]  # fmt: skip
    for name, (title, _) in BENCHMARKS.items():
        lines += [f"### {title}", ""]
        if name in load:
            lines += [*_source(name), *benchmark(load[name])]
        else:
            lines += _not_measured(name, "this benchmark")
    return lines


def generate(results: Path = RESULTS) -> tuple[str, dict[str, bytes]]:
    """The page's Markdown and its figures (file name -> PNG bytes), from the results files in `results`."""
    load = {name: json.loads((results / name).read_text()) for name in SOURCES if (results / name).exists()}
    figures: dict[str, bytes] = {}
    lines = [
        "# Results",
        "",
        "<!-- Written by docs/generate_results.py from docs/results/*.json: edit those, not this page. -->",
        "",
        ("What the package's controllers and learners get, and how fast it runs, each figure read from a results "
         "file kept in the repository and written by the command stated beside it. `python docs/generate_results.py` "
         "writes this page and its figures from those files; the test suite fails when they disagree. A result "
         "whose file is not here is marked not measured. What changed between versions is in the "
         "[changelog](changelog.md)."),
        "",
    ]  # fmt: skip
    missing = []
    for preset in REPORTS:
        name = f"reproduction_{preset}.json"
        if name in load:
            lines += reproduction(name, load[name], figures)
        else:
            missing.append(name)
    if missing:
        lines += ["## The experiment grid, other presets", "",
                  ("Not measured: these presets' reports have no results file in the repository. Each command "
                  "writes one ([reproducing the thesis](reproduction.md))."), "",
                  *(f"- `{n.removeprefix('reproduction_').removesuffix('.json')}`: `{SOURCES[n]}`" for n in missing),
                  ""]  # fmt: skip
    for name, (title, _) in ARENA_REPORTS.items():
        lines += arena_grid(name, title, load.get(name), figures)
    for name, (title, _) in STUDIES.items():
        lines += [f"## {title}", "", *([*_source(name), *benchmark(load[name])] if name in load else _not_measured(name, "this study"))]
    lines += baselines(load)
    if "rl_mappo_distribute.json" in load:
        lines += mappo_distribute(load["rl_mappo_distribute.json"], figures)
    else:
        lines += [
            "## MAPPO on task distribute",
            "",
            *_not_measured("rl_mappo_distribute.json", "the example"),
        ]
    if "rl_mappo_colour.json" in load:
        lines += mappo_colour(load["rl_mappo_colour.json"], figures)
    else:
        lines += ["## MAPPO on task colour", "", *_not_measured("rl_mappo_colour.json", "the example")]
    lines += benchmarks(load)
    return "\n".join(lines).rstrip() + "\n", figures


def arena_grid(name: str, title: str, report: dict | None, figures: dict[str, bytes]) -> list[str]:
    """The 2-D grid's section: per task, each controller's headline score at N and 2 N with its
    interval, the communication network's paired claims, and the 2-D targets as the report states them."""
    from imitation.experiments.arena_report import HEADLINE_TEXT, targets

    lines = [f"## {title}", ""]
    if report is None or not report.get("arena"):
        return lines + _not_measured(name, "the 2-D grid's report")
    agg = report["arena"]
    seeds = sorted({s for e in agg.values() for f in e["figures"].values() for c in f.values() for s in c["seeds"]})
    lines += [*_source(name),
              (f"Seeds {', '.join(map(str, seeds))}. Each score is a mean over the evaluation episodes of the seed plan's "
               "evaluation rows, with its 95 % interval (over seeds with several, else over episodes). "
               "[The 2-D grid](reproduction-2d.md) says what each row is."), ""]  # fmt: skip
    for task, e in agg.items():
        label, digits, scale, _ = HEADLINE_TEXT[e["headline"]]
        n, big = e["n"]["N"], e["n"]["2N"]
        lines += [f"### {task}" + (f" (seeds {', '.join(map(str, seeds))})" if len(seeds) > 1 else ""), "", f"{e['description']}. Headline: {label}.", "",
                  f"| controller | N = {n} | N = {big} |", "|---|---:|---:|"]  # fmt: skip
        for controller, f in e["figures"].items():
            cells = []
            for setting in ("N", "2N"):
                c = f.get(setting)
                if c is None:
                    cells.append("–")
                    continue
                half = "" if c["low"] is None else f" ± {scale * (c['high'] - c['low']) / 2:.{digits}f}"
                cells.append(f"{scale * c['mean']:.{digits}f}{half}")
            lines.append(f"| {controller} | {cells[0]} | {cells[1]} |")
        if e["claims"]:
            lines += ["", "| the communication network ... | N | difference [95 % CI] | verdict |", "|---|---|---|---|"]
            for c in e["claims"]:
                d = c["difference"]
                ci = "" if d["low"] is None else f" [{scale * d['low']:.{digits}f}, {scale * d['high']:.{digits}f}]"
                lines.append(f"| {c['claim']} | {e['n'][c['setting']]} | {scale * d['mean']:.{digits}f}{ci} | {c['verdict']} |")
        lines.append("")
    figure = name.removesuffix(".json") + ".png"
    figures[figure] = _arena_figure(agg)
    lines += [f"![Every controller's headline score at N and 2 N, per task](results/{figure})", ""]
    goals = targets(agg)
    if goals:
        lines += ["### The targets", "", *[f"- {g}" for g in goals], ""]
    if cost := report.get("arena_cost"):
        lines += ["### Cost", "",
                  (f"{cost['jobs']} jobs, {cost['cpu_seconds']:,.0f} CPU-s in all (the longest {cost['longest_cpu_seconds']:,.0f} s): "
                   f"{cost['two_cores_minutes']:.1f} min on two cores of their own in the order `reproduce` runs them, "
                   "besides collecting the demonstrations."), ""]  # fmt: skip
    return lines


def _arena_figure(agg: dict) -> bytes:
    """One panel per 2-D task: each controller's headline score at N and at 2 N, with its interval."""
    from imitation.experiments.arena_report import HEADLINE_TEXT

    fig, axes = plt.subplots(1, len(agg), figsize=(3.2 * len(agg), 3.2), squeeze=False)
    for ax, (task, e) in zip(axes[0], agg.items()):
        label, _, scale, _ = HEADLINE_TEXT[e["headline"]]
        controllers = list(e["figures"])
        for k, setting in enumerate(("N", "2N")):
            cells = [e["figures"][c].get(setting) for c in controllers]
            x = [i + (k - 0.5) * 0.38 for i, c in enumerate(cells) if c is not None]
            mean = [scale * c["mean"] for c in cells if c is not None]
            half = [0.0 if c["low"] is None else scale * (c["high"] - c["low"]) / 2 for c in cells if c is not None]
            ax.bar(x, mean, width=0.38, yerr=half, capsize=2, label=f"N = {e['n'][setting]}")
        ax.set_xticks(range(len(controllers)), controllers, rotation=45, ha="right", fontsize=8)
        ax.set_title(task, fontsize=10)
        ax.set_ylabel(label, fontsize=8)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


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
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--check", action="store_true", help="only check that the page and figures are up to date"
    )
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
