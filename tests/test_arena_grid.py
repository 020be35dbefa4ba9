"""The 2-D grid of `thymio-swarm reproduce` (imitation/experiments: grid, arena_run, arena_report).

Real files, real processes and a real signal: the `quick` preset's 2-D sizes run the task "hops"
(its 40-step episodes make it the cheapest) through the CLI, its results are reused by a second call,
a run killed with SIGKILL resumes, and a bad name ends in one line with exit status 2.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as scipy_stats

from imitation import arena_evaluation, seeds
from imitation.cli import main
from imitation.experiments import arena_report, arena_run
from imitation.experiments.grid import (
    ARENA_EXPERIMENTS,
    ARENA_JOBS,
    ARENA_PARTS,
    PRESETS,
    ArenaSizes,
    doubled,
    split_job,
)
from imitation.experiments.run import resolve_names
from thymio_swarm_env import __version__
from thymio_swarm_env.tasks import get_task

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """`thymio-swarm ARGS` in a process of its own."""
    return subprocess.run([sys.executable, "-m", "imitation.cli", *args], check=False, capture_output=True, text=True,
                          env=ENV, timeout=timeout, cwd=REPO)  # fmt: skip


def _reproduce_argv(root: Path) -> list[str]:
    return ["reproduce", "hops", "--quick", "--jobs", "1", "--root", str(root)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """One run of the tiny preset's hops experiment, through the CLI."""
    root = tmp_path_factory.mktemp("grid2d") / "runs"
    done = _cli(*_reproduce_argv(root))
    assert done.returncode == 0, done.stderr
    return root


# ---------------------------------------------------------------------- the grid's definitions
def test_twice_n_doubles_the_robots_and_the_area():
    for name, exp in ARENA_EXPERIMENTS.items():
        base, twice = exp.layouts()["N"], exp.layouts()["2N"]
        assert base == get_task(name).default_layout
        assert twice.n_robots == 2 * base.n_robots
        assert math.isclose(twice.width * twice.height, 2 * base.width * base.height, rel_tol=1e-12)
        assert twice.start == base.start and twice.obstacles == base.obstacles
    # The chain is stretched along its length, its height kept.
    hops = ARENA_EXPERIMENTS["hops"].layouts()["2N"]
    assert (hops.width, hops.height) == (400.0, 80.0)
    spread = ARENA_EXPERIMENTS["spread"].layouts()["2N"]
    assert math.isclose(spread.width, 120 * math.sqrt(2)) and math.isclose(spread.height, spread.width)
    assert doubled(get_task("majority").default_layout).n_robots == 18


def test_names_expand_and_all_keeps_to_the_thesis_grid():
    assert resolve_names(["hops"]) == [f"hops/{p}" for p in ARENA_PARTS]
    assert resolve_names(["all-2d"]) == list(ARENA_JOBS)
    assert resolve_names(["hops/twin", "c1", "r10"]) == ["c1", "r10", "hops/twin"]
    assert not set(resolve_names(["all", "rl"])) & set(ARENA_JOBS)
    with pytest.raises(ValueError, match="unknown experiment 'sprad'.*spread.*all-2d"):
        resolve_names(["sprad"])


def test_sizes_refuse_bad_values_naming_them():
    with pytest.raises(ValueError, match="eval_runs must be an integer >= 1, got 0"):
        ArenaSizes(runs=10, eval_runs=0)
    with pytest.raises(ValueError, match="dagger_rounds must be an integer in 0 ... 99"):
        ArenaSizes(runs=10, eval_runs=2, dagger_rounds=100)
    for bad in ((("sprad", 2),), (("spread", 100),), (("spread", 2), ("spread", 3)), (("spread", True),), [("spread", 2)]):
        with pytest.raises(ValueError, match=r"dagger_rounds_for must be a tuple of \(2-D task of .*rounds 0 ... 99\)"):
            ArenaSizes(runs=10, eval_runs=2, dagger_rounds_for=bad)


def test_a_task_of_its_own_dagger_rounds_trains_and_records_them_alone():
    quick = PRESETS["quick"]
    own = replace(quick, arena=replace(quick.arena, dagger_rounds=0, dagger_rounds_for=(("spread", 3),)))
    assert own.arena.rounds("spread") == 3 and own.arena.rounds("hops") == 0
    spread = arena_run.identity("spread/communication", own, 0)
    assert spread["sizes"]["dagger_rounds"] == 3 and spread["dagger"]["rounds"] == 3
    assert arena_run.dagger_plan(own, "spread").rounds == 3
    # The other tasks' jobs are those of a preset without the pairs: their results are reused.
    none = replace(quick, arena=replace(quick.arena, dagger_rounds=0))
    assert arena_run.identity("hops/communication", own, 0) == arena_run.identity("hops/communication", none, 0)
    assert "dagger" not in arena_run.identity("hops/twin", own, 0)


