"""Training and closed-loop evaluation on small real datasets (imitation.training, imitation.evaluation)."""

import csv
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from imitation.collect import collect
from imitation.dataset import DatasetConfig, load_dataset
from imitation.evaluation import (
    auc,
    closed_loop,
    distance_over_time,
    make_controller,
    offline_predictions,
    plain_r2,
    run_distance,
    thesis_r2,
)
from imitation.features import heard
from imitation.models import load_model, make_model
from imitation.training import (
    QUICK,
    THESIS,
    THESIS_BPTT,
    TrainConfig,
    TrainingPreset,
    _samples,
    sequence_samples,
    train,
)
from thymio_swarm_env.tasks.rows import RowSpec

ROWS = RowSpec(5, 8.0)


@pytest.fixture(scope="module")
def distribute(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    return load_dataset(
        collect(DatasetConfig("distribute", ROWS, runs=60, seed=0, batch_rows=60), root, progress=False)
    )


@pytest.fixture(scope="module")
def colour(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    return load_dataset(
        collect(DatasetConfig("colour", ROWS, runs=20, seed=0, batch_rows=20), root, progress=False)
    )


def _config(model, input_name="prox_values", epochs=6, **kw):
    # Small batches: these datasets hold only a few hundred samples.
    return TrainConfig(model, input_name, epochs=epochs, batch_size=10, lr=0.003, **kw)


def test_loss_falls_and_is_logged(distribute, tmp_path):
    result = train(distribute, _config("communication", epochs=20), tmp_path, progress=False)
    losses = [h["val_loss"] for h in result.history]
    assert losses[-1] < 0.8 * losses[0]
    with (tmp_path / "losses.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["val_loss"]) for r in rows] == pytest.approx(losses)
    assert result.best_val_loss == min(losses) and result.best_epoch == int(np.argmin(losses))
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "train_config.json").is_file()


def test_training_is_seeded_and_resumes_exactly(distribute, tmp_path):
    straight = train(distribute, _config("distributed", epochs=4), tmp_path / "a", progress=False)
    again = train(distribute, _config("distributed", epochs=4), tmp_path / "b", progress=False)
    train(distribute, _config("distributed", epochs=2), tmp_path / "c", progress=False)
    # A shorter run resumed to 4 epochs reaches the same weights as one straight run of 4 epochs.
    resumed = train(distribute, _config("distributed", epochs=4), tmp_path / "c", resume=True, progress=False)
    a, b, c = (load_model(r.model_path).state_dict() for r in (straight, again, resumed))
    for k in a:
        assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k])
    assert [h["val_loss"] for h in resumed.history] == [h["val_loss"] for h in straight.history]
    other = train(distribute, _config("distributed", epochs=4, seed=1), tmp_path / "d", progress=False)
    assert not torch.equal(load_model(other.model_path).state_dict()["net.0.weight"], a["net.0.weight"])


def test_wrong_task_or_values_are_refused(distribute, colour, tmp_path):
    with pytest.raises(ValueError, match="learns task 'colour'"):
        train(distribute, TrainConfig("colour", "messages", epochs=1), tmp_path, progress=False)
    with pytest.raises(ValueError, match="epochs must be an integer >= 1"):
        TrainConfig("distributed", "all_sensors", epochs=0)
    with pytest.raises(ValueError, match="input for the colour network must be one of"):
        TrainConfig("colour", "prox_values")
    with pytest.raises(ValueError, match="model must be one of"):
        QUICK.config("swarm", "messages")
    with pytest.raises(ValueError, match="colour must be a TrainConfig of the colour network"):
        TrainingPreset("mixed", QUICK.distributed, QUICK.communication, QUICK.distributed)


def test_trained_model_beats_untrained_in_closed_loop(distribute, tmp_path):
    result = train(distribute, _config("distributed", epochs=15), tmp_path, progress=False)
    trained = load_model(result.model_path)
    torch.manual_seed(0)
    untrained = make_model("distributed", "prox_values")
    final = {}
    for name, model in (("trained", trained), ("untrained", untrained)):
        td = closed_loop(
            make_controller("distributed", "distribute", model=model), "distribute", ROWS, 20, seed=500
        )
        final[name] = float(np.median(run_distance(td)[:, -1]))
    assert final["trained"] < 0.5 * final["untrained"]
    pred, target = offline_predictions(trained, distribute.split("val"))
    assert thesis_r2(pred, target) > 0.3


