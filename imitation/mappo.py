"""MAPPO (and IPPO) on the batched env `make_vec_env`, built from torchrl's parts: the learner of the
reproduction's baselines, on the row tasks (`imitation.experiments.rl_baseline`, docs/rl.md) and on the
2-D tasks (`imitation.experiments.arena_mappo`).

* `PPOConfig`: the networks' and PPO's settings and the budget, checked once;
* `make_mappo`: one MLP policy shared by the agents and a centralised (or per-agent) critic, with
  PPO's clipped loss and GAE;
* `make_training_env`: the vector env it trains on, with flat observations and actions;
* `train_mappo`: the PPO loop, validating and keeping the best weights;
* `mappo_controller`: a row task's trained actor as a per-robot `Controller` for
  `imitation.evaluation.closed_loop`; `mappo_policy`: a 2-D task's as a policy factory for
  `imitation.arena_evaluation.evaluate`;
* `save_mappo` / `load_mappo` / `load_mappo_policy`: the policy file.

A 2-D agent reads its flat observation, each field scaled to [0, 1] by its bound and the payloads
heard (and its own last one) one-hot; it acts with a tanh-squashed Gaussian over its two wheels
(where the task has wheels) and one categorical over (colour, message) pairs, the message one of
`vocabulary` payloads 1 ... vocabulary (0 stays "nothing heard").

examples/rl_mappo_distribute.py, examples/rl_mappo_colour.py and examples/rl_mappo_spread.py write
the same method out top to bottom, for reading; this module is the one the reproduction runs and tests.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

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
from thymio_swarm_env.envs.arena_torchrl import ArenaVecEnv
from thymio_swarm_env.sim.robot import MAX_PAYLOAD, MAX_WHEEL_SPEED_CM_S, N_SENSORS
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arena_core import ArenaConfig, ArenaTask
from thymio_swarm_env.tasks.layouts import ArenaSpec
from thymio_swarm_env.tasks.rows import RowSpec

from .arena_evaluation import PolicyFactory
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
ROW_TASKS = ("distribute", "colour")
#: The 2-D tasks MAPPO learns (those `imitation.arena_evaluation.HEADLINE` scores).
ARENA_TASKS = ("spread", "majority", "majority_moving", "hops")
#: PPO's settings of each 2-D task beside `PPOConfig`'s defaults: the colour tasks those of the row
#: colour baseline (a colour or a message helps the team, not only the robot that shows or sends it).
_ARENA_DEFAULTS: dict[str, dict[str, object]] = {
    "spread": {},
    "majority": {"gamma": 0.9, "entropy_coeff": 1e-2, "team_reward": True},
    "majority_moving": {"gamma": 0.9, "entropy_coeff": 1e-2, "team_reward": True},
    "hops": {"gamma": 0.9, "entropy_coeff": 1e-2, "team_reward": True},
}

@dataclass(frozen=True)
class PPOConfig:
    """MAPPO's networks, PPO's hyper-parameters and the training budget (docs/rl.md).

    `iterations` x `frames_per_batch` env-steps (row- or arena-steps) of training; `vocabulary`
    (task "colour" and the 2-D tasks) is the number of payloads an agent may send; with
    `team_reward` each agent learns from the mean reward of its row's (or arena's) agents (a
    message helps the neighbour that hears it, not the sender).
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
        """The settings of docs/rl.md for `task` (those of the row examples; a 2-D task's
        `_ARENA_DEFAULTS`), with `overrides`."""
        if task == "colour":
            defaults: dict[str, object] = {"gamma": 0.9, "entropy_coeff": 1e-2, "team_reward": True}
        elif task == "distribute":
            defaults = {}
        elif task in ARENA_TASKS:
            defaults = _ARENA_DEFAULTS[task]
        else:
            raise ValueError(_TASK_ERROR.format(task=task))
        return cls(task, iterations, **{**defaults, **overrides}).checked()  # type: ignore[arg-type]

    def checked(self) -> PPOConfig:
        """This config, or ValueError naming the first setting out of range."""
        if self.task not in ROW_TASKS + ARENA_TASKS:
            raise ValueError(_TASK_ERROR.format(task=self.task))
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
        # A 2-D robot sends payload 1 + its choice: 0 says nothing.
        top = MAX_PAYLOAD if self.task in ARENA_TASKS else MAX_VOCABULARY
        if isinstance(self.vocabulary, bool) or not isinstance(self.vocabulary, int) or not 2 <= self.vocabulary <= top:
            raise ValueError(f"vocabulary must be an integer in 2 ... {top}, got {self.vocabulary!r}")
        for key in ("team_reward", "centralised_critic"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"{key} must be True or False, got {getattr(self, key)!r}")  # noqa: TRY004
        return self


