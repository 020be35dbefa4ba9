"""Shared fixtures: the Enki reference data in ../shared/reference/enki/."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def _reference_dir() -> Path:
    env = os.environ.get("THYMIO_SWARM_ENKI_REFERENCE")
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve().parent.parent
    candidates += [here.parent / "shared" / "reference" / "enki", here / "shared" / "reference" / "enki"]
    for candidate in candidates:
        if (candidate / "enki_prox_front_nonoise.csv").is_file():
            return candidate
    raise FileNotFoundError(
        "Enki reference data not found; set THYMIO_SWARM_ENKI_REFERENCE to the folder with enki_*.csv "
        f"(looked in {[str(c) for c in candidates]})"
    )


@pytest.fixture(scope="session")
def enki_dir() -> Path:
    return _reference_dir()


def read_csv(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


@pytest.fixture(scope="session")
def enki_noise(enki_dir: Path) -> dict:
    return json.loads((enki_dir / "enki_noise_repeats.json").read_text())
