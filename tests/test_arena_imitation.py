"""2-D imitation: datasets of the 2-D tasks, the pooled-message network, its training and deployment
(imitation.dataset, imitation.collect, imitation.arena_rollouts, imitation.arena_models,
imitation.arena_training), on real files, the real simulator and the real env."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from imitation.arena_evaluation import controller, evaluate
from imitation.arena_models import (
    ArenaPolicy,
    arena_policy,
    decode_message,
    encode_message,
    load_arena_model,
    make_arena_model,
    save_arena_model,
)
from imitation.arena_rollouts import arena_env, record_episode
from imitation.arena_training import (
    ArenaTrainConfig,
    agreement_loss,
    imitation_loss,
    learning_rate,
    step_weights,
    train_arena,
)
from imitation.collect import _collect_chunks, collect
from imitation.dataset import DatasetConfig, DatasetError, check_manifest, load_dataset
from imitation.training import CheckpointError
from thymio_swarm_env.envs.torchrl import GROUP
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.layouts import ArenaSpec

HOPS = DatasetConfig("hops", ArenaSpec(n_robots=6, width=110.0, height=60.0, start="chain"), runs=6, seed=3, batch_rows=3,
                     max_steps=12)  # fmt: skip


@pytest.fixture(scope="module")
def hops_dataset(tmp_path_factory) -> Path:
    return collect(HOPS, tmp_path_factory.mktemp("hops"), progress=False, workers=1)


def test_a_2d_dataset_holds_the_record_and_the_experts_actions(hops_dataset: Path) -> None:
    ds = load_dataset(hops_dataset)
    assert ds.config == HOPS and ds.task == "hops" and ds.config.arena
    assert tuple(ds.data.batch_size) == (6, 12) and ds.meta["shape"] == [6, 12, 6]
    d = ds.data
    for key in ("prox_values", "prox_comm", "message_payload", "message_intensity", "source", "message_sender", "positions",
                "angles", "colours", "messages", "hops", "arena", "index", "mask", "expert_colour", "expert_message",
                "run_id", "step", "solved", "valid"):  # fmt: skip
        assert key in d.keys(), key  # noqa: SIM118 (a TensorDict iterates its batch)
    assert d["run_id"][:, 0].tolist() == list(range(6)) and d["step"][0].tolist() == list(range(12))
    assert bool(d["valid"].all())
    # The omniscient expert shows the colour of the true hop distance of the recorded links.
    hops = d["hops"].long()
    assert torch.equal(d["expert_colour"], torch.where(hops >= 0, hops % 3, 0))
    # The links point at robots of the same arena, and a robot heard at a sensor was sensed there.
    sender = d["message_sender"]
    assert int(sender.max()) < 6 and bool(((sender >= 0) == (d["message_intensity"] > 0)).all())


def test_a_2d_dataset_is_the_same_for_any_workers_and_refuses_an_edit(hops_dataset: Path, tmp_path: Path) -> None:
    two = collect(HOPS, tmp_path / "two", progress=False, workers=2)
    assert load_dataset(two).meta["checksum_sha256"] == load_dataset(hops_dataset).meta["checksum_sha256"]
    target = two / "data" / "positions.memmap"
    raw = bytearray(target.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    target.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="checksum"):
        load_dataset(two)


def test_an_interrupted_2d_collection_resumes_from_its_chunks(hops_dataset: Path, tmp_path: Path, caplog) -> None:
    clean = load_dataset(hops_dataset).meta["checksum_sha256"]
    for case in ("kept", "damaged"):
        # What a collection stopped after its first chunk leaves.
        root = tmp_path / case
        partial = root / f"{HOPS.name}.partial"
        partial.mkdir(parents=True)
        _collect_chunks(HOPS, partial, [0], lambda k, runs: None)
        if case == "damaged":
            target = partial / "chunk_00000" / "data" / "message_sender.memmap"
            target.write_bytes(target.read_bytes()[:-8])
        caplog.clear()
        done = collect(HOPS, root, progress=False, workers=1)
        assert load_dataset(done).meta["checksum_sha256"] == clean and not partial.exists()
        assert ("chunk_00000 fails its check" in caplog.text) == (case == "damaged")


def test_the_demonstrations_replayed_score_as_the_expert(tmp_path: Path) -> None:
    # One chunk of the task's whole episode: the collection's env is the evaluation's, arena for arena.
    task = get_task("majority")
    config = DatasetConfig("majority", ArenaSpec(n_robots=5, width=70.0, height=70.0), runs=4, seed=2, batch_rows=4,
                           max_steps=task.max_cycles)  # fmt: skip
    ds = load_dataset(collect(config, tmp_path, progress=False, workers=1))

    class Replay:
        def __init__(self, env) -> None:
            self.t = 0

        def __call__(self, td):
            action = {k: ds.data[f"expert_{k}"][:, self.t].clone() for k in ("colour", "message")}
            td.set((GROUP, "action"), TensorDict(action, batch_size=td.get((GROUP, "observation")).batch_size))
            self.t += 1
            return td

    replayed = evaluate("majority", Replay, runs=4, seed=2, layout=config.rows)
    expert = evaluate("majority", controller("omniscient"), runs=4, seed=2, layout=config.rows)
    assert replayed.scores["solved_at_end"].tolist() == expert.scores["solved_at_end"].tolist() == [1.0] * 4
    assert np.array_equal(replayed.scores["reward_per_agent_step"], expert.scores["reward_per_agent_step"])
    assert ds.data["solved"][:, -1].tolist() == [True] * 4


def test_a_new_version_of_a_task_collects_its_own_demonstrations(hops_dataset: Path, monkeypatch) -> None:
    # A 2-D dataset's name carries its task's version, so a release whose expert or rules changed
    # never trains on the demonstrations of the one before, collected into the same root.
    assert hops_dataset.name.startswith("hops-v0_omniscient_")
    before = (hops_dataset / "meta.json").read_bytes()
    monkeypatch.setattr(get_task("hops"), "version", 1)
    again = collect(HOPS, hops_dataset.parent, progress=False, workers=1)
    assert again.parent == hops_dataset.parent and again.name == hops_dataset.name.replace("hops-v0_", "hops-v1_", 1)
    assert load_dataset(again).config == HOPS and (hops_dataset / "meta.json").read_bytes() == before
    # A folder named as before names carried versions holds the version of that time (hops v0):
    # its manifest passes while the task is at v0 and is refused, naming both versions, after.
    meta = {**json.loads(before), "name": HOPS.unversioned_name}
    with pytest.raises(DatasetError, match="demonstrations of hops v0 .* this package runs hops v1"):
        check_manifest(meta, hops_dataset / "meta.json")
    monkeypatch.setattr(get_task("hops"), "version", 0)
    assert HOPS.legacy_name == HOPS.unversioned_name != HOPS.name
    assert check_manifest(meta, hops_dataset / "meta.json") == HOPS


def test_2d_dataset_configs_check_their_settings() -> None:
    with pytest.raises(ValueError, match="controller of task 'hops' must be one of"):
        DatasetConfig("hops", controller="manual")
    with pytest.raises(ValueError, match="must be an ArenaSpec"):
        DatasetConfig("spread", rows=HOPS.rows.n_robots)
    with pytest.raises(ValueError, match="stop_when_done must be False"):
        DatasetConfig("spread", stop_when_done=True)
    assert DatasetConfig("spread").max_steps == 250 and DatasetConfig("spread").rows == get_task("spread").default_layout
    assert DatasetConfig.from_json(json.loads(json.dumps(HOPS.to_json()))) == HOPS


def test_payloads_code_messages_apart_from_nothing_said() -> None:
    m = torch.tensor([0.0, 0.3, 1.0])
    assert encode_message(m).tolist() == [1, 1 + round(0.3 * 1024), 1025]
    assert decode_message(torch.tensor([0, 1, 1025])).tolist() == [0.0, 0.0, 1.0]


@pytest.mark.parametrize(("task", "gated", "averaging"), [("majority_moving", True, False), ("hops", False, False), ("majority", True, True)])
def test_the_training_unroll_is_what_the_robots_run(task: str, gated: bool, averaging: bool) -> None:
    """Unrolled through the recorded links, the network computes, step for step, the actions and
    messages it took in closed loop: the links, the timing of messages, `sent` (and the mean
    heard) and the quantisation of training are deployment's."""
    torch.manual_seed(0)
    model = make_arena_model(task, gated=gated, averaging=averaging)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(3.0)  # messages that vary over robots and time
    env = arena_env(task, get_task(task).default_layout, 2, 0, max_steps=15)
    episode = record_episode(env, ArenaPolicy(model, env), 15)
    with torch.no_grad():
        out = model.unroll(episode.to_dict())
    assert len(set(episode["expert_message"].flatten().tolist())) > 10
    assert torch.equal(encode_message(out["message"]), episode["expert_message"])
    assert torch.equal(out["colour_logits"].argmax(-1), episode["expert_colour"])
    if task == "majority_moving":
        assert torch.equal(out["wheels"][..., 0], episode["expert_left"])


