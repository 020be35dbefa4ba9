"""The Results page and its figures are what docs/generate_results.py makes of the results files."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "results.md"
RESULTS = ROOT / "docs" / "results"


@pytest.fixture(scope="module")
def generator():
    spec = importlib.util.spec_from_file_location("generate_results", ROOT / "docs" / "generate_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_page_and_figures_match_their_results_files(generator) -> None:
    page, figures = generator.generate()
    assert generator.differences(page, figures) == [], "run: python docs/generate_results.py"


def _copy(generator, to: Path) -> None:
    for name in generator.SOURCES:
        if (RESULTS / name).exists():
            shutil.copy(RESULTS / name, to / name)


def test_an_edited_number_is_caught(generator, tmp_path: Path) -> None:
    _copy(generator, tmp_path)
    record = json.loads((tmp_path / "rl_mappo_distribute.json").read_text())
    record["eval_median_final_distance_cm"] += 0.01
    (tmp_path / "rl_mappo_distribute.json").write_text(json.dumps(record))
    found = generator.differences(*generator.generate(tmp_path))
    assert found == [f"{PAGE} differs from what its results files give"]


def test_an_edited_curve_is_caught_in_its_figure(generator, tmp_path: Path) -> None:
    _copy(generator, tmp_path)
    record = json.loads((tmp_path / "rl_mappo_colour.json").read_text())
    point = next(p for p in record["curve"] if "validation" in p)
    point["validation"] = 0.5 if point["validation"] < 0.4 else 0.1
    (tmp_path / "rl_mappo_colour.json").write_text(json.dumps(record))
    found = generator.differences(*generator.generate(tmp_path))
    assert found == [f"{RESULTS / 'rl_mappo_colour.png'} differs from what its results file gives"]


def test_page_figures_are_the_files_figures() -> None:
    """Read back from the page, independently of the generator: MAPPO's row, and d1's final distance."""
    page = PAGE.read_text()
    rl = json.loads((RESULTS / "rl_mappo_distribute.json").read_text())
    section = page[page.index("## MAPPO on task distribute") :]
    row = re.search(r"^\| ([\d.]+) \| ([\d.]+) \| (\d+) % \|", section, re.MULTILINE)
    assert float(row.group(1)) == pytest.approx(rl["eval_median_final_distance_cm"], abs=5e-4)
    assert float(row.group(2)) == pytest.approx(rl["eval_mean_final_distance_cm"], abs=5e-4)
    assert int(row.group(3)) == round(100 * rl["eval_solved_fraction"])
    grid = json.loads((RESULTS / "reproduction_quick.json").read_text())
    d1 = re.search(r"^\| d1 \| [^|]+ \| ([\d.-]+) \| ([\d.]+) \|", page, re.MULTILINE)
    (r2,) = grid["experiments"]["d1"]["metrics"]["thesis_r2"]["values"]
    (final,) = grid["experiments"]["d1"]["metrics"]["final_distance"]["values"]
    assert (float(d1.group(1)), float(d1.group(2))) == (
        pytest.approx(r2, abs=5e-3),
        pytest.approx(final, abs=5e-3),
    )


def test_every_file_the_page_names_exists() -> None:
    page = PAGE.read_text()
    named = re.findall(r"\]\((results/[^)]+)\)", page)
    assert len(named) >= 6
    for link in named:
        assert (PAGE.parent / link).is_file(), link


def test_a_missing_file_is_marked_not_measured(generator, tmp_path: Path) -> None:
    _copy(generator, tmp_path)
    (tmp_path / "mappo_fast_r18.json").unlink()
    page, _ = generator.generate(tmp_path)
    section = page[page.index("## MAPPO baselines") : page.index("## MAPPO on task distribute")]
    assert "| r10 |" in section and "| r18 |" not in section
    assert "Not measured: r18 has no results file in the repository." in section


def test_a_benchmark_file_shows_every_field_it_records(generator, tmp_path: Path) -> None:
    """A benchmark that records a new figure needs no change to the generator."""
    record = {"meta": {"repeats": 5, "load_average": [1.5, 1.2, 1.0]},
              "results": [{"n": 10, "steps_per_s": 20817.4, "new_figure": 0.25}, {"n": 50, "steps_per_s": 14829.0}]}  # fmt: skip
    (tmp_path / "sim_speed.json").write_text(json.dumps(record))
    page, _ = generator.generate(tmp_path)
    section = page[page.index("### Simulator speed\n") :]
    section = section[: section.index("\n### ")]
    assert "Recorded with repeats = 5; load_average = 1.5, 1.2, 1." in section
    assert "| n | steps_per_s | new_figure |" in section
    assert "| 10 | 20,817 | 0.25 |" in section and "| 50 | 14,829 |  |" in section


def test_a_mean_with_its_interval_is_one_cell(generator) -> None:
    record = {"results": [{"task": "majority", "bound": {"mean": 0.8503, "ci95": 0.01174}, "split": {"a": 1}}]}
    lines = generator.benchmark(record)
    assert "| task | bound | split.a |" in lines and "| majority | 0.8503 ± 0.01174 | 1 |" in lines


def test_the_majority_bound_on_the_page_is_the_studys() -> None:
    """Read back from the page: the bound on the runs any controller solves, per task and setting."""
    page = PAGE.read_text()
    record = json.loads((RESULTS / "majority_reach.json").read_text())
    for row in record["results"]:
        bound = row["bound_on_solved"]
        match = re.search(rf"^\| {row['task']} \| {row['setting']} \|.* ([\d.]+) ± ([\d.]+) \|$", page, re.MULTILINE)
        assert float(match.group(1)) == pytest.approx(bound["mean"], rel=1e-3)
        assert float(match.group(2)) == pytest.approx(bound["ci95"], rel=1e-3)


def test_the_baselines_table_is_the_files_figures() -> None:
    """Read back from the page, independently of the generator: MAPPO's row of each baseline."""
    page = PAGE.read_text()
    section = page[page.index("## MAPPO baselines") : page.index("## MAPPO on task distribute")]
    for name in ("r10", "r18", "rv9"):
        record = json.loads((RESULTS / f"mappo_fast_{name}.json").read_text())
        mappo = record["closed_loop"]["mappo"]
        row = re.search(
            rf"^\| {name} \| [^|]+ \| mappo \| ([\d.]+) \| [^|]+ \| (\d+) \|", section, re.MULTILINE
        )
        figure = mappo.get("final_distance_median", 100 * mappo.get("final_wrong_fraction", 0))
        assert float(row.group(1)) == pytest.approx(figure, abs=0.051)
        assert int(row.group(2)) == mappo["unfinished_runs"]


