"""Shared fixtures: the Enki reference data (tests/data/enki)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def _reference_dir() -> Path:
    """Enki's ground truth: it ships in tests/data/enki."""
    env = os.environ.get("THYMIO_SWARM_ENKI_REFERENCE")
    candidate = Path(env) if env else Path(__file__).resolve().parent / "data" / "enki"
    if not (candidate / "enki_prox_front_nonoise.csv").is_file():
        raise FileNotFoundError(f"Enki reference data not found in {candidate} (THYMIO_SWARM_ENKI_REFERENCE overrides it)")
    return candidate


@pytest.fixture(scope="session")
def enki_dir() -> Path:
    return _reference_dir()


def read_csv(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


@pytest.fixture(scope="session")
def enki_noise(enki_dir: Path) -> dict:
    return json.loads((enki_dir / "enki_noise_repeats.json").read_text())
