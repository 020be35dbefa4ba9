"""The old import path of the torchrl front end: `make_torchrl_env`, `TorchRLPolicy` and the wrapper
now live in thymio_swarm_env.envs.torchrl, beside `make_vec_env`."""

from .envs.torchrl import ThymioPettingZooWrapper, TorchRLPolicy, make_torchrl_env, make_vec_env

__all__ = ["ThymioPettingZooWrapper", "TorchRLPolicy", "make_torchrl_env", "make_vec_env"]
