"""The RL examples run from top to bottom, learn something in a few seconds, and write what they promise."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, *args: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", [script, *args])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")


def test_mappo_distribute_learns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    # Standing still leaves the rows about 3 cm from their goals (median over the 200 evaluation rows: 2.9 cm);
    # five iterations of MAPPO already bring them well within 1.5 cm.
    _run("rl_mappo_distribute.py", "--iterations", "5", "--eval-every", "5", "--val-rows", "20", "--eval-rows", "50",
         "--out", str(tmp_path), monkeypatch=monkeypatch)  # fmt: skip
    summary = json.loads((tmp_path / "rl_mappo_distribute.json").read_text())
    assert summary["curve"][-1]["frames"] == 5 * 2560
    assert 0 < summary["eval_median_final_distance_cm"] < 1.5
    assert (tmp_path / "rl_mappo_distribute.png").stat().st_size > 10_000
    assert "median final distance" in capsys.readouterr().out


def test_mappo_colour_baselines_and_learning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _run("rl_mappo_colour.py", "--iterations", "5", "--eval-every", "5", "--val-rows", "20", "--eval-rows", "50",
         "--out", str(tmp_path), monkeypatch=monkeypatch)  # fmt: skip
    wrong = json.loads((tmp_path / "rl_mappo_colour.json").read_text())["eval_wrong_fraction"]
    # The counting protocol settles every row of N = 5 within 2 steps; random colours are wrong half the time.
    assert wrong["counting protocol (ends send 1)"] == 0.0
    assert 0.4 < wrong["random colours"] < 0.6
    assert wrong["learned"] < wrong["random colours"]
    assert (tmp_path / "rl_mappo_colour.png").is_file()


def test_sb3_seeding_workaround_reproduces(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, tmp_path: Path
) -> None:
    pytest.importorskip("stable_baselines3")
    # SB3 makes a log folder per learn(), by default in the system's temporary folder.
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))
    outputs = []
    for _ in range(2):
        _run("rl_sb3_distribute.py", "--total-timesteps", "1536", "--copies", "2", "--n-steps", "128",
             "--eval-rows", "3", monkeypatch=monkeypatch)  # fmt: skip
        outputs.append(capsys.readouterr().out.splitlines()[-1].split("; ", 1)[1])
    assert "median final distance" in outputs[0]
    assert outputs[0] == outputs[1]
