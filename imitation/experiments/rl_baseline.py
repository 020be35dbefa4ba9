"""Learning from reward beside imitation: MAPPO (torchrl, on `make_vec_env`) trained on a grid setting's
rows and evaluated in closed loop on the grid's evaluation rows (docs/imitation.md#imitation-against-reinforcement-learning).

A baseline experiment sits beside experiments of the grid (`RL_EXPERIMENTS`): r10 beside d10 / c10
(distribute, N = 5, gap 8), r18 beside d18 / c18 (distribute, N 5 - 10, gap 5 - 24) and rv9 beside v9
(colour, N 5 - 10, gap 5 - 24). For a reproduction seeded `seed` it

* trains on rows of seed `seed` (the seed of the imitation networks' demonstrations),
* keeps the weights that did best on `validation_runs` rows of seed `seed + VALIDATION_SEED_OFFSET`,
  checked every `validate_every` iterations (the only choice made on data outside training),
* runs that policy, the omniscient expert and the hand-written controller through `closed_loop` on
  the `preset.eval_runs` rows of `evaluation_seed(seed)`: the very rows its grid neighbours are
  evaluated on, so `closed_loop_summary`'s figures compare one to one.

Its outputs go to `root/experiments/<name>/`: `results.json` (figures, budget, seed, package
version), `policy.pt` (the trained networks and what rebuilds them), both written atomically, and
the closed-loop plot of the three controllers (`distance.png` or `wrong_colours.png`); a
finished result of the same preset, seed, budget and version is reused.

The networks and the PPO loop are the ones of examples/rl_mappo_distribute.py and
examples/rl_mappo_colour.py (docs/rl.md), which call `make_mappo` and `train_mappo`.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from tqdm.auto import tqdm

from thymio_swarm_env import __version__, make_vec_env
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S
from thymio_swarm_env.tasks.rows import RowSpec

from .. import plots
from ..evaluation import Controller, closed_loop, closed_loop_summary, make_controller
from ..files import locked, write_atomic
from ..rollouts import DEFAULT_MAX_STEPS
from .grid import EVAL_SEED_OFFSET, EXPERIMENTS, Preset, check_seed, evaluation_seed

GROUP = "thymio"
#: The flat observation of an agent: 7 prox_values, 7 prox_comm, then the payloads from behind and the front.
N_SENSORS = 14
OBSERVATION_SIZE = N_SENSORS + 2
#: Validation rows: seed + this, apart from the training (seed) and evaluation (seed + EVAL_SEED_OFFSET) rows.
VALIDATION_SEED_OFFSET = 2 * EVAL_SEED_OFFSET
CONTROLLER = "mappo"


@dataclass(frozen=True)
class RLExperiment:
    """A MAPPO baseline: the task and rows of the grid experiments it sits beside."""

    name: str
    beside: tuple[str, ...]

    @property
    def task(self) -> str:
        """The task of its grid neighbours."""
        return EXPERIMENTS[self.beside[0]].task

    @property
    def rows(self) -> RowSpec:
        """The rows of its grid neighbours."""
        return EXPERIMENTS[self.beside[0]].rows

    def describe(self) -> str:
        """A one-line description, e.g. 'MAPPO, distribute, n5_gap8'."""
        return f"MAPPO, {self.task}, {self.rows.label()}"


RL_EXPERIMENTS = {
    "r10": RLExperiment("r10", ("c10", "d10")),
    "r18": RLExperiment("r18", ("c18", "d18")),
    "rv9": RLExperiment("rv9", ("v9",)),
}
#: The name that stands for every baseline in `reproduce`'s list of experiments.
ALL_RL = "rl"


def split_names(names: list[str] | tuple[str, ...]) -> tuple[list[str], list[str]]:
    """The grid experiments (for `grid.resolve`) and the MAPPO baselines (in `RL_EXPERIMENTS` order) among `names`."""
    grid: list[str] = []
    wanted: set[str] = set()
    for name in names:
        if name == ALL_RL:
            wanted.update(RL_EXPERIMENTS)
        elif name in RL_EXPERIMENTS:
            wanted.add(name)
        elif name == "all" or name in EXPERIMENTS:
            grid.append(name)
        else:
            raise ValueError(
                f"unknown experiment {name!r}: choose from d1 ... d18, c1 ... c18, v1 ... v9, 'all', "
                f"the MAPPO baselines {', '.join(RL_EXPERIMENTS)}, or {ALL_RL!r} for all of them"
            )
    return grid, [n for n in RL_EXPERIMENTS if n in wanted]


# ---------------------------------------------------------------------- budget
@dataclass(frozen=True)
class PPOConfig:
    """MAPPO's networks, PPO's hyper-parameters and the training budget (docs/rl.md).

    `iterations` x `frames_per_batch` row-steps of training; `vocabulary` (task "colour") is the
    number of payloads an agent may send; with `team_reward` each agent learns from the mean reward
    of its row's agents (a message helps the neighbour that hears it, not the sender).
    """

    task: str
    iterations: int
    num_envs: int = 64
    frames_per_batch: int = 2560
    epochs: int = 4
    minibatch_size: int = 640
    lr: float = 1e-3
    gamma: float = 0.95
    lmbda: float = 0.9
    entropy_coeff: float = 1e-4
    vocabulary: int = 4
    team_reward: bool = False
    centralised_critic: bool = True
    validate_every: int = 10
    validation_runs: int = 50

    @classmethod
    def for_task(cls, task: str, iterations: int, **overrides: object) -> PPOConfig:
        """The settings of docs/rl.md for `task` (those of the two examples), with `overrides`."""
        if task == "colour":
            defaults: dict[str, object] = {"gamma": 0.9, "entropy_coeff": 1e-2, "team_reward": True}
        elif task == "distribute":
            defaults = {}
        else:
            raise ValueError(f"task must be 'distribute' or 'colour', got {task!r}")
        return cls(task, iterations, **{**defaults, **overrides}).checked()  # type: ignore[arg-type]

    def checked(self) -> PPOConfig:
        """This config, or ValueError naming the first setting out of range."""
        ints = {"iterations": 0, "num_envs": 1, "frames_per_batch": 1, "epochs": 1, "minibatch_size": 1,
                "validate_every": 1, "validation_runs": 1}  # fmt: skip
        for key, low in ints.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")
        if self.frames_per_batch % self.num_envs:
            raise ValueError(
                f"frames_per_batch must be a multiple of num_envs ({self.num_envs}), got {self.frames_per_batch}"
            )
        for key in ("gamma", "lmbda"):
            if not 0 <= getattr(self, key) <= 1:
                raise ValueError(f"{key} must be in [0, 1], got {getattr(self, key)!r}")
        if not self.lr > 0 or not self.entropy_coeff >= 0:
            raise ValueError(f"lr must be > 0 and entropy_coeff >= 0, got {self.lr!r} and {self.entropy_coeff!r}")
        if not 2 <= self.vocabulary <= 2048:
            raise ValueError(f"vocabulary must be an integer in 2 ... 2048, got {self.vocabulary!r}")
        return self


#: The baseline's budget per preset, as `PPOConfig` settings: 150 iterations of 2,560 row-steps (the
#: N = 5 example's budget, docs/rl.md: 80 to 240 CPU-seconds of training per baseline on the project's VM)
#: for every preset but `quick`, which trains 20.
BUDGETS: dict[str, dict[str, int]] = {"quick": {"iterations": 20}}
DEFAULT_BUDGET = {"iterations": 150}


def budget(exp: RLExperiment, preset: Preset) -> PPOConfig:
    """The fixed budget of baseline `exp` in a reproduction of `preset`."""
    settings = BUDGETS.get(preset.name, DEFAULT_BUDGET)
    return PPOConfig.for_task(exp.task, **settings)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- networks
class _Scale(nn.Module):
    """Readings are in the thousands: bring them near 1 for the networks."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs / 1000.0


