"""DAgger (imitation.dagger): the states come from the learner's rollouts, the labels from the expert;
the rounds' datasets and their manifest; determinism and resuming."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

import imitation.dagger as module
from imitation.cli import main
from imitation.collect import collect
from imitation.dagger import (
    DaggerConfig,
    DaggerError,
    beta,
    collect_round,
    dagger,
    file_sha256,
)
from imitation.dataset import DatasetConfig, DatasetError, load_dataset
from imitation.evaluation import closed_loop, closed_loop_summary, make_controller
from imitation.models import load_model
from imitation.seeds import dagger_round, dagger_validation
from imitation.training import TrainConfig, train
from thymio_swarm_env.tasks.distribute import omniscient_distribute_speed
from thymio_swarm_env.tasks.rows import RowSpec

ROWS = RowSpec(5, 8.0)
RUNS = 6
SEED = dagger_round(0, 1)


def _demos(root, task):
    config = DatasetConfig(task, ROWS, runs=12, seed=0, batch_rows=12, stop_when_done=False)
    return load_dataset(collect(config, root, progress=False))


def _config(model, input_name):
    return TrainConfig(model, input_name, epochs=3, batch_size=10, lr=0.003, unroll=None)


@pytest.fixture(scope="module")
def distribute(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagger")
    demos = _demos(root / "ds", "distribute")
    result = train(demos, _config("communication", "prox_values"), root / "model", progress=False)
    return demos, result.model_path


@pytest.fixture(scope="module")
def colour(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagger")
    demos = _demos(root / "ds", "colour")
    result = train(demos, _config("colour", "messages"), root / "model", progress=False)
    return demos, result.model_path


def _round(demos, model_path, folder, b, **kw):
    return collect_round(model_path, demos, folder, k=1, beta_=b, seed=SEED, runs=RUNS, batch_rows=RUNS, **kw)


def _replay(controller, task):
    """The controller alone in closed loop on the round's rows (same seed, runs and batch)."""
    return closed_loop(controller, task, ROWS, RUNS, SEED, batch_rows=RUNS)