def test_colour_network_learns_from_messages(colour, tmp_path):
    result = train(
        colour,
        QUICK.config("colour", "messages", epochs=8, unroll=2),
        tmp_path,
        progress=False,
    )
    pred, target = offline_predictions(load_model(result.model_path), colour.split("val"))
    assert auc(pred, target) > 0.9


def test_controllers_see_the_same_rows():
    a = closed_loop(make_controller("omniscient", "distribute"), "distribute", ROWS, 6, seed=7, max_steps=3)
    b = closed_loop(make_controller("manual", "distribute"), "distribute", ROWS, 6, seed=7, max_steps=3)
    torch.testing.assert_close(a["position"][:, 0], b["position"][:, 0])
    assert not torch.equal(a["position"][:, -1], b["position"][:, -1])


def test_metrics():
    target = np.linspace(-10, 10, 50)
    assert thesis_r2(target * 0.5 + 3, target) == pytest.approx(1.0)  # blind to scale and offset
    assert plain_r2(target * 0.5 + 3, target) < 0.8
    assert plain_r2(target, target) == pytest.approx(1.0)
    labels = np.r_[np.zeros(20), np.ones(20)]
    assert auc(np.r_[np.zeros(20), np.ones(20)] * 0.8 + 0.1, labels) == pytest.approx(1.0)
    assert auc(np.ones(40) * 0.5, labels) == pytest.approx(0.5)


def test_honest_and_original_distance_statistics():
    # Two runs: one finishes at step 1 and stays at 0.05; one never finishes and stays at 4.
    from tensordict import TensorDict

    distance = torch.tensor([[[0.0, 2.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.05, 0.0]], [[0.0, 4.0, 0.0]] * 3])
    inner = torch.tensor([False, True, False]).expand(2, 3, 3)
    solved = torch.tensor([[False, True, True], [False, False, False]])
    td = TensorDict({"distance": distance, "inner": inner, "solved": solved}, batch_size=[2, 3])
    honest = distance_over_time(td, "honest")
    original = distance_over_time(td, "original")
    assert honest["p50"] == pytest.approx([3.0, 2.025, 2.025])
    assert original["p50"] == pytest.approx([3.0, 2.025, 4.0])  # the finished run has left
    with pytest.raises(ValueError, match="statistic must be"):
        distance_over_time(td, "median")


def test_distributed_loss_and_gradients_are_torchrls_bc_loss_bit_for_bit():
    import warnings

    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from torchrl.objectives import BCLoss

    from imitation.models import StackedNets
    from imitation.training import seed_losses

    torch.manual_seed(0)
    model = make_model("distributed", "all_sensors")
    batch = TensorDict({"observation": torch.randn(100, 14), "action": torch.randn(100) * 10}, batch_size=[100])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        bc = BCLoss(TensorDictModule(model, in_keys=["observation"], out_keys=["action"]), loss_function="mse")
    expected = bc(batch.clone())["loss_bc"]
    expected.backward()
    grads = [p.grad.clone() for p in model.parameters()]
    model.zero_grad()
    got = seed_losses(StackedNets([model]), {k: v.unsqueeze(0) for k, v in batch.items()}, [None])[0]
    got.backward()
    assert torch.equal(got, expected)
    assert all(torch.equal(p.grad, g) for p, g in zip(model.parameters(), grads))


def test_sensed_links_train_and_are_recorded(colour, tmp_path):
    with pytest.raises(ValueError, match=r"links must be one of \('chain', 'sensed'\), got 'wired'"):
        TrainConfig("colour", "messages", links="wired")
    assert "links" not in TrainConfig("colour", "messages").record()
    td = colour.split("train").to_tensordict()
    samples = sequence_samples(td, "messages", None, "sensed")
    # Whole runs: sequence k is run k, and its links are what each robot heard at each step.
    assert torch.equal(samples["links"], heard(td["prox_comm"]))
    assert "links" not in sequence_samples(td, "messages", None)
    config = QUICK.config("colour", "messages", epochs=1, links="sensed")
    result = train(colour, config, tmp_path, progress=False)
    assert json.loads((tmp_path / "train_config.json").read_text())["config"]["links"] == "sensed"
    pred, target = offline_predictions(load_model(result.model_path), colour.split("val"), links="sensed")
    assert pred.shape == target.shape


