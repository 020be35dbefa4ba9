"""Task "distribute", version 1, in PettingZoo's module convention: `parallel_env`, `env`, `raw_env`."""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .envs.pettingzoo import DistributeEnv
from .tasks.distribute import ManualDistribute, OmniscientDistribute

#: The task's controllers, shipped with it as VMAS scenarios ship a heuristic policy: the
#: omniscient expert (reads the state) and the hand-written one (local sensing only).
ExpertPolicy = OmniscientDistribute
HeuristicPolicy = ManualDistribute


def parallel_env(**kwargs: Any) -> DistributeEnv:
    """The parallel env; the keyword arguments are those of `DistributeEnv`."""
    return DistributeEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC form (agents act in turn, the row advances after the last one)."""
    return parallel_to_aec(parallel_env(**kwargs))


env = raw_env
