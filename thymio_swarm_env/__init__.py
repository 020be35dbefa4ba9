"""thymio-swarm: simulated Thymio II swarms for learning communication-aware coordination.

Importing the package registers the tasks with PettingZoo::

    import pettingzoo, thymio_swarm_env
    env = pettingzoo.make("parallel", "thymio/distribute-v1", n_robots=5, avg_gap=8)
    aec = pettingzoo.make("aec", "thymio/colour-v1", end_message=1)

and offers many rows at once as one torchrl env (docs/vec_env.md)::

    env = thymio_swarm_env.make_vec_env("distribute", num_envs=1024, seed=0)
"""

import pettingzoo

from .envs.pettingzoo import ColourEnv, DistributeEnv
from .tasks.colour import ManualColour, OmniscientColour
from .tasks.distribute import ManualDistribute, OmniscientDistribute

__version__ = "0.1.0"

__all__ = [
    "ColourEnv",
    "DistributeEnv",
    "ManualColour",
    "ManualDistribute",
    "OmniscientColour",
    "OmniscientDistribute",
    "__version__",
    "make_torchrl_env",
    "make_vec_env",
]



def __getattr__(name: str):
    # The torchrl front ends import torch: only when asked for.
    if name in ("make_vec_env", "make_torchrl_env"):
        from .envs import torchrl

        return getattr(torchrl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


for _task in ("distribute", "colour"):
    for _version in ("v0", "v1"):
        _module = f"thymio_swarm_env.{_task}_{_version}"
        pettingzoo.register("parallel", f"thymio/{_task}-{_version}", entry_point=f"{_module}:parallel_env")
        pettingzoo.register("aec", f"thymio/{_task}-{_version}", entry_point=f"{_module}:env")
