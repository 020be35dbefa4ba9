"""Reproductions over several seeds: Student-t intervals, paired claims, the multi-seed layout and its resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats as scipy_stats

from imitation.cli import main
from imitation.experiments.grid import PRESETS, Preset
from imitation.experiments.report import write_seeds_report
from imitation.experiments.stats import beats, paired_difference, t_interval
from imitation.seeds import EVALUATION
from imitation.training import QUICK
from thymio_swarm_env import __version__

#: t(0.975) for 2 and 3 degrees of freedom, from a printed table of Student's t.
T_975 = {2: 4.302653, 3: 3.182446}


def test_t_interval_of_a_hand_computed_sample():
    # 1, 2, 3, 4: mean 2.5, s² = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3, standard error √(5/3) / 2.
    i = t_interval([1.0, 2.0, 3.0, 4.0])
    half = T_975[3] * math.sqrt(5 / 3) / 2
    assert i.mean == 2.5 and i.n == 4
    assert i.low == pytest.approx(2.5 - half, abs=1e-5) and i.high == pytest.approx(2.5 + half, abs=1e-5)
    low, high = scipy_stats.t.interval(0.95, 3, loc=2.5, scale=math.sqrt(5 / 3) / 2)
    assert (i.low, i.high) == pytest.approx((low, high), rel=1e-12)
    one = t_interval([3.0])
    assert one.mean == 3.0 and math.isnan(one.low) and not one.excludes(0.0)


@pytest.mark.parametrize("n", [3, 10])
def test_t_interval_covers_the_mean_of_normal_draws_95_percent_of_the_time(n):
    rng = np.random.default_rng(12)
    mu, sigma, repeats = 5.0, 2.0, 4000
    draws = rng.normal(mu, sigma, (repeats, n))
    covered = np.mean([not t_interval(x).excludes(mu) for x in draws])
    # Binomial standard error of the coverage over 4000 repeats: 0.0034.
    assert abs(covered - 0.95) < 0.012
    if n == 3:
        # The normal quantile 1.96 in place of t(2) = 4.30 covers only about 81 %: the t matters.
        z_covered = np.mean(np.abs(draws.mean(1) - mu) <= 1.96 * draws.std(1, ddof=1) / math.sqrt(n))
        assert z_covered < 0.85


def test_paired_difference_sees_what_the_separate_intervals_hide():
    # The seeds differ a lot (0, 10, 20) but b is 0.5 - 0.7 above a in every seed.
    a = [0.0, 10.0, 20.0]
    b = [0.5, 10.6, 20.7]
    ia, ib = t_interval(a), t_interval(b)
    assert ia.high > ib.low  # the separate intervals overlap...
    d = paired_difference(a, b)
    # ...the paired one (differences 0.5, 0.6, 0.7: mean 0.6, s 0.1) excludes 0.
    assert d.mean == pytest.approx(0.6)
    assert d.half_width == pytest.approx(T_975[2] * 0.1 / math.sqrt(3), abs=1e-5)
    assert beats(a, b, higher_is_better=True).verdict == "better"
    assert beats(a, b, higher_is_better=False).verdict == "worse"
    assert beats(a, [1.0, 9.0, 20.5], higher_is_better=True).verdict == "within CI"
    assert beats([1.0], [2.0], higher_is_better=True).verdict == "one seed"
    with pytest.raises(ValueError, match="same number"):
        paired_difference([1.0, 2.0], [1.0])


def _distribute(name: str, model: str, r2: float, final: float, scaling: list[float] | None = None) -> dict:
    cl = {model: {"final_distance_median": final, "steps_to_1cm": 5},
          "omniscient": {"final_distance_median": 0.0, "steps_to_1cm": 2},
          "manual": {"final_distance_median": 0.1, "steps_to_1cm": 3}}  # fmt: skip
    r = {"experiment": name, "description": name, "task": "distribute", "thesis_r2": r2, "plain_r2": r2,
         "closed_loop": cl}  # fmt: skip
    if scaling is not None:
        r["scaling"] = {"n": [5, 10], model: scaling, "manual": [0.1, 0.2], "metric": "final median distance (cm)"}
    return r


def test_report_gives_intervals_scaling_points_and_pair_claims(tmp_path):
    # d1 / c1: communication better on both in every seed; d18 / c18: better "R²", distance within the CI.
    by_seed = {
        s: {
            "d1": _distribute("d1", "distributed", 0.50 + 0.01 * s, 1.0 + 0.1 * s),
            "c1": _distribute("c1", "communication", 0.70 + 0.02 * s, 0.2 + 0.1 * s),
            "d18": _distribute("d18", "distributed", 0.20, 3.0, [2.0, 4.0]),
            "c18": _distribute("c18", "communication", 0.30 + 0.01 * s, (2.0, 4.0, 3.1)[s], [1.0 + s, 3.0]),
        }
        for s in (0, 1, 2)
    }
    preset = Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 10), scaling_runs=2)
    text = write_seeds_report(by_seed, tmp_path, preset, 1.0, 12).read_text()
    record = json.loads((tmp_path / "report.json").read_text())
    c1 = record["experiments"]["c1"]["metrics"]["thesis_r2"]
    assert c1["values"] == [0.70, 0.72, 0.74] and c1["interval"]["mean"] == pytest.approx(0.72)
    assert c1["interval"]["high"] - 0.72 == pytest.approx(T_975[2] * 0.02 / math.sqrt(3), abs=1e-6)
    assert '| c1 | c1 | 3 | 0.72 ± 0.05 |' in text
    # Scaling of c18 at N = 5: 1, 2, 3 over the seeds -> 2.00 ± 4.30 · 1 / √3 = 2.48.
    point = record["experiments"]["c18"]["scaling"]["communication"][0]
    assert point["values"] == [1.0, 2.0, 3.0] and "| communication | 2.00 ± 2.48 | 3.00 ± 0.00 |" in text
    pairs = record["pairs"]
    assert pairs["d1/c1"]["holds"] and pairs["d1/c1"]["final_distance"]["verdict"] == "better"
    assert pairs["d18/c18"]["thesis_r2"]["verdict"] == "better"
    assert pairs["d18/c18"]["final_distance"]["verdict"] == "within CI" and not pairs["d18/c18"]["holds"]
    assert "in 1 / 2 pairs" in text


def test_report_warns_when_its_seeds_come_from_different_platforms(tmp_path):
    one = {"processor": "CPU A", "torch_cpu_capability": "AVX2", "torch": "2.13.0", "numpy": "2.4.6"}
    other = {**one, "processor": "CPU B", "torch_cpu_capability": "AVX512"}
    by_seed = {s: {"c1": {**_distribute("c1", "communication", 0.7, 0.2), "platform": p}}
               for s, p in ((0, one), (1, one), (2, other))}  # fmt: skip
    preset = Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 10), scaling_runs=2)
    text = write_seeds_report(by_seed, tmp_path, preset, 1.0, 3).read_text()
    assert json.loads((tmp_path / "report.json").read_text())["platforms"] == [one, other]
    assert "CPU A (PyTorch CPU capability AVX2)" in text and "CPU B (PyTorch CPU capability AVX512)" in text
    assert "more than one platform" in text
    same = {s: {"c1": {**_distribute("c1", "communication", 0.7, 0.2), "platform": one}} for s in (0, 1)}
    assert "more than one platform" not in write_seeds_report(same, tmp_path, preset, 1.0, 2).read_text()


def _files(folder) -> dict:
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()}


def test_multi_seed_run_resumes_without_recomputing_finished_seeds(tmp_path, monkeypatch, capsys):
    # The smallest configuration of an experiment, through the command line.
    monkeypatch.setitem(PRESETS, "tiny", Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5,),
                                                scaling_runs=2))  # fmt: skip
    root = tmp_path / "runs"
    base = ["reproduce", "v1", "--preset", "tiny", "--root", str(root)]
    assert main([*base, "--seeds", "0", "--jobs", "1"]) == 0
    seed0 = _files(root / "seed-0")
    assert any(p.name == "model.pt" for p in seed0) and not (root / "experiments").exists()
    # Seed 0 done (as after an interrupted run): the two-seed command runs seed 1 only, in the pool.
    assert main([*base, "--seeds", "0-1", "--jobs", "2"]) == 0
    assert _files(root / "seed-0") == seed0
    results = [json.loads((root / f"seed-{s}/experiments/v1/results.json").read_text()) for s in (0, 1)]
    assert results[1]["seed"] == 1 and results[1]["evaluation_seed"] == 1 + EVALUATION
    assert results[1]["package_version"] == __version__ and results[1]["preset_config"]["runs"] == 12
    assert "seed1" in results[1]["dataset"] and results[0]["dataset"] != results[1]["dataset"]
    # Where it was made: this processor and these libraries, as the system and PyTorch report them.
    made = results[1]["platform"]
    assert made["torch"] == torch.__version__ and made["numpy"] == np.__version__
    assert made["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        assert f"model name\t: {made['processor']}" in cpuinfo.read_text()
    record = json.loads((root / "report.json").read_text())
    assert record["platforms"] == [made] and f"Made on {made['processor']}" in (root / "report.md").read_text()
    auc = record["experiments"]["v1"]["metrics"]["auc"]
    assert record["seeds"] == [0, 1] and auc["values"] == [r["auc"] for r in results]
    assert auc["interval"]["n"] == 2 and auc["interval"]["mean"] == pytest.approx(np.mean(auc["values"]))
    assert "seeds 0, 1" in (root / "report.md").read_text() and record["ran"] == 1
    # Everything finished: the same command recomputes nothing.
    both = _files(root / "seed-0") | _files(root / "seed-1")
    assert main([*base, "--seeds", "0", "1", "--jobs", "2"]) == 0
    assert _files(root / "seed-0") | _files(root / "seed-1") == both
    assert json.loads((root / "report.json").read_text())["ran"] == 0


@pytest.mark.parametrize(
    ("seeds", "message"),
    [(["2-1"], "ranges LO-HI with LO <= HI"), (["x"], "--seeds takes integers"), (["10000"], "0 ... 9999")],
)
def test_bad_seeds_name_the_option(seeds, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "v1", "--quick", "--root", str(tmp_path / "r"), "--seeds", *seeds])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_beyond_report_sets_thesis_fixed_beside_it_with_paired_verdicts(tmp_path):
    # c18 over seeds 0 - 2: `beyond` ends 0.5 - 0.6 cm closer than `thesis-fixed` in every seed (the
    # same rows), so the paired difference is "better" although both spread over seeds; their "R²"
    # differences change sign, "within CI".
    def c18(preset: str, s: int, r2: float, final: float) -> dict:
        r = {**_distribute("c18", "communication", r2, final), "preset": preset, "seed": s}
        # The scaling study's N = 50 point; only `beyond` reads it after more steps as well.
        r["scaling"] = {"n": [5, 50], "communication": [0.5, 10.0 + s], "manual": [0.1, 9.0], "metric": "cm"}
        if preset == "beyond":
            r["scaling"]["at_steps"] = {str(k): {"communication": [0.5, 10.0 + s], "manual": [0.1, 9.0]}
                                        for k in (40, 100, 200)}  # fmt: skip
        return r

    def v3(s: int, auc: float) -> dict:
        cl = {"colour": {"final_wrong_fraction": 0.01, "steps_to_99pct_right": 3},
              "manual": {"final_wrong_fraction": 0.5, "steps_to_99pct_right": None}}  # fmt: skip
        return {"experiment": "v3", "description": "v3", "task": "colour", "auc": auc, "accuracy": 0.99,
                "closed_loop": cl, "preset": "beyond", "seed": s}  # fmt: skip

    beyond = {s: {"c18": c18("beyond", s, (0.40, 0.42, 0.41)[s], (1.0, 1.2, 1.1)[s]),
                  "v3": v3(s, (0.9996, 0.9997, 0.9998)[s])} for s in (0, 1, 2)}  # fmt: skip
    for s, (r2, final) in enumerate([(0.41, 1.5), (0.40, 1.8), (0.43, 1.6)]):
        folder = tmp_path / "thesis-fixed" / f"seed-{s}" / "experiments" / "c18"
        folder.mkdir(parents=True)
        (folder / "results.json").write_text(json.dumps(c18("thesis-fixed", s, r2, final)))
    root = tmp_path / "beyond"
    root.mkdir()
    text = write_seeds_report(beyond, root, PRESETS["beyond"], 1.0, 3).read_text()
    rows = {row["figure"]: row for row in json.loads((root / "report.json").read_text())["side_by_side"]}
    distance = rows["final distance (cm)"]
    assert distance["values"]["thesis-fixed"] == {"0": 1.5, "1": 1.8, "2": 1.6}
    # Differences -0.5, -0.6, -0.5: mean -0.533, s 0.0577, half-width 4.30 · 0.0577 / √3 = 0.143.
    diff = distance["difference"]["thesis-fixed"]
    assert diff["verdict"] == "better" and diff["difference"]["mean"] == pytest.approx(-0.5333, abs=1e-4)
    assert diff["difference"]["high"] == pytest.approx(-0.5333 + 0.1434, abs=1e-3)
    assert rows['"R²"']["difference"]["thesis-fixed"]["verdict"] == "within CI"
    # Against the thesis's c18 (R² 0.30, about 1 cm): `beyond`'s R² 0.41 ± 0.025 is better, its
    # 1.10 ± 0.25 cm holds 1 cm; `thesis-fixed`'s 1.63 ± 0.38 cm is worse.
    assert distance["against_thesis"] == {"beyond": "within CI", "thesis-fixed": "worse", "thesis": ""}
    assert rows['"R²"']["against_thesis"]["beyond"] == "better"
    assert ("| c18 | final distance (cm) | 1.10 ± 0.25 (3 seeds) | 1.63 ± 0.38 (3 seeds); worse | — | 1.00 | "
            "-0.53 [-0.68, -0.39] (better) | — |") in text
    assert "| d / c | communication beats its twin" in text
    # Every preset has the scaling study's own N = 50 figure (10, 11, 12: the same in both presets).
    n50 = rows["N = 50 after 40 steps (cm)"]
    assert n50["values"]["thesis-fixed"] == {"0": 10.0, "1": 11.0, "2": 12.0} == n50["values"]["beyond"]
    assert "thesis-fixed" not in rows["N = 50 after 100 steps (cm)"]["difference"]
    # The thesis's AUC of v3 is "1.0", rounded: 0.9997 ± 0.0002 shown as 1.000 holds it.
    assert rows["AUC"]["against_thesis"]["beyond"] == "within CI"