def test_beta_schedule():
    assert [beta(k, 0.5, 0.5) for k in (1, 2, 3)] == [0.5, 0.25, 0.125]
    assert DaggerConfig(rounds=3, beta0=0.8, decay=0.5).beta(2) == pytest.approx(0.4)
    for bad in ({"rounds": 0}, {"beta0": 1.5}, {"decay": -0.1}, {"runs": 2}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DaggerConfig(**bad)


def test_states_come_from_the_learner_labels_from_the_expert(distribute, tmp_path):
    demos, model_path = distribute
    data = _round(demos, model_path, tmp_path / "r", 0.0).data.to_tensordict()
    model = load_model(model_path)
    learner = _replay(make_controller("communication", "distribute", model=model), "distribute")
    expert = _replay(make_controller("omniscient", "distribute"), "distribute")
    # beta = 0: the recorded states are the learner's closed-loop rollout, step for step, not the expert's.
    torch.testing.assert_close(data["position"], learner["position"][:, :-1], rtol=0, atol=0)
    assert (data["message"] == learner["message"][:, :-1]).all()
    assert not torch.allclose(data["position"][:, 1:], expert["position"][:, 1:-1])
    # The labels: the omniscient controller's speed on each recorded state (the task's own rule).
    pos, angle, goal = (data[k].double().numpy() for k in ("position", "angle", "goal"))
    inner = data["inner"].numpy()
    want = omniscient_distribute_speed(pos.reshape(-1, 2), angle.reshape(-1), goal.reshape(-1)).reshape(
        inner.shape
    )
    np.testing.assert_allclose(data["speed"].numpy(), np.where(inner, want, 0.0), rtol=0, atol=1e-5)
    # ... which is not what the learner did there.
    assert not torch.allclose(data["speed"], learner["speed"][:, :-1], atol=0.1)
    # beta = 1: the expert drove every row, so the states are the expert's rollout.
    driven = _round(demos, model_path, tmp_path / "e", 1.0).data.to_tensordict()
    torch.testing.assert_close(driven["position"], expert["position"][:, :-1], rtol=0, atol=0)


def test_colour_states_from_the_learner(colour, tmp_path):
    demos, model_path = colour
    data = _round(demos, model_path, tmp_path / "r", 0.0).data.to_tensordict()
    learner = _replay(make_controller("colour", "colour", model=load_model(model_path)), "colour")
    assert (data["colour"] == learner["colour"][:, :-1]).all()
    assert (data["messages"] == learner["messages"][:, :-1]).all()
    # The learner's colours are not all right, the labels (the goal colour) are the expert's output.
    assert (data["colour"] != data["goal_colour"])[data["inner"]].any()
    expert = make_controller("omniscient", "colour").policy
    labels = expert(data.select("goal_colour", "inner").clone())["colour"]
    assert (labels == torch.where(data["inner"], data["goal_colour"], -1)).all()


def test_mixture_is_seeded_per_row_and_step(distribute, tmp_path):
    demos, model_path = distribute
    a = _round(demos, model_path, tmp_path / "a", 0.5).data.to_tensordict()
    b = _round(demos, model_path, tmp_path / "b", 0.5).data.to_tensordict()
    learner = _round(demos, model_path, tmp_path / "l", 0.0).data.to_tensordict()
    assert (a == b).all()
    assert not torch.equal(a["position"], learner["position"])


def test_round_manifest(distribute, tmp_path):
    demos, model_path = distribute
    folder = tmp_path / "r"
    ds = _round(demos, model_path, folder, 0.25)
    record = ds.meta["dagger"]
    assert record["round"] == 1 and record["beta"] == 0.25 and record["seed"] == SEED
    assert record["policy_sha256"] == file_sha256(model_path) and record["policy"] == str(model_path)
    assert record["demonstrations"] == demos.meta["name"] and record["labels"] == "omniscient"
    assert ds.config.seed == SEED and ds.config.runs == RUNS and not ds.config.stop_when_done
    assert bool(ds.data["valid"].all())
    assert not any(tmp_path.glob("*.partial")) and not any(tmp_path.glob("*.tmp"))
    # The round's record is covered by the dataset's checksum.
    meta_path = folder / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["dagger"]["beta"] = 0.5
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="checksum"):
        load_dataset(folder)


def test_a_round_of_another_run_is_refused(distribute, tmp_path):
    demos, model_path = distribute
    _round(demos, model_path, tmp_path / "r", 0.25)
    with pytest.raises(DaggerError, match="another run"):
        _round(demos, model_path, tmp_path / "r", 0.5)


