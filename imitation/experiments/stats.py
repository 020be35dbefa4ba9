"""Statistics over seeds: Student-t confidence intervals of a mean, and of a paired difference.

A seed is one replicate of the whole pipeline (demonstrations, weights, evaluation rows), so the
figures of one experiment over seeds are independent draws, and an interval over them covers all of
that randomness. With n seeds the interval is mean ± t(n - 1) · s / √n, s the sample standard
deviation: exact for normal draws, and wider than the normal interval (t(2) = 4.30 for 3 seeds
against 1.96), as a few seeds need.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _scipy_stats

LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """The mean of `n` values and its confidence interval [low, high] (NaN bounds when n < 2)."""

    mean: float
    low: float
    high: float
    n: int
    level: float = LEVEL

    @property
    def half_width(self) -> float:
        """The ± of mean ± half_width."""
        return (self.high - self.low) / 2

    def excludes(self, value: float) -> bool:
        """Whether `value` lies outside the interval (never when there is no interval)."""
        return not math.isnan(self.low) and (value < self.low or value > self.high)

    def to_json(self) -> dict:
        """A JSON object; NaN bounds become null."""
        def num(v: float) -> float | None:
            return None if math.isnan(v) else v

        return {"mean": num(self.mean), "low": num(self.low), "high": num(self.high), "n": self.n,
                "level": self.level}  # fmt: skip


def t_interval(values: Sequence[float], level: float = LEVEL) -> Interval:
    """The Student-t confidence interval of the mean of `values` (independent draws)."""
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or len(x) == 0:
        raise ValueError(f"values must be a non-empty sequence of numbers, got {values!r}")
    if not np.isfinite(x).all():
        raise ValueError(f"values must be finite, got {values!r}")
    n, mean = len(x), float(x.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, n, level)
    half = float(_scipy_stats.t.ppf((1 + level) / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return Interval(mean, mean - half, mean + half, n, level)


def paired_difference(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> Interval:
    """The interval of the mean of b - a over pairs (a[i], b[i]) drawn together (the same seed)."""
    if len(a) != len(b):
        raise ValueError(f"paired values need the same number of each, got {len(a)} and {len(b)}")
    return t_interval(np.asarray(b, dtype=float) - np.asarray(a, dtype=float), level)


@dataclass(frozen=True)
class Claim:
    """Whether `b` beats `a` on one figure: the paired difference b - a and the verdict.

    verdict is "better" when the interval of the difference excludes 0 on b's side, "worse" when it
    excludes 0 on a's side, "within CI" when it holds 0, and "one seed" when there is no interval.
    """

    difference: Interval
    verdict: str

    @property
    def holds(self) -> bool:
        """b beats a beyond the confidence interval."""
        return self.verdict == "better"


def beats(a: Sequence[float], b: Sequence[float], *, higher_is_better: bool, level: float = LEVEL) -> Claim:
    """Whether b beats a beyond the confidence interval of their paired difference."""
    diff = paired_difference(a, b, level)
    if diff.n < 2:
        return Claim(diff, "one seed")
    if not diff.excludes(0.0):
        return Claim(diff, "within CI")
    return Claim(diff, "better" if (diff.mean > 0) == higher_is_better else "worse")
