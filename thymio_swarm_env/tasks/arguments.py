"""Checks of the tasks' arguments: each bad value gives a ValueError naming it and what is allowed."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def is_integral(v: Any) -> bool:
    """An int (not a bool), or a finite float with an integer value."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) or (
        isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer()
    )


def int_range(name: str, value: Any, minimum: int) -> tuple[int, int]:
    """An int or an inclusive (low, high) pair of ints, as a (low, high) tuple."""
    pair = value if isinstance(value, Sequence) and not isinstance(value, str) else (value, value)
    if len(pair) != 2 or not all(is_integral(v) for v in pair):
        raise ValueError(f"{name} must be an int >= {minimum} or a (low, high) pair of ints, got {value!r}")
    low, high = int(pair[0]), int(pair[1])
    if pair is not value and low < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if low < minimum or high < low:
        raise ValueError(f"{name} must be >= {minimum}, with low <= high for a range, got {value!r}")
    return low, high


def gap_range(value: Any) -> tuple[float, float, bool]:
    """avg_gap as (low, high, drawn): a fixed number, or a range of integers drawn per episode."""
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != 2 or not all(is_integral(v) for v in value):
            raise ValueError(f"avg_gap must be a finite number >= 0 (cm) or a (low, high) pair of ints, got {value!r}")
        low, high = int_range("avg_gap", value, 0)
        return float(low), float(high), True
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"avg_gap must be a finite number >= 0 (cm) or a (low, high) pair of ints, got {value!r}")  # noqa: TRY004 (bad input is a ValueError throughout)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"avg_gap must be a finite number >= 0 (cm), got {value!r}")
    return float(value), float(value), False


def check_int(name: str, value: Any, low: int, high: int | None = None) -> int:
    """`value` as an int in low ... high (no upper bound if `high` is None)."""
    ok = is_integral(value) and value >= low and (high is None or value <= high)
    if not ok:
        allowed = f">= {low}" if high is None else f"in {low} ... {high}"
        raise ValueError(f"{name} must be an int {allowed}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """`value`, one of the strings `choices`."""
    if not isinstance(value, str) or value not in choices:
        listed = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}" if len(choices) > 1 else repr(choices[0])
        raise ValueError(f"{name} must be {listed}, got {value!r}")
    return value



#: The largest run number a row may start from: run ids and their counters stay in int64.
MAX_RUN = 2**62


def check_bool(name: str, value: Any) -> bool:
    """`value`, a bool (numpy's too); 0, 1, None or a string are refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")  # noqa: TRY004 (bad input is a ValueError throughout)
    return bool(value)


def numeric(value: Any) -> np.ndarray | None:
    """`value` as a float array if it holds numbers (ints or floats; not bools, not strings), else None."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        return None
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return None
    if arr.dtype.kind not in "iuf":
        return None
    return arr.astype(float)


def check_action_array(name: str, value: np.ndarray, shape: tuple[int, ...], discrete: bool) -> np.ndarray:
    """An action field of a whole batch, `value`, as float64 of `shape`: numbers only (no bools),
    and for an integer field (`discrete`) only integral values (NaN and infinities are left to the
    bounds check, which names them)."""
    kind = "ints" if discrete else "numbers"
    if value.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold {kind} (an int or float tensor), got dtype {value.dtype}")
    if tuple(value.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(value.shape)}")
    out = value.astype(np.float64)
    if discrete:
        finite = np.isfinite(out)
        fractional = finite & (out != np.rint(out))
        if fractional.any():
            where = tuple(int(i) for i in np.argwhere(fractional)[0])
            raise ValueError(f"{name} must hold ints, got {float(out[where])!r} at index {where}")
    return out


def check_number_list(name: str, value: Any, low: int, high: int, unit: str) -> np.ndarray:
    """`value` as a flat float array of `low` ... `high` finite numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers ({unit}), got {value!r}") from None
    if arr.ndim != 1 or not low <= len(arr) <= high:
        n = f"{low}" if low == high else f"{low} ... {high}"
        raise ValueError(f"{name} must be a flat sequence of {n} numbers ({unit}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def check_mask(name: str, value: np.ndarray, shapes: Sequence[tuple[int, ...]]) -> np.ndarray:
    """`value`, a bool array of one of `shapes`."""
    wanted = " or ".join(str(tuple(s)) for s in shapes)
    if value.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool tensor of shape {wanted}, got dtype {value.dtype}")
    if tuple(value.shape) not in [tuple(s) for s in shapes]:
        raise ValueError(f"{name} must be a bool tensor of shape {wanted}, got shape {tuple(value.shape)}")
    return value
