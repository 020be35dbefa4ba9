"""thymio-swarm: simulated Thymio II swarms for learning communication-aware coordination.

Importing the package registers the tasks with PettingZoo::

    import pettingzoo, thymio_swarm_env
    env = pettingzoo.make("parallel", "thymio/distribute-v1", n_robots=5, avg_gap=8)
    aec = pettingzoo.make("aec", "thymio/colour-v2", end_message=1)
    arena = pettingzoo.make("parallel", "thymio/spread-v2", n_robots=(6, 10), width=(100, 140))

and offers many rows at once as one torchrl env (docs/vec_env.md)::

    env = thymio_swarm_env.make_vec_env("distribute", num_envs=1024, seed=0)

A task is one module (docs/tasks.md, "Writing a task"); `register` makes a new one a PettingZoo id
and a `make_vec_env` name.
"""

from .colour_v2 import ColourEnv, ManualColour, OmniscientColour
from .distribute_v1 import DistributeEnv, ManualDistribute, OmniscientDistribute
from .envs.arena_pettingzoo import ThymioArenaEnv
from .envs.pettingzoo import ControllerPolicy, ThymioRowEnv
from .envs.registration import register, register_retired
from .tasks import TASKS, Colour, Distribute, EnvConfig, Hops, Majority, MajorityMoving, RowSpec, Spread, Task
from .tasks.arena_core import ArenaConfig
from .tasks.layouts import ArenaSpec

__version__ = "0.1.0"

__all__ = [
    "TASKS",
    "ArenaConfig",
    "ArenaControllerPolicy",
    "ArenaSpec",
    "ArenaVecEnv",
    "Colour",
    "ColourEnv",
    "ControllerPolicy",
    "Distribute",
    "DistributeEnv",
    "EnvConfig",
    "Hops",
    "Majority",
    "MajorityMoving",
    "ManualColour",
    "ManualDistribute",
    "OmniscientColour",
    "OmniscientDistribute",
    "RowSpec",
    "Spread",
    "Task",
    "ThymioArenaEnv",
    "ThymioRowEnv",
    "VecControllerPolicy",
    "__version__",
    "make_torchrl_env",
    "make_vec_env",
    "register",
]


def __getattr__(name: str):
    # The torchrl front ends import torch: only when asked for.
    if name in ("make_vec_env", "make_torchrl_env", "VecControllerPolicy"):
        from .envs import torchrl

        return getattr(torchrl, name)
    if name in ("ArenaControllerPolicy", "ArenaVecEnv"):
        from .envs import arena_torchrl

        return getattr(arena_torchrl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


for _task in tuple(TASKS.values()):
    register(_task)
register_retired()
