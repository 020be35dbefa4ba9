"""The report's table "Imitation against reinforcement learning": on each setting of a MAPPO baseline
(rl_baseline.RL_EXPERIMENTS), the experts, the imitation networks beside it and MAPPO, all on the
same closed-loop rows, as means ± 95 % confidence interval over the seeds that ran them."""

from __future__ import annotations

import math

from ..mappo import CONTROLLER
from .grid import EXPERIMENTS
from .rl_baseline import RL_EXPERIMENTS
from .stats import LEVEL, t_interval

#: Per task, the columns: (label, key of closed_loop_summary, digits, scale).
COLUMNS = {
    "distribute": (("final distance (cm)", "final_distance_median", 3, 1.0), ("steps to 1 cm", "steps_to_1cm", 1, 1.0),
                   ("runs never solved", "unfinished_runs", 0, 1.0)),
    "colour": (("wrong at the end (%)", "final_wrong_fraction", 1, 100.0),
               ("steps to 99 % right", "steps_to_99pct_right", 1, 1.0),
               ("runs with a wrong colour at the end", "unfinished_runs", 0, 1.0)),
}  # fmt: skip


def _cell(values: list[float | None], digits: int, scale: float) -> str:
    """mean ± half-width of the Student-t interval over the seeds that reached a value, and how many never did."""
    reached = [scale * v for v in values if v is not None and math.isfinite(v)]
    if not reached:
        return "never"
    i = t_interval(reached)
    text = f"{i.mean:.{digits}f}" + ("" if i.n < 2 else f" ± {i.half_width:.{digits}f}")
    never = len(values) - len(reached)
    return text + (f" (never in {never} / {len(values)})" if never else "")


def comparison_rows(by_seed: dict[int, dict[str, dict]]) -> list[dict]:
    """Per baseline that ran for some seed and per controller: where its figures come from, the seeds,
    and each figure's values over those seeds (None where a threshold was never reached)."""
    rows = []
    for name, exp in RL_EXPERIMENTS.items():
        seeds = [s for s in by_seed if name in by_seed[s]]
        if not seeds:
            continue
        # The experts and MAPPO from the baseline's own results; each imitation network from its experiment.
        sources = [("omniscient", name), ("manual", name)]
        sources += [(EXPERIMENTS[n].model, n) for n in exp.beside] + [(CONTROLLER, name)]
        for controller, source in sources:
            ran = [s for s in seeds if source in by_seed[s]]
            if not ran:
                continue
            summaries = [by_seed[s][source]["closed_loop"][controller] for s in ran]
            rows.append({"baseline": name, "setting": f"{exp.task}, {exp.rows.label()}", "task": exp.task,
                         "controller": controller, "from": source, "seeds": ran,
                         "values": {key: [c.get(key) for c in summaries] for _, key, _, _ in COLUMNS[exp.task]}})  # fmt: skip
    return rows


def comparison_lines(by_seed: dict[int, dict[str, dict]]) -> list[str]:
    """The Markdown section (empty when no baseline ran)."""
    rows = comparison_rows(by_seed)
    if not rows:
        return []
    lines = ["", "## Imitation against reinforcement learning", "",
             ("Each setting's controllers on the same closed-loop rows (those of the seed's evaluation seed): the "
              "omniscient expert, the hand-written controller, the imitation networks of this preset and MAPPO "
              "trained from reward (`imitation.mappo`, docs/imitation.md). Figures are the mean over the seeds ± the "
              f"half-width of its {100 * LEVEL:.0f} % Student-t confidence interval (no ± for one seed).")]  # fmt: skip
    for task in ("distribute", "colour"):
        task_rows = [r for r in rows if r["task"] == task]
        if not task_rows:
            continue
        columns = COLUMNS[task]
        lines += ["", "| setting | controller | from | seeds | " + " | ".join(c[0] for c in columns) + " |",
                  "|---|---|---|---|" + "---|" * len(columns)]  # fmt: skip
        for r in task_rows:
            cells = [_cell(r["values"][key], digits, scale) for _, key, digits, scale in columns]
            lines.append(f"| {r['setting']} | {r['controller']} | {r['from']} | {len(r['seeds'])} | " + " | ".join(cells) + " |")
    return lines