def test_a_training_option_at_its_default_leaves_a_jobs_identity_as_it_was():
    # The agreement term and the averaging message came after the grid's results: at their defaults
    # they are left out of a job's identity, which lists the training configuration's fields as
    # they were, so those results are reused; the collective decision's networks (majority and
    # majority_moving), which train with the term, and their communication networks, which average
    # (the twins hear nothing to average), record them.
    fields = {"task", "communicate", "hidden", "encoder", "gated", "epochs", "batch_size", "lr", "bptt",
              "seed", "clip", "weighting", "init"}  # fmt: skip
    for job in ARENA_JOBS:
        exp, part = split_job(job)
        if part in ("communication", "twin"):
            config = arena_run.identity(job, PRESETS["fast"], 0)["train_config"]
            decision = exp.task in ("majority", "majority_moving")
            own = ({"agreement", "averaging"} if part == "communication" else {"agreement"}) if decision else set()
            assert set(config) == fields | own, job
    for task in ("majority", "majority_moving"):
        config = arena_run.identity(f"{task}/communication", PRESETS["fast"], 0)["train_config"]
        assert config["agreement"] == 10.0 and config["averaging"] is True


def test_the_2d_sizes_leave_the_thesis_grids_records_alone():
    # A row result records its preset; the 2-D sizes must not make earlier row results look foreign.
    for preset in PRESETS.values():
        assert "arena" not in preset.record()


# ---------------------------------------------------------------------- claims over seeds
def _fake_results(task: str, by_controller: dict[str, list[list[float]]]) -> dict[int, dict[str, dict]]:
    """by_seed results of a task's jobs holding the given episodes' headline scores per seed (both N alike)."""
    exp = ARENA_EXPERIMENTS[task]
    key = arena_evaluation.HEADLINE[task][0]
    out: dict[int, dict[str, dict]] = {}
    for controller, per_seed in by_controller.items():
        part = "controllers" if controller in ("expert", "hand-written", "silent") else controller
        for s, values in enumerate(per_seed):
            job = out.setdefault(s, {}).setdefault(f"{exp.name}/{part}", {"scores": {}})
            job["scores"][controller] = {setting: {key: list(values)} for setting in ("N", "2N")}
    return out


def test_intervals_and_claims_over_seeds_are_student_t_of_the_seed_means():
    comm = [[10.0, 10.4], [9.8, 10.0], [10.1, 10.3]]
    expert = [[10.0, 10.0], [9.6, 9.8], [9.9, 10.1]]
    twin = [[14.0, 15.0], [15.0, 15.2], [13.0, 14.0]]
    agg = arena_report.aggregate(_fake_results("spread", {"communication": comm, "expert": expert, "twin": twin}))
    f = agg["spread"]["figures"]["communication"]["N"]
    means = np.array([np.mean(v) for v in comm])
    half = scipy_stats.t.ppf(0.975, 2) * means.std(ddof=1) / math.sqrt(3)
    assert f["over"] == "seeds" and math.isclose(f["mean"], means.mean())
    assert math.isclose(f["high"] - f["mean"], half, rel_tol=1e-9)
    claims = {(c["against"], c["setting"]): c for c in agg["spread"]["claims"]}
    # Coverage: lower is better; the twin covers far worse, and the network is within 10 % of the expert.
    assert claims[("twin", "N")]["verdict"] == "better"
    within = claims[("expert", "N")]
    diff = means - 1.1 * np.array([np.mean(v) for v in expert])
    assert within["claim"] == "within 10 % of the expert" and within["holds"]
    assert math.isclose(within["difference"]["mean"], diff.mean())
    assert not any(c["against"] == "mappo" for c in agg["spread"]["claims"])


def test_the_cost_is_the_jobs_cpu_time_packed_longest_first_on_two_cores():
    # MAPPO, the communication network, the twin, the controllers, each to the core that frees first
    # (the first on a tie): 300 | 200, then 300 | 300, then 400 | 300: 400 s, 6.67 min.
    by_seed = {0: {"hops/mappo": {"cpu_seconds": 300.0}, "hops/communication": {"cpu_seconds": 200.0},
                   "hops/twin": {"cpu_seconds": 100.0}, "hops/controllers": {"cpu_seconds": 100.0}},
               1: {"hops/controllers": {"seconds": 5.0}}}  # fmt: skip
    cost = arena_report.cost(by_seed)
    assert cost == {"jobs": 4, "cpu_seconds": 700.0, "longest_cpu_seconds": 300.0, "two_cores_minutes": 400.0 / 60}
    assert arena_report.cost({0: {}}) is None


def test_one_seed_gives_intervals_over_its_episodes_paired_by_episode():
    comm, gossip = [1.0, 1.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0]
    agg = arena_report.aggregate(_fake_results("majority", {"communication": [comm], "hand-written": [gossip]}))
    f = agg["majority"]["figures"]["communication"]["N"]
    t = scipy_stats.t.ppf(0.975, 3) * np.std(comm, ddof=1) / 2
    assert f["over"] == "episodes" and f["mean"] == 0.75 and math.isclose(f["high"], 0.75 + t)
    claim = next(c for c in agg["majority"]["claims"] if c["against"] == "hand-written" and c["setting"] == "2N")
    assert claim["over"] == "episodes" and math.isclose(claim["difference"]["mean"], 0.25)
    lines = arena_report.targets(agg)
    assert lines and "75.0" in lines[0] and "not met" in lines[0]