_TASK_ERROR = ("task must be 'distribute' or 'colour' (a row task) or a 2-D task "
               f"({', '.join(map(repr, ARENA_TASKS))}), got {{task!r}}")  # fmt: skip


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
    env's flat action, for a collector), `critic`, `loss` (PPO's, with GAE), the key of the actor's
    sample and the agent slots the networks were built for."""

    actor: ProbabilisticActor
    policy: TensorDictSequential
    critic: TensorDictModule
    loss: ClipPPOLoss
    action_key: str
    n_agents: int

    def state_dict(self) -> dict:
        """The weights of the actor and the critic."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Load weights written by `state_dict`."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])


class _ArenaFeatures(nn.Module):
    """A 2-D agent's flat observation as the networks read it: each field divided by its bound (to
    [0, 1]), except the payloads (heard per sensor, and its own last one), one-hot over 0 (nothing),
    the vocabulary's 1 ... vocabulary, and one slot for any other payload."""

    def __init__(self, task: type[ArenaTask], vocabulary: int) -> None:
        super().__init__()
        self.vocabulary = vocabulary
        self.parts: list[tuple[int, int, bool]] = []
        scale, start = [], 0
        for f in task.observation_fields:
            payload = f.name in _PAYLOAD_FIELDS
            self.parts.append((start, start + f.width, payload))
            scale += [1.0 / f.high] * f.width
            start += f.width
        self.register_buffer("scale", torch.tensor(scale), persistent=False)
        self.width = sum((b - a) * (vocabulary + 2 if payload else 1) for a, b, payload in self.parts)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        scaled = obs * self.scale
        out = []
        for a, b, payload in self.parts:
            if payload:
                heard = obs[..., a:b].long().clamp(0, self.vocabulary + 1)
                out.append(nn.functional.one_hot(heard, self.vocabulary + 2).flatten(-2).float())
            else:
                out.append(scaled[..., a:b])
        return torch.cat(out, dim=-1)


#: The observation fields that hold payloads (one-hot for the networks).
_PAYLOAD_FIELDS = ("message_payload", "sent")


class _WheelsAndChoice(torch.distributions.Distribution):
    """Two wheel speeds (a tanh-squashed Gaussian over [low, high]) and one categorical choice,
    independent; a value is (left, right, choice) with the choice as a float."""

    arg_constraints: ClassVar[dict] = {}
    has_rsample = False

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, logits: torch.Tensor, low: float, high: float) -> None:
        self.wheels = TanhNormal(loc, scale, low=low, high=high)
        self.choice = torch.distributions.Categorical(logits=logits)
        super().__init__(self.choice.batch_shape, torch.Size([3]), validate_args=False)

    def _join(self, wheels: torch.Tensor, choice: torch.Tensor) -> torch.Tensor:
        return torch.cat([wheels, choice.unsqueeze(-1).to(wheels.dtype)], dim=-1)

    def sample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:  # noqa: B008
        with torch.no_grad():
            return self._join(self.wheels.sample(sample_shape), self.choice.sample(sample_shape))

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return self.wheels.log_prob(value[..., :2]) + self.choice.log_prob(value[..., 2].long())

    def entropy(self) -> torch.Tensor:
        # The categorical's exactly; the squashed Gaussian's from one draw, as PPO's loss estimates
        # a TanhNormal's alone.
        return self.choice.entropy() - self.wheels.log_prob(self.wheels.rsample())

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self._join(self.wheels.deterministic_sample, self.choice.probs.argmax(-1))


