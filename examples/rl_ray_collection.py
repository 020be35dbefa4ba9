"""RL collection on Ray: torchrl's `RayCollector` against the local `Collector`, frames per second.

The MAPPO example (examples/rl_mappo_distribute.py) collects its PPO batches with torchrl's local
`Collector`. This script collects the same kind of batches, with the same kind of policy (one
MLP shared by the agents, a tanh-squashed Gaussian) on task "distribute", with the local collector
(one process), with torchrl's `MultiSyncCollector` over `--collectors` local processes and, with
`--ray`, with `RayCollector`: `--collectors` Ray actors, each running its own environment, on a
local Ray instance or on the cluster at `--address`. It prints the frames
per second of each (median over the batches after the first, which pays for start-up) and writes
them to benchmarks/results/rl_ray_collection.json.

    python examples/rl_ray_collection.py                 # the local collector only
    python examples/rl_ray_collection.py --ray           # local, then 2 Ray collectors on this machine
    python examples/rl_ray_collection.py --ray --rows 1 --frames 400     # make_torchrl_env, one row each
    python examples/rl_ray_collection.py --ray --address HEAD:6379 --collectors 8
"""

import argparse
import json
import logging
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

from thymio_swarm_env import __version__, make_torchrl_env, make_vec_env

GROUP = "thymio"


#: The MAPPO example's environment: 5 robots (3 agents), avg_gap 8, 40 steps, flat keys.
ENV = {"n_robots": 5, "avg_gap": 8, "max_cycles": 40, "flat_observation": True, "flat_action": True}


class EnvMaker:
    """Makes one collector's environment: `rows` rows stepped in one world (`make_vec_env`, as the
    MAPPO example), or with `rows` 1 the per-row wrapper (`make_torchrl_env`). A picklable callable,
    so that Ray can ship it to its actors; each collector gets its own `seed`, so its own runs."""

    def __init__(self, rows: int, seed: int) -> None:
        self.rows, self.seed = rows, seed

    def __call__(self):
        if self.rows == 1:
            env = make_torchrl_env("distribute", **ENV)
            env.set_seed(self.seed)
            return env
        return make_vec_env("distribute", self.rows, seed=self.seed, **ENV)


class Scale(nn.Module):
    """Readings are in the thousands, payloads up to 2047: bring them near 1 for the network."""

    def forward(self, x):
        return x / 1000.0


def make_policy(env) -> ProbabilisticActor:
    """The MAPPO example's actor: one MLP shared by all agents, a tanh-squashed Gaussian."""
    spec = env.full_action_spec[GROUP, "action"]
    n_agents, obs_size = spec.shape[-2], env.observation_spec[GROUP, "observation"].shape[-1]
    net = nn.Sequential(
        Scale(),
        MultiAgentMLP(obs_size, 2 * spec.shape[-1], n_agents, centralised=False, share_params=True, depth=2,
                      num_cells=64, activation_class=nn.Tanh),
        NormalParamExtractor(),
    )  # fmt: skip
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        spec=spec,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )


def frames_per_second(collector, batches: int) -> tuple[float, int]:
    """Median frames per second over the batches after the first, and the frames collected."""
    rates, frames = [], 0
    start = time.perf_counter()
    for i, batch in enumerate(collector):
        now = time.perf_counter()
        frames += batch.numel()
        if i > 0:
            rates.append(batch.numel() / (now - start))
        start = now
        if i == batches:
            break
    collector.shutdown()
    return statistics.median(rates), frames


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--ray", action="store_true", help="also collect with torchrl's RayCollector")
    parser.add_argument("--address", help="a running Ray cluster to join (default: start a local instance)")
    parser.add_argument(
        "--collectors", type=int, default=2, help="Ray collector actors, 1 CPU each (default 2)"
    )
    parser.add_argument("--frames", type=int, default=2560,
                        help="row-steps per batch (default 2560, as the MAPPO example)")  # fmt: skip
    parser.add_argument("--batches", type=int, default=6, help="batches timed after the first (default 6)")
    parser.add_argument("--rows", type=int, default=64,
                        help="rows per environment, make_vec_env (default 64, as the MAPPO example); "
                             "1: make_torchrl_env")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if min(args.collectors, args.frames, args.batches, args.rows) < 1:
        parser.error("--collectors, --frames, --batches and --rows must be >= 1")
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = EnvMaker(args.rows, args.seed)()
    policy = make_policy(env)
    total = args.frames * (args.batches + 1)
    local = Collector(env, policy, frames_per_batch=args.frames, total_frames=total,
                      auto_register_policy_transforms=False)  # fmt: skip
    figures = {"local": frames_per_second(local, args.batches)[0]}
    print(f"local Collector: {figures['local']:.0f} frames/s")
    # The same parallelism without Ray: torchrl's collector over `--collectors` local processes.
    makers = [EnvMaker(args.rows, args.seed + k) for k in range(args.collectors)]
    multi = MultiSyncCollector(makers, policy, frames_per_batch=args.frames, total_frames=total,
                               auto_register_policy_transforms=False)  # fmt: skip
    key = f"local_{args.collectors}_processes"
    figures[key] = frames_per_second(multi, args.batches)[0]
    print(f"MultiSyncCollector, {args.collectors} processes: {figures[key]:.0f} frames/s")
    if args.ray:
        from torchrl.collectors.distributed import RayCollector

        # "local": a new instance, never a cluster that a `ray start` on this machine left running.
        init = (
            {"address": args.address}
            if args.address
            else {"address": "local", "num_cpus": args.collectors, "include_dashboard": False}
        )
        collector = RayCollector(
            makers,
            policy,
            frames_per_batch=args.frames,
            total_frames=total,
            sync=True,
            ray_init_config={**init, "log_to_driver": False, "logging_level": logging.WARNING},
            remote_configs={"num_cpus": 1, "num_gpus": 0, "memory": 1024**3},
            collector_kwargs={"auto_register_policy_transforms": False},
        )
        key = f"ray_{args.collectors}_collectors"
        figures[key] = frames_per_second(collector, args.batches)[0]
        print(f"RayCollector, {args.collectors} collectors: {figures[key]:.0f} frames/s "
              f"({figures[key] / figures['local']:.2f} x local)")  # fmt: skip
    out = Path(__file__).resolve().parent.parent / "benchmarks" / "results" / "rl_ray_collection.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {"frames_per_second": figures, "frames_per_batch": args.frames, "batches": args.batches, "rows": args.rows,
              "address": args.address, "machine": platform.node(), "package_version": __version__}  # fmt: skip
    out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
