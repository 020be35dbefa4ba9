"""MAPPO (and IPPO) on the batched env `make_vec_env`, built from torchrl's parts: the learner of the
reproduction's baselines (`imitation.experiments.rl_baseline`, docs/rl.md).

* `PPOConfig`: the networks' and PPO's settings and the budget, checked once;
* `make_mappo`: one MLP policy shared by the agents and a centralised (or per-agent) critic, with
  PPO's clipped loss and GAE;
* `make_training_env`: the vector env it trains on, with flat observations and actions;
* `train_mappo`: the PPO loop, validating and keeping the best weights;
* `mappo_controller`: the trained actor as a per-robot `Controller` for `imitation.evaluation.closed_loop`;
* `save_mappo` / `load_mappo`: the policy file.

examples/rl_mappo_distribute.py and examples/rl_mappo_colour.py write the same method out top to
bottom, for reading; this module is the one the reproduction runs and tests.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from tqdm.auto import tqdm

from thymio_swarm_env import __version__, make_vec_env
from thymio_swarm_env.sim.robot import MAX_PAYLOAD, MAX_WHEEL_SPEED_CM_S, N_SENSORS
from thymio_swarm_env.tasks.rows import RowSpec

from .evaluation import Controller
from .features import SENSOR_SCALE
from .files import write_atomic
from .rollouts import DEFAULT_MAX_STEPS

GROUP = "thymio"
#: The readings of an agent's flat observation: its prox_values, then its prox_comm (N_SENSORS each).
READINGS = 2 * N_SENSORS
#: The flat observation of an agent: the readings, then the payloads from behind and from the front.
OBSERVATION_SIZE = READINGS + 2
#: The most payloads a policy may choose from: every payload the robots can send.
MAX_VOCABULARY = MAX_PAYLOAD + 1
CONTROLLER = "mappo"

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
        if not 2 <= self.vocabulary <= MAX_VOCABULARY:
            raise ValueError(f"vocabulary must be an integer in 2 ... {MAX_VOCABULARY}, got {self.vocabulary!r}")
        return self


#: The baseline's budget per preset, as `PPOConfig` settings: 150 iterations of 2,560 row-steps (the
#: N = 5 example's budget, docs/rl.md: 80 to 240 CPU-seconds of training per baseline on the project's VM)


@dataclass(frozen=True)
class Budget:
    """How long MAPPO trains and how it validates, whatever the task: the settings of `PPOConfig`
    that size a run (the others are the task's, `PPOConfig.for_task`)."""

    iterations: int = 150
    num_envs: int = PPOConfig.num_envs
    frames_per_batch: int = PPOConfig.frames_per_batch
    minibatch_size: int = PPOConfig.minibatch_size
    validation_runs: int = PPOConfig.validation_runs

    def __post_init__(self) -> None:
        self.config("distribute")

    def config(self, task: str) -> PPOConfig:
        """The PPO configuration of `task` with this budget."""
        return PPOConfig.for_task(task, **asdict(self))


# ---------------------------------------------------------------------- networks
class _Scale(nn.Module):
    """Readings are in the thousands: bring them near 1 for the networks, as imitation's networks read them."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs / SENSOR_SCALE


class _Features(nn.Module):
    """Readings / SENSOR_SCALE and the two received payloads one-hot (the last slot: outside the vocabulary)."""

    def __init__(self, vocabulary: int) -> None:
        super().__init__()
        self.vocabulary = vocabulary

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        payloads = obs[..., READINGS:].long().clamp(max=self.vocabulary)
        one_hot = nn.functional.one_hot(payloads, self.vocabulary + 1).flatten(-2).float()
        return torch.cat([obs[..., :READINGS] / SENSOR_SCALE, one_hot], dim=-1)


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
    width = READINGS + 2 * (config.vocabulary + 1) if colour else OBSERVATION_SIZE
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
def make_training_env(config: PPOConfig, rows: RowSpec, seed: int) -> EnvBase:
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


class _Clock:
    """Wall and CPU seconds summed over laps, each from `start()` to `lap()`: the training's time,
    without its validation."""

    def __init__(self) -> None:
        self.seconds = self.cpu_seconds = 0.0
        self.start()

    def start(self) -> None:
        self._wall, self._cpu = time.perf_counter(), time.process_time()

    def lap(self) -> dict[str, float]:
        self.seconds += time.perf_counter() - self._wall
        self.cpu_seconds += time.process_time() - self._cpu
        return {"seconds": self.seconds, "cpu_seconds": self.cpu_seconds}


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
    # Each epoch passes over the batch once, in minibatches drawn without replacement.
    updates = math.ceil(config.frames_per_batch / config.minibatch_size)
    best: tuple[float, dict] | None = None
    clock = _Clock()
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
            buffer = ReplayBuffer(storage=TensorStorage(batch.reshape(-1)), sampler=SamplerWithoutReplacement(),
                                  batch_size=config.minibatch_size)  # fmt: skip
            for _ in range(config.epochs * updates):
                terms = loss(buffer.sample())
                sum(terms[k] for k in ("loss_objective", "loss_critic", "loss_entropy")).backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
                optimiser.zero_grad()
            collector.update_policy_weights_()
            point = {"iteration": i, "frames": (i + 1) * config.frames_per_batch, **clock.lap(),
                     "train_reward": float(batch["next", GROUP, "reward"].mean())}  # fmt: skip
            if validate is not None and ((i + 1) % config.validate_every == 0 or i + 1 == config.iterations):
                point["validation"] = value = float(validate())
                if keep_best and (best is None or value < best[0]):
                    best = (value, {k: {n: t.clone() for n, t in v.items()} for k, v in mappo.state_dict().items()})
                bar.set_postfix(validation=f"{value:.3g}")
            curve.append(point)
            if on_iteration is not None:
                on_iteration(point, batch)
            bar.update()
            clock.start()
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


def save_mappo(mappo: Mappo, config: PPOConfig, n_agents: int, path: str | Path, **extra: object) -> None:
    """Write the networks and what rebuilds them (`config`, `n_agents`, the package version, and
    `extra`, e.g. the seed) to `path`, atomically."""
    buffer = io.BytesIO()
    torch.save({"ppo": asdict(config), "n_agents": n_agents, "state_dict": mappo.state_dict(),
                "package_version": __version__, **extra}, buffer)  # fmt: skip
    write_atomic(path, buffer.getvalue())


def load_mappo(path: str | Path) -> tuple[Mappo, PPOConfig]:
    """The networks and config of a policy file written by `save_mappo`."""
    saved = torch.load(path, weights_only=True)
    config = PPOConfig(**saved["ppo"]).checked()
    mappo = make_mappo(config, saved["n_agents"])
    mappo.load_state_dict(saved["state_dict"])
    return mappo, config

