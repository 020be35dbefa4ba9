"""Every file the command line reads, however malformed, is read or refused with the reader's one
documented error; under `reproduce`, a results.json that cannot be used is run again.

The files are generated (hypothesis), not listed: a sound file of each kind, then one change of
its content (any value anywhere replaced, removed or repeated) or of its bytes (truncated, a byte
flipped, another encoding, random bytes, nesting too deep to parse, numbers too long to convert).
"""

from __future__ import annotations

import contextlib
import json
import shutil
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imitation.cli import _load_model, main
from imitation.collect import CHUNK_MANIFEST, BadChunk, _checked_chunk, _collect_chunks
from imitation.dataset import Dataset, DatasetConfig, DatasetError, load_dataset
from imitation.experiments.grid import EXPERIMENTS, Preset, dataset_config
from imitation.experiments.run import reproduce, train_record
from imitation.models import make_model, save_model
from imitation.seeds import evaluation as evaluation_seed
from imitation.training import QUICK
from thymio_swarm_env import __version__
from thymio_swarm_env.tasks.rows import RowSpec

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), database=None)
CONFIG = DatasetConfig("distribute", RowSpec(5, 8.0), runs=3, seed=1, batch_rows=3, max_steps=4)
TINY = Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 7), scaling_runs=2)

# ---------------------------------------------------------------------- malformed content, generated
SCALARS = (st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8)
           | st.sampled_from(["", "nan", "distribute", "colour", "communication", "p50", "\udcff"]))  # fmt: skip
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                      max_leaves=10)  # fmt: skip


@st.composite
def edited(draw, document: object) -> object:
    """`document` with one node replaced by any value, removed, or repeated (a list one longer)."""
    document = json.loads(json.dumps(document))
    if not isinstance(document, (dict, list)) or not document or draw(st.integers(0, 19)) == 0:
        return draw(VALUES)
    # Down from the root, stopping at each level with chance 1/3: the keys near the root, which
    # readers check first, are edited as often as the many numbers deep down.
    path = (draw(st.sampled_from(list(document) if isinstance(document, dict) else range(len(document)))),)
    node = document[path[0]]
    while isinstance(node, (dict, list)) and node and draw(st.integers(0, 2)):
        key = draw(st.sampled_from(list(node) if isinstance(node, dict) else range(len(node))))
        path, node = (*path, key), node[key]
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    how = draw(st.sampled_from(["replace", "remove", "repeat"]))
    if how == "replace":
        parent[path[-1]] = draw(VALUES)
    elif how == "remove":
        del parent[path[-1]]
    elif isinstance(parent, list):
        parent.insert(path[-1], parent[path[-1]])
    else:
        parent[path[-1]] = [parent[path[-1]]] * 2
    return document


@st.composite
def malformed(draw, document: object) -> bytes:
    """The bytes of a file that was `document`: edited, then perhaps damaged or re-encoded."""
    text = json.dumps(draw(edited(document)) if draw(st.booleans()) else document, indent=1)
    raw = text.encode("utf-8", "surrogatepass")
    how = draw(st.sampled_from(["as is", "truncated", "flipped", "utf-16", "latin-1", "random", "deep", "digits", "bom"]))
    if how == "truncated":
        return raw[: draw(st.integers(0, max(len(raw) - 1, 0)))]
    if how == "flipped" and raw:
        i = draw(st.integers(0, len(raw) - 1))
        return raw[:i] + bytes([raw[i] ^ draw(st.integers(1, 255))]) + raw[i + 1 :]
    if how == "utf-16":
        return text.encode("utf-16", "surrogatepass")
    if how == "latin-1":
        return text.replace('"', '"\xe9', 1).encode("latin-1", "replace")
    if how == "random":
        return draw(st.binary(max_size=64))
    if how == "deep":
        return b"[" * 200_000 + b"]" * 200_000
    if how == "digits":
        return b'{"closed_loop": ' + b"7" * 10_000 + b"}"
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    return raw


# ---------------------------------------------------------------------- results.json
def _percentiles(steps: int) -> dict:
    return {k: [float(i) / (j + 1) for i in range(steps)] for j, k in enumerate(("p10", "p25", "p50", "p75", "p90"))}


def _experiment_results(name: str) -> dict:
    """A results.json of experiment `name` of preset TINY, seed 0, as `run_experiment` writes it."""
    exp = EXPERIMENTS[name]
    config = TINY.train_config(exp, 0)
    results = {"experiment": name, "description": exp.describe(), "task": exp.task, "preset": TINY.name, "seed": 0,
               "package_version": __version__, "dataset": dataset_config(exp, TINY, 0).name,
               "train": {**train_record(config), "seconds": 1.0, "best_epoch": 1, "best_val_loss": 0.1},
               "collect_seconds": 1.0, "evaluation_seed": evaluation_seed(0),
               "preset_config": json.loads(json.dumps(TINY.record())), "seconds": 3.0}  # fmt: skip
    controllers = ("omniscient", "manual", exp.model)
    if exp.task == "distribute":
        results.update(thesis_r2=0.5, plain_r2=0.4)
        results["closed_loop"] = {c: {"honest": _percentiles(5), "original": _percentiles(5), "final_distance_median": 1.0,
                                      "steps_to_1cm": 3} for c in controllers}  # fmt: skip
    else:
        results.update(auc=0.9, accuracy=0.8)
        results["closed_loop"] = {c: {"wrong_mean": [1.0, 0.5], "wrong_std": [0.1, 0.1], "final_wrong_fraction": 0.1,
                                      "steps_to_99pct_right": None} for c in controllers}  # fmt: skip
    return results