def test_the_thesis_preset_trains_with_the_thesis_settings():
    # docs/networks.md#training-settings: Adam, lr 0.01 / batch 100 / 50 epochs for the distributed
    # network, lr 0.001 / batch 10 / 500 and 100 epochs for the communication and colour networks,
    # 2-step windows, exact messages; thesis-bptt unrolls the communicating networks over whole runs.
    assert THESIS.config("distributed", "prox_values", seed=4) == TrainConfig(
        "distributed", "prox_values", epochs=50, batch_size=100, lr=0.01, seed=4
    )
    assert THESIS.config("communication", "all_sensors") == TrainConfig("communication", epochs=500, batch_size=10, lr=0.001)
    assert THESIS.config("colour", "messages") == TrainConfig("colour", "messages", epochs=100, batch_size=10, lr=0.001)
    assert THESIS_BPTT.config("colour", "messages", epochs=None).unroll is None
    assert THESIS_BPTT.config("colour", "messages", epochs=None).epochs == 100


def _per_batch_training(dataset, config):
    """Training as it was before one gather per epoch: each batch indexed from the samples, the
    networks' own forward and unroll, the loss of each batch on its own. The weights and the
    epochs' losses."""
    torch.manual_seed(config.seed)
    model = make_model(config.model, config.input, config.hidden, config.end_message)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, fused=True)
    generator = torch.Generator().manual_seed(config.seed)
    samples = {split: dict(_samples(dataset, split, config).items()) for split in ("train", "val")}

    def loss_of(batch, gen):
        if config.model == "distributed":
            return F.mse_loss(model(batch["observation"]), batch["action"], reduction="none").mean()
        step_mask = batch["step_mask"]
        length = max(int(step_mask.sum(1).max()), 1)
        step_mask, target = step_mask[:, :length], batch["target"][:, :length]
        sensing = batch["sensing"][:, :length] if "sensing" in batch else None
        links = batch["links"][:, :length] if "links" in batch else None
        out, _ = model.unroll(sensing, batch["inner"], length, gen, config.quantise, links)
        weight = (batch["inner"][:, None, :] & step_mask[:, :, None]).float()
        if config.model == "colour":
            per = F.binary_cross_entropy(out.clamp(1e-6, 1 - 1e-6), target, reduction="none")
        else:
            per = (out - target) ** 2
        return (per * weight).sum() / weight.sum().clamp(min=1)

    history = []
    torch.set_num_threads(1)
    for _ in range(config.epochs):
        order = torch.randperm(len(next(iter(samples["train"].values()))), generator=generator)
        total = 0.0
        for first in range(0, len(order), config.batch_size):
            picked = order[first : first + config.batch_size]
            loss = loss_of({k: c[picked] for k, c in samples["train"].items()}, generator)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(picked)
        with torch.no_grad():
            val = float(loss_of(samples["val"], torch.Generator().manual_seed(config.seed + 1)))
        history.append((total / len(order), val))
    return model.state_dict(), history


@pytest.mark.parametrize("model, input_name, extra", [
    ("distributed", "prox_values", {"batch_size": 7}),
    ("communication", "all_sensors", {"unroll": None, "quantise": True, "end_message": 2047}),
    ("communication", "prox_comm", {"unroll": 2}),
    ("colour", "messages", {"unroll": None, "quantise": True, "hidden": 32, "links": "sensed"}),
])  # fmt: skip
def test_one_gather_per_epoch_trains_as_indexing_each_batch_did(distribute, colour, tmp_path, model, input_name, extra):
    # Batches are views of one shuffled copy per epoch, and the loss runs through the batched
    # network of one seed; the bits are those of indexing each batch and the network's own calls.
    config = TrainConfig(model, input_name, epochs=2, lr=0.01, **{"batch_size": 10, **extra})
    data = colour if model == "colour" else distribute
    weights, history = _per_batch_training(data, config)
    result = train(data, config, tmp_path, progress=False)
    assert [(h["train_loss"], h["val_loss"]) for h in result.history] == history
    final = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(final[k], weights[k]) for k in weights)