def test_an_averaging_message_is_the_mean_heard_where_the_network_says_so() -> None:
    """With its gate shut (z = 0) and its mix at the mean (a = 1), an averaging network sends the
    mean of the messages it hears, over the sensors that hear one, and its own last message where
    none does; with the mix at 0 it sends the plain gated network's message."""
    torch.manual_seed(3)
    model = make_arena_model("majority", gated=True, averaging=True)
    payload = torch.tensor([[1 + 256, 0, 1 + 768, 0, 0, 1 + 512, 0], [0] * 7])
    obs = {"prox_values": torch.zeros(2, 7), "prox_comm": torch.zeros(2, 7), "message_payload": payload,
           "message_intensity": (payload > 0) * 3000.0, "opinion": torch.tensor([[1.0], [0.0]]), "sent": torch.tensor([[1.0 + 900], [1.0 + 100]])}  # fmt: skip
    with torch.no_grad():
        model.out.bias[-3], model.out.bias[-2] = 50.0, -50.0  # a -> 1, z -> 0
        m = model.observe(obs)["message"]
        assert m.tolist() == pytest.approx([0.5, 100 / 1024], abs=1e-6)  # (0.25 + 0.75 + 0.5) / 3; nothing heard: its own
        model.out.bias[-3] = -50.0  # a -> 0: the candidate alone, as the plain network's
        plain = make_arena_model("majority", gated=True)
        plain.load_state_dict({k: v if v.shape == plain.state_dict()[k].shape else torch.cat([v[:-3], v[-2:]]) for k, v in model.state_dict().items()})
        assert torch.allclose(model.observe(obs)["message"], plain.observe(obs)["message"], atol=1e-6)


