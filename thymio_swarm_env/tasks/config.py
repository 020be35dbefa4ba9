"""`EnvConfig`: every setting of a row task's episodes, validated once, read by the core and both views."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ..sim.robot import MAX_PAYLOAD
from .arguments import MAX_RUN, check_bool, check_choice, check_int
from .rows import RowSpec
from .task import Task

INITIAL_MESSAGES = ("zero", "random")
#: The boolean settings of every task's episodes.
BOOL_SETTINGS = ("sensor_noise", "motor_noise", "clip_actions", "flat_observation", "flat_action")


def check_settings(config: Any, *, task_max_cycles: bool = False) -> None:
    """Validate, in place, the settings every task's config has (`EnvConfig`, `ArenaConfig`):
    ``max_cycles`` (None too with `task_max_cycles`: the task's default), ``initial_message``,
    ``first_run``, the `BOOL_SETTINGS` and ``terminate_when_solved`` (None or a bool)."""
    set_ = lambda name, value: object.__setattr__(config, name, value)
    if config.max_cycles is not None or not task_max_cycles:
        set_("max_cycles", check_int("max_cycles", config.max_cycles, 1))
    set_("initial_message", check_choice("initial_message", config.initial_message, INITIAL_MESSAGES))
    set_("first_run", check_int("first_run", config.first_run, 0, MAX_RUN))
    for name in BOOL_SETTINGS:
        set_(name, check_bool(name, getattr(config, name)))
    if config.terminate_when_solved is not None:
        set_("terminate_when_solved", check_bool("terminate_when_solved", config.terminate_when_solved))


def build_task(task: type[Task], options: Mapping[str, Any], settings: str) -> Task:
    """The task built with its `options`, or a TypeError naming the unknown ones; `settings` names
    the config's settings for the message."""
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    allowed = [n for n, p in inspect.signature(task.__init__).parameters.items() if n != "self" and p.kind in named]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise TypeError(f"unexpected keyword arguments {unknown}: the settings are those of {settings} and task {task.name!r} takes {allowed or 'no options'}")
    return task(**options)


@dataclass(frozen=True)
class EnvConfig:
    """The settings of a task's episodes, shared by the PettingZoo env and `make_vec_env`.

    Attributes:
        rows: how initial rows are drawn (`RowSpec`: ``n_robots`` and ``avg_gap``).
        max_cycles: steps after which an episode is truncated (>= 1).
        sensor_noise, motor_noise: the simulator's noise (docs/simulator.md).
        end_message: payload (0 ... MAX_PAYLOAD = 2047) the two end robots broadcast every step.
        initial_message: what the agents broadcast before the first observation: "zero", or
            "random" payloads int(U(0, 1) * MESSAGE_SCALE) (0 ... 1023), as the communication network starts.
        first_run: run of row 0's first reset (0 ... 2**62).
        terminate_when_solved: end an episode as soon as its task is solved; None takes the task's
            default (`Task.terminate_when_solved`: True for "distribute", False for "colour").
        clip_actions: clip actions outside their bounds to the bounds (NaN is always an error).
        flat_observation: one Box per agent, the observation fields in the task's order.
        flat_action: one Box per agent, the action fields in the task's order; integer fields
            are rounded to the nearest integer.
    """

    rows: RowSpec = field(default_factory=RowSpec)
    max_cycles: int = 40
    sensor_noise: bool = True
    motor_noise: bool = True
    end_message: int = 0
    initial_message: Literal["zero", "random"] = "zero"
    first_run: int = 0
    terminate_when_solved: bool | None = None
    clip_actions: bool = False
    flat_observation: bool = False
    flat_action: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.rows, RowSpec):
            raise ValueError(f"rows must be a RowSpec, got {type(self.rows).__name__}")  # noqa: TRY004
        check_settings(self)
        object.__setattr__(self, "end_message", check_int("end_message", self.end_message, 0, MAX_PAYLOAD))

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any]) -> tuple[EnvConfig, dict[str, Any]]:
        """The config from flat keyword arguments (``n_robots`` and ``avg_gap`` make `rows`), and the
        arguments that are not the config's (a task's options, say)."""
        names = {f.name for f in dataclasses.fields(cls)} - {"rows"}
        own = {k: v for k, v in kwargs.items() if k in names}
        rest = {k: v for k, v in kwargs.items() if k not in names and k not in ("n_robots", "avg_gap")}
        rows = RowSpec(**{k: kwargs[k] for k in ("n_robots", "avg_gap") if k in kwargs})
        return cls(rows=rows, **own), rest

    def for_task(self, default_termination: bool) -> EnvConfig:
        """This config with `terminate_when_solved` decided: the task's default where it is None."""
        if self.terminate_when_solved is not None:
            return self
        return dataclasses.replace(self, terminate_when_solved=default_termination)


def task_and_config(task: type[Task], config: EnvConfig | None, kwargs: Mapping[str, Any]) -> tuple[Task, EnvConfig]:
    """The task built with its options and the config, from a view's keyword arguments: either a
    ready `config` or its fields as keywords (``n_robots``, ``avg_gap``, ``max_cycles``, ...);
    the other keywords are the task's options (``reward`` of "distribute")."""
    if config is not None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        fields = {f.name for f in dataclasses.fields(EnvConfig)} | {"n_robots", "avg_gap"}
        both = sorted(set(kwargs) & fields)
        if both:
            raise ValueError(f"give the settings {both} in config or as keywords, not both")
        options = dict(kwargs)
    else:
        config, options = EnvConfig.from_kwargs(kwargs)
    built = build_task(task, options, "EnvConfig (n_robots, avg_gap, max_cycles, ...)")
    return built, config.for_task(task.terminate_when_solved)