# ---------------------------------------------------------------------- end to end
def test_tiny_preset_writes_results_plots_and_report(tiny):
    report = (tiny / "report.md").read_text()
    assert "## The 2-D grid" in report and "| expert |" in report and "| communication |" in report
    sizes = PRESETS["quick"].arena
    for job in (f"hops/{p}" for p in ARENA_PARTS):
        r = json.loads((tiny / "experiments" / job / "results.json").read_text())
        assert (r["seed"], r["package_version"], r["preset"]) == (0, __version__, "quick")
        assert r["sizes"]["eval_runs"] == sizes.eval_runs and r["evaluation_seed"] == seeds.evaluation(0)
        assert (tiny / "experiments" / job / "recording.npz").is_file()
    # Every score is arena_evaluation's on the seed plan's evaluation rows.
    own = arena_evaluation.evaluate("hops", arena_evaluation.controller("relay"), runs=sizes.eval_runs,
                                    seed=seeds.evaluation(0), layout=ARENA_EXPERIMENTS["hops"].layouts()["2N"])  # fmt: skip
    r = json.loads((tiny / "experiments" / "hops" / "controllers" / "results.json").read_text())
    assert r["scores"]["hand-written"]["2N"]["final_reward"] == own.scores["final_reward"].tolist()
    # The expert reads the true hop counts: every robot right at the end; a silent robot knows only
    # whether it is the source, so it cannot be right everywhere.
    assert r["headline"]["expert"]["N"] == 1.0 and r["headline"]["silent"]["N"] < 1.0
    # The networks train by behavioural cloning and the tiny preset's DAgger round, the best round kept.
    net = json.loads((tiny / "experiments" / "hops" / "communication" / "results.json").read_text())
    assert net["train"]["dagger"]["rounds"] == sizes.dagger_rounds == 1
    assert net["train"]["dagger"]["selected_round"] in (0, 1) and net["train_config"]["communicate"] is True
    twin = json.loads((tiny / "experiments" / "hops" / "twin" / "results.json").read_text())
    assert twin["train_config"]["communicate"] is False and twin["train"]["dataset"] == net["train"]["dataset"]
    summary = json.loads((tiny / "experiments" / "hops" / "results.json").read_text())
    assert summary["package_version"] == __version__ and summary["seeds"] == [0]
    for png in summary["plots"]:
        assert (tiny / "experiments" / "hops" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (tiny / "experiments" / "hops" / png).with_suffix(".csv").is_file()
    assert {"success_against_n.png", "trajectories_N.png", "trajectories_2N.png", "messages_N.png"} <= set(summary["plots"])


def test_a_second_call_reuses_every_job(tiny):
    before = {job: (tiny / "experiments" / job / "results.json").stat().st_mtime_ns for job in resolve_names(["hops"])}
    assert main(_reproduce_argv(tiny)) == 0
    assert "ran 0 of them" in (tiny / "report.md").read_text()
    assert before == {job: (tiny / "experiments" / job / "results.json").stat().st_mtime_ns for job in before}


def test_a_run_killed_with_sigkill_resumes(tmp_path):
    root = tmp_path / "runs"
    first = root / "experiments" / "hops" / "controllers" / "results.json"
    child = subprocess.Popen([sys.executable, "-m", "imitation.cli", *_reproduce_argv(root)], env=ENV, cwd=REPO,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not first.is_file() and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert child.poll() is None and first.is_file(), "reproduce ended, or never finished its first job"
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(10) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
    kept = first.stat().st_mtime_ns
    assert not (root / "report.md").exists()
    assert main(_reproduce_argv(root)) == 0
    assert first.stat().st_mtime_ns == kept
    report = (root / "report.md").read_text()
    ran = int(report.split("This command ran ")[1].split(" ")[0])
    assert 1 <= ran <= len(ARENA_PARTS) - 1
    assert all((root / "experiments" / job / "results.json").is_file() for job in resolve_names(["hops"]))


def test_a_bad_experiment_name_is_one_line_and_status_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["reproduce", "hops", "sprad", "--quick", "--root", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.count("\n") == 1 and "unknown experiment 'sprad'" in err and "all-2d" in err
    assert not (tmp_path / "runs").exists()


def test_a_job_of_other_sizes_trains_afresh_in_the_same_folder(tmp_path):
    # The networks resume from their checkpoints; one left by other sizes is another's training.
    from dataclasses import replace

    from imitation.experiments.run import reproduce

    quick = PRESETS["quick"]
    longer = replace(quick, arena=replace(quick.arena, epochs=2))
    reproduce(["hops/twin"], quick, tmp_path, progress=False)
    reproduce(["hops/twin"], longer, tmp_path, progress=False)
    r = json.loads((tmp_path / "experiments" / "hops" / "twin" / "results.json").read_text())
    assert r["train_config"]["epochs"] == 2 and len(r["train"]["history"]) == 2