def test_the_twin_never_hears_a_message() -> None:
    torch.manual_seed(1)
    twin = make_arena_model("majority", communicate=False)
    env = arena_env("majority", get_task("majority").default_layout, 2, 0, max_steps=5)
    episode = record_episode(env, ArenaPolicy(twin, env), 5).to_dict()
    noisy = {**episode, "message_payload": torch.randint(1, 1025, episode["message_payload"].shape).float()}
    with torch.no_grad():
        assert torch.equal(twin.observe(episode)["colour_logits"], twin.observe(noisy)["colour_logits"])
    assert int(episode["expert_message"].abs().sum()) == 0


def test_a_model_file_records_its_task_and_is_checked(tmp_path: Path) -> None:
    model = make_arena_model("hops", hidden=8, encoder=4)
    save_arena_model(model, tmp_path / "model.pt")
    back = load_arena_model(tmp_path / "model.pt", task="hops")
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), back.state_dict().values()))
    with pytest.raises(ValueError, match="expected task 'spread'"):
        load_arena_model(tmp_path / "model.pt", task="spread")
    payload = torch.load(tmp_path / "model.pt", weights_only=True)
    torch.save({**payload, "format_version": 99}, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="format 99"):
        load_arena_model(tmp_path / "future.pt")
    torch.save({**payload, "hidden": 9}, tmp_path / "resized.pt")
    with pytest.raises(ValueError, match="does not match"):
        load_arena_model(tmp_path / "resized.pt")


def test_training_configs_name_the_bad_setting() -> None:
    for change, name in (({"lr": 0}, "lr"), ({"epochs": 0}, "epochs"), ({"bptt": 0}, "bptt"), ({"hidden": 2}, "hidden"),
                         ({"task": "distribute"}, "task"), ({"communicate": 1}, "communicate"),
                         ({"gated": True}, "gated must be False for task 'hops'"), ({"weighting": "late"}, "weighting"),
                         ({"agreement": -0.5}, "agreement"), ({"task": "spread", "agreement": 1.0}, "no colour"),
                         ({"task": "majority", "averaging": True}, "averaging must be False unless gated"), ({"averaging": 1}, "averaging"),
                         ({"schedule": "linear"}, "schedule must be one of"),
                         ({"task": "majority", "gated": True, "averaging": True, "communicate": False}, "no-communication twin")):  # fmt: skip
        with pytest.raises(ValueError, match=name):
            ArenaTrainConfig(**{"task": "hops", **change})