class _Features(nn.Module):
    """Readings / 1000 and the two received payloads one-hot (the last slot: outside the vocabulary)."""

    def __init__(self, vocabulary: int) -> None:
        super().__init__()
        self.vocabulary = vocabulary

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        payloads = obs[..., N_SENSORS:].long().clamp(max=self.vocabulary)
        one_hot = nn.functional.one_hot(payloads, self.vocabulary + 1).flatten(-2).float()
        return torch.cat([obs[..., :N_SENSORS] / 1000.0, one_hot], dim=-1)


class _SpeedToAction(nn.Module):
    """The env's flat action (speed, message) from the policy's speed, with the message 0."""

    def forward(self, speed: torch.Tensor) -> torch.Tensor:
        return torch.cat([speed, torch.zeros_like(speed)], dim=-1)


class _ChoiceToAction(nn.Module):
    """The env's flat action (colour, message) from the index colour * vocabulary + message."""

    def __init__(self, vocabulary: int) -> None:
        super().__init__()
        self.vocabulary = vocabulary

    def forward(self, choice: torch.Tensor) -> torch.Tensor:
        return torch.stack([choice // self.vocabulary, choice % self.vocabulary], dim=-1).float()


@dataclass
class Mappo:
    """MAPPO's parts: `actor` (the stochastic per-agent policy), `policy` (the actor followed by the
    env's flat action, for a collector), `critic`, and `loss` (PPO's, with GAE)."""

    actor: ProbabilisticActor
    policy: TensorDictSequential
    critic: TensorDictModule
    loss: ClipPPOLoss
    action_key: str

    def state_dict(self) -> dict:
        """The weights of the actor and the critic."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Load weights written by `state_dict`."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])


def make_mappo(config: PPOConfig, n_agents: int) -> Mappo:
    """MAPPO for `config.task` with `n_agents` agent slots: one MLP (2 x 64, tanh) shared by the agents;
    a tanh-squashed Gaussian over the speed range (distribute, message 0) or a categorical over
    (colour, message) pairs (colour); a critic that sees every agent's observation (or, without
    `centralised_critic`, only its own: IPPO). Draws the initial weights from torch's global generator."""
    colour = config.task == "colour"
    features: nn.Module = _Features(config.vocabulary) if colour else _Scale()
    width = N_SENSORS + 2 * (config.vocabulary + 1) if colour else OBSERVATION_SIZE
    outputs = 2 * config.vocabulary if colour else 2
    mlp = {"depth": 2, "num_cells": 64, "activation_class": nn.Tanh, "share_params": True}
    actor_net = nn.Sequential(features, MultiAgentMLP(width, outputs, n_agents, centralised=False, **mlp))
    if colour:
        action_key = "choice"
        actor = ProbabilisticActor(
            TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "logits")]),
            in_keys=[(GROUP, "logits")],
            out_keys=[(GROUP, action_key)],
            distribution_class=torch.distributions.Categorical,
            return_log_prob=True,
        )
        to_action: nn.Module = _ChoiceToAction(config.vocabulary)
    else:
        action_key = "speed"
        actor = ProbabilisticActor(
            TensorDictModule(nn.Sequential(actor_net, NormalParamExtractor()), in_keys=[(GROUP, "observation")],
                             out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
            in_keys=[(GROUP, "loc"), (GROUP, "scale")],
            out_keys=[(GROUP, action_key)],
            distribution_class=TanhNormal,
            distribution_kwargs={"low": -MAX_WHEEL_SPEED_CM_S, "high": MAX_WHEEL_SPEED_CM_S},
            return_log_prob=True,
        )  # fmt: skip
        to_action = _SpeedToAction()
    policy = TensorDictSequential(
        actor, TensorDictModule(to_action, in_keys=[(GROUP, action_key)], out_keys=[(GROUP, "action")])
    )
    critic_net = nn.Sequential(
        _Features(config.vocabulary) if colour else _Scale(),
        MultiAgentMLP(width, 1, n_agents, centralised=config.centralised_critic, **mlp),
    )
    critic = TensorDictModule(critic_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=config.entropy_coeff, normalize_advantage=False)  # fmt: skip
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, action_key), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  sample_log_prob=(GROUP, f"{action_key}_log_prob"))  # fmt: skip
    loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda)
    return Mappo(actor, policy, critic, loss, action_key)


