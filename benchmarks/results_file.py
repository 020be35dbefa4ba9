"""Where the benchmarks write their figures: benchmarks/results/<name>.json (not tracked)."""

from __future__ import annotations

import json
from pathlib import Path

RESULTS_DIR = Path(__file__).parent / "results"


def write_results(data: object, out: Path | None = None, name: str | None = None) -> Path:
    """Write `data` as JSON to `out` (or RESULTS_DIR/<name>.json) atomically, and return the path."""
    if out is None:
        out = RESULTS_DIR / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(out)
    return out
