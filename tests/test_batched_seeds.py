"""Seeds trained together (imitation.training.train_seeds, imitation.dagger.dagger_seeds,
imitation.experiments.run.run_experiment_seeds): each seed's files are those of training it alone."""

import dataclasses
import json

import pytest
import torch
from torch import nn

from imitation.cli import main
from imitation.collect import collect
from imitation.dagger import DaggerConfig, dagger, dagger_seeds
from imitation.dataset import DatasetConfig, load_dataset
from imitation.experiments.grid import PRESETS, Preset
from imitation.experiments.run import reproduce
from imitation.models import StackedNets, _StackedUnrolled, make_model
from imitation.training import QUICK, TrainConfig, train, train_seeds
from thymio_swarm_env.tasks.rows import RowSpec

VARIABLE = RowSpec((5, 10), (5, 24))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    # Rows of 5 - 10 robots: the seeds' datasets hold different numbers of samples, so their
    # distributed networks train in groups of different sizes, and end on batches of their own.
    root = tmp_path_factory.mktemp("ds")

    def dataset(task, runs, seed):
        return load_dataset(collect(DatasetConfig(task, VARIABLE, runs=runs, seed=seed, batch_rows=runs,
                                                  stop_when_done=False), root, progress=False))  # fmt: skip

    return {task: [dataset(task, runs, s) for s in (0, 1, 2)] for task, runs in (("distribute", 30), ("colour", 16))}


def _same_files(alone, together):
    for name in ("model.pt", "checkpoint.pt", "losses.csv", "train_config.json"):
        a, b = alone / name, together / name
        if name.endswith(".pt"):
            a, b = torch.load(a, weights_only=False), torch.load(b, weights_only=False)
            for key in ("state_dict", "model"):
                if key in a:
                    assert all(torch.equal(a[key][k], b[key][k]) for k in a[key]), (alone, key)
            if "optimiser" in a:
                sa, sb = a["optimiser"]["state"], b["optimiser"]["state"]
                assert sa.keys() == sb.keys() and a["optimiser"]["param_groups"] == b["optimiser"]["param_groups"]
                assert all(torch.equal(sa[i][k], sb[i][k]) for i in sa for k in sa[i])
                assert torch.equal(a["generator"], b["generator"])
                assert [(h["train_loss"], h["val_loss"]) for h in a["history"]] == [
                    (h["train_loss"], h["val_loss"]) for h in b["history"]
                ]
        elif name == "losses.csv":
            strip = [[line.rsplit(",", 1)[0] for line in p.read_text().splitlines()] for p in (a, b)]
            assert strip[0] == strip[1], alone
        else:
            assert a.read_text() == b.read_text()


@pytest.mark.parametrize("config", [
    TrainConfig("distributed", "all_sensors", epochs=3, batch_size=100, lr=0.01),
    TrainConfig("communication", "prox_comm", epochs=2, batch_size=10, lr=0.003, quantise=True, unroll=None,
                end_message=2047),
    TrainConfig("communication", "all_sensors", epochs=2, batch_size=30, lr=0.01, quantise=True, unroll=2),
    TrainConfig("colour", "messages", epochs=3, batch_size=3, lr=0.003, quantise=True, unroll=None, hidden=32,
                end_message=2047, links="sensed"),
], ids=["distributed", "communication", "windows", "colour"])  # fmt: skip
def test_seeds_trained_together_are_the_seeds_trained_alone_bit_for_bit(data, tmp_path, config):
    datasets = data[config.task]
    configs = [dataclasses.replace(config, seed=s) for s in (0, 1, 2)]
    for ds, c in zip(datasets, configs):
        train(ds, c, tmp_path / f"alone-{c.seed}", progress=False)
    # The same dataset twice too: two seeds of one size stack, the third trains beside them.
    results = train_seeds([datasets[0], datasets[1], datasets[0]], configs, [tmp_path / f"together-{s}" for s in (0, 1, 2)],
                          progress=False)  # fmt: skip
    train(datasets[0], configs[2], tmp_path / "alone-2b", progress=False)
    for s, alone in ((0, "alone-0"), (1, "alone-1"), (2, "alone-2b")):
        _same_files(tmp_path / alone, tmp_path / f"together-{s}")
        assert results[s].model_path == tmp_path / f"together-{s}" / "model.pt"
    # Each seed's weights are its own: seeds trained together do not collapse into one.
    w = [torch.load(r.model_path, weights_only=True)["state_dict"]["net.0.weight"] for r in results]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[0], w[2])


def test_seeds_resume_each_from_its_own_checkpoint(data, tmp_path):
    config = TrainConfig("communication", "prox_values", epochs=3, batch_size=10, lr=0.003, unroll=None)
    configs = [dataclasses.replace(config, seed=s) for s in (0, 1)]
    datasets = data["distribute"][:2]
    for ds, c in zip(datasets, configs):
        train(ds, c, tmp_path / f"alone-{c.seed}", progress=False)
    # Seed 0 stopped after one epoch; seed 1 starts afresh beside it.
    train(datasets[0], dataclasses.replace(configs[0], epochs=1), tmp_path / "together-0", progress=False)
    train_seeds(datasets, configs, [tmp_path / "together-0", tmp_path / "together-1"], resume=[True, False], progress=False)
    for s in (0, 1):
        _same_files(tmp_path / f"alone-{s}", tmp_path / f"together-{s}")


