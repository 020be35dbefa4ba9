"""The `beyond` preset: its settings stay out of the other presets' records, its experiments run end
to end (DAgger, long rows, longer scaling runs), and the hidden-width option survives save and load."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from imitation.collect import collect
from imitation.dagger import DaggerConfig
from imitation.dataset import DatasetConfig, load_dataset
from imitation.experiments.grid import EXPERIMENTS, PRESETS, dataset_config
from imitation.experiments.run import finished, fit, reproduce
from imitation.models import MODEL_KINDS, load_model, make_model, save_model
from imitation.seeds import dagger_validation
from imitation.training import BEYOND, TrainConfig, TrainingPreset, train
from thymio_swarm_env import __version__
from thymio_swarm_env.tasks.rows import RowSpec

#: What `fast` recorded in every results.json before the beyond fields existed, written out by hand.
FAST_RECORD = {
    "name": "fast", "runs": 1000, "train": "fast", "eval_runs": 200, "scaling_ns": [5, 8, 10, 15, 20, 30, 40, 50],
    "scaling_runs": 100, "full_episodes": True, "response_samples": 100,
}  # fmt: skip
THESIS_KEYS = {"name", "runs", "train", "eval_runs", "scaling_ns", "scaling_runs", "full_episodes", "response_samples"}


def test_existing_presets_record_what_they_recorded_so_their_results_stay_finished(tmp_path):
    for name in ("thesis", "thesis-bptt", "thesis-fixed", "fast", "quick"):
        assert set(PRESETS[name].record()) == THESIS_KEYS, name
    assert json.loads(json.dumps(PRESETS["fast"].record())) == FAST_RECORD
    # A results.json of `fast` written before the new fields existed is still a finished run.
    folder = tmp_path / "experiments" / "d1"
    folder.mkdir(parents=True)
    old = {"experiment": "d1", "preset": "fast", "package_version": __version__, "preset_config": FAST_RECORD,
           "dataset": dataset_config(EXPERIMENTS["d1"], PRESETS["fast"], 0).name}  # fmt: skip
    (folder / "results.json").write_text(json.dumps(old))
    assert finished("d1", PRESETS["fast"], tmp_path, 0) == old
    # ...and one of another recipe is not.
    changed = dataclasses.replace(PRESETS["fast"], dagger=DaggerConfig(rounds=1, runs=500, validation_runs=200))
    assert finished("d1", changed, tmp_path, 0) is None
    assert {k: v for k, v in changed.record().items() if k.startswith("dagger")} == {"dagger_rounds": 1}
    # A schedule setting those results never held is recorded too, and redoes them.
    other = dataclasses.replace(changed, dagger=dataclasses.replace(changed.dagger, beta0=0.25))
    assert other.record()["dagger_beta0"] == 0.25 and other.record()["dagger_rounds"] == 1
    # Nor one whose training preset has changed since: a v9 trained with the ends sending 0, when
    # `beyond`'s ends now send 2047.
    folder = tmp_path / "experiments" / "v9"
    folder.mkdir(parents=True)
    v9 = {"experiment": "v9", "preset": "beyond", "package_version": __version__,
          "preset_config": json.loads(json.dumps(PRESETS["beyond"].record())),
          "dataset": dataset_config(EXPERIMENTS["v9"], PRESETS["beyond"], 0).name,
          "train": {"epochs": 20, "batch_size": 10, "lr": 0.003, "unroll": None, "hidden": 32, "seconds": 1.0}}  # fmt: skip
    (folder / "results.json").write_text(json.dumps(v9))
    assert finished("v9", PRESETS["beyond"], tmp_path, 0) is None
    v9["train"]["end_message"] = 2047
    (folder / "results.json").write_text(json.dumps(v9))
    assert finished("v9", PRESETS["beyond"], tmp_path, 0) == v9


def test_beyond_resolves_for_every_network_and_records_its_settings():
    beyond = PRESETS["beyond"]
    for exp in EXPERIMENTS.values():
        config = beyond.train_config(exp, 0)
        assert config.unroll is None or exp.model == "distributed"
        assert (config.model, config.input, config.seed) == (exp.model, exp.input, 0)
    record = beyond.record()
    assert record["dagger_rounds"] >= 1 and record["long_rows"]["n_robots"] == (5, 50) and record["long_init"]
    assert record["long_experiments"] == ("v9",)
    assert beyond.training.config("colour", "messages").hidden == 32
    assert record["scaling_steps"] == (40, 100, 200)


def test_experiments_named_for_more_rounds_redo_alone(tmp_path):
    beyond = PRESETS["beyond"]
    assert beyond.rounds_for("d1") == 5 and beyond.rounds_for("c18") == beyond.rounds_for("d18") == 8
    assert beyond.rounds_for("v9") == 0
    # Results of the preset before it named c18 and d18 (all five rounds): finished where the rounds
    # are the same, redone for c18 and d18 alone.
    before = json.loads(json.dumps({k: v for k, v in beyond.record().items() if k != "dagger_rounds_for"}))
    for name in ("d1", "c17", "v9", "c18", "d18"):
        folder = tmp_path / "experiments" / name
        folder.mkdir(parents=True)
        old = {"experiment": name, "preset": "beyond", "package_version": __version__, "preset_config": before,
               "dataset": dataset_config(EXPERIMENTS[name], beyond, 0).name}  # fmt: skip
        (folder / "results.json").write_text(json.dumps(old))
        assert (finished(name, beyond, tmp_path, 0) is None) == (name in ("c18", "d18")), name
    # An experiment named with the preset's own number of rounds is the same experiment.
    same = dataclasses.replace(beyond, dagger_rounds_for=(("c17", 5),))
    assert finished("c17", same, tmp_path, 0) is not None


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("dagger", 5, "dagger must be a DaggerConfig"), ("training", "fast", "training must be a TrainingPreset"),
     ("rl", {"iterations": 3}, "rl must be a Budget"), ("long_steps", 1, "long_steps must be"),
     ("scaling_steps", (100, 40), "scaling_steps must be a non-empty increasing"),
     ("long_rows", (5, 50), "long_rows must be a RowSpec"), ("long_epochs", 0, "long_epochs must be an integer >= 1"),
     ("long_init", 1, "long_init must be True or False"),
     ("long_experiments", ("c1",), "long_experiments must be a tuple of scaling experiments"),
     ("dagger_rounds_for", (("v9", 8),), r"dagger_rounds_for must be a tuple of \(experiment of task 'distribute'"),
     ("dagger_rounds_for", (("c18", 100),), r"rounds 0 \.\.\. 99\) tuples, each experiment once, got \('c18', 100\)"),
     ("dagger_rounds_for", (("d19", 8),), r"got \('d19', 8\)"), ("dagger_rounds_for", (["c18", 8],), r"got \['c18', 8\]"),
     ("dagger_rounds_for", (("c18", 8), ("c18", 5)), "each experiment once, got"),
     ("dagger_rounds_for", (("c18", True),), r"got \('c18', True\)")],
)  # fmt: skip
def test_bad_beyond_settings_name_the_field(field, value, message):
    with pytest.raises((ValueError, TypeError), match=message):
        dataclasses.replace(PRESETS["beyond"], **{field: value})


def test_rounds_for_named_experiments_need_a_schedule():
    with pytest.raises(ValueError, match="dagger_rounds_for needs a DAgger schedule: dagger is None"):
        dataclasses.replace(PRESETS["fast"], dagger_rounds_for=(("c18", 8),))


def test_beyond_experiment_runs_end_to_end_on_long_rows_and_resumes(tmp_path):
    # Our own preset, shrunk: 12 runs, 1 epoch, DAgger rounds of 3 runs (three rounds for c18, the
    # others five), long rows of 11 - 12 robots for c18 (DAgger and a long-row network in one
    # experiment).
    beyond = PRESETS["beyond"]
    small = TrainingPreset("beyond", *(dataclasses.replace(getattr(BEYOND, m), epochs=1) for m in MODEL_KINDS))
    tiny = dataclasses.replace(beyond, runs=12, eval_runs=4, scaling_ns=(5, 12), scaling_runs=2, training=small,
                               dagger=dataclasses.replace(beyond.dagger, runs=3, validation_runs=4),
                               dagger_rounds_for=(("c18", 3),), long_rows=RowSpec((11, 12), (5, 24)), long_epochs=2,
                               long_experiments=("c18",), scaling_steps=(40, 45), response_samples=2)  # fmt: skip
    root = tmp_path / "beyond"
    reproduce(["c18"], tiny, root, jobs=1, progress=False)
    out = root / "experiments" / "c18"
    r = json.loads((out / "results.json").read_text())
    # DAgger trained the grid cell's network: c18's three rounds, with their configuration, seed and
    # version.
    record = json.loads((out / "model" / "dagger.json").read_text())
    assert [k["round"] for k in record["rounds"]] == [0, 1, 2, 3] and record["package_version"] == __version__
    assert record["train"]["seed"] == 0 and record["dagger"]["runs"] == 3 and record["dagger"]["rounds"] == 3
    assert r["train"]["dagger_rounds"] == 3 and r["train"]["dagger_warm_epochs"] == 20
    # Each round trains on from the round before, for the preset's warm epochs.
    round_3 = json.loads((out / "model" / "round_3" / "model" / "train_config.json").read_text())
    assert round_3["config"]["init"] == str(out / "model" / "round_2" / "model" / "model.pt")
    assert round_3["config"]["epochs"] == 20
    # The grid cell is the round that did best on the validation rows, as many as the evaluation's.
    scores = [k["validation"] for k in record["rounds"]]
    selected = r["train"]["dagger_selected_round"]
    assert record["selected_round"] == selected and scores[selected] == min(scores)
    assert record["validation"]["runs"] == 4 and record["validation"]["seed"] == dagger_validation(0)
    assert r["train"]["best_epoch"] == record["rounds"][selected]["best_epoch"]
    # The scaling network trained on the long rows: every run has 11 or 12 robots, padded to 12,
    # beyond the 10 of c18's own rows, for long_epochs, by behavioural cloning, starting from the
    # grid cell's network (long_init).
    long_ds = load_dataset(root / "datasets" / r["long_rows"]["dataset"])
    n = long_ds.split("train").to_tensordict()["n_robots"][:, 0]
    assert int(n.min()) >= 11 and int(n.max()) == 12 and long_ds.split("train")["mask"].shape[-1] == 12
    first = json.loads((out / "model_long" / "train_config.json").read_text())
    assert first["dataset"] == r["long_rows"]["dataset"] and first["config"]["epochs"] == 2
    assert first["config"]["init"] == str(out / "model" / f"round_{selected}" / "model" / "model.pt")
    assert not (out / "model_long" / "dagger.json").exists()
    assert r["scaling"]["trained_on"] == "n11-12_gap5-24"
    # The scaling study read after 40 and 45 steps; the table's figure is the first.
    at = r["scaling"]["at_steps"]
    assert set(at) == {"40", "45"} and at["40"]["communication"] == r["scaling"]["communication"]
    assert all(v >= 0 for v in at["45"]["communication"] + at["45"]["manual"])
    # Finished: a second call recomputes nothing, and its report sets a sibling `thesis-fixed`
    # reproduction (here a copy with another "R²") beside it and the thesis's figure.
    stamp = (out / "results.json").stat().st_mtime_ns
    assert finished("c18", tiny, root, 0) is not None
    sibling = tmp_path / "thesis-fixed" / "experiments" / "c18"
    sibling.mkdir(parents=True)
    (sibling / "results.json").write_text(json.dumps({**r, "preset": "thesis-fixed", "thesis_r2": 0.5}))
    report = reproduce(["c18"], tiny, root, jobs=1, progress=False).read_text()
    assert (out / "results.json").stat().st_mtime_ns == stamp
    assert "| experiment | figure | `beyond` | `thesis-fixed` | `thesis` | thesis |" in report
    assert f'| c18 | "R²" | {r["thesis_r2"]:.2f} | 0.50 | — | 0.30 |' in report
    assert "| c18 | N = 50 after 40 steps (cm) | — | — | — | 10.00 |" in report  # scaling_ns stops at 12
    # Stopped before its results were written: the rerun trains nothing again (DAgger rounds and the
    # long-row network resume from their checkpoints) and gives the same figures.
    models = {p: p.stat().st_mtime_ns for p in out.rglob("model.pt")}
    (out / "results.json").unlink()
    reproduce(["c18"], tiny, root, jobs=1, progress=False)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("model.pt")} == models
    assert json.loads((out / "results.json").read_text())["scaling"] == r["scaling"]


def test_beyond_trains_the_colour_network_without_dagger(tmp_path):
    ds = load_dataset(
        collect(DatasetConfig("colour", RowSpec(5, 8.0), runs=9, seed=0, batch_rows=9), tmp_path / "ds", progress=False)
    )
    plan = dataclasses.replace(PRESETS["beyond"].dagger, rounds=5)
    fit(ds, TrainConfig("colour", "messages", epochs=1, batch_size=3), tmp_path / "m", plan, False)
    assert (tmp_path / "m" / "model.pt").is_file() and not (tmp_path / "m" / "dagger.json").exists()


def test_hidden_width_round_trips_through_save_and_load(tmp_path):
    for kind, input_name in (("distributed", "prox_values"), ("communication", "all_sensors"), ("colour", "messages")):
        model = make_model(kind, input_name, hidden=16)
        assert model.net[0].out_features == 16
        save_model(model, tmp_path / f"{kind}.pt")
        loaded = load_model(tmp_path / f"{kind}.pt")
        assert loaded.hidden == 16
        for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True):
            assert torch.equal(a, b)
    # The thesis's width writes the file it wrote before the option existed: no "hidden" key.
    save_model(make_model("colour", "messages"), tmp_path / "thesis.pt")
    assert "hidden" not in torch.load(tmp_path / "thesis.pt", weights_only=True)
    assert load_model(tmp_path / "thesis.pt").hidden == 10
    assert "hidden" not in TrainConfig("colour", "messages").record()
    assert TrainConfig("colour", "messages", hidden=32).record()["hidden"] == 32
    with pytest.raises(ValueError, match="hidden must be an integer in 1 ... 1024"):
        TrainConfig("colour", "messages", hidden=0)


def test_a_wider_network_trains_and_a_curriculum_starts_from_its_init(tmp_path):
    ds = load_dataset(
        collect(DatasetConfig("colour", RowSpec(5, 8.0), runs=9, seed=0, batch_rows=9), tmp_path / "ds", progress=False)
    )
    first = train(ds, TrainConfig("colour", "messages", epochs=2, batch_size=3, lr=0.003, hidden=12), tmp_path / "a",
                  progress=False)  # fmt: skip
    assert load_model(first.model_path).hidden == 12
    assert json.loads((tmp_path / "a" / "train_config.json").read_text())["config"]["hidden"] == 12
    # Zero epochs of learning would leave the init's weights: one epoch at lr ~0 keeps them to 1e-6.
    init = str(first.model_path)
    config = TrainConfig("colour", "messages", epochs=1, batch_size=3, lr=1e-9, hidden=12, init=init)
    second = train(ds, config, tmp_path / "b", progress=False)
    for a, b in zip(load_model(init).state_dict().values(), load_model(second.model_path).state_dict().values(),
                    strict=True):  # fmt: skip
        assert torch.allclose(a, b, atol=1e-6)
    record = json.loads((tmp_path / "b" / "train_config.json").read_text())
    assert record["config"]["init"] == init and len(record["init_sha256"]) == 64
    # Moved with its init, the run resumes (the init is its SHA-256, not its path); another init
    # at the same path is another run.
    (tmp_path / "a").rename(tmp_path / "moved_a")
    (tmp_path / "b").rename(tmp_path / "moved_b")
    moved = dataclasses.replace(config, epochs=2, init=str(tmp_path / "moved_a" / "model.pt"))
    assert train(ds, moved, tmp_path / "moved_b", resume=True, progress=False).best_epoch >= 0
    other = train(ds, TrainConfig("colour", "messages", epochs=1, batch_size=3, lr=0.5, hidden=12), tmp_path / "a",
                  progress=False)  # fmt: skip
    with pytest.raises(ValueError, match="belongs to another run .*init_sha256"):
        train(ds, dataclasses.replace(moved, init=str(other.model_path)), tmp_path / "moved_b", resume=True, progress=False)
    # An init of another width is refused, naming it.
    with pytest.raises(ValueError, match="does not fit the colour network reading messages with hidden 10"):
        train(ds, TrainConfig("colour", "messages", epochs=1, init=init), tmp_path / "c", progress=False)
