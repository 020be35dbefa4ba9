"""Running one episode of a task with a controller, recording what evaluation and plots need."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Policy = Callable[[dict[str, Any], Any], dict[str, Any]]


@dataclass
class Episode:
    """One recorded episode; per-observation arrays have T+1 rows (the reset included).

    Attributes:
        positions: (T+1, N) x of every robot (cm); goals: (N,) cm.
        colours: (T+1, N) colour shown (-1 none); goal_colours: (N,).
        messages: (T+1, N) payload each robot broadcast before that observation.
        rewards: (T, N-2) per agent.
        terminated, truncated: how the episode ended.
        frames: rendered RGB frames, when asked for.
    """

    positions: np.ndarray
    goals: np.ndarray
    colours: np.ndarray
    goal_colours: np.ndarray
    messages: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.rewards)

    def inner_distances(self) -> np.ndarray:
        """(T+1, N-2) |x - goal| of the inner robots (cm)."""
        return np.abs(self.positions - self.goals)[:, 1:-1]


def run_episode(env: Any, policy: Policy, seed: int | None = None, options: dict | None = None, render: bool = False) -> Episode:
    """Reset `env` and step it with `policy(observations, env)` until no agents are left.

    Args:
        env: a task env (parallel API), or a wrapper of one.
        render: collect `env.render()` frames (the env needs render_mode="rgb_array").
    """
    observations, _ = env.reset(seed=seed, options=options)
    base = env.unwrapped
    records, rewards, frames = [base.state_dict()], [], []
    if render:
        frames.append(env.render())
    terminations: dict = {}
    truncations: dict = {}
    while env.agents:
        observations, reward, terminations, truncations, _ = env.step(policy(observations, env))
        records.append(base.state_dict())
        rewards.append(list(reward.values()))
        if render:
            frames.append(env.render())
    return Episode(
        positions=np.array([r["positions"][:, 0] for r in records]),
        goals=records[0]["goals"],
        colours=np.array([r["colours"] for r in records]),
        goal_colours=records[0]["goal_colours"],
        messages=np.array([r["messages"] for r in records]),
        rewards=np.array(rewards),
        terminated=any(terminations.values()),
        truncated=any(truncations.values()),
        frames=frames,
    )
