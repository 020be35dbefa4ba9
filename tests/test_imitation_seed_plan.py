"""The seed plan (imitation.seeds): no two purposes share a row, the rows that did not move are where
they were, and the pipeline draws its rows from the plan."""

from __future__ import annotations

import itertools

import pytest

from imitation import seeds
from imitation.experiments.grid import EXPERIMENTS, PRESETS, dataset_config, long_dataset_config

SEEDS = range(10)
ROUNDS = range(1, 17)


def _seeds_of_each_purpose() -> dict[str, set[int]]:
    return {
        "demonstrations": {seeds.demonstrations(s) for s in SEEDS},
        "evaluation": {seeds.evaluation(s) for s in SEEDS},
        "dagger validation": {seeds.dagger_validation(s) for s in SEEDS},
        "dagger rounds": {seeds.dagger_round(s, k) for s in SEEDS for k in ROUNDS},
        "rl training": {seeds.rl_training(s) for s in SEEDS},
        "rl validation": {seeds.rl_validation(s) for s in SEEDS},
        "studies' held-out rows": {seeds.held_out(s) for s in SEEDS},
    }


def test_no_two_purposes_share_a_seed_for_seeds_0_to_9_and_rounds_0_to_16():
    # A row is drawn from (seed, run): purposes on different seeds never share one.
    purposes = _seeds_of_each_purpose()
    for (a, sa), (b, sb) in itertools.combinations(purposes.items(), 2):
        assert not sa & sb, f"{a} and {b} share seeds {sorted(sa & sb)}"
    # Within one purpose, every seed (and DAgger round) has rows of its own.
    assert len(purposes["dagger rounds"]) == len(SEEDS) * len(ROUNDS)
    assert all(len(v) == len(SEEDS) for k, v in purposes.items() if k != "dagger rounds")


def test_every_seed_of_a_reproduction_stays_inside_its_purposes_range():
    last = seeds.SEEDS - 1
    ranges = [
        (seeds.demonstrations(0), seeds.demonstrations(last)),
        (seeds.evaluation(0), seeds.evaluation(last)),
        (seeds.dagger_validation(0), seeds.dagger_round(last, seeds.MAX_ROUNDS - 1)),
        (seeds.rl_training(0), seeds.rl_training(last)),
        (seeds.rl_validation(0), seeds.rl_validation(last)),
    ]
    for (_, high), (low, _) in itertools.pairwise(ranges):
        assert high < low
    assert ranges[-1][1] < seeds.END


def test_the_rows_of_datasets_evaluation_and_dagger_did_not_move():
    # Their seeds are those every dataset and imitation result was made with, so those stay valid.
    assert [seeds.demonstrations(s) for s in (0, 3)] == [0, 3]
    assert [seeds.evaluation(s) for s in (0, 3)] == [10_000, 10_003]
    assert seeds.dagger_round(0, 1) == 20_001 and seeds.dagger_round(2, 5) == 20_205
    assert seeds.dagger_validation(3) == 20_300
    assert seeds.held_out(0) == 10_100  # the studies' figures in the docs were measured on these


def test_the_grid_draws_its_demonstrations_from_the_plan():
    for name in ("d1", "c18", "v9"):
        assert dataset_config(EXPERIMENTS[name], PRESETS["beyond"], 4).seed == seeds.demonstrations(4)
    assert long_dataset_config(EXPERIMENTS["v9"], PRESETS["beyond"], 4).seed == seeds.demonstrations(4)


@pytest.mark.parametrize(
    ("call", "message"),
    [(lambda: seeds.evaluation(10_000), r"seed must be an integer in 0 \.\.\. 9999"),
     (lambda: seeds.rl_training(-1), "seed must be an integer in 0 .* got -1"),
     (lambda: seeds.demonstrations(True), "got True"),
     (lambda: seeds.dagger_round(0, 0), r"k must be a DAgger round, an integer in 1 \.\.\. 99, got 0"),
     (lambda: seeds.dagger_round(0, 100), "got 100")],
)  # fmt: skip
def test_a_seed_outside_the_plan_is_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call()