class _Heads(nn.Module):
    """The actor MLP's outputs as (loc, scale) of the two wheels and the choice's logits."""

    def __init__(self) -> None:
        super().__init__()
        self.normal = NormalParamExtractor()

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        loc, scale = self.normal(out[..., :4])
        return loc, scale, out[..., 4:]


class _ArenaToAction(nn.Module):
    """The env's flat action of a 2-D task (its action fields in order) from the policy's sample:
    (left, right, choice) or the choice alone, the choice being colour * vocabulary + message index."""

    def __init__(self, task: type[ArenaTask], vocabulary: int) -> None:
        super().__init__()
        self.names = [f.name for f in task.action_fields]
        self.vocabulary = vocabulary

    def forward(self, sample: torch.Tensor) -> torch.Tensor:
        return torch.stack([v.float() for v in _arena_fields(sample, self.names, self.vocabulary).values()], dim=-1)


def _arena_fields(sample: torch.Tensor, names: list[str], vocabulary: int) -> dict[str, torch.Tensor]:
    """The action fields `names` (of left, right, colour, message, in this order) of a 2-D policy's
    sample. The message is the payload 1 + its index."""
    wheels = "left" in names
    choice = sample[..., 2].long() if wheels else sample.long()
    out = {"left": sample[..., 0], "right": sample[..., 1]} if wheels else {}
    if "colour" in names:
        out["colour"] = choice // vocabulary
    out["message"] = 1 + choice % vocabulary
    return out


def _arena_layout(task: str) -> tuple[type[ArenaTask], bool, int]:
    """The 2-D task's class, whether it has wheels, and its colours (1 where it has none)."""
    arena = get_task(task)
    fields = {f.name: f for f in arena.action_fields}
    if list(fields)[-1] != "message" or ("left" in fields) != ("right" in fields) or not set(fields) <= {"left", "right", "colour", "message"}:
        raise ValueError(f"task {task!r}: MAPPO acts on (left, right, colour, message) in this order, got {list(fields)}")
    colours = int(fields["colour"].high) + 1 if "colour" in fields else 1
    return arena, "left" in fields, colours


#: The actor's and the critic's MLP (2 x 64, tanh), shared by the agents.
_MLP = {"depth": 2, "num_cells": 64, "activation_class": nn.Tanh, "share_params": True}


def _arena_actor(config: PPOConfig, n_agents: int) -> tuple[ProbabilisticActor, nn.Module, str]:
    """A 2-D task's actor for `n_agents` slots, the module that maps its sample to the env's flat
    action, and the key of its sample."""
    arena, wheels, colours = _arena_layout(config.task)
    features = _ArenaFeatures(arena, config.vocabulary)
    choices = colours * config.vocabulary
    net = nn.Sequential(features, MultiAgentMLP(features.width, 4 * wheels + choices, n_agents, centralised=False, **_MLP))
    obs = [(GROUP, "observation")]
    if wheels:
        action_key = "wheels_choice"
        actor = ProbabilisticActor(
            TensorDictModule(nn.Sequential(net, _Heads()), in_keys=obs, out_keys=[(GROUP, "loc"), (GROUP, "scale"), (GROUP, "logits")]),
            in_keys=[(GROUP, "loc"), (GROUP, "scale"), (GROUP, "logits")],
            out_keys=[(GROUP, action_key)],
            distribution_class=_WheelsAndChoice,
            distribution_kwargs={"low": -MAX_WHEEL_SPEED_CM_S, "high": MAX_WHEEL_SPEED_CM_S},
            return_log_prob=True,
        )  # fmt: skip
    else:
        action_key = "choice"
        actor = ProbabilisticActor(
            TensorDictModule(net, in_keys=obs, out_keys=[(GROUP, "logits")]),
            in_keys=[(GROUP, "logits")],
            out_keys=[(GROUP, action_key)],
            distribution_class=torch.distributions.Categorical,
            return_log_prob=True,
        )
    return actor, _ArenaToAction(arena, config.vocabulary), action_key


