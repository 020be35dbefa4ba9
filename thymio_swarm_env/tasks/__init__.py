"""The row tasks, defined once: rows and seeding (`rows`), the batched core (`core`), and each task's
rules and controllers (`distribute`, `colour`). The PettingZoo and torchrl envs (thymio_swarm_env.envs)
are views of the core."""

from __future__ import annotations

from .colour import ColourRules
from .core import RowsCore, TaskRules
from .distribute import DistributeRules
from .rows import RowSpec

TASK_RULES: dict[str, type[TaskRules]] = {"distribute": DistributeRules, "colour": ColourRules}

__all__ = ["TASK_RULES", "ColourRules", "DistributeRules", "RowSpec", "RowsCore", "TaskRules"]
