"""Demonstration datasets: collection, storage, splits, resume and bad input (imitation.dataset)."""

import json
import shutil

import numpy as np
import pytest
import torch

from imitation.collect import _write_chunk, collect, default_workers
from imitation.dataset import DatasetConfig, DatasetError, load_dataset, split_runs
from thymio_swarm_env.tasks.rows import RowSpec

CONFIG = DatasetConfig("distribute", RowSpec((5, 6), 8.0), runs=10, seed=3, batch_rows=5)


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory):
    return collect(CONFIG, tmp_path_factory.mktemp("datasets"), progress=False)


def test_fields_of_spec_5_1(dataset_path):
    ds = load_dataset(dataset_path, task="distribute")
    data = ds.data
    assert tuple(data.batch_size) == (10, 40)
    for key in (
        "run_id",
        "step",
        "index",
        "n_robots",
        "position",
        "angle",
        "goal",
        "prox_values",
        "prox_comm",
        "messages",
        "speed",
        "message",
        "colour",
        "goal_colour",
        "mask",
        "inner",
        "valid",
    ):
        assert key in data.keys()  # noqa: SIM118 (a TensorDict iterates its batch)
    assert data["run_id"][:, 0].tolist() == list(range(10))
    assert data["step"][0].tolist() == list(range(40))
    # The thesis stopped recording a run once solved: recorded steps form a prefix, ending unsolved.
    valid = data["valid"]
    assert (valid[:, 0]).all() and not valid[:, -1].any()
    assert not data["solved"][valid].any()
    meta = json.loads((dataset_path / "meta.json").read_text())
    assert meta["package_version"] and meta["seed"] == 3 and len(meta["checksum_sha256"]) == 64


def test_stopping_at_solved_records_what_whole_episodes_record(dataset_path, tmp_path):
    # The episodes of a stop_when_done dataset end once every row is solved, so the steps after a
    # run is solved are not simulated: the recorded steps must equal those of whole episodes.
    stopped = load_dataset(dataset_path).data
    whole = load_dataset(
        collect(DatasetConfig(**{**CONFIG.__dict__, "stop_when_done": False}), tmp_path, progress=False)
    ).data
    valid = stopped["valid"]
    assert torch.equal(valid, ~(torch.cumsum(whole["solved"].long(), dim=1) > 0))
    assert whole["valid"].all()
    for key in stopped.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
        if key != "valid":
            assert torch.equal(stopped[key][valid], whole[key][valid]), key
    # A step not recorded keeps the run's fixed fields; what was simulated reads "none".
    for key in ("run_id", "step", "n_robots", "index", "mask", "inner", "goal", "goal_colour"):
        assert torch.equal(stopped[key], whole[key]), key
    gone = ~valid
    assert stopped["solved"][gone].all() and (stopped["colour"][gone] == -1).all()
    for key in ("prox_values", "prox_comm", "messages", "position", "distance", "speed", "message"):
        assert (stopped[key][gone] == 0).all(), key


def test_reload_and_recollect_are_identical(dataset_path, tmp_path):
    again = load_dataset(collect(CONFIG, tmp_path, progress=False))
    first = load_dataset(dataset_path)
    assert (first.data == again.data).all()
    assert first.meta["checksum_sha256"] == again.meta["checksum_sha256"]
    other_seed = load_dataset(
        collect(DatasetConfig(**{**CONFIG.__dict__, "seed": 4}), tmp_path, progress=False)
    )
    assert not torch.equal(other_seed.data["goal"], first.data["goal"])


@pytest.mark.parametrize("runs", [3, 7, 10, 1000])
def test_split_by_run_60_20_20(runs):
    split = split_runs(runs, seed=1)
    everything = np.concatenate(list(split.values()))
    assert sorted(everything.tolist()) == list(range(runs))
    assert all(len(v) >= 1 for v in split.values())
    if runs == 1000:
        assert [len(split[s]) for s in ("train", "val", "test")] == [600, 200, 200]
    assert all(np.array_equal(split_runs(runs, 1)[s], split[s]) for s in split)


