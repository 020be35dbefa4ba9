"""What every batched task core shares: the seeding rule, the checks of actions, the layout of the state.

`RowsCore` (tasks/core.py) and `ArenaCore` (tasks/arena_core.py) both derive from `BatchedCore`, and
the views (envs/) read any core through its interface: ``configure``, ``counts``, ``agent_offset``,
``num_envs``, ``n_max``, ``n_agents``, ``max_cycles``, ``mask``, ``agent_mask``, ``n``, ``run_id``,
``steps``, ``rewards``, ``solved``, ``terminated``, ``truncated``, ``world``, ``seed``, ``reset``,
``check_actions``, ``action_bounds``, ``step``, ``state`` and ``state_limits``.

Seeding: env slot b draws the runs first_run + b, first_run + b + B, ... of the seed, in the order
of its resets. When every slot is reset at once the world's noise comes from (seed, run of slot 0, B);
random initial payloads come from (seed, run of the first slot reset, slots reset, 1).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from .arguments import check_int
from .rows import RobotCounts

#: A per-robot field of a global state: (name, width, low, high).
StateField = tuple[str, int, float, float]


def fresh_seed() -> int:
    """A seed drawn from the operating system, in 0 ... 2**63 - 1."""
    return int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))


class BatchedCore:
    """The parts of a batched core that do not depend on the task's geometry. A subclass sets
    `task`, `config` (with ``first_run``), `num_envs` and `agent_mask`, and calls `seed` in its
    constructor."""

    task: Any
    config: Any
    num_envs: int
    world: Any
    #: Agent slot j is robot j + agent_offset: the first and last `agent_offset` robots of an
    #: episode are not agents (a row's two ends).
    agent_offset: ClassVar[int] = 0

    @staticmethod
    def configure(task: type, config: Any, kwargs: Mapping[str, Any]) -> tuple[Any, Any]:
        """The task built with its options and the config, from a view's keyword arguments."""
        raise NotImplementedError

    @property
    def counts(self) -> RobotCounts:
        """The bounds of the episodes' number of robots."""
        raise NotImplementedError

    def state_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (S,) float32 of a slot's `state()`."""
        raise NotImplementedError

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None) -> None:
        """Reseed: the next reset of env slot b draws run first_run + b again."""
        self.seed_value = check_int("seed", fresh_seed() if seed is None else seed, 0)
        self.resets = np.zeros(self.num_envs, dtype=np.int64)

    def first_run_of(self, which: np.ndarray) -> np.ndarray:
        """The runs the next resets of the env slots `which` draw."""
        return self.config.first_run + which + self.resets[which] * self.num_envs

    def world_seed(self, runs: np.ndarray) -> int:
        """The seed of the noise of a world built by a reset of every slot, whose runs are `runs`."""
        return np.random.SeedSequence([self.seed_value, int(runs[0]), self.num_envs]).generate_state(1)[0]

    def message_rng(self, runs: np.ndarray) -> np.random.Generator:
        """The generator of the random initial payloads of a reset of the slots whose runs are `runs`."""
        return np.random.default_rng([self.seed_value, int(runs[0]), len(runs), 1])

    # ------------------------------------------------------------------ reset
    def _runs_to_start(self, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The slots `rows` (B,) bool to reset (all when None, and at the first reset: there is no
        episode yet to keep going), their indices and the runs they draw, counted as drawn; None
        when no slot is to be reset."""
        b = self.num_envs
        first = self.world is None
        rows = np.ones(b, dtype=bool) if rows is None or first else np.asarray(rows, dtype=bool).reshape(b)
        if not rows.any():
            return None
        which = np.flatnonzero(rows)
        runs = self.first_run_of(which)
        self.resets[which] += 1
        return rows, which, runs

    def _finish_rows(self, rows: np.ndarray, which: np.ndarray) -> None:
        """Episode counters and the first observation of the slots just reset, after the sensing."""
        self.steps[which] = 0
        self.rewards[which] = 0.0
        self.terminated[which] = False
        self.truncated[which] = False
        self._observe(rows)
        self.solved[which] = self.task.solved(self)[which]

    # ------------------------------------------------------------------ actions
    @property
    def agent_mask(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (fields,) of an action, as float32 spaces hold them."""
        fields = self.task.action_fields
        # As float32 spaces hold them, so that a sampled 16.6f passes.
        low = np.array([f.low for f in fields], dtype=np.float32).astype(float)
        high = np.array([f.high for f in fields], dtype=np.float32).astype(float)
        return low, high

    @property
    def _discrete(self) -> np.ndarray:
        return np.array([f.discrete for f in self.task.action_fields], dtype=bool)

    def check_actions(self, values: np.ndarray, clip: bool) -> tuple[np.ndarray, tuple[int, int, int] | None]:
        """The agents' actions (B, agents, fields) checked against the fields' bounds, integer fields
        rounded; with `clip`, out-of-bounds values are clipped to the bounds (NaN is never valid).

        Returns the actions and, where one is out of bounds, (env slot, agent slot, field) of the first.
        """
        low, high = self.action_bounds
        present = self.agent_mask[..., None]
        if clip:
            # To the exact bounds (16.6, not float32's 16.6000004), as the motors clamp.
            exact_low = np.array([f.low for f in self.task.action_fields], dtype=float)
            exact_high = np.array([f.high for f in self.task.action_fields], dtype=float)
            values = np.where(np.isnan(values), values, np.clip(values, exact_low, exact_high))
        bad = present & (~np.isfinite(values) | (values < low) | (values > high))
        if bad.any():
            return values, tuple(int(i) for i in np.argwhere(bad)[0])
        discrete = self._discrete
        if discrete.any():
            values = values.copy()
            values[..., discrete] = np.rint(values[..., discrete])
        return values, None


def field_bounds(fields: tuple[StateField, ...], n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the per-robot `fields` of a state over n_max robots, field-major."""
    low = np.concatenate([np.full(w * n_max, lo) for _, w, lo, _ in fields])
    high = np.concatenate([np.full(w * n_max, hi) for _, w, _, hi in fields])
    return low, high


def split_fields(state: np.ndarray, fields: tuple[StateField, ...], n_max: int) -> tuple[dict[str, np.ndarray], int]:
    """The named per-robot `fields` of state vectors (..., S): (..., n_max, w) for a width w > 1,
    (..., n_max) for the others; and the column where they end."""
    out, start = {}, 0
    for name, width, _, _ in fields:
        part = state[..., start : start + width * n_max]
        out[name] = part.reshape(*state.shape[:-1], n_max, width) if width > 1 else part
        start += width * n_max
    return out, start
