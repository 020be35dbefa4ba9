"""Task "distribute" in BenchMARL (MAPPO), in its own virtual environment.

BenchMARL 1.5.2 pins ``torchrl < 0.12``; this package needs torchrl 0.14, so the two cannot share
an environment. In a separate venv, with this repository checked out (docs/rl.md explains each line):

    python -m venv ~/venvs/benchmarl
    ~/venvs/benchmarl/bin/pip install torch==2.13.0          # a CPU build first, or pip pulls CUDA's
    ~/venvs/benchmarl/bin/pip install benchmarl==1.5.2 -c <(echo torch==2.13.0)
    ~/venvs/benchmarl/bin/pip install --no-deps -e .          # this package, without its torchrl pin
    ~/venvs/benchmarl/bin/pip install "pymunk>=7.4,<8" "pettingzoo>=1.25,<2" scipy matplotlib imageio
    ~/venvs/benchmarl/bin/python examples/rl_benchmarl_distribute.py --frames 60000

The task is `make_torchrl_env` (a PettingZoo wrapper, one row per env) behind a BenchMARL
`TaskClass`; BenchMARL stacks ``on_policy_n_envs_per_worker`` of them in a `SerialEnv`.
"""

import argparse
import copy
from pathlib import Path

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from thymio_swarm_env.torchrl_adapter import make_torchrl_env


class ThymioDistributeTask(PettingZooClass):
    """BenchMARL's view of task "distribute": continuous actions, a global state, no render."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = copy.deepcopy(self.config)

        def make():
            env = make_torchrl_env("distribute", device=device, **config)
            env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env) -> bool:
        return False

    @staticmethod
    def env_name() -> str:
        return "thymio"


parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--frames", type=int, default=60_000, help="environment steps of training")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--out", type=Path, default=Path("benchmarl_runs"))
args = parser.parse_args()

task = ThymioDistributeTask(
    name="distribute", config={"n_robots": 5, "avg_gap": 8, "max_cycles": 40, "flat_observation": True, "flat_action": True}
)
config = ExperimentConfig.get_from_yaml()
config.sampling_device = config.train_device = config.buffer_device = "cpu"
config.max_n_frames = args.frames
config.on_policy_collected_frames_per_batch = 2000
config.on_policy_n_envs_per_worker = 10
config.on_policy_n_minibatch_iters = 4
config.on_policy_minibatch_size = 400
config.evaluation_interval = 20_000
config.evaluation_episodes = 10
config.loggers = ["csv"]
args.out.mkdir(parents=True, exist_ok=True)
config.save_folder = str(args.out)
experiment = Experiment(
    task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
    critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed, config=config,
)  # fmt: skip
experiment.run()
