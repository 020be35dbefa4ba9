"""Closed-loop evaluation of any controller of a 2-D task (tasks/arena_core.py) on `make_vec_env`.

Every controller of a 2-D task is scored here, the same way: the task's own controllers (its
expert, its hand-written protocol, its silent one), imitation's networks and MAPPO's policies.
A controller is given as a *policy factory*: a callable that takes the `ArenaVecEnv` and returns a
torchrl policy (``td -> td`` writing ``("thymio", "action")``), such as
``lambda env: ArenaControllerPolicy(env, "gossip")``.

An evaluation runs `runs` episodes of (seed, run 0 ... runs - 1) in one batch, each for the task's
full `max_cycles` steps (never terminated when solved: a decision must hold, and a spread must
stay spread), noise on unless told. Its scores per episode:

| score                   | tasks            | meaning                                                    |
| ----------------------- | ---------------- | ---------------------------------------------------------- |
| `solved_at_end`         | all              | the task's success test holds at the last step             |
| `solved_ever`           | all              | it held at some step                                       |
| `final_reward`          | all              | mean reward per robot at the last step                     |
| `reward_per_agent_step` | all              | mean reward per robot and step                             |
| `coverage_cm`           | spread           | mean distance from a point of the arena to its nearest robot, at the end (`tasks.spread.coverage_cost`) |
| `final_distance_cm`     | spread           | mean distance of a robot to its assigned Voronoi point, at the end |

`HEADLINE` names the score each task is judged by, and whether higher is better.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from thymio_swarm_env import make_vec_env
from thymio_swarm_env.envs.arena_torchrl import ArenaControllerPolicy, ArenaVecEnv
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arena_core import ArenaConfig, ArenaTask
from thymio_swarm_env.tasks.layouts import ArenaSpec
from thymio_swarm_env.tasks.spread import coverage_cost

PolicyFactory = Callable[[ArenaVecEnv], Callable[[TensorDictBase], TensorDictBase]]

#: The score each 2-D task is judged by, and True where higher is better.
HEADLINE: dict[str, tuple[str, bool]] = {
    "spread": ("coverage_cm", False),
    "majority": ("solved_at_end", True),
    "majority_moving": ("solved_at_end", True),
    "hops": ("final_reward", True),
}


def arena_tasks() -> tuple[str, ...]:
    """The names of the registered 2-D tasks that have a headline score."""
    return tuple(name for name in HEADLINE if issubclass(get_task(name), ArenaTask))


def controller(name: str) -> PolicyFactory:
    """The policy factory of the controller `name` of a task's table."""
    return lambda env: ArenaControllerPolicy(env, name)


def coverage_cm(positions: np.ndarray, mask: np.ndarray, size: np.ndarray, obstacles: list[tuple] | None = None) -> np.ndarray:
    """The coverage cost (B,) cm of arenas of any sizes: `tasks.spread.coverage_cost` of each, the
    mean distance from a point of the free arena to its nearest robot (lower is better).

    Args:
        positions: (B, M, 2) robot centres in each arena's frame (cm); mask: (B, M) the real robots;
        size: (B, 2) each arena's (width, height); obstacles: per arena, its static obstacles.
    """
    return np.array([
        coverage_cost(positions[b : b + 1], mask[b : b + 1], float(w), float(h), tuple(obstacles[b]) if obstacles else ())[0]
        for b, (w, h) in enumerate(size)
    ])


@dataclass
class Episodes:
    """What an evaluation keeps.

    Attributes:
        task: the task's name. seed: the seed of the starts. scores: per score of the module's
            table, its value per episode (runs,).
        positions: (runs, steps + 1, M, 2) cm, from the start; colours, messages: (runs, steps, M)
            the LED codes shown and the payloads sent at each step; solved: (runs, steps); mask:
            (runs, M) the real robots; size: (runs, 2) the arenas' sides. Kept with ``record=True``.
    """

    task: str
    seed: int
    scores: dict[str, np.ndarray]
    positions: np.ndarray | None = None
    colours: np.ndarray | None = None
    messages: np.ndarray | None = None
    solved: np.ndarray | None = None
    mask: np.ndarray | None = None
    size: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, float]:
        """The mean of each score over the episodes."""
        return {k: float(np.mean(v)) for k, v in self.scores.items()}


def make_env(task: str, layout: ArenaSpec | None, runs: int, seed: int, *, noise: bool = True, **kwargs: Any) -> ArenaVecEnv:
    """The env of an evaluation: `runs` arenas of (seed, run 0 ... runs - 1), never terminated when
    solved, actions clipped to their bounds (a network's wheel speed may exceed them)."""
    config = ArenaConfig(layout=layout, sensor_noise=noise, motor_noise=noise, terminate_when_solved=False, clip_actions=True, **kwargs)
    return make_vec_env(task, runs, seed=seed, config=config)


def evaluate(
    task: str,
    policy: PolicyFactory,
    *,
    runs: int,
    seed: int,
    layout: ArenaSpec | None = None,
    noise: bool = True,
    record: bool = False,
) -> Episodes:
    """Run `policy` on `runs` episodes of `task` (its default layout unless `layout`) and score them.

    The same (task, policy, runs, seed, layout, noise) gives the same scores, bit for bit."""
    env = make_env(task, layout, runs, seed, noise=noise)
    act = policy(env)
    core = env.core
    steps = core.max_cycles
    reward = np.zeros(runs)
    solved = np.zeros((runs, steps), dtype=bool)
    keep: dict[str, list[np.ndarray]] = {"positions": [], "colours": [], "messages": []}
    td = env.reset()
    if record:
        keep["positions"].append(core.positions())
    with torch.no_grad():
        for t in range(steps):
            td = env.step(act(td))["next"]
            reward += core.rewards.sum(axis=1) / core.n
            solved[:, t] = core.solved
            if record:
                keep["positions"].append(core.positions())
                keep["colours"].append(np.where(core.mask, core.colours, -1))
                keep["messages"].append(core.sent[..., 0].copy())
    scores = {
        "solved_at_end": core.solved.astype(float),
        "solved_ever": solved.any(axis=1).astype(float),
        "final_reward": core.rewards.sum(axis=1) / core.n,
        "reward_per_agent_step": reward / steps,
    }
    if task == "spread":
        obstacles = [lay.obstacles for lay in core.layouts]
        scores["coverage_cm"] = coverage_cm(core.positions(), core.mask, core.size, obstacles)
        scores["final_distance_cm"] = np.array(
            [np.hypot(*(core.positions()[b] - core.goals[b]).T)[core.mask[b]].mean() for b in range(runs)]
        )
    out = Episodes(task, seed, scores)
    if record:
        out.positions = np.stack(keep["positions"], axis=1)
        out.colours = np.stack(keep["colours"], axis=1)
        out.messages = np.stack(keep["messages"], axis=1)
        out.solved, out.mask, out.size = solved, core.mask.copy(), core.size.copy()
    return out


def headline(task: str, episodes: Episodes) -> float:
    """The task's headline score (`HEADLINE`), the mean over the episodes."""
    return float(np.mean(episodes.scores[HEADLINE[task][0]]))
