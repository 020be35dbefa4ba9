"""Networks, masks, losses, saving and ONNX export (imitation.models, imitation.training, imitation.export)."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from imitation.evaluation import closed_loop, make_controller
from imitation.export import export_onnx
from imitation.features import heard
from imitation.models import ColourNet, CommunicationNet, DistributedNet, load_model, make_model, save_model
from imitation.training import distributed_samples, sequence_loss, sequence_samples
from thymio_swarm_env import ColourEnv
from thymio_swarm_env.tasks.rows import RowSpec


def _batch(n_max=7, steps=3, seed=0):
    """Two rows padded to n_max robots: one of N = 5 and one of N = n_max."""
    g = torch.Generator().manual_seed(seed)
    inner = torch.zeros(2, n_max, dtype=torch.bool)
    inner[0, 1:4] = True
    inner[1, 1 : n_max - 1] = True
    return TensorDict(
        {
            "sensing": torch.rand(2, steps, n_max, 7, generator=g),
            "target": torch.randn(2, steps, n_max, generator=g),
            "inner": inner,
            "step_mask": torch.ones(2, steps, dtype=torch.bool),
        },
        batch_size=[2],
    )


def _sizes(model):
    return [tuple(p.shape) for p in model.parameters()]


def test_architectures_follow_spec():
    assert _sizes(DistributedNet("all_sensors")) == [(10, 14), (10,), (10, 10), (10,), (1, 10), (1,)]
    assert _sizes(CommunicationNet("prox_values")) == [(10, 9), (10,), (10, 10), (10,), (2, 10), (2,)]
    assert _sizes(ColourNet()) == [(10, 2), (10,), (10, 10), (10,), (2, 10), (2,)]


@torch.no_grad()
def test_masks_hide_padding_ends_and_finished_steps():
    torch.manual_seed(0)
    model = CommunicationNet("prox_values")
    batch = _batch()
    garbage = batch.clone()
    pad = ~batch["inner"]  # the ends and the padding
    garbage["sensing"][:, :, :, :][pad[:, None, :].expand(-1, 3, -1)] = 1e3
    garbage["target"][pad[:, None, :].expand(-1, 3, -1)] = -1e3
    out, msg = model.unroll(batch["sensing"], batch["inner"], 3, torch.Generator().manual_seed(1))
    out_g, _ = model.unroll(garbage["sensing"], garbage["inner"], 3, torch.Generator().manual_seed(1))
    inner = batch["inner"][:, None, :].expand(-1, 3, -1)
    torch.testing.assert_close(out[inner], out_g[inner])
    assert (out[~inner] == 0).all() and (msg[~inner] == 0).all()
    loss = sequence_loss(model, batch, torch.Generator().manual_seed(1))
    assert float(loss) == pytest.approx(
        float(sequence_loss(model, garbage, torch.Generator().manual_seed(1)))
    )
    # A step past the end of a run does not count either.
    cut = batch.clone()
    cut["step_mask"][0, 2] = False
    cut["target"][0, 2] = 1e3
    late = batch.clone()
    late["step_mask"][0, 2] = False
    assert float(sequence_loss(model, cut, torch.Generator().manual_seed(1))) == pytest.approx(
        float(sequence_loss(model, late, torch.Generator().manual_seed(1)))
    )


def test_loss_over_sequences_of_several_lengths_matches_the_full_unroll():
    # Batches of whole runs mix lengths; the loss skips the steps past the longest sequence, which
    # must give the loss and gradients of unrolling every padded step with the masks.
    torch.manual_seed(0)
    model = CommunicationNet("prox_values")
    batch = _batch(steps=5)
    batch["step_mask"][0, 2:] = False  # a run of 2 steps
    batch["step_mask"][1, 3:] = False  # a run of 3 steps
    loss = sequence_loss(model, batch, torch.Generator().manual_seed(1))
    grads = torch.autograd.grad(loss, list(model.parameters()))
    out, _ = model.unroll(batch["sensing"], batch["inner"], 5, torch.Generator().manual_seed(1))
    weight = (batch["inner"][:, None, :] & batch["step_mask"][:, :, None]).float()
    full = (((out - batch["target"]) ** 2) * weight).sum() / weight.sum()
    torch.testing.assert_close(loss, full)
    for a, b in zip(grads, torch.autograd.grad(full, list(model.parameters())), strict=True):
        torch.testing.assert_close(a, b)
    # The third step of the longer run counts: changing its target changes the loss.
    changed = batch.clone()
    changed["target"][1, 2] += 1.0
    assert float(sequence_loss(model, changed, torch.Generator().manual_seed(1))) != pytest.approx(float(loss))


def test_messages_flow_between_neighbours_only():
    torch.manual_seed(0)
    model = CommunicationNet("prox_values")
    batch = _batch()
    changed = batch.clone()
    changed["sensing"][1, 0, 1] += 1.0  # robot 1 of row 1 senses something else at step 0
    a, _ = model.unroll(batch["sensing"], batch["inner"], 3, torch.Generator().manual_seed(2))
    b, _ = model.unroll(changed["sensing"], changed["inner"], 3, torch.Generator().manual_seed(2))
    moved = (a - b).abs() > 0
    assert moved[1, 0].nonzero().flatten().tolist() == [1]  # step 0: itself only
    # Step 1: its message reaches its front neighbour (robot 0 is an end); step 2: back to it, and on.
    assert moved[1, 1].nonzero().flatten().tolist() == [2]
    assert moved[1, 2].nonzero().flatten().tolist() == [1, 3]
    assert not moved[0].any()  # the other row never hears it


def _dataset_td(runs=3, steps=6, n_max=6):
    g = torch.Generator().manual_seed(0)
    inner = torch.zeros(runs, steps, n_max, dtype=torch.bool)
    inner[..., 1:4] = True
    valid = torch.ones(runs, steps, dtype=torch.bool)
    valid[0, 4:] = False
    valid[1, 1:] = False
    return TensorDict(
        {
            "prox_values": torch.rand(runs, steps, n_max, 7, generator=g) * 4000,
            "prox_comm": torch.rand(runs, steps, n_max, 7, generator=g) * 4000,
            "speed": torch.randn(runs, steps, n_max, generator=g),
            "goal_colour": torch.zeros(runs, steps, n_max, dtype=torch.int64),
            "inner": inner,
            "valid": valid,
        },
        batch_size=[runs, steps],
    )


def test_samples_take_agents_and_recorded_steps_only():
    td = _dataset_td()
    samples = distributed_samples(td, "all_sensors")
    assert len(samples) == 3 * (4 + 1 + 6)
    assert samples["observation"].shape[-1] == 14 and float(samples["observation"].max()) <= 4.0
    seqs = sequence_samples(td, "prox_values", 2)
    # Windows of 2 recorded steps, stride 1: 3 + 0 + 5, and the 1-step run as one masked window.
    assert len(seqs) == 3 + 1 + 5
    assert seqs["step_mask"].sum(1).tolist().count(1) == 1
    whole = sequence_samples(td, "prox_values", None)
    assert len(whole) == 3 and whole["step_mask"].sum(1).tolist() == [4, 1, 6]


@pytest.mark.parametrize(
    "kind,input_name",
    [("distributed", "prox_comm"), ("communication", "all_sensors"), ("colour", "messages")],
)
def test_saved_model_reloads_identically(tmp_path, kind, input_name):
    torch.manual_seed(3)
    model = make_model(kind, input_name)
    save_model(model, tmp_path / "m.pt")
    again = load_model(tmp_path / "m.pt", kind=kind)
    for (k, v), (k2, v2) in zip(model.state_dict().items(), again.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)


def test_model_file_that_does_not_match_is_reported(tmp_path):
    save_model(DistributedNet("all_sensors"), tmp_path / "m.pt")
    with pytest.raises(ValueError, match="holds a 'distributed' network, expected 'communication'"):
        load_model(tmp_path / "m.pt", kind="communication")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    payload["input"] = "prox_values"  # 7 inputs, but the weights have 14
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="does not match the distributed network reading prox_values"):
        load_model(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a model file"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError, match="no model file"):
        load_model(tmp_path / "absent.pt")


def test_onnx_export_computes_the_same_step(tmp_path):
    from onnx.reference import ReferenceEvaluator

    torch.manual_seed(0)
    model = CommunicationNet("prox_values")
    path = export_onnx(model, tmp_path / "c.onnx")
    x = np.random.default_rng(0).random((5, 9), dtype=np.float32)
    speed, message = ReferenceEvaluator(str(path)).run(None, {"x": x})
    with torch.no_grad():
        expected_speed, expected_message = model.cell(torch.as_tensor(x[:, :7]), torch.as_tensor(x[:, 7:]))
    np.testing.assert_allclose(speed, expected_speed.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(message, expected_message.numpy(), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="is a folder: give the path of the .onnx file"):
        export_onnx(model, tmp_path)


def test_straight_through_quantisation_is_the_payload_with_identity_gradient():
    from imitation.models import quantise, quantise_straight_through

    m = torch.tensor([0.0, 0.0004, 0.3, 0.99999], requires_grad=True)
    q = quantise_straight_through(m)
    assert quantise(m).tolist() == [0, 0, 307, 1023]
    assert q.tolist() == pytest.approx([0.0, 0.0, 307 / 1024, 1023 / 1024])
    q.sum().backward()
    assert m.grad.tolist() == [1.0, 1.0, 1.0, 1.0]


def test_unrolled_mlp_matches_the_modules_bit_for_bit():
    from imitation.models import _Unrolled

    torch.manual_seed(0)
    model = CommunicationNet("all_sensors")
    x = torch.randn(4, 7, 16, requires_grad=True)
    expected = model.net(x)
    (expected**2).sum().backward()
    grads = [p.grad.clone() for p in model.parameters()] + [x.grad.clone()]
    model.zero_grad()
    x.grad = None
    got = _Unrolled(model.net)(x)
    (got**2).sum().backward()
    assert torch.equal(got, expected)
    assert all(torch.equal(a, b) for a, b in zip([p.grad for p in model.parameters()] + [x.grad], grads))


def _plain_unroll(model, sensing, inner, steps, generator, quantise, links):
    """The unroll as docs/networks.md defines it, op by op through the modules: messages padded,
    sliced and stacked, the rounding in no_grad, the ends' payload added at every step."""
    padded_inner = torch.nn.functional.pad(inner, (1, 1))
    ends = model.end_message / 1024 * ((padded_inner[:, :-2] | padded_inner[:, 2:]) & ~inner).float()
    mask = inner.float()
    messages = torch.rand(inner.shape, generator=generator) * mask
    if quantise:
        with torch.no_grad():
            step = torch.floor(messages * 1024).clamp(0, 2047) / 1024 - messages
        messages = messages + step
    messages = messages + ends
    outputs, sent = [], []
    for t in range(steps):
        padded = torch.nn.functional.pad(messages, (1, 1))
        incoming = torch.stack([padded[..., :-2], padded[..., 2:]], dim=-1)
        if links is not None:
            incoming = incoming * links[:, t]
        x = incoming if sensing is None else torch.cat([sensing[:, t], incoming], dim=-1)
        raw, message = model.net(x).unbind(-1)
        out = torch.sigmoid(raw) if model.kind == "colour" else raw
        messages = torch.sigmoid(message) * mask
        if quantise:
            with torch.no_grad():
                step = torch.floor(messages * 1024).clamp(0, 2047) / 1024 - messages
            messages = messages + step
        messages = messages + ends
        outputs.append(out)
        sent.append(messages)
    return torch.stack(outputs, dim=1) * mask[:, None], torch.stack(sent, dim=1)


