"""The pool's order: the longest experiments go first, so that the grid does not end on one long job."""

from imitation.experiments.grid import EXPERIMENTS, PRESETS, order
from imitation.experiments.run import _expected_cost


def test_communication_networks_of_the_longest_rows_go_first_and_distributed_ones_last():
    ranked = sorted(order(), key=lambda name: _expected_cost(name, PRESETS["fast"]))
    kinds = [EXPERIMENTS[n].model for n in ranked]
    assert kinds == ["communication"] * 18 + ["colour"] * 9 + ["distributed"] * 18
    # c18 (variable N up to the scaling study's rows) first, then the N = 8 rows before the N = 5 ones.
    assert ranked[0] == "c18"
    assert [EXPERIMENTS[n].rows.n_max for n in ranked[:18]] == sorted(
        (EXPERIMENTS[n].rows.n_max for n in ranked[:18]), reverse=True
    )


def test_experiments_with_more_dagger_rounds_go_first():
    ranked = sorted(order(), key=lambda name: _expected_cost(name, PRESETS["beyond"]))
    # c18 and d18 run eight rounds, the other distribute networks five.
    assert ranked[:2] == ["c18", "d18"]
    assert [EXPERIMENTS[n].model for n in ranked[2:19]] == ["communication"] * 17
