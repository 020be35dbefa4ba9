"""The MAPPO baselines beside the grid (imitation.experiments.rl_baseline, on imitation.mappo): real torchrl
training with tiny budgets, evaluated on the grid's closed-loop rows, resumed, reported, and refused on bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from imitation.cli import main
from imitation.evaluation import closed_loop, closed_loop_summary, make_controller
from imitation.experiments.grid import EXPERIMENTS, PRESETS, Preset
from imitation.experiments.rl_baseline import RL_EXPERIMENTS, run_rl_experiment
from imitation.experiments.run import finished
from imitation.mappo import GROUP, Budget, PPOConfig, load_mappo, make_mappo, mappo_controller
from imitation.rollouts import make_env, robot_view
from imitation.seeds import evaluation as evaluation_seed
from imitation.seeds import rl_training, rl_validation
from imitation.training import QUICK
from thymio_swarm_env import __version__
from thymio_swarm_env.tasks.rows import RowSpec

#: One iteration of 16 rows x 40 steps, validated on 10 rows.
SMALL = Budget(iterations=1, num_envs=16, frames_per_batch=640, minibatch_size=320, validation_runs=10)
TINY = Preset("tiny", runs=12, training=QUICK, eval_runs=20, scaling_ns=(5,), scaling_runs=2, rl=SMALL)


@pytest.fixture
def tiny(monkeypatch: pytest.MonkeyPatch) -> Preset:
    """The preset "tiny" (grid and command line), whose baselines train for one small iteration."""
    monkeypatch.setitem(PRESETS, "tiny", TINY)
    return TINY


def _with_budget(monkeypatch: pytest.MonkeyPatch, **budget: int) -> Preset:
    """The preset "tiny" with another RL budget."""
    preset = dataclasses.replace(TINY, rl=dataclasses.replace(SMALL, **budget))
    monkeypatch.setitem(PRESETS, "tiny", preset)
    return preset


def _files(folder) -> dict:
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_baselines_sit_on_their_grid_neighbours_rows():
    assert {n: (e.task, e.rows) for n, e in RL_EXPERIMENTS.items()} == {
        "r10": ("distribute", RowSpec(5, 8.0)),
        "r18": ("distribute", RowSpec((5, 10), (5, 24))),
        "rv9": ("colour", RowSpec((5, 10), (5, 24))),
    }
    for exp in RL_EXPERIMENTS.values():
        assert all(EXPERIMENTS[n].rows == exp.rows and EXPERIMENTS[n].task == exp.task for n in exp.beside)


def test_untrained_policy_is_no_better_than_standing_still_and_the_expert_reaches_the_goal(tiny, monkeypatch, tmp_path):
    r = run_rl_experiment("r10", _with_budget(monkeypatch, iterations=0), tmp_path, seed=0, progress=False)
    cl = r["closed_loop"]
    # Step 0 is the same rows for every controller: the distance of robots that do not move.
    still = cl["omniscient"]["honest"]["p50"][0]
    assert cl["mappo"]["honest"]["p50"][0] == cl["manual"]["honest"]["p50"][0] == still
    assert 1.0 < still < 6.0  # N = 5 at gap 8: the inner robots start a few cm from their goals
    assert cl["mappo"]["final_distance_median"] > 0.8 * still and cl["mappo"]["steps_to_1cm"] is None
    assert cl["omniscient"]["final_distance_median"] < 0.01 and cl["omniscient"]["unfinished_runs"] == 0
    assert r["curve"] == [] and r["frames"] == 0 and r["best_validation"] is None
    # The saved policy is the one that was evaluated.
    mappo, config = load_mappo(tmp_path / "experiments" / "r10" / "policy.pt")
    td = closed_loop(mappo_controller(mappo, config), "distribute", RowSpec(5, 8.0), 20, evaluation_seed(0))
    assert json.dumps(closed_loop_summary("mappo", td, "distribute")) == json.dumps(cl["mappo"])


def test_training_writes_policy_and_results_evaluated_on_the_grids_rows(tiny, tmp_path):
    r = run_rl_experiment("r18", tiny, tmp_path, seed=3, progress=False)
    out = tmp_path / "experiments" / "r18"
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(r))
    assert (r["seed"], r["training_seed"], r["validation_seed"], r["evaluation_seed"]) == (3, rl_training(3), rl_validation(3), 10_003)
    assert r["results_format"] == 2
    assert r["package_version"] == __version__ and r["ppo"]["iterations"] == 1 and r["frames"] == 640
    assert r["preset"] == "tiny" and r["eval_runs"] == 20 and r["beside"] == ["c18", "d18"]
    assert len(r["curve"]) == 1 and r["best_validation"] == r["curve"][0]["validation"] > 0
    assert (out / "distance.png").stat().st_size > 10_000
    saved = torch.load(out / "policy.pt", weights_only=True)
    assert saved["seed"] == 3 and saved["n_agents"] == 8 and saved["ppo"] == r["ppo"]
    # The experts' figures are those of the grid's experiment for the same seed: run_experiment evaluates
    # them with these calls, on preset.eval_runs rows of evaluation_seed(seed).
    rows = EXPERIMENTS["c18"].rows
    for name in ("omniscient", "manual"):
        td = closed_loop(make_controller(name, "distribute"), "distribute", rows, 20, evaluation_seed(3))
        assert json.dumps(r["closed_loop"][name]) == json.dumps(closed_loop_summary(name, td, "distribute"))
    other = closed_loop(make_controller("omniscient", "distribute"), "distribute", rows, 20, evaluation_seed(4))
    assert closed_loop_summary("omniscient", other, "distribute")["honest"] != r["closed_loop"]["omniscient"]["honest"]


@pytest.mark.parametrize(("task", "rows"), [("distribute", RowSpec((5, 10), (5, 24))), ("colour", RowSpec((5, 10), 8.0))])
def test_the_deployed_policy_reads_what_training_sees(task, rows):
    # The closed loop rebuilds each agent's observation from the per-robot record: it must be the
    # env's flat observation, so the controller acts as the policy that was trained.
    torch.manual_seed(0)
    config = PPOConfig.for_task(task, 1)
    env = make_env(task, rows, 16, 5, flat_observation=True)
    td = env.reset()
    mappo = make_mappo(config, env.observation_spec[GROUP, "observation"].shape[-2])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        action = mappo.policy(td.clone())[GROUP, "action"]
    view = mappo_controller(mappo, config).policy(robot_view(td))
    agents = robot_view(td)["inner"][:, 1:-1]
    first = view["speed" if task == "distribute" else "colour"][:, 1:-1]
    assert torch.equal(first[agents].float(), action[..., 0][agents])
    assert torch.equal(view["message"][:, 1:-1][agents].float(), action[..., 1][agents])
    assert not first[~agents].any() if task == "distribute" else (first[~agents] == -1).all()


def test_reproduce_reports_imitation_against_rl_over_seeds_and_resumes(tiny, monkeypatch, tmp_path):
    root = tmp_path / "runs"
    base = ["reproduce", "v9", "rv9", "--preset", "tiny", "--root", str(root), "--jobs", "1"]
    assert main([*base, "--seeds", "0", "1"]) == 0
    for s in (0, 1):
        v9, rv9 = (json.loads((root / f"seed-{s}/experiments/{n}/results.json").read_text()) for n in ("v9", "rv9"))
        # The same rows: the experts do exactly the same beside the imitation network and beside MAPPO.
        assert rv9["closed_loop"]["omniscient"] == v9["closed_loop"]["omniscient"]
        assert rv9["closed_loop"]["manual"] == v9["closed_loop"]["manual"]
        assert rv9["closed_loop"]["omniscient"]["final_wrong_fraction"] == 0.0  # it shows the goal colour
        assert (root / f"seed-{s}/experiments/rv9/wrong_colours.png").is_file()
    record = json.loads((root / "report.json").read_text())
    rows = {r["controller"]: r for r in record["imitation_vs_rl"]}
    assert set(rows) == {"omniscient", "manual", "colour", "mappo"} and rows["colour"]["from"] == "v9"
    assert rows["mappo"]["seeds"] == [0, 1] and record["ran"] == 4
    wrong = rows["mappo"]["values"]["final_wrong_fraction"]
    text = (root / "report.md").read_text()
    assert "## Imitation against reinforcement learning" in text
    assert f"| mappo | rv9 | 2 | {100 * np.mean(wrong):.1f} ± " in text
    assert "| omniscient | rv9 | 2 | 0.0 ± 0.0 |" in text
    # Everything finished: nothing is recomputed.
    before = _files(root)
    assert main([*base, "--seeds", "0", "1"]) == 0
    after = _files(root)
    assert {p: v for p, v in after.items() if "report" not in p.name} == {p: v for p, v in before.items() if "report" not in p.name}
    assert json.loads((root / "report.json").read_text())["ran"] == 0
    # A corrupt result is run again; the imitation experiment beside it is not.
    (root / "seed-0/experiments/rv9/results.json").write_text("{")
    assert main([*base, "--seeds", "0", "1"]) == 0
    assert json.loads((root / "report.json").read_text())["ran"] == 1


def test_a_single_seed_report_has_the_table_and_another_budget_runs_again(tiny, monkeypatch, tmp_path):
    argv = ["reproduce", "r10", "--preset", "tiny", "--root", str(tmp_path)]
    assert main(argv) == 0
    section = (tmp_path / "report.md").read_text().split("## Imitation against reinforcement learning")[1]
    table = [line for line in section.splitlines() if line.startswith("| distribute")]
    assert [line.split(" | ")[1:3] for line in table] == [["omniscient", "r10"], ["manual", "r10"], ["mappo", "r10"]]
    assert all(line.split(" | ")[3] == "1" and "±" not in line for line in table)
    policy = tmp_path / "experiments/r10/policy.pt"
    saved = policy.read_bytes()
    assert main(argv) == 0 and policy.read_bytes() == saved
    _with_budget(monkeypatch, iterations=2)
    assert main(argv) == 0
    assert json.loads((tmp_path / "experiments/r10/results.json").read_text())["ppo"]["iterations"] == 2


def test_a_baseline_of_the_old_results_format_trains_again_and_says_why(tiny, tmp_path, capsys):
    run_rl_experiment("r10", tiny, tmp_path, seed=0, progress=False)
    assert finished("r10", tiny, tmp_path, 0) is not None
    path = tmp_path / "experiments/r10/results.json"
    old = json.loads(path.read_text())
    # Format 1 trained on the demonstrations' seed and validated on seed + 20,000, DAgger's rows.
    del old["results_format"]
    path.write_text(json.dumps({**old, "training_seed": 0, "validation_seed": 20_000}))
    capsys.readouterr()
    assert finished("r10", tiny, tmp_path, 0) is None
    err = capsys.readouterr().err
    assert "is of results format 1" in err and "r10 runs again" in err and len(err.strip().splitlines()) == 1


def test_bad_input_is_refused(tiny, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "r11", "--preset", "tiny", "--root", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and len(err.strip().splitlines()) == 1
    assert "unknown experiment 'r11'" in err and "r10, r18, rv9" in err
    with pytest.raises(ValueError, match="iterations must be an integer >= 0"):
        PPOConfig.for_task("distribute", -1)
    with pytest.raises(ValueError, match="frames_per_batch must be a multiple of num_envs"):
        PPOConfig.for_task("distribute", 1, frames_per_batch=100)
    with pytest.raises(ValueError, match="task must be 'distribute' or 'colour'"):
        PPOConfig.for_task("flock", 1)
    with pytest.raises(ValueError, match="unknown MAPPO baseline 'd10'"):
        run_rl_experiment("d10", tiny, tmp_path)
    with pytest.raises(ValueError, match="seed must be an integer in 0 ... 9999"):
        run_rl_experiment("r10", tiny, tmp_path, seed=10_000)
    assert not any(tmp_path.iterdir())
