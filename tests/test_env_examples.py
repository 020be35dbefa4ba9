"""The examples run from top to bottom and write what they promise."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import imageio.v3 as iio
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, *args: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", [script, *args])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")


@pytest.mark.parametrize("task", ["distribute", "colour"])
def test_random_rollout(task: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    _run("random_rollout.py", "--task", task, "--seed", "1", monkeypatch=monkeypatch)
    assert "episode" in capsys.readouterr().out


def test_expert_gif(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    _run("expert_gif.py", "--out", str(tmp_path), "--n-robots", "5", "--avg-gap", "8", monkeypatch=monkeypatch)
    for task in ("distribute", "colour"):
        for controller in ("omniscient", "manual"):
            frames = iio.imread(tmp_path / f"{task}_{controller}.gif", index=None)
            assert frames.ndim == 4 and len(frames) >= 2
    assert (tmp_path / "distribute_omniscient_trajectories.png").is_file()
    assert "right colours 3/3" in capsys.readouterr().out


def test_torchrl_rollout(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    _run("torchrl_rollout.py", "--frames", "100", monkeypatch=monkeypatch)
    out = capsys.readouterr().out
    assert "batch 1: 200 frames" in out and "partial reset" in out
