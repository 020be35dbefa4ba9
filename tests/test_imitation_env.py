"""The batched torchrl environment of many rows (imitation.batched_env)."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from imitation.batched_env import RowConfig, RowsEnv
from imitation.experts import omniscient_distribute


def test_specs_match_the_data():
    check_env_specs(RowsEnv("distribute", RowConfig((5, 7), 8.0), 3, seed=0))
    check_env_specs(RowsEnv("colour", RowConfig(5, (5, 24)), 2, seed=0))


def test_rows_follow_spec_3_1():
    rows = RowConfig(6, 13.0)
    x = rows.draw(seed=4, run_id=2)
    gaps = np.diff(x) - 11.0
    assert len(x) == 6 and x[0] == 0.0
    assert gaps.mean() == pytest.approx(13.0) and (gaps >= 0).all()
    env = RowsEnv("colour", rows, 1, seed=4, first_run=2)
    td = env.reset()
    np.testing.assert_allclose(td["position"][0, :, 0].numpy(), x, atol=1e-4)
    np.testing.assert_allclose(td["goal"][0].numpy(), np.linspace(x[0], x[-1], 6), atol=1e-4)
    assert td["goal_colour"][0].tolist() == [1, 1, 1, 0, 0, 0]
    assert td["inner"][0].tolist() == [False, True, True, True, True, False]


def test_same_seed_same_rows_whatever_the_batch():
    rows = RowConfig((5, 10), (5, 24))
    small = RowsEnv("distribute", rows, 2, seed=9, first_run=3).reset()
    big = RowsEnv("distribute", rows, 6, seed=9, first_run=0).reset()
    torch.testing.assert_close(small["goal"], big["goal"][3:5])
    torch.testing.assert_close(small["n_robots"], big["n_robots"][3:5])


def test_padding_is_masked_and_rows_do_not_interact():
    # Without noise, a row simulated in a batch of other (longer) rows reads exactly as when alone.
    rows = RowConfig((5, 9), 8.0)
    kwargs = {"sensor_noise": False, "motor_noise": False, "max_steps": 5}
    alone = RowsEnv("distribute", rows, 1, seed=1, first_run=2, n_max=9, **kwargs)
    batch = RowsEnv("distribute", rows, 4, seed=1, first_run=0, **kwargs)
    a = alone.rollout(5, omniscient_distribute(), break_when_any_done=False)
    b = batch.rollout(5, omniscient_distribute(), break_when_any_done=False)
    for key in ("prox_values", "prox_comm", "messages", "position", "speed"):
        torch.testing.assert_close(a[key][0], b[key][2])
    pad = ~b["mask"]
    assert pad.any(), "the batch should mix row lengths"
    for key in ("prox_values", "prox_comm", "messages", "speed"):
        assert (b[key][pad] == 0).all()


def test_omniscient_solves_distribute():
    env = RowsEnv("distribute", RowConfig(5, 8.0), 8, seed=0)
    td = env.rollout(40, omniscient_distribute(), break_when_any_done=False)
    assert td["next", "solved"][:, -1].all()
    assert (td["next", "distance"][:, -1][td["inner"][:, 0]] < 0.1).all()


def test_terminate_when_solved_ends_at_the_slowest_row():
    rows, policy = RowConfig(5, 8.0), omniscient_distribute()
    full = RowsEnv("distribute", rows, 8, seed=0).rollout(40, policy, break_when_any_done=False)
    short = RowsEnv("distribute", rows, 8, seed=0, terminate_when_solved=True).rollout(40, policy)
    solved = full["next", "solved"]
    # The step after which every row has been solved at least once.
    last = int((torch.cumsum(solved.long(), dim=1) > 0).all(0).float().argmax())
    assert short.batch_size[1] == last + 1 < 40
    assert short["next", "terminated"][:, -1].all() and not short["next", "truncated"].any()
    assert not short["next", "done"][:, :-1].any()
    # Ending early changes nothing before the end.
    torch.testing.assert_close(short["position"], full["position"][:, : last + 1])


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="n_robots"):
        RowConfig(2, 8.0)
    with pytest.raises(ValueError, match="avg_gap"):
        RowConfig(5, -1.0)
    with pytest.raises(ValueError, match="task"):
        RowsEnv("dance", RowConfig(), 1, seed=0)


def test_ends_are_walls():
    env = RowsEnv("distribute", RowConfig(5, 2.0), 2, seed=0, max_steps=20)
    td = env.reset()
    start = td["position"][..., 0].clone()
    for _ in range(20):
        td["speed"] = torch.full(td["goal"].shape, -16.6)
        td["message"] = torch.zeros(td["goal"].shape, dtype=torch.int64)
        td = env.step(td)["next"]
    ends = ~td["inner"] & td["mask"]
    torch.testing.assert_close(td["position"][..., 0][ends], start[ends])
    assert (td["position"][..., 0][td["inner"]] < start[td["inner"]]).all()