def test_dagger_is_deterministic_and_resumes(distribute, tmp_path):
    demos, _ = distribute
    config = TrainConfig("distributed", "prox_values", epochs=2, batch_size=50, lr=0.01)
    plan = DaggerConfig(rounds=2, runs=4, batch_rows=4)
    full = dagger(demos, config, plan, tmp_path / "full", progress=False)
    # Stopped after one round, then asked for two: round 1 is reused, round 2 added.
    dagger(demos, config, DaggerConfig(rounds=1, runs=4, batch_rows=4), tmp_path / "resumed", progress=False)
    round_1 = (tmp_path / "resumed" / "round_1" / "dataset" / "meta.json").stat().st_mtime_ns
    resumed = dagger(demos, config, plan, tmp_path / "resumed", progress=False)
    assert (tmp_path / "resumed" / "round_1" / "dataset" / "meta.json").stat().st_mtime_ns == round_1
    for a, b in zip(full.rounds, resumed.rounds):
        if a["dataset"] is not None:  # the manifests differ in the policy's path only
            assert (
                load_dataset(a["dataset"]).data.to_tensordict()
                == load_dataset(b["dataset"]).data.to_tensordict()
            ).all()
        for key, value in load_model(a["model"]).state_dict().items():
            assert torch.equal(value, load_model(b["model"]).state_dict()[key])
    # Each round's states were visited by the model of the round before.
    for k in (1, 2):
        meta = load_dataset(tmp_path / "full" / f"round_{k}" / "dataset").meta["dagger"]
        assert meta["policy_sha256"] == full.rounds[k - 1]["model_sha256"] and meta["beta"] == beta(
            k, 0.5, 0.5
        )
    summary = json.loads((tmp_path / "full" / "dagger.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [0, 1, 2]


def test_warm_started_rounds_train_on_from_the_round_before(distribute, tmp_path):
    demos, _ = distribute
    config = TrainConfig("distributed", "prox_values", epochs=3, batch_size=50, lr=0.01)
    plan = DaggerConfig(rounds=2, runs=4, batch_rows=4, warm_start=True, round_epochs=1)
    warm = dagger(demos, config, plan, tmp_path / "warm", progress=False)
    for k in (1, 2):
        record = json.loads((tmp_path / "warm" / f"round_{k}" / "model" / "train_config.json").read_text())
        assert record["config"]["init"] == str(warm.rounds[k - 1]["model"])
        assert record["init_sha256"] == warm.rounds[k - 1]["model_sha256"]
        assert record["config"]["epochs"] == 1
        losses = (tmp_path / "warm" / f"round_{k}" / "model" / "losses.csv").read_text().splitlines()
        assert len(losses) == 1 + 1  # the header and the one epoch
    # One epoch on from round 0 is not one epoch from random weights.
    cold = dagger(demos, config, DaggerConfig(rounds=1, runs=4, batch_rows=4, round_epochs=1), tmp_path / "cold",
                  progress=False)  # fmt: skip
    assert cold.rounds[0]["model_sha256"] == warm.rounds[0]["model_sha256"]
    a, b = load_model(warm.rounds[1]["model"]).state_dict(), load_model(cold.rounds[1]["model"]).state_dict()
    assert any(not torch.equal(a[key], b[key]) for key in a)
    with pytest.raises(ValueError, match="round_epochs must be an integer >= 1 or None, got 0"):
        DaggerConfig(round_epochs=0)
    with pytest.raises(ValueError, match="warm_start must be True or False, got 1"):
        DaggerConfig(warm_start=1)


def test_select_best_keeps_the_round_that_does_best_on_validation_rows(distribute, tmp_path):
    demos, _ = distribute
    config = TrainConfig("communication", "prox_values", epochs=2, batch_size=10, lr=0.01, unroll=None, seed=3)
    plan = DaggerConfig(rounds=2, runs=4, batch_rows=4, warm_start=True, round_epochs=1, select="best",
                        validation_runs=5)  # fmt: skip
    result = dagger(demos, config, plan, tmp_path / "best", progress=False)
    # Each round's score: its model in closed loop on the validation rows, whose seed is none of
    # this run's rounds', the demonstrations' or the evaluation rows'.
    seed = dagger_validation(3)
    assert json.loads((tmp_path / "best" / "dagger.json").read_text())["validation"]["seed"] == seed
    for r in result.rounds:
        controller = make_controller("communication", "distribute", model=load_model(r["model"]))
        td = closed_loop(controller, "distribute", ROWS, 5, seed, batch_rows=4)
        assert r["validation"] == closed_loop_summary("communication", td, "distribute")["final_distance_median"]
    scores = [r["validation"] for r in result.rounds]
    assert result.selected == scores.index(min(scores))
    assert result.model_path == tmp_path / "best" / f"round_{result.selected}" / "model" / "model.pt"
    summary = json.loads((tmp_path / "best" / "dagger.json").read_text())
    assert summary["selected_round"] == result.selected and summary["validation"]["runs"] == 5
    # "last" keeps round K whatever the rounds' scores, and scores none of them.
    last = dagger(demos, config, replace(plan, select="last"), tmp_path / "last", progress=False)
    assert last.selected == 2 and last.model_path == tmp_path / "last" / "round_2" / "model" / "model.pt"
    assert all(r["validation"] is None for r in last.rounds)
    for bad, message in (({"select": "worst"}, r"select must be one of \('last', 'best'\), got 'worst'"),
                         ({"validation_runs": 0}, "validation_runs must be an integer >= 1, got 0")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            DaggerConfig(**bad)


def test_select_best_scores_colour_rounds_by_their_wrong_colours(colour, tmp_path):
    demos, _ = colour
    config = TrainConfig("colour", "messages", epochs=2, batch_size=10, lr=0.003, unroll=None)
    plan = DaggerConfig(rounds=1, runs=4, batch_rows=4, select="best", validation_runs=6)
    result = dagger(demos, config, plan, tmp_path / "best", progress=False)
    for r in result.rounds:
        controller = make_controller("colour", "colour", model=load_model(r["model"]))
        td = closed_loop(controller, "colour", ROWS, 6, dagger_validation(0), batch_rows=4)
        # The fraction of inner robots not showing their goal colour at the end, from the states.
        wrong = ((td["colour"] != td["goal_colour"]) & td["inner"])[:, -2].sum(-1).double()
        fraction = (wrong / td["inner"][:, 0].sum(-1)).mean().item()
        assert r["validation"] == pytest.approx(fraction) and 0 <= r["validation"] <= 1
    assert result.selected == [r["validation"] for r in result.rounds].index(min(r["validation"] for r in result.rounds))


def test_cli_train_dagger(distribute, tmp_path, capsys):
    demos, _ = distribute
    args = ["train", "--dataset", str(demos.path), "--model", "distributed", "--input", "prox_values", "--epochs", "2",
            "--dagger-rounds", "1", "--dagger-runs", "4", "--out", str(tmp_path / "m")]  # fmt: skip
    assert main(args) == 0
    assert str(tmp_path / "m" / "round_1" / "model" / "model.pt") in capsys.readouterr().out
    assert load_dataset(tmp_path / "m" / "round_1" / "dataset").meta["dagger"]["beta"] == 0.5
    assert main([*args[:-1], str(tmp_path / "w"), "--dagger-warm-start", "--dagger-round-epochs", "1"]) == 0
    capsys.readouterr()
    record = json.loads((tmp_path / "w" / "round_1" / "model" / "train_config.json").read_text())
    assert record["config"]["epochs"] == 1 and record["config"]["init"].endswith("round_0/model/model.pt")
    assert main([*args[:-1], str(tmp_path / "b"), "--dagger-select", "best", "--dagger-validation-runs", "3"]) == 0
    picked = json.loads((tmp_path / "b" / "dagger.json").read_text())["selected_round"]
    out = capsys.readouterr().out
    assert "closed-loop validation" in out and str(tmp_path / "b" / f"round_{picked}" / "model" / "model.pt") in out
    with pytest.raises(SystemExit) as err:
        main([*args[:-1], str(tmp_path / "bad"), "--dagger-beta0", "2"])
    assert err.value.code == 2
    line = capsys.readouterr().err.strip()
    assert "beta0 must be a number in [0, 1]" in line and "\n" not in line
    assert not (tmp_path / "bad").exists()


def test_a_stopped_round_resumes_from_its_chunks(distribute, tmp_path, monkeypatch):
    demos, model_path = distribute
    real, calls = module.rollout_records, []

    def dies_at_the_second_chunk(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # stopped in the middle of the round
        return real(*args, **kwargs)

    def run(folder, b):
        return collect_round(model_path, demos, folder, k=1, beta_=b, seed=SEED, runs=RUNS, batch_rows=3)

    monkeypatch.setattr(module, "rollout_records", dies_at_the_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "r", 0.5)
    assert (tmp_path / "r.partial" / "chunk_00000").is_dir() and not (tmp_path / "r").exists()
    resumed = run(tmp_path / "r", 0.5)  # the fault fired once: chunk 1 now, chunk 0 reused
    assert len(calls) == 3 and not (tmp_path / "r.partial").exists()
    monkeypatch.setattr(module, "rollout_records", real)
    fresh = run(tmp_path / "fresh", 0.5)
    assert (resumed.data.to_tensordict() == fresh.data.to_tensordict()).all()
    # A stopped round of another beta leaves chunks that the next round must not reuse.
    calls.clear()
    monkeypatch.setattr(module, "rollout_records", dies_at_the_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "x", 0.0)
    monkeypatch.setattr(module, "rollout_records", real)
    assert (run(tmp_path / "x", 0.5).data.to_tensordict() == fresh.data.to_tensordict()).all()