@pytest.mark.parametrize("kind, quantise, links, end_message", [
    ("communication", False, False, 0), ("communication", True, False, 0), ("communication", True, True, 0),
    ("communication", True, False, 5), ("colour", True, False, 0), ("colour", True, True, 2047),
])  # fmt: skip
def test_unroll_is_the_plain_definition_bit_for_bit(kind, quantise, links, end_message):
    """The unroll's shortcuts (neighbours by one matrix product, no zero added, the rounding on a
    detached view) give the same outputs, messages and gradients, to the bit, as the plain steps."""
    torch.manual_seed(0)
    model = make_model(kind, "messages" if kind == "colour" else "prox_values", end_message=end_message)
    batch = _batch(n_max=9, steps=12, seed=3)
    sensing = None if kind == "colour" else batch["sensing"]
    heard_links = None
    if links:
        heard_links = (torch.rand(2, 12, 9, 2, generator=torch.Generator().manual_seed(4)) > 0.3).float()
    results = []
    for unroll in (_plain_unroll, type(model).unroll):
        model.zero_grad()
        generator = torch.Generator().manual_seed(5)
        out, sent = unroll(model, sensing, batch["inner"], 12, generator, quantise, heard_links)
        ((out - batch["target"]) ** 2).sum().backward()
        results.append([out, sent] + [p.grad.clone() for p in model.parameters()])
    assert results[0][1].abs().sum() > 0 and all(g.abs().sum() > 0 for g in results[0][2:])
    assert all(torch.equal(a, b) for a, b in zip(*results))


