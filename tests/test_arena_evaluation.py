"""The shared closed-loop evaluation of the 2-D tasks (imitation/arena_evaluation.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imitation.arena_evaluation import HEADLINE, controller, coverage_cm, evaluate, headline


def test_coverage_of_one_robot_in_a_square_is_the_mean_distance_to_its_centre() -> None:
    # The mean distance from a uniform point of a square of side L to its centre is
    # L (sqrt(2) + ln(1 + sqrt(2))) / 6.
    side = 100.0
    got = coverage_cm(np.array([[[50.0, 50.0]]]), np.array([[True]]), np.array([[side, side]]))
    assert got[0] == pytest.approx(side * (math.sqrt(2) + math.log(1 + math.sqrt(2))) / 6, rel=1e-3)
    # Four robots at the centres of the quarters: each covers a square of half the side.
    quarters = np.array([[[25.0, 25.0], [75.0, 25.0], [25.0, 75.0], [75.0, 75.0], [0.0, 0.0]]])
    four = coverage_cm(quarters, np.array([[True] * 4 + [False]]), np.array([[side, side]]))
    assert four[0] == pytest.approx(got[0] / 2, rel=1e-3)


@pytest.mark.parametrize(
    ("task", "best", "worse"),
    [("majority", "omniscient", "silent"), ("hops", "omniscient", "silent"), ("spread", "omniscient", "repel")],
)
def test_the_expert_scores_best_and_the_scores_repeat(task: str, best: str, worse: str) -> None:
    score, higher = HEADLINE[task]
    expert = evaluate(task, controller(best), runs=6, seed=11, record=True)
    other = evaluate(task, controller(worse), runs=6, seed=11)
    if task != "spread":
        assert headline(task, expert) == 1.0 and expert.scores["solved_at_end"].all()
    assert (headline(task, expert) > headline(task, other)) == higher
    again = evaluate(task, controller(best), runs=6, seed=11)
    np.testing.assert_array_equal(again.scores[score], expert.scores[score])
    steps = expert.solved.shape[1]
    assert expert.positions.shape[:2] == (6, steps + 1) and expert.colours.shape[:2] == (6, steps)
    if task == "spread":
        start = coverage_cm(expert.positions[:, 0], expert.mask, expert.size)
        assert (expert.scores["coverage_cm"] < 0.7 * start).all()