def test_the_agreement_term_counts_the_links_whose_robots_disagree() -> None:
    """At step 0 robots 0 and 2 are sure of colour 0, robot 1 of colour 1; at step 1 all of colour
    0. 0 hears 1, 1 hears 0 and 2, 2 hears 0 (at two sensors); robot 3 is padding and its links do
    not count: of the ten links, the three of step 0 that join robot 1 to another disagree."""
    first = torch.tensor([[30.0, 0.0], [0.0, 30.0], [30.0, 0.0], [0.0, 30.0]])
    logits = torch.stack([first, torch.tensor([30.0, 0.0]).expand(4, 2)]).view(1, 2, 4, 2)
    sender = torch.full((1, 2, 4, 7), -1)
    sender[0, :, 0, 0], sender[0, :, 1, :2], sender[0, :, 2, 3:5], sender[0, :, 3, 0] = 1, torch.tensor([0, 2]), 0, 1
    mask = torch.tensor([1.0, 1.0, 1.0, 0.0]).expand(1, 2, 4)
    assert float(agreement_loss(logits, sender, mask)) == pytest.approx(3 / 10)
    assert float(agreement_loss(torch.zeros(1, 2, 4, 2), sender, mask)) == 0.0  # all unsure: all agree


def test_the_agreement_option_adds_its_term_and_is_left_out_at_zero() -> None:
    torch.manual_seed(0)
    model = make_arena_model("majority", gated=True)
    env = arena_env("majority", get_task("majority").default_layout, 2, 0, max_steps=8)
    episode = record_episode(env, ArenaPolicy(model, env), 8).to_dict()
    with torch.no_grad():
        plain = imitation_loss(model, episode, weighting="ramp")
        both = imitation_loss(model, episode, weighting="ramp", agreement=2.0)
        term = agreement_loss(model.unroll(episode)["colour_logits"], episode["message_sender"], step_weights(episode["mask"], "ramp"))
    assert float(term) > 0
    assert float(both) == pytest.approx(float(plain) + 2.0 * float(term), rel=1e-6)
    assert "agreement" not in ArenaTrainConfig("majority").to_json()  # the files of runs without it are unchanged
    config = ArenaTrainConfig("majority", agreement=2.0)
    assert ArenaTrainConfig.from_json(config.to_json()) == config


def test_the_averaging_option_is_left_out_at_its_default_and_kept_in_model_files(tmp_path: Path) -> None:
    assert "averaging" not in ArenaTrainConfig("majority", gated=True).to_json()  # the files of runs without it are unchanged
    config = ArenaTrainConfig("majority", gated=True, averaging=True)
    assert ArenaTrainConfig.from_json(config.to_json()) == config and config.model().averaging
    save_arena_model(config.model(), tmp_path / "averaging.pt")
    assert load_arena_model(tmp_path / "averaging.pt").averaging
    # A file written before the option existed has no "averaging": it is the plain network.
    payload = torch.load(tmp_path / "averaging.pt", weights_only=True)
    plain = make_arena_model("majority", gated=True)
    del payload["averaging"]
    torch.save({**payload, "state_dict": plain.state_dict()}, tmp_path / "older.pt")
    assert not load_arena_model(tmp_path / "older.pt").averaging
    # And a plain network writes no such key, as before the option.
    save_arena_model(plain, tmp_path / "plain.pt")
    assert "averaging" not in torch.load(tmp_path / "plain.pt", weights_only=True)


def test_training_is_seeded_keeps_the_best_weights_and_resumes(hops_dataset: Path, tmp_path: Path) -> None:
    ds = load_dataset(hops_dataset)
    config = ArenaTrainConfig("hops", hidden=8, encoder=4, epochs=4, batch_size=2)
    a = train_arena(ds, config, tmp_path / "a", progress=False)
    b = train_arena(ds, config, tmp_path / "b", progress=False)
    assert (tmp_path / "a" / "model.pt").read_bytes() == (tmp_path / "b" / "model.pt").read_bytes()
    assert a.history[-1]["train_loss"] < a.history[0]["train_loss"]
    assert a.best_val_loss == min(h["val_loss"] for h in a.history)
    assert json.loads((tmp_path / "a" / "train_config.json").read_text())["dataset"] == ds.meta["name"]
    # Two epochs, then two more on resume: the same bits as four at once.
    train_arena(ds, dataclasses.replace(config, epochs=2), tmp_path / "c", progress=False)
    train_arena(ds, config, tmp_path / "c", resume=True, progress=False)
    assert all(torch.equal(x, y) for x, y in zip(load_arena_model(tmp_path / "c" / "model.pt").state_dict().values(),
                                                 load_arena_model(b.model_path).state_dict().values()))  # fmt: skip
    with pytest.raises(CheckpointError, match="lr"):
        train_arena(ds, dataclasses.replace(config, lr=0.1), tmp_path / "c", resume=True, progress=False)