def test_distributed_forward_is_the_modules_bit_for_bit():
    """The MLP applied without its modules' calls gives the modules' speeds to the bit, for a batch
    of robots (training) and for rows of robots (deployment)."""
    torch.manual_seed(0)
    model = DistributedNet("all_sensors")
    for x in (torch.randn(50, 14), torch.randn(4, 9, 14)):
        got = model(x)
        assert got.shape == x.shape[:-1]
        assert torch.equal(got, model.net(x).squeeze(-1))


def test_straight_through_quantisation_reads_exactly_the_payload_everywhere():
    from imitation.models import quantise, quantise_straight_through

    m = torch.cat([torch.rand(100_000), torch.linspace(-3, 3, 10_001), torch.arange(1025) / 1024])
    m = torch.cat([m, torch.nextafter(m, torch.tensor(9.0)), torch.nextafter(m, torch.tensor(-9.0))])
    assert torch.equal(quantise_straight_through(m), quantise(m).float() / 1024)


def test_sensed_links_keep_an_unheard_neighbours_message_out():
    """With robot 2's front link silent, nothing robot 4 senses reaches robots 0-2; all links heard is the chain."""
    torch.manual_seed(0)
    model = CommunicationNet("prox_values")
    batch = _batch(steps=6)
    changed = batch.clone()
    changed["sensing"][1, 0, 4] += 1.0
    links = torch.ones(2, 6, 7, 2)
    chain, _ = model.unroll(batch["sensing"], batch["inner"], 6, torch.Generator().manual_seed(2))
    heard_all, _ = model.unroll(batch["sensing"], batch["inner"], 6, torch.Generator().manual_seed(2), links=links)
    assert torch.equal(chain, heard_all)
    links[1, :, 2, 1] = 0.0
    a, _ = model.unroll(batch["sensing"], batch["inner"], 6, torch.Generator().manual_seed(2), links=links)
    b, _ = model.unroll(changed["sensing"], changed["inner"], 6, torch.Generator().manual_seed(2), links=links)
    moved = ((a - b).abs() > 0)[1].any(0)
    assert moved.nonzero().flatten().tolist() == [3, 4, 5]
    c, _ = model.unroll(changed["sensing"], changed["inner"], 6, torch.Generator().manual_seed(2))
    assert ((chain - c).abs() > 0)[1, :, 2].any()  # in a chain it does reach robot 2


