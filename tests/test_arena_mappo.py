"""MAPPO on the 2-D tasks (imitation.mappo, imitation.experiments.arena_mappo): real torchrl training
with tiny budgets on every 2-D task, the saved policy reloaded and scored by arena_evaluation, the
deployed policy acting as in training at any N, seeds, resume, locks, and bad input refused."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import TanhNormal

from imitation import seeds
from imitation.arena_evaluation import HEADLINE, evaluate, headline
from imitation.arena_evaluation import make_env as evaluation_env
from imitation.experiments.arena_mappo import run_arena_mappo
from imitation.files import FolderLocked, take_lock
from imitation.mappo import (
    ARENA_TASKS,
    GROUP,
    Budget,
    PPOConfig,
    _ArenaFeatures,
    _WheelsAndChoice,
    load_mappo,
    load_mappo_policy,
    make_mappo,
    make_training_env,
    mappo_controller,
    mappo_policy,
    save_mappo,
    train_mappo,
)
from thymio_swarm_env import __version__
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.layouts import ArenaSpec
from thymio_swarm_env.tasks.rows import RowSpec

#: One iteration of 8 arenas x 20 steps, validated once on 4 arenas.
TINY = Budget(iterations=1, num_envs=8, frames_per_batch=160, minibatch_size=80, validation_runs=4)
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread, as the reproduction's workers run: the networks are tiny."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _doubled(task: str) -> ArenaSpec:
    """The task's default layout with twice the robots in twice the area (the 2-D grid's 2N)."""
    lay = get_task(task).default_layout
    return dataclasses.replace(lay, n_robots=2 * lay.n_robots, width=lay.width * math.sqrt(2), height=lay.height * math.sqrt(2))


def _weights(path: Path) -> dict:
    return torch.load(path, weights_only=True)["state_dict"]


def _learning(r: dict) -> list:
    """A run's learning curve without its timings."""
    return [(p["train_reward"], p.get("validation")) for p in r["curve"]]


@pytest.mark.parametrize("task", ARENA_TASKS)
def test_a_tiny_budget_trains_saves_and_scores_on_the_evaluation_arenas(task, tmp_path):
    out = tmp_path / task
    r = run_arena_mappo(task, TINY, 2, out, eval_runs=3, eval_layouts={"N": None, "2N": _doubled(task)})
    assert json.loads((out / "results.json").read_text()) == r
    assert (r["task"], r["seed"], r["package_version"], r["frames"], r["n_agents"]) == (task, 2, __version__, 160, get_task(task).default_layout.n_robots)
    assert (r["training_seed"], r["validation_seed"], r["evaluation_seed"]) == (seeds.rl_training(2), seeds.rl_validation(2), seeds.evaluation(2))
    assert r["ppo"] == dataclasses.asdict(TINY.config(task)) and r["headline"] == HEADLINE[task][0]
    assert len(r["curve"]) == 1 and r["best_validation"] == r["curve"][0]["validation"]
    # The saved policy is the one scored: reloaded, it gives the same scores on the same arenas, at N and at 2N.
    policy = load_mappo_policy(out / "policy.pt")
    for label, layout in (("N", None), ("2N", _doubled(task))):
        episodes = evaluate(task, policy, runs=3, seed=seeds.evaluation(2), layout=layout)
        assert headline(task, episodes) == r["evaluation"][label]["headline"]
        assert {k: v.tolist() for k, v in episodes.scores.items()} == r["evaluation"][label]["scores"]
    # Validation chose on the validation arenas: its score is theirs, not the evaluation's.
    validation = evaluate(task, policy, runs=4, seed=seeds.rl_validation(2))
    assert headline(task, validation) == r["best_validation"]


