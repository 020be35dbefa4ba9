"""Checks of the values users hand the simulator: clear errors that name the value."""

from __future__ import annotations

import numpy as np


def shaped(
    name: str, value: object, shape: tuple[int, ...], dtype: type | None = float, strict: bool = False
) -> np.ndarray:
    """`value` as an array of `shape` (the same object if it already is one), broadcast from a
    scalar or a smaller shape unless `strict`."""
    try:
        array = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r}") from None
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r}")
    if array.shape == shape:
        return array
    if strict:
        raise ValueError(f"{name} must have shape {shape} (one row per robot), got {array.shape}")
    try:
        return np.broadcast_to(array, shape)
    except ValueError:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}") from None


def check_finite(name: str, value: np.ndarray) -> None:
    """Raise a ValueError naming the robots whose rows of `value` are not all finite."""
    if not np.all(np.isfinite(value)):
        bad = np.flatnonzero(~np.isfinite(np.asarray(value, dtype=float).reshape(len(value), -1)).all(axis=1))
        raise ValueError(
            f"{name} must be finite; robot(s) {bad.tolist()} have {np.asarray(value)[bad].tolist()}"
        )


def check_seed(seed: object) -> object:
    """`seed`, unchanged, if it is None or an integer >= 0 (what seeds a numpy generator), else a
    ValueError that says so."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    return seed