def test_heard_links_are_the_messages_the_simulator_delivers():
    """A free gap of 50 cm is beyond communication's 47.75 cm reach; at 0.1 cm the robot behind is
    in the blind spot of the one in front (docs/robot-model.md#communication)."""
    env = ColourEnv(n_robots=6, end_message=1, sensor_noise=False, motor_noise=False)
    env.reset(options={"gaps": [8.0, 0.1, 50.0, 8.0, 8.0]})
    action = {a: {"colour": 1, "message": 1} for a in env.agents}
    obs, *_ = env.step(action)
    for agent, expected in {"thymio_1": [1, 0], "thymio_2": [1, 0], "thymio_3": [0, 1], "thymio_4": [1, 1]}.items():
        got = heard(torch.as_tensor(obs[agent]["prox_comm"]))
        assert got.tolist() == expected == (obs[agent]["messages"] > 0).astype(float).tolist(), agent


def test_the_ends_payload_is_the_networks_in_training_and_in_the_simulator(tmp_path):
    """The ends send the model's `end_message` in the unroll, and its controller has the
    simulator's end robots broadcast the same payload."""
    torch.manual_seed(0)
    model = make_model("colour", "messages", end_message=1500)
    inner = _batch()["inner"]
    _, sent = model.unroll(None, inner, 4, torch.Generator().manual_seed(0), quantise=True)
    assert torch.all(sent[0, :, [0, 4]] == 1500 / 1024) and torch.all(sent[0, :, 5:] == 0)
    assert torch.all(sent[1, :, [0, 6]] == 1500 / 1024)
    save_model(model, tmp_path / "m.pt")
    assert load_model(tmp_path / "m.pt").end_message == 1500
    td = closed_loop(make_controller("colour", "colour", model=model), "colour", RowSpec(5, 8.0), 2, seed=0, max_steps=3)
    received = td["messages"][:, 1:, :, :]  # after the first step: what was broadcast during it
    assert torch.all(received[:, :, 1, 0] == 1500) and torch.all(received[:, :, 3, 1] == 1500)
    with pytest.raises(ValueError, match=r"end_message must be an integer payload in 0 ... 2047"):
        make_model("colour", "messages", end_message=2048)
    with pytest.raises(ValueError, match="the distributed network sends no messages"):
        make_model("distributed", "prox_values", end_message=1)
