"""Every path the command line takes, whatever its bytes, works or is one line with exit status 2
(imitation.cli): real collections, trainings, evaluations, plots and exports into folders named
with undecodable bytes, line breaks, spaces, a leading dash, names too long for the file system."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from imitation.cli import main

REPO = Path(__file__).resolve().parents[1]

NAMES = {
    "undecodable": os.fsdecode(b"bytes-\xff\xfe"),
    "line-breaks": "line\nbreak\rand\x0bmore",
    "spaces-and-unicode": " é ü 名 ",
    "leading-dash": "-rf",
    "too-long": "n" * 300,  # beyond NAME_MAX (255)
    "too-deep": "/".join(["d" * 200] * 25),  # beyond PATH_MAX (4096)
}


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    """The command line, in this process: its exit status, stdout and stderr."""
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    out, err = capsys.readouterr()
    return code, out, err


def _works_or_one_line(done: tuple[int, str, str], command: str) -> bool:
    code, _, err = done
    assert code in (0, 2), err
    if code == 2:
        assert len(err.splitlines()) == 1 and err.startswith(f"thymio-swarm {command}: error: "), err
        assert ": error: unexpected " not in err, err
    return code == 0


@pytest.mark.parametrize("kind", list(NAMES))
def test_collect_train_evaluate_plot_into_any_path(kind, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    base = tmp_path / NAMES[kind]
    root = f"./{base.relative_to(tmp_path)}" if kind == "leading-dash" else str(base)
    collect = ["collect", "--task", "distribute", "--runs", "3", "--batch-rows", "3", "--max-steps", "3",
               "--workers", "1", "--root", f"{root}/datasets"]  # fmt: skip
    if not _works_or_one_line(done := _run(collect, capsys), "collect"):
        expected = "a path must be UTF-8 (torch opens no other)" if kind == "undecodable" else "File name too long"
        assert kind in ("undecodable", "too-long", "too-deep") and expected in done[2], done[2]
        return
    (dataset,) = (base / "datasets").iterdir()
    out = f"{root}/model"
    train = ["train", "--dataset", str(dataset), "--model", "distributed", "--preset", "quick", "--epochs", "1", "--out", out]
    assert _works_or_one_line(_run(train, capsys), "train")
    done = _run(["evaluate", "--model", f"{out}/model.pt", "--runs", "2", "--max-steps", "3"], capsys)
    assert _works_or_one_line(done, "evaluate")
    assert (base / "model" / "evaluation" / "distance.png").is_file()
    assert _works_or_one_line(_run(["plot", f"{out}/evaluation/results.json"], capsys), "plot")


@pytest.mark.parametrize("kind", ["undecodable", "line-breaks", "too-long"])
def test_paths_that_cannot_be_read_are_one_line(kind, tmp_path, capsys):
    missing = str(tmp_path / NAMES[kind] / "x")
    for argv in (["train", "--dataset", missing, "--model", "distributed"], ["evaluate", "--model", missing],
                 ["export", "--model", missing], ["plot", missing], ["reproduce", "d1", "--quick", "--root", missing, "--jobs", "0"]):  # fmt: skip
        assert not _works_or_one_line(_run(argv, capsys), argv[0])


def test_an_undecodable_path_is_one_line_from_a_real_process(tmp_path):
    # A process's stderr and stdout, not pytest's: the message escapes the bytes it cannot write.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-m", "imitation.cli", "plot", str(tmp_path / NAMES["undecodable"])],
                          capture_output=True, env=env, timeout=120, check=False)  # fmt: skip
    assert done.returncode == 2
    expected = (f"thymio-swarm plot: error: argument results: a path must be UTF-8 (torch opens no other), got "
                f"'{tmp_path}/bytes-\\udcff\\udcfe' (see thymio-swarm plot --help)")  # fmt: skip
    assert done.stderr.decode().splitlines() == [expected]