# ---------------------------------------------------------------------- training
def training_env(config: PPOConfig, rows: RowSpec, seed: int) -> EnvBase:
    """`config.num_envs` rows of `rows` from seed `seed`, flat observations and actions, 40-step episodes.

    A "distribute" row ends when solved (what comes after does not count in the closed-loop
    figures); a "colour" row runs its 40 steps, since a row must stay right, not be right once."""
    return make_vec_env(config.task, config.num_envs, seed=seed, n_robots=rows.n_robots, avg_gap=rows.avg_gap,
                        max_cycles=DEFAULT_MAX_STEPS, flat_observation=True, flat_action=True,
                        terminate_when_solved=config.task == "distribute", clip_actions=True)  # fmt: skip


def _team_reward(batch: TensorDictBase) -> None:
    """Each agent's reward becomes the mean over its row's agents (the padding of a shorter row left out)."""
    reward = batch["next", GROUP, "reward"]
    if (GROUP, "mask") in batch.keys(include_nested=True):
        present = batch[GROUP, "mask"].unsqueeze(-1).float()
        mean = (reward * present).sum(-2, keepdim=True) / present.sum(-2, keepdim=True).clamp_min(1)
    else:
        mean = reward.mean(-2, keepdim=True)
    batch["next", GROUP, "reward"] = mean.expand_as(reward).clone()


