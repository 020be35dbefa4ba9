"""Task "distribute", version 0: kept so that code written for it runs; it makes the version 1 env.

Version 1 draws the row of run r from (seed, r), so a seed gives other rows than in version 0
(see the version history in docs/distribute.md). Everything else a v0 user wrote still works.
"""

from __future__ import annotations

import warnings
from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from . import distribute_v1
from .envs.pettingzoo import DistributeEnv

ExpertPolicy = distribute_v1.ExpertPolicy
HeuristicPolicy = distribute_v1.HeuristicPolicy
_WARNING = (
    "thymio/distribute-v0 now makes the v1 env: the same API, but the rows of a seed are drawn by the (seed, run) "
    "rule of v1 (docs/distribute.md, version history); use thymio/distribute-v1"
)


def parallel_env(**kwargs: Any) -> DistributeEnv:
    """The v1 parallel env, with a warning that v0's rows are not reproduced."""
    warnings.warn(_WARNING, UserWarning, stacklevel=2)
    return distribute_v1.parallel_env(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC form of `parallel_env`."""
    return parallel_to_aec(parallel_env(**kwargs))


env = raw_env