EVALUATION = {"model": "m/model.pt", "task": "distribute", "rows": "n5_gap8", "runs": 3, "seed": 1, "max_steps": 5,
              "closed_loop": {c: {"honest": _percentiles(4), "original": _percentiles(4)} for c in ("omniscient", "manual")},
              "scaling": {"n": [5, 7], "distributed": [1.0, 2.0], "manual": [1.5, 2.0], "metric": "final median distance (cm)",
                          "trained_on": "n5-10_gap5-24", "at_steps": {"40": {"manual": [1.0, 2.0]}}}}  # fmt: skip


def _one_line_or_success(argv: list[str], capsys) -> int:
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    err = capsys.readouterr().err
    assert code in (0, 2), err
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"thymio-swarm {argv[0]}: error: "), err
        assert ": error: unexpected " not in lines[0], lines[0]  # a bug, not a refusal
    return code


@SETTINGS
@given(content=malformed(EVALUATION))
def test_plot_reads_or_refuses_any_results_file(tmp_path_factory, capsys, content):
    folder = tmp_path_factory.mktemp("plot")
    (folder / "results.json").write_bytes(content)
    if _one_line_or_success(["plot", str(folder / "results.json")], capsys) == 0:
        assert (folder / "distance.png").is_file() or (folder / "wrong_colours.png").is_file()


@pytest.mark.parametrize("name", ["d1", "c1"])
def test_a_sound_results_file_is_reused(name, tmp_path):
    asked = _reproduce_with(tmp_path, name, json.dumps(_experiment_results(name)).encode())
    assert asked == []


def _reproduce_with(root: Path, name: str, content: bytes) -> list:
    """Run `reproduce` of experiment `name` over a results.json of `content`; the runner, which
    `reproduce` calls for the experiments it does not reuse, answers with a sound results.json
    without running anything. Returns what it was asked to run."""
    folder = root / "experiments" / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "results.json").write_bytes(content)
    asked: list = []

    def runner(todo, preset, where, *, jobs, progress):
        asked.extend(todo)
        return {(n, s): _experiment_results(n) for n, s in todo}

    report = reproduce([name], TINY, root, progress=False, runner=runner)
    assert report.read_text().startswith("# Reproduction report")
    return asked


@SETTINGS
@given(name=st.sampled_from(["d1", "c1"]), data=st.data())
def test_reproduce_reuses_or_runs_again_any_results_file(tmp_path_factory, name, data):
    content = data.draw(malformed(_experiment_results(name)))
    _reproduce_with(tmp_path_factory.mktemp("reproduce"), name, content)  # never raises, always reports


# ---------------------------------------------------------------------- datasets and chunks
@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory) -> Path:
    from imitation.collect import collect

    return collect(CONFIG, tmp_path_factory.mktemp("datasets"), progress=False, workers=1)


@SETTINGS
@given(data=st.data())
def test_a_dataset_loads_or_is_one_dataset_error(dataset_path, tmp_path_factory, data):
    copy = tmp_path_factory.mktemp("dataset") / CONFIG.name
    shutil.copytree(dataset_path, copy)
    target = data.draw(st.sampled_from(["meta.json", "data/meta.json"]))
    (copy / target).write_bytes(data.draw(malformed(json.loads((copy / target).read_text()))))
    with contextlib.suppress(DatasetError):
        assert isinstance(load_dataset(copy), Dataset)


@pytest.fixture(scope="module")
def chunk_path(tmp_path_factory) -> Path:
    partial = tmp_path_factory.mktemp("partial")
    _collect_chunks(CONFIG, partial, [0], lambda k, runs: None)
    return partial / "chunk_00000"


@SETTINGS
@given(data=st.data())
def test_a_chunk_is_sound_or_one_bad_chunk(chunk_path, tmp_path_factory, data):
    copy = tmp_path_factory.mktemp("chunk") / "chunk_00000"
    shutil.copytree(chunk_path, copy)
    target = data.draw(st.sampled_from([CHUNK_MANIFEST, "data/meta.json"]))
    (copy / target).write_bytes(data.draw(malformed(json.loads((copy / target).read_text()))))
    with contextlib.suppress(BadChunk):
        _checked_chunk(copy, CONFIG, 0)


# ---------------------------------------------------------------------- model files
TENSORS = st.builds(
    lambda shape, dtype: torch.zeros(shape, dtype=dtype),
    st.lists(st.integers(0, 12), max_size=3), st.sampled_from([torch.float32, torch.float64, torch.int64, torch.bool,
                                                                torch.complex64, torch.float16]),
)  # fmt: skip


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "model.pt"
    save_model(make_model("communication", "prox_comm"), path)
    return path


@SETTINGS
@given(data=st.data())
def test_a_model_file_loads_or_is_one_value_error(model_file, tmp_path_factory, data):
    payload = torch.load(model_file, weights_only=True)
    path = tmp_path_factory.mktemp("model") / "model.pt"
    if data.draw(st.booleans()):  # a torch file of other content
        keys = [*payload, *(f"state_dict/{k}" for k in payload["state_dict"])]
        key = data.draw(st.sampled_from(keys))
        value = data.draw(VALUES | TENSORS)
        where = payload["state_dict"] if key.startswith("state_dict/") else payload
        where[key.removeprefix("state_dict/")] = value
        torch.save(payload, path)
    else:  # damaged bytes
        raw = model_file.read_bytes()
        cut = data.draw(st.integers(0, len(raw)))
        flip = data.draw(st.integers(0, len(raw) - 1))
        raw = raw[:flip] + bytes([raw[flip] ^ 0x5A]) + raw[flip + 1 :] if data.draw(st.booleans()) else raw[:cut]
        path.write_bytes(raw)
    with contextlib.suppress(ValueError, FileNotFoundError):  # the command line prints them in one line
        _load_model(path)
