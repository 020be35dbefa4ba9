"""The views of the batched task cores, generic over the registered tasks: the PettingZoo
`ParallelEnv` (one row, `pettingzoo`; one arena, `arena_pettingzoo`), the torchrl vector env (many
rows, `torchrl`; many arenas, `arena_torchrl`), and the tasks' PettingZoo ids (`registration`)."""
