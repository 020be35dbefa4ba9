"""Task "colour", version 2, in PettingZoo's module convention (`parallel_env`, `env`, `raw_env`),
with named classes of its env and controllers for imports and docs. They hold no logic: the task
is `thymio_swarm_env.tasks.colour.Colour`."""

from __future__ import annotations

import functools

from .envs.pettingzoo import ControllerPolicy, ThymioRowEnv
from .envs.registration import aec_env
from .envs.registration import parallel_env as _parallel_env
from .tasks.colour import Colour


class ColourEnv(ThymioRowEnv):
    __doc__ = Colour.__doc__
    __init__ = functools.partialmethod(ThymioRowEnv.__init__, Colour)


class OmniscientColour(ControllerPolicy):
    """The expert of task "colour": every robot shows its goal colour from the first step. Message 0."""

    __init__ = functools.partialmethod(ControllerPolicy.__init__, Colour, "omniscient")


class ManualColour(ControllerPolicy):
    """The counting protocol of task "colour", from the received messages and N only; the env's
    ends must broadcast 1 (``end_message=1``), distinct from "not informed" (0)."""

    __init__ = functools.partialmethod(ControllerPolicy.__init__, Colour, "manual")


#: The task's controllers, as VMAS scenarios ship a heuristic policy.
ExpertPolicy = OmniscientColour
HeuristicPolicy = ManualColour
parallel_env = functools.partial(_parallel_env, Colour)
raw_env = functools.partial(aec_env, Colour)
env = raw_env
