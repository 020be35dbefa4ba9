"""Task "colour", version 1, in PettingZoo's module convention: `parallel_env`, `env`, `raw_env`."""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .envs.pettingzoo import ColourEnv
from .tasks.colour import ManualColour, OmniscientColour

#: The task's controllers, shipped with it as VMAS scenarios ship a heuristic policy: the
#: omniscient expert (reads the state) and the hand-written one (local sensing only).
ExpertPolicy = OmniscientColour
HeuristicPolicy = ManualColour


def parallel_env(**kwargs: Any) -> ColourEnv:
    """The parallel env; the keyword arguments are those of `ColourEnv`."""
    return ColourEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC form (agents act in turn, the row advances after the last one)."""
    return parallel_to_aec(parallel_env(**kwargs))


env = raw_env
