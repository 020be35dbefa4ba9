"""Fuzzing the action parsing of the PettingZoo env and of make_vec_env: whatever an action holds,
a step either succeeds or raises the documented ValueError, and a refused step changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from tensordict import TensorDict

from thymio_swarm_env import ColourEnv, DistributeEnv, make_vec_env

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

numbers = st.one_of(
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 2047, 2048, -1, 16.6, 16.7, -16.6, 0.5, 3.7]),
)
dtypes = st.sampled_from([np.bool_, np.int8, np.uint8, np.int64, np.float16, np.float32, np.float64, np.complex64])


def _array(shape: st.SearchStrategy) -> st.SearchStrategy:
    return dtypes.flatmap(lambda dt: hnp.arrays(dt, shape, elements=None))


values = st.one_of(
    numbers,
    st.booleans(),
    st.none(),
    st.text(max_size=3),
    st.lists(numbers, max_size=3),
    _array(hnp.array_shapes(min_dims=0, max_dims=2, max_side=3)),
)


def _field_dict(names: list[str]) -> st.SearchStrategy:
    keys = st.sampled_from([*names, "colour", "speed", "extra"])
    return st.dictionaries(keys, values, max_size=4) | st.fixed_dictionaries({n: values for n in names})


@pytest.mark.parametrize(("cls", "flat"), [(DistributeEnv, False), (DistributeEnv, True), (ColourEnv, False), (ColourEnv, True)])
@SETTINGS
@given(data=st.data())
def test_pettingzoo_actions_either_step_or_raise_a_value_error(cls, flat: bool, data: st.DataObject) -> None:
    env = cls(n_robots=5, flat_action=flat)
    env.reset(seed=0)
    names = [f.name for f in env.task.action_fields]
    action = values if flat else st.one_of(_field_dict(names), values)
    agents = st.sampled_from([*env.agents, "thymio_9", "robot"])
    actions = data.draw(st.one_of(st.dictionaries(agents, action, max_size=4), st.fixed_dictionaries({a: action for a in env.agents}), values))
    before = env.state()
    try:
        env.step(actions)
    except ValueError:
        np.testing.assert_array_equal(env.state(), before)


def _vec_fields(names: list[str], discrete: list[bool], b: int, a: int) -> st.SearchStrategy:
    shapes = st.sampled_from([(b, a), (b, a), (b, a, 1), (b, a, 2)])

    def field(name: str) -> st.SearchStrategy:
        return shapes.flatmap(lambda shape: _array(st.just(shape)))

    keys = st.lists(st.sampled_from([*names, "extra"]), unique=True, min_size=0, max_size=3) | st.just(names)
    return keys.flatmap(lambda ks: st.fixed_dictionaries({k: field(k) for k in ks}))


@pytest.mark.parametrize(("task", "flat"), [("distribute", False), ("distribute", True), ("colour", False), ("colour", True)])
@SETTINGS
@given(data=st.data())
def test_vector_actions_either_step_or_raise_a_value_error(task: str, flat: bool, data: st.DataObject) -> None:
    env = make_vec_env(task, 2, seed=0, flat_action=flat)
    td = env.reset()
    b, a = 2, env.n_agents
    fields = env.task.action_fields
    if flat:
        shape = data.draw(st.sampled_from([(b, a, len(fields)), (b, a, len(fields)), (b, a, 1), (b, a), (b, a, 3)]))
        action = torch.from_numpy(data.draw(_array(st.just(shape))))
    else:
        arrays = data.draw(_vec_fields([f.name for f in fields], [f.discrete for f in fields], b, a))
        action = TensorDict({k: torch.from_numpy(v) for k, v in arrays.items()}, batch_size=(b, a))
    td["thymio", "action"] = action
    before = env.core.state().copy()
    try:
        env.step(td)
    except ValueError:
        np.testing.assert_array_equal(env.core.state(), before)


@SETTINGS
@given(data=st.data())
def test_vector_reset_masks_either_reset_or_raise_a_value_error(data: st.DataObject) -> None:
    env = make_vec_env("distribute", 3, seed=0, avg_gap=(5, 24))
    td = env.reset()
    key = data.draw(st.sampled_from(["_reset", ("thymio", "_reset")]))
    lead = (3,) if key == "_reset" else (3, env.n_agents)
    shape = data.draw(st.sampled_from([lead, (*lead, 1), (*lead, 2)]))
    mask = data.draw(_array(st.just(shape)))
    td[key] = torch.from_numpy(mask)
    runs = env.core.run_id.copy()
    try:
        env.reset(td)
    except ValueError:
        np.testing.assert_array_equal(env.core.run_id, runs)
    else:
        assert mask.dtype == np.bool_
        reset = mask.reshape(3, -1).any(-1)
        assert (env.core.run_id != runs).tolist() == reset.tolist()
