"""imitation.rollouts: the experts and networks run on make_vec_env, and what datasets and evaluation read back."""

import hashlib

import numpy as np
import pytest
import torch

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.experts import expert_policy
from imitation.rollouts import RobotPolicy, make_env, rollout_records
from thymio_swarm_env.tasks.rows import RowSpec

#: sha256 over the tensors (sorted by key) of datasets that imitation's own batched env collected
#: before the task core existed (dataset format 2; format 3 holds the same data): the port keeps
#: them bit for bit.
EARLIER_DATASETS = {
    ("distribute", "manual", (5, 7), (5, 24), 9, 1, 4): "b54f91f56d630b79d3687fd23f7fc258f713ac1a2906156db80fcc6c8fa9d8fb",
    ("colour", "manual", (5, 8), 8.0, 6, 2, 3): "4a27acb6fcab0e13fd3e8889a816623d9eb67f550b6808b4a7b7a35caea2671d",
}


@pytest.mark.parametrize("key", list(EARLIER_DATASETS))
def test_datasets_are_those_collected_before_the_core_bit_for_bit(key: tuple, tmp_path) -> None:
    task, controller, n, gap, runs, seed, batch = key
    config = DatasetConfig(task, RowSpec(n, gap), controller=controller, runs=runs, seed=seed, batch_rows=batch)
    data = load_dataset(collect(config, tmp_path, progress=False, workers=1)).data.to_tensordict().to_dict()
    digest = hashlib.sha256()
    for k in sorted(data):
        digest.update(k.encode())
        digest.update(data[k].contiguous().numpy().tobytes())
    assert digest.hexdigest() == EARLIER_DATASETS[key]


def test_the_record_holds_the_drawn_rows() -> None:
    rows = RowSpec(6, 13.0)
    x = rows.draw(seed=4, run=2)
    gaps = np.diff(x) - 11.0
    assert len(x) == 6 and x[0] == 0.0
    assert gaps.mean() == pytest.approx(13.0) and (gaps >= 0).all()
    td = make_env("colour", rows, 1, seed=4, first_run=2).reset()
    robots = td["robots"]
    np.testing.assert_allclose(robots["position"][0, :, 0].numpy(), x, atol=1e-4)
    np.testing.assert_allclose(robots["goal"][0].numpy(), np.linspace(x[0], x[-1], 6), atol=1e-4)
    assert robots["goal_colour"][0].tolist() == [1, 1, 1, 0, 0, 0]
    assert robots["inner"][0].tolist() == [False, True, True, True, True, False]
    assert td["row", "run_id"].tolist() == [2]


def test_padding_is_masked_and_rows_do_not_interact() -> None:
    # Without noise, a row simulated in a batch of other (longer) rows reads exactly as when alone.
    rows = RowSpec((5, 9), 8.0)
    kwargs = {"max_steps": 5, "sensor_noise": False, "motor_noise": False}
    alone = make_env("distribute", rows, 1, seed=1, first_run=2, **kwargs)
    batch = make_env("distribute", rows, 4, seed=1, first_run=0, **kwargs)
    expert = expert_policy("distribute", "omniscient")
    a, _ = rollout_records(alone, RobotPolicy(expert, alone), 5)
    b, _ = rollout_records(batch, RobotPolicy(expert, batch), 5)
    n = int(a["n_robots"][0, 0])
    for key in ("prox_values", "prox_comm", "messages", "position", "speed"):
        torch.testing.assert_close(a[key][0, :, :n], b[key][2, :, :n])
    pad = ~b["mask"]
    assert pad.any(), "the batch should mix row lengths"
    for key in ("prox_values", "prox_comm", "messages", "speed"):
        assert (b[key][pad] == 0).all()


def test_the_omniscient_expert_solves_distribute() -> None:
    env = make_env("distribute", RowSpec(5, 8.0), 8, seed=0)
    states, after = rollout_records(env, RobotPolicy(expert_policy("distribute", "omniscient"), env), 40)
    assert states.batch_size == (8, 40)
    assert after["solved"][:, -1].all()
    assert (after["distance"][:, -1][after["inner"][:, -1]] < 0.1).all()


def test_stop_when_solved_ends_at_the_slowest_row() -> None:
    rows, expert = RowSpec(5, 8.0), expert_policy("distribute", "omniscient")
    full_env = make_env("distribute", rows, 8, seed=0)
    full, _ = rollout_records(full_env, RobotPolicy(expert, full_env), 40)
    short_env = make_env("distribute", rows, 8, seed=0, terminate_when_solved=True)
    short, after = rollout_records(short_env, RobotPolicy(expert, short_env), 40, stop_when_solved=True)
    # The step at which every row has been solved at least once.
    last = int((torch.cumsum(full["solved"].long(), dim=1) > 0).all(0).float().argmax())
    assert short.batch_size[1] == last < 40
    assert after["solved"][:, -1].any() and not after["solved"][:, :-1].all(0).any()
    # Ending early changes nothing before the end.
    torch.testing.assert_close(short["position"], full["position"][:, :last])


def test_bad_configuration_names_the_parameter() -> None:
    with pytest.raises(ValueError, match="n_robots"):
        RowSpec(2, 8.0)
    with pytest.raises(ValueError, match="avg_gap"):
        RowSpec(5, -1.0)
    with pytest.raises(ValueError, match="task"):
        make_env("dance", RowSpec(), 1, seed=0)
