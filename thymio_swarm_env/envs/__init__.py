"""The views of the batched task core, generic over the registered tasks: the PettingZoo
`ParallelEnv` (one row, `pettingzoo`), the torchrl vector env (many rows, `torchrl`), and the
tasks' PettingZoo ids (`registration`)."""
