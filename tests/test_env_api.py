"""The tasks pass PettingZoo's own API tests, in both forms and with the flat options."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

from thymio_swarm_env import colour_v2, distribute_v1
from thymio_swarm_env.envs.pettingzoo import ThymioRowEnv

# PettingZoo's checks warn about what these tasks do on purpose: Dict spaces, unbounded positions in
# the state, agents absent from a short row, and the test's own dummy reset option.
pytestmark = [
    pytest.mark.filterwarnings("ignore:Observation is not a NumPy array"),
    pytest.mark.filterwarnings("ignore:.*should be gymnasium.spaces.box or gymnasium.spaces.discrete"),
    pytest.mark.filterwarnings("ignore:.*state space value is.*infinity"),
    pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents"),
    pytest.mark.filterwarnings("ignore:reset options \\['options'\\] are ignored"),
]

MODULES = {"distribute": distribute_v1, "colour": colour_v2}
VARIANTS = [
    ("distribute", {}),
    ("distribute", {"n_robots": (3, 8), "avg_gap": (5, 24)}),
    ("distribute", {"flat_observation": True, "flat_action": True}),
    ("colour", {"end_message": 1}),
    ("colour", {"n_robots": (5, 10), "flat_observation": True, "flat_action": True}),
]
IDS = [f"{task}-{'-'.join(kw) or 'default'}" for task, kw in VARIANTS]


@pytest.mark.parametrize(("task", "kwargs"), VARIANTS, ids=IDS)
def test_parallel_api(task: str, kwargs: dict) -> None:
    parallel_api_test(MODULES[task].parallel_env(**kwargs), num_cycles=100)


@pytest.mark.parametrize(("task", "kwargs"), VARIANTS, ids=IDS)
def test_aec_api(task: str, kwargs: dict) -> None:
    api_test(MODULES[task].env(**kwargs), num_cycles=100)


@pytest.mark.parametrize(("task", "kwargs"), VARIANTS, ids=IDS)
def test_spaces_also_as_pettingzoos_dicts(task: str, kwargs: dict) -> None:
    env = MODULES[task].parallel_env(**kwargs)
    assert list(env.observation_spaces) == list(env.action_spaces) == env.possible_agents
    for agent in env.possible_agents:
        assert env.observation_spaces[agent] is env.observation_space(agent)
        assert env.action_spaces[agent] is env.action_space(agent)


@pytest.mark.parametrize(("task", "kwargs"), VARIANTS, ids=IDS)
def test_seeding(task: str, kwargs: dict) -> None:
    seed_test(functools.partial(MODULES[task].env, **kwargs), num_cycles=30)
    parallel_seed_test(functools.partial(MODULES[task].parallel_env, **kwargs), num_cycles=30)


@pytest.mark.parametrize("task", MODULES)
def test_max_cycles(task: str) -> None:
    # Random colours solve a 5-robot row within 4 steps now and then, which would end the episode
    # before max_cycles: this test is about truncation only.
    mod = MODULES[task]
    max_cycles_test(
        SimpleNamespace(
            parallel_env=functools.partial(mod.parallel_env, terminate_when_solved=False),
            env=functools.partial(mod.env, terminate_when_solved=False),
        )
    )


@pytest.mark.parametrize("task", MODULES)
def test_render(task: str) -> None:
    render_test(MODULES[task].env)


@pytest.mark.parametrize(("task", "kwargs"), VARIANTS, ids=IDS)
def test_state(task: str, kwargs: dict) -> None:
    state_test(MODULES[task].env(**kwargs), MODULES[task].parallel_env(**kwargs))


VERSIONS = {"distribute": 1, "colour": 2}


@pytest.mark.parametrize("task", MODULES)
def test_registered_on_import(task: str) -> None:
    par = pettingzoo.make("parallel", f"thymio/{task}-v{VERSIONS[task]}", n_robots=6, avg_gap=13)
    assert isinstance(par.unwrapped, ThymioRowEnv)
    assert par.unwrapped.metadata["name"] == f"thymio_{task}_v{VERSIONS[task]}"
    par.reset(seed=0)
    assert par.unwrapped.n_robots == 6
    gaps = np.diff(par.unwrapped.state_dict()["positions"][:, 0]) - 11.0
    assert gaps.mean() == pytest.approx(13.0)
    aec = pettingzoo.make("aec", f"thymio/{task}-v{VERSIONS[task]}", n_robots=5)
    assert isinstance(aec, pettingzoo.AECEnv)
    aec.reset(seed=0)
    assert aec.agents == ["thymio_1", "thymio_2", "thymio_3"]


@pytest.mark.parametrize(
    ("old", "current", "changed"),
    [
        ("distribute-v0", "distribute-v1", r"\(seed, r\)"),
        ("colour-v0", "colour-v2", r"\(seed, r\).*terminate_when_solved=True"),
        ("colour-v1", "colour-v2", "terminate_when_solved=True for v1's episodes"),
        ("spread-v0", "spread-v2", "adds the payload a robot broadcasts.*centroid of its Voronoi cell"),
        ("spread-v1", "spread-v2", "centroid of its current Voronoi cell"),
    ],
)
def test_retired_versions_name_the_current_one_and_what_changed(old: str, current: str, changed: str) -> None:
    import importlib

    from pettingzoo.utils.deprecated_module import DeprecatedEnv

    message = f"thymio/{old} is retired: use thymio/{current}.*{changed}"
    for env_type in ("parallel", "aec"):
        with pytest.raises(DeprecatedEnv, match=message):
            pettingzoo.make(env_type, f"thymio/{old}", n_robots=6)
    if old.startswith("spread"):
        return  # The 2-D tasks have no PettingZoo-style module per version.
    module = importlib.import_module(f"thymio_swarm_env.{old.replace('-', '_')}")
    with pytest.raises(DeprecatedEnv, match=message):
        module.parallel_env(n_robots=6)
