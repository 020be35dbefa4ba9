"""The 2-D examples run from top to bottom and write what they promise."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import imageio.v3 as iio
import pytest

from thymio_swarm_env.tasks.spread import points_cost

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, *args: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", [script, *args])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")


def test_arena_gif(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "hops.gif"
    _run("arena_gif.py", "--task", "hops", "--controller", "relay", "--max-cycles", "3", "--out", str(out), monkeypatch=monkeypatch)
    frames = iio.imread(out, index=None)
    assert len(frames) == 4 and "solved" in capsys.readouterr().out


def test_mappo_spread_trains_and_compares_with_the_controllers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _run("rl_mappo_spread.py", "--iterations", "2", "--num-envs", "8", "--steps-per-batch", "25", "--minibatch-size", "100",
         "--eval-arenas", "8", "--out", str(tmp_path), monkeypatch=monkeypatch)  # fmt: skip
    summary = json.loads((tmp_path / "rl_mappo_spread.json").read_text())
    assert [p["frames"] for p in summary["curve"]] == [200, 400]
    assert set(summary["eval"]) == {"mappo", "repel", "omniscient"}
    # The expert covers the arena as well as its 8 centroidal Voronoi points and solves every
    # arena; two iterations of training do not.
    assert summary["eval"]["omniscient"]["coverage_cm"] < 1.02 * points_cost(8, 120.0, 120.0)
    assert summary["eval"]["omniscient"]["solved"] == 1.0
    assert summary["eval"]["mappo"]["coverage_cm"] > summary["eval"]["omniscient"]["coverage_cm"]