def test_too_few_runs_is_refused():
    with pytest.raises(ValueError, match="runs must be an integer >= 3"):
        DatasetConfig("distribute", runs=2)


def test_resume_reuses_finished_chunks(dataset_path, tmp_path):
    reference = load_dataset(dataset_path).data
    partial = tmp_path / f"{CONFIG.name}.partial"
    partial.mkdir()
    chunk = reference[:5].to_tensordict()
    chunk["speed"][0, 0, 1] = 123.0  # a mark: only a reused chunk can carry it
    _write_chunk(partial / "chunk_00000", CONFIG, 0, chunk)
    resumed = load_dataset(collect(CONFIG, tmp_path, progress=False)).data
    assert float(resumed["speed"][0, 0, 1]) == 123.0
    assert (resumed[5:] == reference[5:]).all()
    assert not partial.exists()


def test_broken_data_file_is_reported(dataset_path, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(dataset_path, broken)
    target = broken / "data" / "speed.memmap"
    raw = bytearray(target.read_bytes())
    raw[:4] = b"\xff\xff\xff\xff"
    target.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="corrupt"):
        load_dataset(broken)


def test_missing_or_wrong_datasets_are_reported(dataset_path, tmp_path):
    with pytest.raises(DatasetError, match="no dataset at"):
        load_dataset(tmp_path / "nothing")
    with pytest.raises(DatasetError, match="holds task 'distribute'"):
        load_dataset(dataset_path, task="colour")
    no_meta = tmp_path / "no_meta"
    shutil.copytree(dataset_path, no_meta)
    (no_meta / "meta.json").unlink()
    with pytest.raises(DatasetError, match="no meta.json"):
        load_dataset(no_meta)
    bad_meta = tmp_path / "bad_meta"
    shutil.copytree(dataset_path, bad_meta)
    (bad_meta / "meta.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        load_dataset(bad_meta)


def test_colour_demonstrations_run_the_full_episode(tmp_path):
    ds = load_dataset(
        collect(DatasetConfig("colour", RowSpec(5, 8.0), runs=3, batch_rows=3), tmp_path, progress=False)
    )
    assert ds.data["valid"].all()
    inner = ds.data["inner"]
    assert (ds.data["colour"][inner] == ds.data["goal_colour"][inner]).all()


def test_dataset_is_the_same_for_any_number_of_workers(dataset_path, tmp_path):
    # Two workers: each simulates one of the two chunks in its own process.
    two = load_dataset(collect(CONFIG, tmp_path / "two", progress=False, workers=2))
    one = load_dataset(dataset_path)
    assert (two.data == one.data).all()
    assert two.meta["checksum_sha256"] == one.meta["checksum_sha256"]
    # Three chunks over two workers (shares of 2 and 1) against one process running on through all three.
    config = DatasetConfig("distribute", RowSpec(5, 8.0), runs=7, seed=5, batch_rows=3)
    sequential = load_dataset(collect(config, tmp_path / "one", progress=False, workers=1))
    parallel = load_dataset(collect(config, tmp_path / "three", progress=False, workers=3))
    assert sequential.meta["checksum_sha256"] == parallel.meta["checksum_sha256"]


def test_resume_collects_whichever_chunks_are_missing(dataset_path, tmp_path):
    reference = load_dataset(dataset_path)
    partial = tmp_path / f"{CONFIG.name}.partial"
    partial.mkdir()
    _write_chunk(partial / "chunk_00001", CONFIG, 1, reference.data[5:].to_tensordict())  # the second chunk only
    resumed = load_dataset(collect(CONFIG, tmp_path, progress=False, workers=2))
    assert resumed.meta["checksum_sha256"] == reference.meta["checksum_sha256"]


@pytest.mark.parametrize("workers", [0, -1, 1.5, "2", True])
def test_bad_workers_are_refused(workers, tmp_path):
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        collect(CONFIG, tmp_path, progress=False, workers=workers)
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_default_workers_is_one_or_two():
    assert default_workers() in (1, 2)
