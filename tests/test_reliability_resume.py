"""A resumed collection checks what it resumes, and a dataset's folder is its configuration's alone
(imitation.collect, imitation.dataset).

The chunks of an interrupted collection are written by the real collector into `<name>.partial/`,
then damaged or replaced as a crash, a disk or a person could; the next `collect` must give the
dataset that an uninterrupted one gives, bit for bit, and name each chunk it collected again.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import pytest

from imitation.cli import main
from imitation.collect import CHUNK_MANIFEST, CollectError, _collect_chunks, collect
from imitation.dataset import DatasetConfig, data_checksum, load_dataset
from thymio_swarm_env.tasks.rows import RowSpec

CONFIG = DatasetConfig("distribute", RowSpec(5, 8.0), runs=9, seed=4, batch_rows=3, max_steps=10)


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    """The dataset of an uninterrupted collection."""
    return collect(CONFIG, tmp_path_factory.mktemp("clean"), progress=False, workers=1)


def _partial(root: Path, config: DatasetConfig = CONFIG, chunks: tuple[int, ...] = (0, 1)) -> Path:
    """What an interrupted collection of `config` into `root` leaves: the chunks `chunks`."""
    partial = root / f"{config.name}.partial"
    partial.mkdir(parents=True)
    _collect_chunks(config, partial, list(chunks), lambda k, runs: None)
    return partial


def _truncate(chunk: Path, tmp_path: Path) -> None:
    target = chunk / "data" / "speed.memmap"
    os.truncate(target, target.stat().st_size // 2)


def _flip_a_byte(chunk: Path, tmp_path: Path) -> None:
    target = chunk / "data" / "position.memmap"
    raw = bytearray(target.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    target.write_bytes(bytes(raw))


def _from_another_seed(chunk: Path, tmp_path: Path) -> None:
    other = _partial(tmp_path / "other", DatasetConfig("distribute", RowSpec(5, 8.0), runs=9, seed=5, batch_rows=3, max_steps=10))
    shutil.rmtree(chunk)
    shutil.move(other / "chunk_00001", chunk)


def _of_another_shape(chunk: Path, tmp_path: Path) -> None:
    other = _partial(tmp_path / "other", DatasetConfig("distribute", RowSpec(5, 8.0), runs=9, seed=4, batch_rows=4, max_steps=10))
    shutil.rmtree(chunk)
    shutil.move(other / "chunk_00001", chunk)


def _the_first_chunk_again(chunk: Path, tmp_path: Path) -> None:
    shutil.rmtree(chunk)
    shutil.copytree(chunk.parent / "chunk_00000", chunk)


def _forged_run_ids(chunk: Path, tmp_path: Path) -> None:
    # A chunk 0 whose record claims to be chunk 1, with a checksum that fits its record.
    shutil.rmtree(chunk)
    shutil.copytree(chunk.parent / "chunk_00000", chunk)
    record = json.loads((chunk / CHUNK_MANIFEST).read_text())
    record.update(chunk=1, run_ids=[3, 4, 5])
    record["checksum_sha256"] = data_checksum(chunk / "data", record)
    (chunk / CHUNK_MANIFEST).write_text(json.dumps(record))


def _without_manifest(chunk: Path, tmp_path: Path) -> None:
    (chunk / CHUNK_MANIFEST).unlink()


def _garbage_manifest(chunk: Path, tmp_path: Path) -> None:
    (chunk / CHUNK_MANIFEST).write_bytes(b"\xff\xfe[[[" * 50)


def _a_file(chunk: Path, tmp_path: Path) -> None:
    shutil.rmtree(chunk)
    chunk.write_bytes(b"not a chunk")


TAMPERS = [_truncate, _flip_a_byte, _from_another_seed, _of_another_shape, _the_first_chunk_again, _forged_run_ids,
           _without_manifest, _garbage_manifest, _a_file]  # fmt: skip


@pytest.mark.parametrize("tamper", TAMPERS, ids=[t.__name__.strip("_") for t in TAMPERS])
def test_resume_collects_again_any_chunk_that_fails_its_check(tamper, clean, tmp_path, caplog):
    root = tmp_path / "datasets"
    partial = _partial(root)
    tamper(partial / "chunk_00001", tmp_path)
    with caplog.at_level(logging.WARNING, logger="imitation.collect"):
        resumed = load_dataset(collect(CONFIG, root, progress=False, workers=1))
    reference = load_dataset(clean)
    assert resumed.meta["checksum_sha256"] == reference.meta["checksum_sha256"]
    assert (resumed.data == reference.data).all()
    named = [r.getMessage() for r in caplog.records if "chunk_00001" in r.getMessage()]
    assert len(named) == 1 and "collecting it again" in named[0], caplog.text
    assert not any("chunk_00000" in r.getMessage() for r in caplog.records)  # the sound chunk is kept


def test_a_resumed_sound_chunk_is_kept(clean, tmp_path, caplog, monkeypatch):
    import imitation.collect as collect_module

    root = tmp_path / "datasets"
    _partial(root)
    collected = []

    def counted(config, where, chunks, report):  # the real collector, recording what it is asked for
        collected.extend(chunks)
        _collect_chunks(config, where, chunks, report)

    monkeypatch.setattr(collect_module, "_collect_chunks", counted)
    with caplog.at_level(logging.WARNING, logger="imitation.collect"):
        collect(CONFIG, root, progress=False, workers=1)
    assert collected == [2] and not caplog.records
    assert load_dataset(root / CONFIG.name).meta["checksum_sha256"] == load_dataset(clean).meta["checksum_sha256"]


def test_a_chunk_damaged_after_collection_never_reaches_the_dataset(tmp_path, monkeypatch):
    import imitation.collect as collect_module

    real = collect_module._collect_missing

    def then_damage(config, partial, workers, progress):  # the fault: a disk that corrupts a written chunk
        real(config, partial, workers, progress)
        _flip_a_byte(partial / "chunk_00002", tmp_path)

    monkeypatch.setattr(collect_module, "_collect_missing", then_damage)
    with pytest.raises(CollectError, match=r"chunk_00002 fails its check after collection \(its data do not match its checksum\)"):
        collect(CONFIG, tmp_path, progress=False, workers=1)
    assert not (tmp_path / CONFIG.name).exists()


# ------------------------------------------------------------------------------------ folder names
SMALL = {"task": "distribute", "runs": 3, "batch_rows": 3, "max_steps": 2}


@pytest.mark.parametrize(
    ("a", "b"),
    [(RowSpec(5, 10.1234561), RowSpec(5, 10.12345)), (RowSpec(10**6, 8.0), RowSpec(10**6 + 1, 8.0)),
     (RowSpec(5, 1e-7), RowSpec(5, 1.00000001e-7))],
    ids=["gap-digits", "million-robots", "tiny-gaps"],
)  # fmt: skip
def test_two_configurations_never_share_a_name(a, b):
    assert DatasetConfig(rows=a, **SMALL).name != DatasetConfig(rows=b, **SMALL).name


def test_names_of_exact_labels_are_those_of_earlier_releases():
    # The grid's datasets keep their folders (and reproduce its finished experiments).
    config = DatasetConfig("distribute", RowSpec((5, 10), (5, 24)), runs=1000, seed=0)
    assert config.name == config.legacy_name == "distribute_omniscient_n5-10_gap5-24_runs1000_steps40_b100_seed0_v3"
    assert DatasetConfig("distribute", RowSpec(5, 8)).name == DatasetConfig("distribute", RowSpec(5, 8.0)).name


def test_close_gaps_are_two_datasets(tmp_path):
    first = collect(DatasetConfig(rows=RowSpec(5, 10.1234561), **SMALL), tmp_path, progress=False, workers=1)
    second = collect(DatasetConfig(rows=RowSpec(5, 10.12345), **SMALL), tmp_path, progress=False, workers=1)
    assert first != second
    assert load_dataset(first).config.rows.avg_gap == 10.1234561
    assert load_dataset(second).config.rows.avg_gap == 10.12345


def _legacy(tmp_path: Path, config: DatasetConfig) -> Path:
    """A dataset of `config` as an earlier release named it."""
    path = collect(config, tmp_path / "new", progress=False, workers=1)
    meta = json.loads((path / "meta.json").read_text())
    meta["name"] = config.legacy_name
    meta["checksum_sha256"] = data_checksum(path / "data", meta)
    (path / "meta.json").write_text(json.dumps(meta))
    (tmp_path / "datasets").mkdir()
    return path.rename(tmp_path / "datasets" / config.legacy_name)


def test_an_old_folder_loads_and_collect_refuses_a_request_it_does_not_hold(tmp_path, capsys):
    config = DatasetConfig(rows=RowSpec(5, 10.12345), **SMALL)
    old = _legacy(tmp_path, config)
    assert old.name.endswith(config.legacy_name) and "gap10.1235_" in old.name
    assert load_dataset(old).config == config  # old folders still load
    # 10.1235 is exactly what the old folder's name says, but not what it holds.
    argv = ["collect", "--task", "distribute", "--runs", "3", "--batch-rows", "3", "--max-steps", "2",
            "--avg-gap", "10.1235", "--root", str(tmp_path / "datasets")]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line == (f"thymio-swarm collect: error: {old} holds another configuration than the one requested "
                    "(avg_gap 10.12345, not 10.1235): move it away, or replace it with --force")  # fmt: skip


# ------------------------------------------------------------------------------------- symlinks
@pytest.mark.parametrize("where", ["dataset", "partial", "dangling"])
def test_a_symlink_planted_at_a_dataset_folder_is_one_line_naming_it(where, clean, tmp_path, capsys):
    root = tmp_path / "datasets"
    root.mkdir()
    target = tmp_path / "elsewhere"
    shutil.copytree(clean, target)
    link = root / (CONFIG.name + (".partial" if where == "partial" else ""))
    link.symlink_to(target if where != "dangling" else tmp_path / "nothing")
    argv = ["collect", "--task", "distribute", "--runs", "9", "--seed", "4", "--batch-rows", "3", "--max-steps", "10",
            "--root", str(root), "--force"]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line == (f"thymio-swarm collect: error: {link} is a symbolic link, not a folder that collect made: "
                    "remove it, or collect into another --root")  # fmt: skip
    assert load_dataset(target).meta == load_dataset(clean).meta  # what it points to is untouched
