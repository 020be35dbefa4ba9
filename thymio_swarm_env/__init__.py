"""thymio-swarm: simulated Thymio II swarms for learning communication-aware coordination.

Importing the package registers the tasks with PettingZoo::

    import pettingzoo, thymio_swarm_env
    env = pettingzoo.make("parallel", "thymio/distribute-v0", n_robots=5, avg_gap=8)
    aec = pettingzoo.make("aec", "thymio/colour-v0", end_message=1)
"""

import pettingzoo

from .colour import ColourEnv
from .controllers import ManualColour, ManualDistribute, OmniscientColour, OmniscientDistribute
from .distribute import DistributeEnv

__version__ = "0.1.0"

__all__ = [
    "ColourEnv",
    "DistributeEnv",
    "ManualColour",
    "ManualDistribute",
    "OmniscientColour",
    "OmniscientDistribute",
    "__version__",
]

for _task in ("distribute", "colour"):
    pettingzoo.register("parallel", f"thymio/{_task}-v0", entry_point=f"thymio_swarm_env.{_task}_v0:parallel_env")
    pettingzoo.register("aec", f"thymio/{_task}-v0", entry_point=f"thymio_swarm_env.{_task}_v0:env")