def test_the_deployed_policy_acts_as_in_training_and_reloads(tmp_path):
    # majority_moving has all four action fields: wheels, colour and message.
    task = "majority_moving"
    torch.manual_seed(0)
    config = PPOConfig.for_task(task, 1)
    layout = get_task(task).default_layout
    flat = make_training_env(dataclasses.replace(config, num_envs=6), layout, 11)
    mappo = make_mappo(config, flat.n_agents)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        trained = mappo.policy(flat.reset())[GROUP, "action"]
    # The evaluation env of the same arenas gives Dict observations and takes Dict actions.
    env = evaluation_env(task, layout, 6, 11)
    td = mappo_policy(mappo, config)(env)(env.reset())
    deployed = torch.stack([td[GROUP, "action", k].float() for k in ("left", "right", "colour", "message")], dim=-1)
    assert torch.equal(deployed, trained)
    assert td[GROUP, "action", "colour"].dtype == torch.int64
    assert set(td[GROUP, "action", "message"].unique().tolist()) <= {1, 2, 3, 4}  # payload 1 + index, never 0
    assert (deployed[..., :2].abs() <= MAX_WHEEL_SPEED_CM_S).all()
    save = tmp_path / "policy.pt"
    save_mappo(mappo, config, flat.n_agents, save, seed=0)
    fresh = evaluation_env(task, layout, 6, 11)
    again = load_mappo_policy(save)(fresh)(fresh.reset())
    assert all(torch.equal(again[GROUP, "action", k], td[GROUP, "action", k]) for k in ("left", "right", "colour", "message"))


