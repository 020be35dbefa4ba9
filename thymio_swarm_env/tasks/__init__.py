"""The tasks, each defined once in its own module: the row tasks (`distribute`, `colour`) over the
shared rows and seeding (`rows`), settings (`config`), task tables (`task`) and batched core
(`core`); the 2-D tasks (`spread`, `majority`, `hops`) over the arena core (`arena_core`) and
starts (`layouts`). The
PettingZoo env and `make_vec_env` (thymio_swarm_env.envs) are generic views of any registered task."""

from __future__ import annotations

from .arguments import check_choice
from .colour import Colour
from .config import EnvConfig
from .core import RowsCore
from .distribute import Distribute
from .hops import Hops
from .majority import Majority, MajorityMoving
from .rows import RowSpec
from .spread import Spread
from .task import ActionField, Controller, ObservationField, Task

#: The registered tasks by name.
TASKS: dict[str, type[Task]] = {}


def register_task(task: type[Task]) -> type[Task]:
    """Add `task` to `TASKS`, after checking its tables (a name taken by another class is an error);
    returns it, to serve as a class decorator. `thymio_swarm_env.register` also registers it with PettingZoo."""
    if not (isinstance(task, type) and issubclass(task, Task)) or not task.name:
        raise ValueError(f"task must be a subclass of Task with a name, got {task!r}")
    task.check_tables()
    if TASKS.get(task.name, task) is not task:
        raise ValueError(f"a task named {task.name!r} is registered already ({TASKS[task.name].__qualname__})")
    TASKS[task.name] = task
    return task


def get_task(task: str | type[Task]) -> type[Task]:
    """The task class of a registered name (a class is returned as it is)."""
    if isinstance(task, type) and issubclass(task, Task):
        return task
    check_choice("task", task, tuple(TASKS))
    return TASKS[task]


register_task(Distribute)
register_task(Colour)
# The 2-D tasks (arena_core, layouts).
for _task in (Spread, Majority, MajorityMoving, Hops):
    register_task(_task)

__all__ = [
    "TASKS", "ActionField", "Colour", "Controller", "Distribute", "EnvConfig", "Hops", "Majority", "MajorityMoving",
    "ObservationField", "RowSpec", "RowsCore", "Spread", "Task", "get_task", "register_task",
]
