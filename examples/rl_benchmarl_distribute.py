"""Task "distribute" in BenchMARL (MAPPO), from its own virtual environment.

BenchMARL 1.5.2 pins ``torchrl < 0.12``; this package needs torchrl 0.14, so the two cannot share
an environment. In a separate venv, from a checkout of this repository (docs/guides/rl.md explains each line):

    python -m venv ~/venvs/benchmarl
    ~/venvs/benchmarl/bin/pip install torch==2.13.0          # a CPU build first, or pip pulls CUDA's
    echo "torch==2.13.0" > /tmp/torch-constraint.txt
    ~/venvs/benchmarl/bin/pip install benchmarl==1.5.2 -c /tmp/torch-constraint.txt
    ~/venvs/benchmarl/bin/pip install --no-deps -e .          # this package, without its torchrl pin
    ~/venvs/benchmarl/bin/pip install "pymunk>=7.4,<8" "gymnasium>=1.0,<2" "pettingzoo>=1.27,<2" scipy matplotlib imageio
    ~/venvs/benchmarl/bin/python examples/rl_benchmarl_distribute.py

The task is `make_vec_env` behind a BenchMARL `TaskClass`: it is already batched, so BenchMARL
steps its ``num_envs`` rows in one world, as it does VMAS's scenarios.
"""

import argparse
import copy
from pathlib import Path

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite

import thymio_swarm_env


class ThymioDistributeTask(TaskClass):
    """BenchMARL's view of task "distribute" on `make_vec_env`: continuous actions, a global state."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = copy.deepcopy(self.config)
        return lambda: thymio_swarm_env.make_vec_env("distribute", num_envs, seed=seed or 0, device=device, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return self.config["max_cycles"]

    def group_map(self, env):
        return env.group_map

    def observation_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for group in self.group_map(env):
            del spec[group, "info"]
        del spec["state"]
        return spec

    def info_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for group in self.group_map(env):
            del spec[group, "observation"]
        del spec["state"]
        return spec

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return "thymio"


parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--frames", type=int, default=300_000, help="frames (row-steps) of training")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--out", type=Path, default=Path("benchmarl_runs"))
args = parser.parse_args()

# clip_actions: BenchMARL's Gaussian policy may step a hair outside the bounds.
task = ThymioDistributeTask(
    name="distribute",
    config={"n_robots": 5, "avg_gap": 8, "max_cycles": 40, "flat_observation": True, "flat_action": True, "clip_actions": True},
)
config = ExperimentConfig.get_from_yaml()
config.sampling_device = config.train_device = config.buffer_device = "cpu"
config.max_n_frames = args.frames
config.on_policy_collected_frames_per_batch = 2560
config.on_policy_n_envs_per_worker = 64
config.on_policy_n_minibatch_iters = 4
config.on_policy_minibatch_size = 640
config.evaluation_interval = 25_600
config.evaluation_episodes = 64
config.loggers = ["csv"]
args.out.mkdir(parents=True, exist_ok=True)
config.save_folder = str(args.out)
experiment = Experiment(
    task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
    critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed, config=config,
)  # fmt: skip
experiment.run()