def test_nested_records_become_rows_with_their_names(generator) -> None:
    """Records under names (task, then controller) are one row each, a name column per level."""
    record = {"episodes": 64, "results": {"spread": {"greedy": {"solved": 0.5}, "assign": {"solved": 1.0}},
                                           "hops": {"manual": {"solved": 0.25, "hops_at_start": 3}}}}  # fmt: skip
    lines = generator.benchmark(record)
    assert lines[0] == "Recorded with episodes = 64."
    assert "|  |   | solved | hops_at_start |" in lines
    assert "| spread | greedy | 0.5 |  |" in lines and "| hops | manual | 0.25 | 3 |" in lines


def test_a_beyond_report_is_set_beside_the_other_presets(generator) -> None:
    row = {"experiment": "c18", "figure": "final distance (cm)", "digits": 2, "scale": 1.0, "thesis": 1.0,
           "values": {"beyond": {"0": 0.5, "1": 0.7}, "thesis-fixed": {"0": 1.5, "1": 1.9}, "thesis": {}},
           "against_thesis": {"beyond": "better", "thesis-fixed": "", "thesis": ""},
           "difference": {"thesis-fixed": {"seeds": [0, 1], "verdict": "better",
                                           "difference": {"mean": -1.1, "low": -1.5, "high": -0.7}}}}  # fmt: skip
    lines = generator.side_by_side({"preset": "beyond", "side_by_side": [row]})
    assert (
        "| experiment | figure | thesis | `beyond` | `thesis-fixed` | `thesis` | `beyond` − `thesis-fixed` |"
        in lines
    )
    assert (
        "| c18 | final distance (cm) | 1.00 | 0.60 better | 1.70 | — | -1.10 [-1.50, -0.70], better |"
        in lines
    )
