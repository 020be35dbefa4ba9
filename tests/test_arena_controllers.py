"""The 2-D tasks' controllers against their experts, and the geometry their rules rest on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy
from thymio_swarm_env.tasks.spread import coverage_points


def _run(task: str, controller: str, b: int = 16, steps: int | None = None, **kwargs) -> tuple:
    """Every arena for `steps` steps under `controller`; returns the core and per-step solved (T, B)."""
    env = make_vec_env(task, b, seed=0, **kwargs)
    policy = ArenaControllerPolicy(env, controller)
    core = env.core
    td = env.reset()
    solved, rewards = [], []
    with torch.no_grad():
        for _ in range(steps or core.max_cycles):
            td = env.step(policy(td))["next"]
            solved.append(core.solved.copy())
            rewards.append(core.rewards.sum() / core.mask.sum())
    return core, np.array(solved), float(np.mean(rewards))


def test_coverage_points_of_a_square_are_the_centres_of_its_quarters() -> None:
    # The centroidal Voronoi partition of a square into 4 is its four quarters.
    points = coverage_points(4, 100.0, 100.0)
    expected = np.array([(25.0, 25.0), (75.0, 25.0), (25.0, 75.0), (75.0, 75.0)])
    order = np.lexsort((points[:, 0], points[:, 1]))
    np.testing.assert_allclose(points[order], expected, atol=1.0)


def test_the_spread_expert_solves_every_arena_and_repel_only_spreads() -> None:
    _, solved, _ = _run("spread", "omniscient", steps=60)
    assert solved[-1].all(), "16 cm/s covers the 27 cm of a start's mean distance well within 6 s"
    _, solved, reward = _run("spread", "repel", steps=150)
    assert not solved.any()
    # It spreads the cluster (positive progress on average) without covering the arena.
    assert reward > 0


def test_majority_gossip_beats_silence_and_silence_solves_only_unanimous_starts() -> None:
    _, solved, expert = _run("majority", "omniscient", steps=20)
    assert solved.all() and expert == 1.0
    core, solved, silent = _run("majority", "silent", steps=20)
    opinions = core.opinion[..., 0]
    unanimous = np.array([len(set(opinions[b, : core.n[b]].tolist())) == 1 for b in range(core.num_envs)])
    np.testing.assert_array_equal(solved[-1], unanimous)
    _, solved, gossip = _run("majority", "gossip", steps=100)
    assert gossip > silent + 0.05 and solved[-1].mean() > unanimous.mean()


@pytest.mark.parametrize("noise", [False, True])
def test_the_relay_reaches_the_expert_and_nothing_silent_comes_close(noise: bool) -> None:
    kwargs = {"sensor_noise": noise, "motor_noise": noise}
    core, solved, relay = _run("hops", "relay", **kwargs)
    hops = core.hops[core.mask]
    # Breadth-first search settles one hop per step: every arena solved by the end.
    assert solved[-1].all()
    assert (core.hops.max(axis=1) >= 3).mean() >= 0.5, "most starts need three hops or more"
    if not noise:
        first = solved.argmax(axis=0) + 1
        assert (first <= core.hops.max(axis=1) + 2).all()
    _, _, silent = _run("hops", "silent", **kwargs)
    assert relay > 0.9 and silent < 0.6 and hops.max() >= 5
