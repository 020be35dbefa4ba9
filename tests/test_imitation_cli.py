"""The thymio-swarm command line and the experiment grid (imitation.cli, imitation.experiments)."""

import argparse
import json

import pytest

from imitation.cli import main
from imitation.experiments.grid import EXPERIMENTS, Preset, resolve
from imitation.experiments.run import reproduce
from imitation.training import QUICK

TINY = Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 7), scaling_runs=2)


def _fails(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_grid_has_the_45_experiments_of_spec_5_6():
    assert len(EXPERIMENTS) == 45
    assert (EXPERIMENTS["d6"].input, EXPERIMENTS["d6"].rows.avg_gap) == ("prox_comm", 24.0)
    assert (EXPERIMENTS["c15"].rows.n_robots, EXPERIMENTS["c15"].rows.avg_gap) == (8, (5, 24))
    assert EXPERIMENTS["v3"].rows.n_robots == 5 and EXPERIMENTS["v9"].rows.n_robots == (5, 10)
    assert resolve(["c1", "d1"]) == ["d1", "c1"] and len(resolve(["all"])) == 45


def test_unknown_experiment_is_an_error(capsys):
    err = _fails(["reproduce", "d19", "--quick"], capsys)
    assert "unknown experiment 'd19'" in err and "d1 ... d18" in err


@pytest.mark.parametrize("command", ["collect", "train", "evaluate", "plot", "export", "reproduce"])
def test_every_command_explains_its_options(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "--" in out and "help" in out


def test_bad_values_name_the_option(capsys, tmp_path):
    err = _fails(["collect", "--task", "distribute", "--n-robots", "five"], capsys)
    assert "--n-robots must be an integer or an integer range" in err
    err = _fails(["collect", "--task", "distribute", "--n-robots", "2", "--root", str(tmp_path)], capsys)
    assert "n_robots must be an integer >= 3" in err
    err = _fails(["collect", "--task", "distribute", "--workers", "0", "--root", str(tmp_path)], capsys)
    assert "workers must be an integer >= 1" in err
    err = _fails(["train", "--dataset", str(tmp_path / "none"), "--model", "distributed"], capsys)
    assert "no dataset at" in err
    err = _fails(["collect", "--task", "distribute", "--seed", "-1", "--root", str(tmp_path)], capsys)
    assert err.splitlines() == ["thymio-swarm collect: error: seed must be an int >= 0, got -1"]  # before any progress bar
    assert not any(tmp_path.iterdir())  # nothing left behind
    # argparse's own errors are one line too, with where to look.
    err = _fails(["collect", "--task", "foo"], capsys)
    expected = ("thymio-swarm collect: error: argument --task: invalid choice: 'foo' (choose from 'distribute', 'colour', "
                "'spread', 'majority', 'majority_moving', 'hops') "
                "(see thymio-swarm collect --help)")
    assert err.splitlines() == [expected]
    assert len(_fails(["reproduce"], capsys).splitlines()) == 1


def test_collect_train_evaluate_export(tmp_path, capsys):
    root = tmp_path / "datasets"
    assert (
        main(["collect", "--task", "distribute", "--runs", "6", "--batch-rows", "6", "--root", str(root)])
        == 0
    )
    (dataset,) = root.iterdir()
    out = tmp_path / "model"
    main(["train", "--dataset", str(dataset), "--model", "communication", "--input", "prox_comm", "--preset", "quick",
          "--epochs", "2", "--out", str(out)])  # fmt: skip
    assert (out / "model.pt").is_file() and (out / "losses.csv").is_file()
    main(["evaluate", "--model", str(out / "model.pt"), "--runs", "3", "--max-steps", "5"])
    results = json.loads((out / "evaluation" / "results.json").read_text())
    assert set(results["closed_loop"]) == {"omniscient", "manual", "communication"}
    assert (out / "evaluation" / "distance.png").is_file() and (out / "evaluation" / "distance.csv").is_file()
    err = _fails(["evaluate", "--model", str(out / "model.pt"), "--runs", "3", "--max-steps", "0"], capsys)
    assert "max_steps must be an int >= 1, got 0" in err
    main(["plot", str(out / "evaluation" / "results.json")])
    main(["export", "--model", str(out / "model.pt")])
    assert (out / "model.onnx").is_file()
    err = _fails(
        ["train", "--dataset", str(dataset), "--model", "colour", "--out", str(tmp_path / "c")], capsys
    )
    assert "learns task 'colour'" in err


def test_reproduce_writes_report_with_figures(tmp_path):
    report = reproduce(["d1", "c1"], TINY, tmp_path, progress=False, jobs=2)
    text = report.read_text()
    assert "| [d1](experiments/d1/)" in text and "R² 0.59" in text and "d1 / c1" in text
    for name in ("d1", "c1"):
        folder = tmp_path / "experiments" / name
        results = json.loads((folder / "results.json").read_text())
        assert {"thesis_r2", "plain_r2", "closed_loop"} <= set(results)
        for plot in (
            "distance",
            "distance_original",
            "trajectories",
            "control",
            "response_sensing",
            "response_position",
        ):
            assert (folder / f"{plot}.png").is_file() and (folder / f"{plot}.csv").is_file()


def test_train_takes_the_hidden_width_and_starting_weights(tmp_path, capsys):
    import torch

    from imitation.models import load_model

    root = tmp_path / "datasets"
    main(["collect", "--task", "distribute", "--runs", "6", "--batch-rows", "6", "--root", str(root)])
    (dataset,) = root.iterdir()
    common = ["train", "--dataset", str(dataset), "--model", "distributed", "--preset", "quick", "--epochs", "1"]
    main([*common, "--hidden", "16", "--out", str(tmp_path / "wide")])
    wide = load_model(tmp_path / "wide" / "model.pt")
    assert {p.shape[0] for p in wide.parameters() if p.ndim == 2} == {16, 1}
    # At a learning rate of 1e-9 an epoch leaves the starting weights: with --init, those of `wide`.
    main([*common, "--hidden", "16", "--init", str(tmp_path / "wide" / "model.pt"), "--lr", "1e-9",
          "--out", str(tmp_path / "again")])  # fmt: skip
    again = load_model(tmp_path / "again" / "model.pt")
    for a, b in zip(wide.parameters(), again.parameters()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    err = _fails([*common, "--init", str(tmp_path / "wide" / "model.pt"), "--out", str(tmp_path / "narrow")], capsys)
    assert "does not fit" in err and "hidden 10" in err
    (tmp_path / "garbage.pt").write_bytes(b"not a model")
    err = _fails([*common, "--init", str(tmp_path / "garbage.pt"), "--out", str(tmp_path / "garbage")], capsys)
    assert "garbage.pt is not a model file" in err
    # A pickle of arbitrary objects is refused without torch's advice to load it unrestricted.
    torch.save({"format_version": 1, "config": argparse.Namespace(a=1)}, tmp_path / "pickled.pt")
    err = _fails([*common, "--init", str(tmp_path / "pickled.pt"), "--out", str(tmp_path / "pickled")], capsys)
    assert "pickled.pt is not a model file (it holds Python objects" in err and "weights_only" not in err
    for refused in ("narrow", "garbage", "pickled"):
        assert not (tmp_path / refused).exists(), refused  # a refused init leaves no output folder
    err = _fails([*common, "--hidden", "0", "--out", str(tmp_path / "none")], capsys)
    assert "hidden" in err