def train_mappo(
    env: EnvBase,
    mappo: Mappo,
    config: PPOConfig,
    *,
    validate: Callable[[], float] | None = None,
    keep_best: bool = True,
    on_iteration: Callable[[dict, TensorDictBase], None] | None = None,
    progress: bool = False,
) -> list[dict]:
    """Train `mappo` on `env` for `config.iterations` PPO iterations; return one point per iteration.

    Every `validate_every` iterations (and after the last) `validate()` scores the policy, lower is
    better; with `keep_best` the weights of the best score are loaded at the end. Each point holds
    the iteration, frames, training wall and CPU seconds (validation excluded), the mean training
    reward per agent-step and, where validated, "validation". `on_iteration(point, batch)` sees each
    point (which it may add to) with the batch it was trained on. Agent slots that hold no robot
    (rows of different N) get no advantage, so no gradient.
    """
    curve: list[dict] = []
    if config.iterations == 0:
        return curve
    optimiser = torch.optim.Adam(mappo.loss.parameters(), lr=config.lr)
    collector = Collector(env, mappo.policy, frames_per_batch=config.frames_per_batch,
                          total_frames=config.frames_per_batch * config.iterations,
                          auto_register_policy_transforms=False)  # fmt: skip
    best: tuple[float, dict] | None = None
    seconds = cpu_seconds = 0.0
    start, cpu_start = time.perf_counter(), time.process_time()
    bar = tqdm(total=config.iterations, desc=f"MAPPO {config.task}", unit="it", disable=not progress)
    try:
        for i, batch in enumerate(collector):
            for group in optimiser.param_groups:
                group["lr"] = config.lr * (1 - i / config.iterations)
            if config.team_reward:
                _team_reward(batch)
            loss = mappo.loss
            with torch.no_grad():
                loss.value_estimator(batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
                if (GROUP, "mask") in batch.keys(include_nested=True):
                    batch["advantage"] = batch["advantage"] * batch[GROUP, "mask"].unsqueeze(-1)
            flat = batch.reshape(-1)
            for _ in range(config.epochs):
                for index in torch.randperm(len(flat)).split(config.minibatch_size):
                    terms = loss(flat[index])
                    total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                    optimiser.zero_grad()
                    total.backward()
                    nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                    optimiser.step()
            collector.update_policy_weights_()
            seconds += time.perf_counter() - start
            cpu_seconds += time.process_time() - cpu_start
            point = {"iteration": i, "frames": (i + 1) * config.frames_per_batch, "seconds": seconds,
                     "cpu_seconds": cpu_seconds, "train_reward": float(batch["next", GROUP, "reward"].mean())}  # fmt: skip
            if validate is not None and ((i + 1) % config.validate_every == 0 or i + 1 == config.iterations):
                point["validation"] = value = float(validate())
                if keep_best and (best is None or value < best[0]):
                    best = (value, {k: {n: t.clone() for n, t in v.items()} for k, v in mappo.state_dict().items()})
                bar.set_postfix(validation=f"{value:.3g}")
            curve.append(point)
            if on_iteration is not None:
                on_iteration(point, batch)
            bar.update()
            start, cpu_start = time.perf_counter(), time.process_time()
    finally:
        bar.close()
        collector.shutdown()
    if best is not None:
        mappo.load_state_dict(best[1])
    return curve


# ---------------------------------------------------------------------- closed loop
class _Deployed(nn.Module):
    """The actor's most likely action as a per-robot controller (imitation.rollouts): each agent slot
    reads its robot's flat observation, as the env gives it in training."""

    def __init__(self, mappo: Mappo, config: PPOConfig) -> None:
        super().__init__()
        self.actor = mappo.actor
        self.key = mappo.action_key
        self.vocabulary = config.vocabulary

    def forward(self, prox_values: torch.Tensor, prox_comm: torch.Tensor, messages: torch.Tensor, inner: torch.Tensor):
        agents = inner[:, 1:-1]
        obs = torch.cat([prox_values, prox_comm, messages.float()], dim=-1)[:, 1:-1] * agents.unsqueeze(-1)
        td = TensorDict({GROUP: {"observation": obs}}, batch_size=obs.shape[:1])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.actor(td)[GROUP, self.key]
        if self.key == "speed":
            speed = torch.zeros(inner.shape)
            speed[:, 1:-1] = action[..., 0] * agents
            return speed, torch.zeros(inner.shape, dtype=torch.int64)
        colour = torch.full(inner.shape, -1, dtype=torch.int64)
        message = torch.zeros(inner.shape, dtype=torch.int64)
        colour[:, 1:-1] = torch.where(agents, action // self.vocabulary, -1)
        message[:, 1:-1] = torch.where(agents, action % self.vocabulary, 0)
        return colour, message


def mappo_controller(mappo: Mappo, config: PPOConfig) -> Controller:
    """The trained policy as a `Controller` for `closed_loop` (the ends send 0, as in training)."""
    out_keys = ["speed", "message"] if config.task == "distribute" else ["colour", "message"]
    module = TensorDictModule(_Deployed(mappo, config), in_keys=["prox_values", "prox_comm", "messages", "inner"],
                              out_keys=out_keys)  # fmt: skip
    return Controller(CONTROLLER, module, "zero", 0)


def score(summary: dict, task: str) -> float:
    """The figure validation minimises: the final distance (cm) or the fraction of wrong colours at the end."""
    return summary["final_distance_median"] if task == "distribute" else summary["final_wrong_fraction"]


# ---------------------------------------------------------------------- experiment
def experiment_dir(name: str, root: str | Path) -> Path:
    """Where baseline `name` of a reproduction under `root` writes."""
    return Path(root) / "experiments" / name


def _identity(exp: RLExperiment, preset: Preset, seed: int) -> dict:
    """What a results.json must match to be reused."""
    return {"experiment": exp.name, "preset": preset.name, "seed": seed, "package_version": __version__,
            "eval_runs": preset.eval_runs, "ppo": asdict(budget(exp, preset))}  # fmt: skip


def finished_rl(name: str, preset: Preset, root: str | Path, seed: int) -> dict | None:
    """The results of baseline `name` under `root` if a run of the same preset, seed, budget and package
    version finished there with its policy, else None (also for an unreadable results.json)."""
    out = experiment_dir(name, root)
    try:
        r = json.loads((out / "results.json").read_text())
    except (OSError, ValueError):
        return None
    want = json.loads(json.dumps(_identity(RL_EXPERIMENTS[name], preset, seed)))
    same = isinstance(r, dict) and all(r.get(k) == v for k, v in want.items())
    return r if same and (out / "policy.pt").is_file() else None


def run_rl_experiment(name: str, preset: Preset, root: str | Path, *, seed: int = 0, progress: bool = True) -> dict:
    """Train baseline `name` on its rows for `budget`, evaluate it beside the omniscient and the manual
    controllers on the grid's evaluation rows of `seed`, write its results and policy, return the
    results. One process at a time runs it into its folder (`imitation.files.locked`)."""
    if name not in RL_EXPERIMENTS:
        raise ValueError(f"unknown MAPPO baseline {name!r}: choose from {', '.join(RL_EXPERIMENTS)}")
    exp, seed = RL_EXPERIMENTS[name], check_seed(seed)
    out = experiment_dir(name, root)
    out.mkdir(parents=True, exist_ok=True)
    with locked(out, "running an experiment in"):
        return _run_rl_experiment(exp, preset, out, seed, progress)


def _run_rl_experiment(exp: RLExperiment, preset: Preset, out: Path, seed: int, progress: bool) -> dict:
    config = budget(exp, preset)
    t0, cpu0 = time.perf_counter(), time.process_time()
    torch.manual_seed(seed)
    env = training_env(config, exp.rows, seed)
    n_agents = env.full_action_spec[GROUP, "action"].shape[-2]
    mappo = make_mappo(config, n_agents)
    controller = mappo_controller(mappo, config)
    validation_seed = seed + VALIDATION_SEED_OFFSET

    def validate() -> float:
        td = closed_loop(controller, exp.task, exp.rows, config.validation_runs, validation_seed)
        return score(closed_loop_summary(CONTROLLER, td, exp.task), exp.task)

    try:
        curve = train_mappo(env, mappo, config, validate=validate, progress=progress)
    finally:
        env.close()
    train_seconds = time.perf_counter() - t0
    train_cpu_seconds = time.process_time() - cpu0
    runs, eval_seed = preset.eval_runs, evaluation_seed(seed)
    sensing = "all_sensors"
    controllers = {
        "omniscient": make_controller("omniscient", exp.task),
        "manual": make_controller("manual", exp.task, sensing=sensing),
        CONTROLLER: controller,
    }
    closed = {k: closed_loop_summary(k, closed_loop(c, exp.task, exp.rows, runs, eval_seed), exp.task)
              for k, c in controllers.items()}  # fmt: skip
    if exp.task == "distribute":
        plots.distance_over_time({k: v["honest"] for k, v in closed.items()}, out / "distance.png", "honest")
    else:
        plots.wrong_colours({k: (v["wrong_mean"], v["wrong_std"]) for k, v in closed.items()}, out / "wrong_colours.png")
    buffer = io.BytesIO()
    torch.save({"ppo": asdict(config), "n_agents": n_agents, "state_dict": mappo.state_dict(),
                "package_version": __version__, "seed": seed}, buffer)  # fmt: skip
    write_atomic(out / "policy.pt", buffer.getvalue())
    results = {
        **_identity(exp, preset, seed),
        "description": exp.describe(),
        "task": exp.task,
        "rows": exp.rows.label(),
        "beside": list(exp.beside),
        "training_seed": seed,
        "validation_seed": validation_seed,
        "evaluation_seed": eval_seed,
        "frames": config.iterations * config.frames_per_batch,
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "best_validation": min((p["validation"] for p in curve if "validation" in p), default=None),
        "curve": curve,
        "closed_loop": closed,
        "seconds": time.perf_counter() - t0,
    }
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    return results


def load_mappo(path: str | Path) -> tuple[Mappo, PPOConfig]:
    """The networks and config of a policy.pt written by `run_rl_experiment`."""
    saved = torch.load(path, weights_only=True)
    config = PPOConfig(**saved["ppo"]).checked()
    mappo = make_mappo(config, saved["n_agents"])
    mappo.load_state_dict(saved["state_dict"])
    return mappo, config