def test_a_cosine_schedule_lowers_the_rate_to_nearly_0_and_fixes_the_epochs(hops_dataset: Path, tmp_path: Path) -> None:
    config = ArenaTrainConfig("hops", hidden=8, encoder=4, epochs=4, batch_size=2, lr=0.01, schedule="cosine")
    # lr (1 + cos(pi e / 4)) / 2 for e = 0 ... 3
    assert [learning_rate(config, e) for e in range(4)] == pytest.approx([0.01, 0.0085355, 0.005, 0.0014645], rel=1e-4)
    assert learning_rate(dataclasses.replace(config, schedule="constant"), 3) == 0.01
    assert "schedule" not in ArenaTrainConfig("hops").to_json()  # the files of runs without it are unchanged
    assert ArenaTrainConfig.from_json(config.to_json()) == config
    ds = load_dataset(hops_dataset)
    cosine = train_arena(ds, config, tmp_path / "cosine", progress=False)
    constant = train_arena(ds, dataclasses.replace(config, schedule="constant"), tmp_path / "constant", progress=False)
    # The same first epoch, at the same rate; then the rates part.
    assert cosine.history[0]["train_loss"] == constant.history[0]["train_loss"]
    assert cosine.history[-1]["train_loss"] != constant.history[-1]["train_loss"]
    state = torch.load(tmp_path / "cosine" / "checkpoint.pt", weights_only=True)["optimiser"]
    assert state["param_groups"][0]["lr"] == pytest.approx(learning_rate(config, 3))
    # Going on to more epochs would change the rates of those already run: refused.
    with pytest.raises(CheckpointError, match="epochs"):
        train_arena(ds, dataclasses.replace(config, epochs=6), tmp_path / "cosine", resume=True, progress=False)


def test_a_trained_network_runs_in_the_evaluation(hops_dataset: Path, tmp_path: Path) -> None:
    ds = load_dataset(hops_dataset)
    result = train_arena(ds, ArenaTrainConfig("hops", hidden=8, encoder=4, epochs=1), tmp_path, progress=False)
    episodes = evaluate("hops", arena_policy(load_arena_model(result.model_path)), runs=3, seed=5, layout=HOPS.rows, record=True)
    assert set(np.unique(episodes.colours)) <= {-1, 0, 1, 2}
    assert episodes.messages.min() >= 1  # every robot says something, 1 + round(m * 1024)
    with pytest.raises(ValueError, match="task 'hops'"):
        arena_policy(load_arena_model(result.model_path))(arena_env("spread", get_task("spread").default_layout, 1, 0))


# majority_moving: wheels, colour, the task's own field and `sent`; majority: the averaging message.
@pytest.mark.parametrize(("task", "settings"), [("majority_moving", {}), ("majority", {"gated": True, "averaging": True})])
def test_the_exported_step_runs_in_onnxruntime_as_in_torch(tmp_path: Path, task: str, settings: dict) -> None:
    ort = pytest.importorskip("onnxruntime")
    from imitation.export import export_onnx, step_input_names, step_output_names

    torch.manual_seed(2)
    model = make_arena_model(task, **settings)
    env = arena_env(task, get_task(task).default_layout, 2, 0, max_steps=8)
    episode = record_episode(env, ArenaPolicy(model, env), 8)
    path = export_onnx(model, tmp_path / "step.onnx")
    session = ort.InferenceSession(str(path))
    # Observations the robots met, one robot and step per row of the batch.
    flat = {k: episode[k].reshape(-1, *episode[k].shape[3:]).float() for k in step_input_names(model)}
    flat = {k: v[:, None] if v.dim() == 1 else v for k, v in flat.items()}
    outputs = session.run(None, {k: v.numpy() for k, v in flat.items()})
    with torch.no_grad():
        expected = model.observe(flat)
    for name, got in zip(step_output_names(model), outputs):
        np.testing.assert_allclose(got, expected[name].numpy(), rtol=1e-5, atol=1e-5)
    # What the robots sent is what the exported graph's message encodes to.
    sent = encode_message(torch.as_tensor(outputs[-1]))
    assert torch.equal(sent, episode["expert_message"].reshape(-1))


