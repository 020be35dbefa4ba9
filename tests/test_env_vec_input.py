"""make_vec_env tried as a new RL user would: resets with masks, and bad actions and settings, each
answered by the documented ValueError naming what is wrong (docs/vec_env.md)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from thymio_swarm_env import DistributeEnv, make_vec_env


def _actions(env, **fields: torch.Tensor) -> TensorDict:
    """Zero actions (B, A) for every field, with `fields` overriding some."""
    b, a = env.batch_size[0], env.n_agents
    zeros = {f.name: torch.zeros(b, a, dtype=torch.int64 if f.discrete else torch.float32) for f in env.task.action_fields}
    return TensorDict({**zeros, **fields}, batch_size=(b, a))


def _step(env, action) -> TensorDict:
    td = env.reset()
    td["thymio", "action"] = action
    return env.step(td)


# ---------------------------------------------------------------------------------------- resets
def test_a_first_reset_with_a_mask_starts_every_row() -> None:
    # There is no episode to keep before the first reset: a mask of some rows, or of none, starts
    # them all, with the rows of a plain reset.
    plain = make_vec_env("distribute", 3, seed=5).reset()
    for mask in ([True, False, True], [False, False, False]):
        env = make_vec_env("distribute", 3, seed=5)
        td = env.reset(TensorDict({"_reset": torch.tensor(mask)}, [3]))
        assert torch.equal(td["state"], plain["state"])
        assert env.core.run_id.tolist() == [0, 1, 2]


def test_the_documented_partial_reset_restarts_only_the_masked_rows() -> None:
    env = make_vec_env("distribute", 3, seed=5, avg_gap=(5, 24))
    td = env.reset()
    before = td["state"].clone()
    td["_reset"] = torch.tensor([False, True, False])
    td = env.reset(td)
    assert env.core.run_id.tolist() == [0, 4, 2]
    assert torch.equal(td["state"][[0, 2]], before[[0, 2]])
    pz = DistributeEnv(avg_gap=(5, 24))
    pz.reset(seed=5)
    while pz.run < 4:
        pz.reset()
    np.testing.assert_array_equal(td["state"][1].numpy(), pz.state())
    # An all-False mask on a running env resets nothing.
    td["_reset"] = torch.zeros(3, dtype=torch.bool)
    assert torch.equal(env.reset(td)["state"], td["state"]) and env.core.run_id.tolist() == [0, 4, 2]


@pytest.mark.parametrize(
    ("key", "mask", "match"),
    [
        ("_reset", torch.ones(3), r"'_reset' must be a bool tensor of shape \(3,\) or \(3, 1\), got dtype float32"),
        ("_reset", torch.ones(3, dtype=torch.int64), "got dtype int64"),
        ("_reset", torch.ones(3, 2, dtype=torch.bool), r"got shape \(3, 2\)"),
        (("thymio", "_reset"), torch.ones(3, 3, 2, dtype=torch.bool), r"\('thymio', '_reset'\) must be a bool tensor of shape \(3, 3\) or \(3, 3, 1\), got shape \(3, 3, 2\)"),
        (("thymio", "_reset"), torch.ones(3, 3, 1), "got dtype float32"),
    ],
)
def test_a_reset_mask_of_the_wrong_dtype_or_shape_is_a_clear_error(key, mask: torch.Tensor, match: str) -> None:
    env = make_vec_env("distribute", 3, seed=0)
    td = env.reset()
    td[key] = mask
    with pytest.raises(ValueError, match=match):
        env.reset(td)


# ---------------------------------------------------------------------------------------- actions
def test_a_bool_speed_is_refused_as_the_pettingzoo_env_refuses_it() -> None:
    env = make_vec_env("distribute", 2, seed=0)
    with pytest.raises(ValueError, match=r"\('thymio', 'action', 'speed'\) must hold numbers .* got dtype bool"):
        _step(env, _actions(env, speed=torch.ones(2, 3, dtype=torch.bool)))


def test_a_non_integral_message_is_refused_and_an_integral_float_is_taken() -> None:
    env = make_vec_env("distribute", 2, seed=0, motor_noise=False, sensor_noise=False)
    message = torch.zeros(2, 3)
    message[1, 2] = 3.7
    with pytest.raises(ValueError, match=r"\('thymio', 'action', 'message'\) must hold ints, got 3.7\d* at index \(1, 2\)"):
        _step(env, _actions(env, message=message))
    message[1, 2] = 4.0
    out = _step(env, _actions(env, message=message))
    assert env.core.world.comm_tx[env.core.flat[1, 3]] == 4
    assert out["next", "thymio", "observation", "messages"][1, 1, 1].item() == 4.0  # heard by the robot behind


@pytest.mark.parametrize("flat", [False, True])
def test_an_action_of_the_wrong_shape_is_the_documented_value_error(flat: bool) -> None:
    env = make_vec_env("distribute", 2, seed=0, flat_action=flat)
    if flat:
        action, match = torch.zeros(2, 3), r"\('thymio', 'action'\) must have shape \(2, 3, 2\), got \(2, 3\)"
    else:
        action, match = _actions(env, speed=torch.zeros(2, 3, 1)), r"'speed'\) must have shape \(2, 3\), got \(2, 3, 1\)"
    with pytest.raises(ValueError, match=match):
        _step(env, action)


def test_a_first_run_too_large_for_the_run_counters_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"first_run must be an int in 0 \.\.\. 4611686018427387904, got 1180591620717411303424"):
        make_vec_env("distribute", 2, first_run=2**70)
    env = make_vec_env("distribute", 2, first_run=2**62)
    env.reset()
    assert env.core.run_id.tolist() == [2**62, 2**62 + 1]
