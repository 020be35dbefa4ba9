"""The tasks' PettingZoo ids ("thymio/<task>-v<version>") and the ids of earlier versions, which
raise an error that says what changed, as PettingZoo's own retired versions do."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import pettingzoo
from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.deprecated_module import DeprecatedEnv

from ..tasks import TASKS, get_task, register_task
from ..tasks.arena_core import ArenaConfig, ArenaTask
from ..tasks.config import EnvConfig
from ..tasks.task import Task
from .arena_pettingzoo import ThymioArenaEnv
from .pettingzoo import ThymioRowEnv

#: What each retired version's user must know: (task, version) -> what changed since.
RETIRED = {
    ("distribute", 0): "v1 draws the row of run r from (seed, r), so a seed gives other rows and noise; "
    "the API is the same (docs/distribute.md, version history)",
    ("colour", 0): "v1 draws the row of run r from (seed, r), so a seed gives other rows and noise; v2 no "
    "longer ends an episode when every robot shows its goal colour: pass terminate_when_solved=True for "
    "that (docs/colour.md, version history)",
    ("spread", 0): "v1 adds the payload a robot broadcasts to its action (`message`) and the last one it "
    "sent to its observation (`sent`); v2's omniscient expert drives each robot to the centroid of its "
    "Voronoi cell (`centroids` in the state) instead of an assigned point, and an arena is solved at "
    "any centroidal Voronoi configuration of low cost, however turned (docs/spread.md, version history)",
    ("spread", 1): "v2's omniscient expert drives each robot to the centroid of its current Voronoi cell "
    "(`centroids`, new in the state and infos) instead of to the point of a global assignment, and an "
    "arena is solved at any centroidal Voronoi configuration of low cost, however turned (v1: every robot "
    "near its assigned point); the rewards are the same (docs/spread.md, version history)",
    ("colour", 1): "v2 no longer ends an episode when every robot shows its goal colour: pass "
    "terminate_when_solved=True for v1's episodes (docs/colour.md, version history)",
}


def parallel_env(task: str | type[Task], config: EnvConfig | ArenaConfig | None = None, **kwargs: Any) -> ThymioRowEnv | ThymioArenaEnv:
    """The parallel env of a task; the keywords are those of `ThymioRowEnv` (`ThymioArenaEnv` for a 2-D task)."""
    if issubclass(get_task(task), ArenaTask):
        return ThymioArenaEnv(task, config, **kwargs)
    return ThymioRowEnv(task, config, **kwargs)


def aec_env(task: str | type[Task], config: EnvConfig | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form (agents act in turn, the row advances after the last one)."""
    return parallel_to_aec(parallel_env(task, config, **kwargs))


def retired(task: str, version: int) -> Callable[..., Any]:
    """The entry point of a retired version: it raises a `DeprecatedEnv` (an ImportError) naming
    the current version and what changed."""
    current = TASKS[task].env_name()

    def env(*args: Any, **kwargs: Any) -> Any:
        raise DeprecatedEnv(f"thymio/{task}-v{version} is retired: use {current}. {RETIRED[task, version]}")

    return env


def register(task: type[Task]) -> type[Task]:
    """Register a task: in `tasks.TASKS` (so that `make_vec_env` and `ThymioRowEnv` know its name)
    and with PettingZoo as "thymio/<name>-v<version>", in both forms. Returns the task."""
    register_task(task)
    for env_type, make in (("parallel", parallel_env), ("aec", aec_env)):
        pettingzoo.register(env_type, task.env_name(), entry_point=functools.partial(make, task.name))
    return task


def register_retired() -> None:
    """Register the retired ids of `RETIRED` with PettingZoo."""
    for task, version in RETIRED:
        for env_type in ("parallel", "aec"):
            pettingzoo.register(env_type, f"thymio/{task}-v{version}", entry_point=retired(task, version))
