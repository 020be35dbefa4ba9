"""The front ends of the batched task core: the PettingZoo `ParallelEnv` (one row) and the torchrl
vector env (many rows)."""
