"""The research scripts under studies/ stand alone (they import only installed packages, never one
another or the benchmarks) and run, on a few rows, to figures that physics or the rules fix."""

from __future__ import annotations

import ast
import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

from imitation import seeds
from thymio_swarm_env.tasks.spread import COVER_MARGIN, points_cost

ROOT = Path(__file__).resolve().parent.parent
STUDIES = sorted((ROOT / "studies").glob("*.py"))
SCRIPTS = {p.stem for p in STUDIES} | {p.stem for p in (ROOT / "benchmarks").glob("*.py")} | {p.stem for p in (ROOT / "examples").glob("*.py")}


def test_the_studies_are_the_five_analyses():
    assert [p.stem for p in STUDIES] == ["beyond_limits", "beyond_settle", "colour_reach", "majority_reach", "spread_training"]


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_a_study_imports_no_other_script(path: Path):
    # What a study imports must come from an installed package: then `python studies/x.py` runs
    # without PYTHONPATH, and no study depends on another.
    tree = ast.parse(path.read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module and node.level == 0}  # fmt: skip
    assert not any(isinstance(node, ast.ImportFrom) and node.level for node in ast.walk(tree))
    assert imported.isdisjoint(SCRIPTS), imported & SCRIPTS


def _run(name: str, *args: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    monkeypatch.setattr(sys, "argv", [f"{name}.py", *args, "--name", "out", "--results", str(tmp_path)])
    runpy.run_path(str(ROOT / "studies" / f"{name}.py"), run_name="__main__")
    return json.loads((tmp_path / "out.json").read_text())


def test_beyond_limits_the_omniscient_expert_holds_short_rows_at_their_goals(tmp_path, monkeypatch):
    out = _run("beyond_limits", "experts", "--n", "5", "--runs", "3", tmp_path=tmp_path, monkeypatch=monkeypatch)
    assert out["seed"] == seeds.evaluation(0)
    # It sees every goal: within a tenth of a millimetre after 40 steps; so does the light cone,
    # which at N = 5 waits at most 2 steps for the ends' information.
    for key in ("distribute/omniscient/n5", "distribute/lightcone/n5"):
        assert all(v < 0.01 for v in out[key].values()), out[key]
    assert all(v == 0.0 for v in out["colour/omniscient/n5"].values())


def test_beyond_settle_runs_on_the_held_out_rows(tmp_path, monkeypatch):
    out = _run("beyond_settle", "--n", "5", "--runs", "3", tmp_path=tmp_path, monkeypatch=monkeypatch)
    assert out["rows_seed"] == seeds.held_out(0) == 10_100
    # The hand-written controller settles near the goal but not on it, having only local sensing.
    final = out["controllers"]["manual"]["final_distance_median"]
    assert 0 < final["200"] < 1.0 and final["10"] > final["40"]


def test_colour_reach_the_counting_protocol_is_right_wherever_every_link_is_heard(tmp_path, monkeypatch):
    out = _run("colour_reach", "--runs", "3", tmp_path=tmp_path, monkeypatch=monkeypatch)
    assert out["seed"] == seeds.evaluation(0)
    assert sum(out["robots_by_reach"].values()) == out["inner_robots"] > 0
    assert out["controllers"]["manual"]["wrong_in_rows_all_heard"] == 0


def test_majority_reach_best_chances_follow_from_the_tasks_draw():
    study = runpy.run_path(str(ROOT / "studies" / "majority_reach.py"))
    vectors, weight, majority = study["prior"](9)
    assert weight.sum() == pytest.approx(1.0) and (weight[majority == 1].sum() == pytest.approx(0.5))
    alone, everyone = ([i == 0 for i in range(9)], [True] * 9)
    # Alone, a robot is right when it holds the majority's opinion: 1 - E[k] / N with k uniform in 0 ... 4.
    assert study["best_chance"](np.array(alone), vectors, weight, majority) == pytest.approx(1 - 2 / 9)
    assert study["best_chance"](np.array(everyone), vectors, weight, majority) == pytest.approx(1.0)


def test_majority_reach_runs_on_the_evaluation_rows(tmp_path, monkeypatch):
    out = _run("majority_reach", "--tasks", "majority", "--settings", "N", "--runs", "3", tmp_path=tmp_path, monkeypatch=monkeypatch)
    assert out["rows_seed"] == seeds.evaluation(0) and out["seed"] == 0
    (row,) = out["results"]
    assert row["n_robots"] == 9 and row["runs"] == 3
    # Every robot knows at least its own opinion, so no bound falls below a lone robot's chance.
    assert 1 - 2 / 9 - 1e-9 <= row["bound_on_solved"]["mean"] <= 1.0
    # Where the heard opinions fix the majority, showing the likelier colour is right.
    assert row["majority_determined_for_every_robot"]["mean"] <= row["flooding_solved"]["mean"]


def test_spread_training_scores_a_variant_beside_the_expert_on_the_validation_rows(tmp_path, monkeypatch):
    args = ("--preset", "quick", "--runs", "2", "--root", str(tmp_path / "root"))
    cosine = ("--variant", "cosine", "--schedule", "cosine", *args)
    out = _run("spread_training", *cosine, tmp_path=tmp_path, monkeypatch=monkeypatch)
    (row,) = out["results"]
    assert row["rows_seed"] == seeds.dagger_validation(0) and row["schedule"] == "cosine" and row["epochs"] == 1
    # The expert solves every start: it ends within the success test's margin of the coverage points' cost.
    assert 0 < row["expert N"]["mean"] <= (1 + COVER_MARGIN) * points_cost(8, 120.0, 120.0)
    assert row["network / expert N"] == pytest.approx(row["network N"]["mean"] / row["expert N"]["mean"])
    # Another variant joins the file; a finished training is only scored again, to the same figures.
    _run("spread_training", "--variant", "grid", *args, tmp_path=tmp_path, monkeypatch=monkeypatch)
    model = tmp_path / "root" / "seed-0" / "cosine" / "model.pt"
    written = model.stat().st_mtime_ns
    again = _run("spread_training", *cosine, tmp_path=tmp_path, monkeypatch=monkeypatch)
    assert model.stat().st_mtime_ns == written  # not trained again
    assert [r["variant"] for r in again["results"]] == ["cosine", "grid"]
    assert again["results"][0] == row and again["results"][1]["schedule"] == "constant"
