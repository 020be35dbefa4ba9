"""The command line's one-line items of issue 29: each bad input or fault is one line with exit
status 2, or a correct result (imitation.cli)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from imitation import plots
from imitation.cli import MAX_RESULTS_BYTES, main
from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.models import make_model, save_model
from thymio_swarm_env.tasks.rows import RowSpec

CONFIG = DatasetConfig("distribute", RowSpec(5, 8.0), runs=6, seed=3, batch_rows=3, max_steps=10)


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory) -> Path:
    return collect(CONFIG, tmp_path_factory.mktemp("datasets"), progress=False, workers=1)


def _model(path: Path, nan: bool = False) -> Path:
    torch.manual_seed(0)
    model = make_model("distributed", "all_sensors")
    if nan:
        with torch.no_grad():
            model.net[0].weight[0, 0] = float("nan")
    path.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, path)
    return path


def _fails(argv: list[str], capsys) -> str:
    """Run the command line: exit status 2 and one line on stderr, returned."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"thymio-swarm {argv[0]}: error: "), lines
    return lines[0]


@pytest.mark.parametrize("text", ["0-", "-0", "0--1", "1-x", "+1", "0-1-2", "", " - "])
def test_seeds_that_are_not_seeds_or_ranges_are_refused(text, capsys):
    line = _fails(["reproduce", "d1", "--quick", "--seeds", text], capsys)
    assert "--seeds takes integers or ranges LO-HI" in line


def test_train_refuses_a_negative_seed_as_collect_and_evaluate_do(dataset_path, tmp_path, capsys):
    out = tmp_path / "model"
    line = _fails(["train", "--dataset", str(dataset_path), "--model", "distributed", "--epochs", "1", "--seed", "-1",
                   "--out", str(out)], capsys)  # fmt: skip
    assert line.endswith("seed must be an int in 0 ... 9223372036854775807, got -1")
    assert not out.exists()


@pytest.mark.parametrize("command", [["collect", "--task", "distribute", "--runs", "3"], ["reproduce", "d1", "--quick"]])
def test_an_empty_root_is_refused_and_nothing_is_written_here(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    line = _fails([*command, "--root", ""], capsys)
    assert "argument --root: a path must not be empty (use . for the current folder)" in line
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("inside", ["data", "data/deeper", "."])
def test_train_never_writes_inside_a_dataset(inside, dataset_path, tmp_path, capsys):
    dataset = tmp_path / "copy"
    import shutil

    shutil.copytree(dataset_path, dataset)
    out = dataset / inside
    line = _fails(["train", "--dataset", str(dataset), "--model", "distributed", "--epochs", "1", "--out", str(out)], capsys)
    assert f"--out {out} is inside the dataset {dataset.absolute()}" in line
    load_dataset(dataset)  # its checksum still holds


def test_evaluate_and_export_refuse_a_model_with_nan_weights(tmp_path, capsys):
    model = _model(tmp_path / "model" / "model.pt", nan=True)
    for argv in (["evaluate", "--model", str(model), "--runs", "2", "--max-steps", "3"],
                 ["export", "--model", str(model)]):  # fmt: skip
        line = _fails(argv, capsys)
        assert line.endswith(f"{model} holds weights that are not finite (NaN or inf) in 'net.0.weight': train it again")
    assert sorted(p.name for p in model.parent.iterdir()) == ["model.pt"]  # no evaluation/, no model.onnx


def test_plot_refuses_a_results_file_too_large_to_read_at_once(tmp_path, capsys):
    path = tmp_path / "results.json"
    with open(path, "wb") as f:  # sparse: no disk space, and never read
        f.truncate(MAX_RESULTS_BYTES + 1)
    line = _fails(["plot", str(path)], capsys)
    assert f"{path} is 1024 MB, more than the 1024 MB that `plot` reads" in line


def test_long_curves_are_drawn_at_most_every_k_th_step():
    for length in (1, 40, plots.MAX_DRAWN_STEPS, plots.MAX_DRAWN_STEPS + 1, 435_000_000 // 100):
        steps, note = plots._drawn_steps(length)
        assert steps[0] == 0 and steps[-1] == length - 1 and len(steps) <= plots.MAX_DRAWN_STEPS
        assert (note == "") == (length <= plots.MAX_DRAWN_STEPS) == (len(steps) == length)


def _results(steps: int, scaling: dict | None = None) -> dict:
    p = {k: [1.0] * steps for k in ("p10", "p25", "p50", "p75", "p90")}
    results = {"task": "distribute", "closed_loop": {n: {"honest": p, "original": p} for n in ("omniscient", "manual", "distributed")}}
    if scaling is not None:
        results["scaling"] = scaling
    return results


def test_plot_takes_the_scaling_study_of_the_beyond_preset(tmp_path):
    # reproduce writes 'trained_on' (a label) and 'at_steps' (figures after longer runs) in 'scaling'.
    scaling = {"n": [5, 10], "distributed": [1.0, 2.0], "manual": [1.5, 2.5], "metric": "final median distance (cm)",
               "trained_on": "n5-10_gap5-24", "at_steps": {"40": {"distributed": [1.0, 2.0]}, "80": {"distributed": [0.5, 1.0]}}}  # fmt: skip
    path = tmp_path / "results.json"
    path.write_text(json.dumps(_results(5, scaling)))
    assert main(["plot", str(path)]) == 0
    assert (tmp_path / "scaling.png").is_file()


def test_an_unexpected_error_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    from imitation import cli

    def broken(args):  # the fault: a bug deep inside a command
        raise KeyError("somewhere")

    monkeypatch.setitem(cli.COMMANDS, "plot", broken)
    monkeypatch.delenv(cli.TRACEBACK_VARIABLE, raising=False)
    line = _fails(["plot", str(tmp_path / "results.json")], capsys)
    assert line.startswith("thymio-swarm plot: error: unexpected KeyError: 'somewhere' (a bug of thymio-swarm ")
    monkeypatch.setenv(cli.TRACEBACK_VARIABLE, "1")
    with pytest.raises(KeyError):
        main(["plot", str(tmp_path / "results.json")])
    assert os.environ[cli.TRACEBACK_VARIABLE] == "1"
