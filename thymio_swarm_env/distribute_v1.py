"""Task "distribute", version 1, in PettingZoo's module convention (`parallel_env`, `env`,
`raw_env`), with named classes of its env and controllers for imports and docs. They hold no
logic: the task is `thymio_swarm_env.tasks.distribute.Distribute`."""

from __future__ import annotations

import functools

from .envs.pettingzoo import ControllerPolicy, ThymioRowEnv
from .envs.registration import aec_env
from .envs.registration import parallel_env as _parallel_env
from .tasks.distribute import Distribute


class DistributeEnv(ThymioRowEnv):
    __doc__ = Distribute.__doc__
    __init__ = functools.partialmethod(ThymioRowEnv.__init__, Distribute)


class OmniscientDistribute(ControllerPolicy):
    """The expert of task "distribute": reads the true poses and goals. Message 0."""

    __init__ = functools.partialmethod(ControllerPolicy.__init__, Distribute, "omniscient")


class ManualDistribute(ControllerPolicy):
    """The hand-written proportional controller of task "distribute", from each robot's own sensing
    only (option ``sensing``: "all_sensors", "prox_values" or "prox_comm"). Message 0."""

    __init__ = functools.partialmethod(ControllerPolicy.__init__, Distribute, "manual")


#: The task's controllers, as VMAS scenarios ship a heuristic policy.
ExpertPolicy = OmniscientDistribute
HeuristicPolicy = ManualDistribute
parallel_env = functools.partial(_parallel_env, Distribute)
raw_env = functools.partial(aec_env, Distribute)
env = raw_env