def test_at_another_n_each_agent_acts_as_it_would_at_the_training_n():
    task = "hops"
    torch.manual_seed(0)
    config = PPOConfig.for_task(task, 1)
    n = get_task(task).default_layout.n_robots
    mappo = make_mappo(config, n)
    big = evaluation_env(task, _doubled(task), 4, 3)
    td = big.reset()
    assert big.n_agents == 2 * n
    acted = mappo_policy(mappo, config)(big)(td.clone())
    # The first N agents' observations through the actor built for N give the same actions.
    obs = torch.cat([td[GROUP, "observation", f.name] for f in big.task.observation_fields], dim=-1)[:, :n]
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        choice = mappo.actor(TensorDict({GROUP: {"observation": obs}}, batch_size=[4]))[GROUP, "choice"]
    assert torch.equal(acted[GROUP, "action", "colour"][:, :n], choice // config.vocabulary)
    assert torch.equal(acted[GROUP, "action", "message"][:, :n], 1 + choice % config.vocabulary)


def test_variable_n_trains_through_the_mask_and_absent_agents_do_nothing():
    task = "spread"
    layout = ArenaSpec(n_robots=(2, 5), width=80.0, height=80.0, start="cluster")
    torch.manual_seed(0)
    config = TINY.config(task)
    env = make_training_env(config, layout, 5)
    mappo = make_mappo(config, env.n_agents)
    seen = []
    curve = train_mappo(env, mappo, config, on_iteration=lambda point, batch: seen.append(batch))
    mask = seen[0][GROUP, "mask"]
    assert not mask.all() and mask.any(-1).all()
    assert torch.isfinite(torch.tensor(curve[0]["train_reward"]))
    eval_env = evaluation_env(task, layout, 8, 1)
    td = mappo_policy(mappo, config)(eval_env)(eval_env.reset())
    absent = ~td[GROUP, "mask"]
    assert absent.any()
    for key in ("left", "right", "message"):
        assert (td[GROUP, "action", key][absent] == 0).all()


def test_observations_reach_the_networks_scaled_to_the_unit_interval():
    for task in ARENA_TASKS:
        env = make_training_env(TINY.config(task), get_task(task).default_layout, 0)
        features = _ArenaFeatures(get_task(task), 4)
        obs = env.reset()[GROUP, "observation"]
        for _ in range(5):
            td = env.rand_action(env.reset())
            obs = torch.cat([obs, env.step(td)["next", GROUP, "observation"]])
        x = features(obs)
        assert x.shape[-1] == features.width and x.min() >= 0 and x.max() <= 1
        # Robots start near each other: they hear someone, and the readings are not all 0.
        assert x.max() == 1 and (x[..., :7] > 0).any()


def test_the_joint_distribution_is_its_two_independent_parts():
    torch.manual_seed(0)
    loc, scale, logits = torch.randn(5, 3, 2), torch.rand(5, 3, 2) + 0.1, torch.randn(5, 3, 6)
    dist = _WheelsAndChoice(loc, scale, logits, low=-MAX_WHEEL_SPEED_CM_S, high=MAX_WHEEL_SPEED_CM_S)
    value = dist.sample()
    assert value.shape == (5, 3, 3) and (value[..., :2].abs() < MAX_WHEEL_SPEED_CM_S).all()
    wheels = TanhNormal(loc, scale, low=-MAX_WHEEL_SPEED_CM_S, high=MAX_WHEEL_SPEED_CM_S)
    choice = torch.distributions.Categorical(logits=logits)
    assert torch.allclose(dist.log_prob(value), wheels.log_prob(value[..., :2]) + choice.log_prob(value[..., 2].long()))
    best = dist.deterministic_sample
    assert torch.equal(best[..., 2].long(), logits.argmax(-1))
    assert torch.allclose(best[..., :2], wheels.deterministic_sample)
    # The entropy: the categorical's exactly, plus a one-draw estimate of the Gaussian part's.
    estimates = torch.stack([dist.entropy() for _ in range(4000)]).mean(0)
    reference = choice.entropy() - wheels.log_prob(wheels.sample((4000,))).mean(0)
    assert torch.allclose(estimates, reference, atol=0.15)


def test_same_seed_same_weights_and_another_seed_others(tmp_path):
    a = run_arena_mappo("majority", TINY, 0, tmp_path / "a")
    b = run_arena_mappo("majority", TINY, 0, tmp_path / "b")
    c = run_arena_mappo("majority", TINY, 1, tmp_path / "c")
    wa, wb, wc = (_weights(tmp_path / k / "policy.pt") for k in "abc")
    assert all(torch.equal(wa[part][k], wb[part][k]) for part in wa for k in wa[part])
    assert not all(torch.equal(wa["actor"][k], wc["actor"][k]) for k in wa["actor"])
    assert a["curve"][0]["train_reward"] == b["curve"][0]["train_reward"] != c["curve"][0]["train_reward"]


def test_a_finished_run_is_reused_and_anything_else_trains_again(tmp_path):
    out = tmp_path / "hops"
    first = run_arena_mappo("hops", TINY, 0, out)
    stamp = (out / "policy.pt").stat().st_mtime_ns
    assert run_arena_mappo("hops", TINY, 0, out) == first and (out / "policy.pt").stat().st_mtime_ns == stamp
    # Another budget, a corrupt result, a policy that is not the one recorded: each trains again.
    two = run_arena_mappo("hops", dataclasses.replace(TINY, iterations=2), 0, out)
    assert len(two["curve"]) == 2
    (out / "results.json").write_text("{")
    assert _learning(run_arena_mappo("hops", dataclasses.replace(TINY, iterations=2), 0, out)) == _learning(two)
    (out / "policy.pt").write_bytes(b"not a policy")
    again = run_arena_mappo("hops", dataclasses.replace(TINY, iterations=2), 0, out)
    assert _learning(again) == _learning(two) and load_mappo(out / "policy.pt")[1] == PPOConfig(**again["ppo"])
    # An interrupted run left a policy and no results: it trains again, to the same weights.
    (out / "results.json").unlink()
    assert run_arena_mappo("hops", dataclasses.replace(TINY, iterations=2), 0, out)["policy_sha256"] == again["policy_sha256"]
    assert not list(out.glob("*.tmp"))


def test_a_folder_another_process_writes_into_is_refused(tmp_path):
    out = tmp_path / "spread"
    fd = take_lock(out / ".lock", "testing")
    try:
        # The lock is held by this process's descriptor; flock refuses a second descriptor too.
        with pytest.raises(FolderLocked, match="training MAPPO in"):
            run_arena_mappo("spread", TINY, 0, out)
    finally:
        os.close(fd)
    assert not (out / "results.json").exists()


def test_bad_input_is_refused_naming_the_parameter(tmp_path):
    with pytest.raises(ValueError, match="vocabulary must be an integer in 2 ... 2047"):
        PPOConfig.for_task("hops", 1, vocabulary=2048)
    with pytest.raises(ValueError, match="vocabulary must be an integer in 2 ... 2047"):
        PPOConfig.for_task("spread", 1, vocabulary=1)
    with pytest.raises(ValueError, match="team_reward must be True or False"):
        PPOConfig.for_task("majority", 1, team_reward="yes")
    with pytest.raises(ValueError, match="task must be .* 'majority_moving', 'hops'\\), got 'flock'"):
        PPOConfig.for_task("flock", 1)
    with pytest.raises(ValueError, match="task must be"):
        PPOConfig("flock", 1).checked()
    with pytest.raises(ValueError, match="rows of 2-D task 'spread' must be an ArenaSpec"):
        make_training_env(TINY.config("spread"), RowSpec(5, 8.0), 0)
    with pytest.raises(ValueError, match="rows of row task 'distribute' must be a RowSpec"):
        make_training_env(TINY.config("distribute"), ArenaSpec(), 0)
    mappo = make_mappo(TINY.config("spread"), 8)
    with pytest.raises(ValueError, match="for 2-D task 'spread' use mappo_policy"):
        mappo_controller(mappo, TINY.config("spread"))
    with pytest.raises(ValueError, match="for row task 'distribute' use mappo_controller"):
        mappo_policy(make_mappo(TINY.config("distribute"), 3), TINY.config("distribute"))
    with pytest.raises(ValueError, match="trained on task 'spread', not on 'hops'"):
        mappo_policy(mappo, TINY.config("spread"))(evaluation_env("hops", None, 1, 0))
    with pytest.raises(ValueError, match="task must be a 2-D task"):
        run_arena_mappo("distribute", TINY, 0, tmp_path / "x")
    with pytest.raises(ValueError, match="eval_runs must be an integer >= 0"):
        run_arena_mappo("spread", TINY, 0, tmp_path / "x", eval_runs=-1)
    with pytest.raises(ValueError, match="layout must be an ArenaSpec or None"):
        run_arena_mappo("spread", TINY, 0, tmp_path / "x", layout=RowSpec(5, 8.0))
    with pytest.raises(ValueError, match="eval_layouts must map labels"):
        run_arena_mappo("spread", TINY, 0, tmp_path / "x", eval_runs=1, eval_layouts={"2N": 16})
    with pytest.raises(ValueError, match="budget must be a Budget"):
        run_arena_mappo("spread", {"iterations": 1}, 0, tmp_path / "x")
    with pytest.raises(ValueError, match="seed must be an integer in 0 ... 9999"):
        run_arena_mappo("spread", TINY, 10_000, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_the_example_is_the_librarys_method(tmp_path, monkeypatch):
    # examples/rl_mappo_spread.py writes imitation.mappo's method out: with the same settings and seed
    # it trains the same policy (the same rewards on the same arenas, iteration after iteration).
    argv = ["rl_mappo_spread.py", "--iterations", "2", "--num-envs", "8", "--steps-per-batch", "25", "--minibatch-size", "100",
            "--eval-arenas", "4", "--seed", "3", "--out", str(tmp_path)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    runpy.run_path(str(EXAMPLES / "rl_mappo_spread.py"), run_name="__main__")
    example = json.loads((tmp_path / "rl_mappo_spread.json").read_text())
    torch.manual_seed(3)
    config = PPOConfig.for_task("spread", 2, num_envs=8, frames_per_batch=200, minibatch_size=100)
    env = make_training_env(config, get_task("spread").default_layout, 3)
    mappo = make_mappo(config, env.n_agents)
    curve = train_mappo(env, mappo, config)
    assert [p["train_reward"] for p in example["curve"]] == [p["train_reward"] for p in curve]
    scores = evaluate("spread", mappo_policy(mappo, config), runs=4, seed=10_000).summary()
    assert example["eval"]["mappo"]["coverage_cm"] == scores["coverage_cm"]
    assert np.isclose(example["eval"]["omniscient"]["solved"], 1.0)
