"""Imitation learning of communication-aware Thymio II controllers (docs/networks.md, docs/evaluation.md).

The pipeline: `collect` demonstrations of an expert on the vector env of many rows,
`thymio_swarm_env.make_vec_env` (`imitation.rollouts`, `imitation.collect`), store them as
memory-mapped tensordicts (`imitation.dataset`; what a network reads: `imitation.features`), `train` the distributed, communication and colour networks by behavioural
cloning (`imitation.models`, `imitation.training`, `imitation.dagger`), `evaluate` them in closed loop on
the same initial rows as the experts (`imitation.evaluation`), and `reproduce` the thesis's
experiment grid (`imitation.experiments`, `imitation.cli`), with MAPPO (`imitation.mappo`) learning
the same settings from reward, every row from the seed plan (`imitation.seeds`). The 2-D tasks
have their own network, training, DAgger and recording (`imitation.arena_models`,
`imitation.arena_training`, `imitation.arena_dagger`, `imitation.arena_rollouts`), over the same
datasets, and are scored by `imitation.arena_evaluation`.
"""

from thymio_swarm_env import __version__

__all__ = ["__version__"]
