"""The simulator against ground truth measured in Enki (tests/data/enki/).

Each gap sweep is rebuilt as Enki's was: robot A at the origin, robot B in front or behind at a
free gap g, both facing +x with motors at 0, one step of 0.1 s, then A's (and B's) readings.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import read_csv

from thymio_swarm_env.sim import World

SIDES = {"front": 1.0, "back": -1.0}


def pair_world(gap: float, side: str, *, noise: bool = False, seed: int = 0, comm: bool = False) -> World:
    world = World(seed=seed, sensor_noise=noise, motor_noise=False)
    world.add_robots([(0.0, 0.0), (SIDES[side] * (gap + 11.0), 0.0)])
    if comm:
        world.comm_enabled[:] = True
        world.comm_tx[:] = [111, 222]
    world.step(0.1)
    return world


def event_from(world: World, receiver: int) -> tuple[int, np.ndarray, int]:
    rows = np.flatnonzero(world.comm_receiver == receiver)
    if len(rows) == 0:
        return 0, np.zeros(7), 0
    return len(rows), world.comm_intensities[rows[0]], int(world.comm_payload[rows[0]])


@pytest.mark.parametrize("side", SIDES)
def test_proximity_matches_enki_without_noise(enki_dir, side):
    rows = read_csv(enki_dir / f"enki_prox_{side}_nonoise.csv")
    assert len(rows) == 81
    for row in rows:
        ours = pair_world(row["gap_cm"], side).prox_values[0]
        enki = np.array([row[f"prox{i}"] for i in range(7)])
        assert np.array_equal(ours == 0, enki == 0), (row["gap_cm"], ours, enki)
        np.testing.assert_allclose(ours, enki, rtol=5e-3, err_msg=f"gap {row['gap_cm']}")


@pytest.mark.parametrize("side", SIDES)
def test_communication_matches_enki_without_noise(enki_dir, side):
    rows = read_csv(enki_dir / f"enki_comm_{side}_nonoise.csv")
    assert len(rows) == 221
    for row in rows:
        world = pair_world(row["gap_cm"], side, comm=True)
        for receiver, prefix, n_col, sender_tx in (
            (0, "int", "n_events_A", 222),
            (1, "B_int", "n_events_B", 111),
        ):
            n_events, ours, payload = event_from(world, receiver)
            enki = np.array([row[f"{prefix}{i}"] for i in range(7)])
            where = f"{side} gap {row['gap_cm']} receiver {receiver}"
            assert n_events == row[n_col], where
            assert np.array_equal(ours > 0, enki > 0), (where, ours, enki)
            assert np.abs(ours - enki).max() <= 2, (where, ours, enki)
            if n_events:
                assert payload == sender_tx
        # Enki's per-sensor payloads of the event A received.
        enki_payloads = np.array([row[f"payload{i}"] for i in range(7)])
        event = world.events_of(0)
        ours_payloads = np.array(event[0].payloads) if event else np.zeros(7)
        assert np.array_equal(ours_payloads, enki_payloads), row["gap_cm"]


@pytest.mark.parametrize("side", SIDES)
def test_proximity_range_limits(side):
    """docs/robot-model.md#proximity-sensors: side sensors see a robot ahead up to 7.5 cm, the centre one up to 11.25 cm, the
    back ones up to 10.5 cm."""

    def last_seen(sensor: int) -> float:
        gaps = np.arange(0, 20.01, 0.25)
        seen = [g for g in gaps if pair_world(g, side).prox_values[0, sensor] > 0]
        return max(seen)

    if side == "front":
        assert last_seen(2) == 11.25
        assert last_seen(1) == last_seen(3) == 7.5
    else:
        assert last_seen(5) == last_seen(6) == 10.5


def test_every_reading_is_zero_or_above_cutoff():
    world = World(seed=3, sensor_noise=True, motor_noise=False)
    rng = np.random.default_rng(0)
    world.add_robots(rng.uniform(-40, 40, (30, 2)), rng.uniform(-np.pi, np.pi, 30))
    world.step(0.1)
    v = world.prox_values
    assert np.all((v == 0) | ((v >= 1000) & (v <= 4505)))
    assert (v > 0).any()


def test_communication_reach_and_blind_spot():
    """One slice reaches 45.98 cm, several reach the 48 cm limit; a robot almost touching the one
    in front does not hear it, while it is heard."""
    heard_at = [g for g in np.arange(40, 50, 0.25) if event_from(pair_world(g, "front", comm=True), 0)[0]]
    assert max(heard_at) == 47.75
    touching = pair_world(0.1, "front", comm=True)
    assert event_from(touching, 0)[0] == 0
    assert event_from(touching, 1)[0] == 1


NOISE_CASES = [("prox", side, g) for side in SIDES for g in (0.0, 0.5, 2.0, 5.0, 8.0)] + [
    ("comm", side, g) for side in SIDES for g in (0.0, 5.0, 15.0, 30.0, 40.0)
]


@pytest.mark.parametrize("kind,side,gap", NOISE_CASES)
def test_noise_spread_matches_enki(enki_noise, kind, side, gap):
    """Repeated noisy readings: zeros stay 0, and the spread is Enki's sd of 2.87.

    Enki's own reference has 20 samples per sensor (sd 1.6 ... 3.8), too few to pin the sd down;
    we take 400 and check their sd against the model's 2.87 and their mean against Enki's.
    """
    enki = enki_noise[f"{kind}_{side}_g{gap}"]["same_world_steps"]
    world = World(seed=11, sensor_noise=True, motor_noise=False)
    world.add_robots([(0.0, 0.0), (SIDES[side] * (gap + 11.0), 0.0)])
    if kind == "comm":
        world.comm_enabled[:] = True
    samples = []
    for _ in range(400):
        world.step(0.1)
        samples.append(world.prox_values[0] if kind == "prox" else event_from(world, 0)[1])
    samples = np.array(samples)
    enki_mean = np.array(enki["mean"])
    zero = enki_mean == 0
    assert np.all(samples[:, zero] == 0)
    max_value = 4505 if kind == "prox" else 4600
    for i in np.flatnonzero(~zero):
        ours = samples[:, i]
        assert abs(ours.mean() - enki_mean[i]) < 3.0, (i, ours.mean(), enki_mean[i])
        if enki_mean[i] < max_value - 10:
            # 400 samples: the sd of the sd is about 0.1; comm readings are truncated to ints.
            assert 2.87 - 0.4 < ours.std() < 2.87 + 0.4, (i, ours.std())
        else:
            assert ours.std() < 2.87 + 0.4