def test_train_seeds_refuses_configs_that_differ_beyond_the_seed(data, tmp_path):
    ds = data["distribute"][0]
    a = TrainConfig("distributed", "all_sensors", epochs=1)
    with pytest.raises(ValueError, match="may differ only in seed and init"):
        train_seeds([ds, ds], [a, dataclasses.replace(a, lr=0.1, seed=1)], [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="out_dirs must be 2 different folders"):
        train_seeds([ds, ds], [a, dataclasses.replace(a, seed=1)], [tmp_path / "a", tmp_path / "a"])
    with pytest.raises(ValueError, match="networks stack only with one kind"):
        StackedNets([make_model("distributed", "all_sensors"), make_model("communication", "all_sensors")])


def test_stacked_layers_are_each_networks_own_at_every_size():
    # Every row count from a last batch of one sample to a whole validation split, the shapes of
    # the three networks' layers: the stacked MLP's outputs and gradients are each network's own.
    for n_in, hidden, n_out in ((7, 10, 1), (16, 10, 2), (2, 32, 2)):
        nets = []
        for k in range(3):
            torch.manual_seed(k)
            nets.append(nn.Sequential(nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                      nn.Linear(hidden, n_out)))  # fmt: skip
        for rows in (*range(1, 50), 64, 70, 96, 100, 128, 1000):
            x, g = torch.randn(3, rows, n_in), torch.randn(3, rows, n_out)
            for net in nets:
                net.zero_grad()
            out = _StackedUnrolled(nets)(x)
            out.backward(g)
            grads = [[p.grad.clone() for p in net.parameters()] for net in nets]
            for k, net in enumerate(nets):
                net.zero_grad()
                alone = net(x[k].clone())
                alone.backward(g[k].clone())
                assert torch.equal(alone, out[k]), (n_in, hidden, rows, k)
                assert all(torch.equal(p.grad, q) for p, q in zip(net.parameters(), grads[k])), (n_in, hidden, rows, k)


def test_dagger_seeds_are_dagger_alone(data, tmp_path):
    config = TrainConfig("communication", "prox_values", epochs=1, batch_size=10, lr=0.003, unroll=None)
    plan = DaggerConfig(rounds=1, runs=3, warm_start=True, round_epochs=1, select="best", validation_runs=3)
    demos = data["distribute"][:2]
    configs = [dataclasses.replace(config, seed=s) for s in (0, 1)]
    alone = [dagger(d, c, plan, tmp_path / f"alone-{c.seed}", progress=False) for d, c in zip(demos, configs)]
    together = dagger_seeds(demos, configs, plan, [tmp_path / f"together-{s}" for s in (0, 1)], progress=False)
    for s, (a, t) in enumerate(zip(alone, together)):
        assert a.selected == t.selected
        # The files name their folders; the weights are the same bits.
        for ra, rt in zip(a.rounds, t.rounds):
            wa, wt = (torch.load(r["model"], weights_only=True)["state_dict"] for r in (ra, rt))
            assert all(torch.equal(wa[k], wt[k]) for k in wa), (s, ra["round"])
        assert [r["validation"] for r in a.rounds] == [r["validation"] for r in t.rounds]


def _results(root, seeds, names):
    drop = {"seconds", "collect_seconds", "all_seconds", "trained_with_seeds"}
    out = {}
    for s in seeds:
        for n in names:
            r = json.loads((root / f"seed-{s}" / "experiments" / n / "results.json").read_text())
            r["train"] = {k: v for k, v in r["train"].items() if k not in drop}
            r.pop("long_rows", None)
            out[s, n] = {k: v for k, v in r.items() if k not in drop}
    return out


def test_reproduce_batches_seeds_by_default_and_the_flag_turns_it_off(tmp_path, monkeypatch):
    monkeypatch.setitem(PRESETS, "tiny", Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5,),
                                                scaling_runs=2))  # fmt: skip
    base = ["reproduce", "d1", "v1", "--preset", "tiny", "--seeds", "0-1", "--jobs", "1"]
    assert main([*base, "--root", str(tmp_path / "batched")]) == 0
    assert main([*base, "--root", str(tmp_path / "alone"), "--no-batch-seeds"]) == 0
    batched = _results(tmp_path / "batched", (0, 1), ("d1", "v1"))
    assert batched == _results(tmp_path / "alone", (0, 1), ("d1", "v1"))
    record = json.loads((tmp_path / "batched" / "seed-1" / "experiments" / "v1" / "results.json").read_text())
    assert record["trained_with_seeds"] == 2
    assert "trained_with_seeds" not in json.loads((tmp_path / "alone" / "seed-1" / "experiments" / "v1" / "results.json").read_text())
    # Finished seeds are reused whichever way they trained.
    assert reproduce(["d1", "v1"], PRESETS["tiny"], tmp_path / "alone", seeds=[0, 1], jobs=1, progress=False).is_file()