def test_a_dagger_round_records_the_learners_states_with_the_experts_labels(tmp_path: Path) -> None:
    from imitation.arena_dagger import collect_arena_round

    ds = load_dataset(collect(HOPS, tmp_path / "demos", progress=False, workers=1))
    torch.manual_seed(0)
    save_arena_model(make_arena_model("hops", hidden=8, encoder=4), tmp_path / "model.pt")
    rounds = {b: collect_arena_round(tmp_path / "model.pt", ds, tmp_path / f"round_{b}", k=1, beta_=b, seed=20_001, runs=3,
                                     batch_rows=3) for b in (0.0, 1.0)}  # fmt: skip
    for b, r in rounds.items():
        d = r.data
        assert r.meta["dagger"]["beta"] == b and d["expert_colour"].shape == (3, 12, 6)
        hops = d["hops"].long()
        assert torch.equal(d["expert_colour"], torch.where(hops >= 0, hops % 3, 0))  # the expert labels every state
        shown = d["colours"][:, 1:].long()  # the colour shown at t + 1 is the one chosen at t
        agrees = float((shown == d["expert_colour"][:, :-1]).float().mean())
        assert (agrees == 1.0) == (b == 1.0), agrees
        # The messages are the learner's, whoever drives.
        assert int(d["messages"][:, 1:].min()) >= 1
    # The same round again is reused; a round of another schedule in its folder is refused.
    from imitation.dagger import DaggerError

    again = collect_arena_round(tmp_path / "model.pt", ds, tmp_path / "round_1.0", k=1, beta_=1.0, seed=20_001, runs=3, batch_rows=3)
    assert again.meta["checksum_sha256"] == rounds[1.0].meta["checksum_sha256"]
    with pytest.raises(DaggerError):
        collect_arena_round(tmp_path / "model.pt", ds, tmp_path / "round_1.0", k=1, beta_=0.5, seed=20_001, runs=3, batch_rows=3)


def test_the_command_collects_trains_evaluates_and_exports_a_2d_network(tmp_path: Path, capsys) -> None:
    from imitation.cli import main

    root = tmp_path / "datasets"
    base = ["--n-robots", "5", "--width", "100", "--height", "60"]
    assert main(["collect", "--task", "hops", *base, "--runs", "3", "--batch-rows", "3", "--max-steps", "6", "--root", str(root),
                 "--workers", "1"]) == 0  # fmt: skip
    dataset = capsys.readouterr().out.strip().splitlines()[-1]
    assert load_dataset(dataset).config.rows == ArenaSpec(5, 100.0, 60.0, 0, "chain")
    out = tmp_path / "model"
    assert main(["train", "--dataset", dataset, "--model", "arena-silent", "--epochs", "1", "--hidden", "8", "--out", str(out)]) == 0
    assert not load_arena_model(out / "model.pt", task="hops").communicate
    assert main(["evaluate", "--model", str(out / "model.pt"), *base, "--runs", "2", "--seed", "7"]) == 0
    results = json.loads((out / "evaluation" / "results.json").read_text())
    assert set(results["closed_loop"]) == {"omniscient", "relay", "silent", "arena-silent"} and results["seed"] == 7
    assert results["closed_loop"]["omniscient"]["final_reward"] == 1.0
    assert main(["export", "--model", str(out / "model.pt")]) == 0 and (out / "model.onnx").is_file()
    capsys.readouterr()
    for argv, message in ((["collect", "--task", "hops", "--controller", "gossip", "--root", str(root)], "controller of task 'hops'"),
                          (["collect", "--task", "hops", "--avg-gap", "8", "--root", str(root)], "--avg-gap sets a row's gaps"),
                          (["train", "--dataset", dataset, "--model", "colour"], "--model must be one of"),
                          (["evaluate", "--model", str(out / "model.pt"), "--width", "3"], "width must be a number of cm"),
                          (["evaluate", "--model", str(out / "model.pt"), "--max-steps", "5"], "whole episode")):  # fmt: skip
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