def _ppo(config: PPOConfig, actor: ProbabilisticActor, to_action: nn.Module, critic: TensorDictModule, action_key: str, n_agents: int) -> Mappo:
    """The policy (actor, then the env's action) and PPO's clipped loss with GAE over `actor` and `critic`."""
    policy = TensorDictSequential(
        actor, TensorDictModule(to_action, in_keys=[(GROUP, action_key)], out_keys=[(GROUP, "action")])
    )
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=config.entropy_coeff, normalize_advantage=False)  # fmt: skip
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, action_key), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  sample_log_prob=(GROUP, f"{action_key}_log_prob"))  # fmt: skip
    loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda)
    return Mappo(actor, policy, critic, loss, action_key, n_agents)


def make_mappo(config: PPOConfig, n_agents: int) -> Mappo:
    """MAPPO for `config.task` with `n_agents` agent slots: one MLP (2 x 64, tanh) shared by the agents;
    a tanh-squashed Gaussian over the speed range (distribute, message 0), a categorical over
    (colour, message) pairs (colour), or for a 2-D task a tanh-squashed Gaussian over its wheels
    where it has wheels and a categorical over its (colour, message) pairs; a critic that sees
    every agent's observation (or, without `centralised_critic`, only its own: IPPO). Draws the
    initial weights from torch's global generator."""
    if config.task in ARENA_TASKS:
        actor, to_action, action_key = _arena_actor(config, n_agents)
        features = _ArenaFeatures(get_task(config.task), config.vocabulary)
        critic_net = nn.Sequential(features, MultiAgentMLP(features.width, 1, n_agents, centralised=config.centralised_critic, **_MLP))
        critic = TensorDictModule(critic_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
        return _ppo(config, actor, to_action, critic, action_key, n_agents)
    colour = config.task == "colour"
    features: nn.Module = _Features(config.vocabulary) if colour else _Scale()
    width = READINGS + 2 * (config.vocabulary + 1) if colour else OBSERVATION_SIZE
    outputs = 2 * config.vocabulary if colour else 2
    actor_net = nn.Sequential(features, MultiAgentMLP(width, outputs, n_agents, centralised=False, **_MLP))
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
    critic_net = nn.Sequential(
        _Features(config.vocabulary) if colour else _Scale(),
        MultiAgentMLP(width, 1, n_agents, centralised=config.centralised_critic, **_MLP),
    )
    critic = TensorDictModule(critic_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return _ppo(config, actor, to_action, critic, action_key, n_agents)


# ---------------------------------------------------------------------- training
def make_training_env(config: PPOConfig, rows: RowSpec | ArenaSpec, seed: int) -> EnvBase:
    """`config.num_envs` rows of `rows` (or arenas of a 2-D task's layout) from seed `seed`, flat
    observations and actions.

    A row runs 40 steps. A "distribute" row ends when solved (what comes after does not count in
    the closed-loop figures); a "colour" row runs its 40 steps, since a row must stay right, not be
    right once. A 2-D arena runs the task's `max_cycles` with noise and is never ended when solved,
    as `imitation.arena_evaluation` scores it (a decision must hold, a spread stay spread)."""
    if config.task in ARENA_TASKS:
        if not isinstance(rows, ArenaSpec):
            raise ValueError(f"rows of 2-D task {config.task!r} must be an ArenaSpec (its layout), got {type(rows).__name__}")
        arena = ArenaConfig(layout=rows, terminate_when_solved=False, clip_actions=True, flat_observation=True, flat_action=True)
        return make_vec_env(config.task, config.num_envs, seed=seed, config=arena)
    if not isinstance(rows, RowSpec):
        raise ValueError(f"rows of row task {config.task!r} must be a RowSpec, got {type(rows).__name__}")  # noqa: TRY004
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
    """The trained policy of a row task as a `Controller` for `closed_loop` (the ends send 0, as in training)."""
    if config.task not in ROW_TASKS:
        raise ValueError(f"mappo_controller runs a row task's policy; for 2-D task {config.task!r} use mappo_policy")
    out_keys = ["speed", "message"] if config.task == "distribute" else ["colour", "message"]
    module = TensorDictModule(_Deployed(mappo, config), in_keys=["prox_values", "prox_comm", "messages", "inner"],
                              out_keys=out_keys)  # fmt: skip
    return Controller(CONTROLLER, module, "zero", 0)


class _ArenaDeployed:
    """A 2-D task's trained actor on an `ArenaVecEnv` (``td -> td``): every agent's most likely
    action from its observation (flat, or the fields concatenated in the task's order, which is
    the flat one), written as the env takes actions; absent agents get zero actions."""

    def __init__(self, actor: ProbabilisticActor, config: PPOConfig, env: ArenaVecEnv) -> None:
        self.actor = actor
        self.env = env
        _, self.wheels, _ = _arena_layout(config.task)
        self.vocabulary = config.vocabulary
        self.key = "wheels_choice" if self.wheels else "choice"
        self.fields = [f.name for f in env.task.observation_fields]
        self.actions = [f.name for f in env.task.action_fields]

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        obs = td[GROUP, "observation"]
        if isinstance(obs, TensorDictBase):
            obs = torch.cat([obs[name] for name in self.fields], dim=-1)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            sample = self.actor(TensorDict({GROUP: {"observation": obs}}, batch_size=td.batch_size))[GROUP, self.key]
        fields = _arena_fields(sample, self.actions, self.vocabulary)
        present = td.get((GROUP, "mask"), None)
        if present is not None:
            fields = {k: torch.where(present, v, torch.zeros_like(v)) for k, v in fields.items()}
        if self.env.flat_action:
            td[GROUP, "action"] = torch.stack([v.float() for v in fields.values()], dim=-1)
        else:
            td[GROUP, "action"] = TensorDict({k: v if k in ("colour", "message") else v.float() for k, v in fields.items()},
                                             batch_size=obs.shape[:-1])  # fmt: skip
        return td


def mappo_policy(mappo: Mappo, config: PPOConfig) -> PolicyFactory:
    """A 2-D task's trained policy as a policy factory for `imitation.arena_evaluation.evaluate`
    (``env -> (td -> td)``): its most likely action, from each agent's own observation. On an env of
    another agent count (another N) it runs a copy of the actor built for it, with the same weights."""
    if config.task not in ARENA_TASKS:
        raise ValueError(f"mappo_policy runs a 2-D task's policy; for row task {config.task!r} use mappo_controller")

    def factory(env: ArenaVecEnv) -> Callable[[TensorDictBase], TensorDictBase]:
        if env.task.name != config.task:
            raise ValueError(f"the policy was trained on task {config.task!r}, not on {env.task.name!r}")
        actor = mappo.actor
        if env.n_agents != mappo.n_agents:
            # The agents share one set of weights: only the slots the actor checks for differ. Built
            # without drawing from torch's global generator, whose draws training owns.
            with torch.random.fork_rng():
                actor, _, _ = _arena_actor(config, env.n_agents)
            actor.load_state_dict(mappo.actor.state_dict())
        return _ArenaDeployed(actor, config, env)

    return factory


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


def load_mappo_policy(path: str | Path) -> PolicyFactory:
    """The policy factory (`mappo_policy`) of a 2-D task's policy file written by `save_mappo`."""
    return mappo_policy(*load_mappo(path))

