"""What a task is made of: its action fields, its observation fields, its controllers and its rules.

A task is one module (tasks/distribute.py, tasks/colour.py, or a user's own file) holding one
`Task` subclass. The batched core (`RowsCore`) runs its rules; the PettingZoo env, `make_vec_env`
and imitation's experts read its tables (`action_fields`, `observation_fields`, `controllers`) and
nothing else, so that a new task needs no edit anywhere else (docs/tasks.md, "Writing a task").

Controllers are array-level functions over robots: ``fn(inputs, **options) -> {field: (K,)}``,
where `inputs` maps each key the controller `reads` to an array over the same K robots (K, ...):
the task's observation keys (what the robot senses) and the privileged keys of `PRIVILEGED_KEYS`
(what only an omniscient controller may read). A view gathers those arrays from its own format.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium
import numpy as np

from .arguments import check_choice

if TYPE_CHECKING:
    from .core import RowsCore

#: The privileged per-robot inputs of a controller, beside the observations: (K, 2) position (cm,
#: the row's frame), (K,) heading (rad), goal x (cm), goal colour (1 blue, 0 red) and N (robots in
#: the robot's row, ends included).
PRIVILEGED_KEYS = ("position", "angle", "goal", "goal_colour", "n_robots")


@dataclass(frozen=True)
class ActionField:
    """One component of an action: a continuous value in [low, high] or an integer 0 ... high.

    Attributes:
        none: what a robot that does not act (an end, a padding slot) records for this field.
    """

    name: str
    low: float
    high: float
    discrete: bool
    unit: str = ""
    none: float = 0

    def space(self) -> gymnasium.Space:
        """The field's own gymnasium space (Box (1,) or Discrete)."""
        if self.discrete:
            return gymnasium.spaces.Discrete(int(self.high) + 1)
        return gymnasium.spaces.Box(self.low, self.high, (1,), np.float32)

    def describe(self) -> str:
        kind = "an int" if self.discrete else "a finite number"
        return f"{kind} in {np.float32(self.low):g} ... {np.float32(self.high):g} {self.unit}".rstrip()


@dataclass(frozen=True)
class ObservationField:
    """One component of an agent's observation: `width` float32 values in [low, high], read from the
    core's per-robot array `source` (B, M, width)."""

    name: str
    width: int
    low: float
    high: float
    source: str

    def read(self, core: RowsCore) -> np.ndarray:
        """The field for every robot slot (B, M, width)."""
        return getattr(core, self.source)


@dataclass(frozen=True)
class Controller:
    """A controller of a task: ``fn(inputs, **options) -> {action field: (K,) array}``.

    Attributes:
        reads: the input keys `fn` needs: observation keys of the task and `PRIVILEGED_KEYS`.
        options: the choices of each option (the first is the default), as ``{"sensing": (...)}``.
        end_message: the payload the env's end robots must broadcast for it, if it needs one.
        doc: one line for the docs.
    """

    fn: Callable[..., dict[str, np.ndarray]]
    reads: tuple[str, ...]
    options: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    end_message: int | None = None
    doc: str = ""

    def bind(self, *args: Any, **kwargs: Any) -> dict[str, Any]:
        """The options of `args` / `kwargs` (in the order of `options`), checked, defaults filled in."""
        names = list(self.options)
        if len(args) > len(names):
            raise ValueError(f"the controller takes the options {names}, got {len(args)} positional values")
        given = dict(zip(names, args))
        for key, value in kwargs.items():
            if key not in self.options or key in given:
                raise ValueError(f"unknown or repeated controller option {key!r}; the options are {names}")
            given[key] = value
        return {k: check_choice(k, given.get(k, choices[0]), choices) for k, choices in self.options.items()}

    def check_end_message(self, end_message: int, name: str) -> None:
        """ValueError unless an env whose ends broadcast `end_message` suits this controller."""
        if self.end_message is not None and end_message != self.end_message:
            raise ValueError(
                f"the {name} controller needs an env with end_message={self.end_message} (the ends start "
                f"its protocol), got {end_message}"
            )


class Task:
    """A task of the row: its tables (read by every view) and its rules (run by the core).

    A subclass sets `name`, `version`, `action_fields`, `observation_fields`, `controllers`,
    `reward_range` and `terminate_when_solved`, and implements `apply`, `rewards` and `solved`;
    `reset_rows` may set per-task state of the rows being reset. Its ``__init__`` keyword
    arguments are the task's own options (``reward`` of "distribute"), which the views pass on.
    """

    name: ClassVar[str] = ""
    #: PettingZoo's version rule: bumped whenever a change can change what a user observes or learns.
    version: ClassVar[int] = 0
    action_fields: ClassVar[tuple[ActionField, ...]] = ()
    observation_fields: ClassVar[tuple[ObservationField, ...]] = ()
    controllers: ClassVar[Mapping[str, Controller]] = {}
    #: Bounds of one agent's reward in one step.
    reward_range: ClassVar[tuple[float, float]] = (-np.inf, np.inf)
    #: The default of `EnvConfig.terminate_when_solved`.
    terminate_when_solved: ClassVar[bool] = True

    def reset_rows(self, core: RowsCore, rows: np.ndarray) -> None:
        """Per-task state of `rows` (B,) bool at reset, before the first sensing."""

    def apply(self, core: RowsCore, values: np.ndarray) -> None:
        """Set the world's inputs from the agents' actions: `values` (K, fields) for the robots
        `core.agent_robots` (K,), in `action_fields` order."""
        raise NotImplementedError

    def rewards(self, core: RowsCore, before: np.ndarray) -> np.ndarray:
        """Per-robot rewards (B, M) of the step just taken (0 where not an agent); `before` holds
        the distances to the goals (B, M) before it."""
        raise NotImplementedError

    def solved(self, core: RowsCore) -> np.ndarray:
        """(B,) bool: the row's task is done now."""
        raise NotImplementedError

    def goal_marker_x(self, core: RowsCore, row: int) -> np.ndarray:
        """Where rendering marks each robot's goal (in its goal colour): at the goal position."""
        return core.goals[row, : core.n[row]]

    # ------------------------------------------------------------------ derived from the tables
    @classmethod
    def env_name(cls) -> str:
        """The PettingZoo id, e.g. "thymio/distribute-v1"."""
        return f"thymio/{cls.name}-v{cls.version}"

    @classmethod
    def controller(cls, name: str) -> Controller:
        """The controller `name` of the table, or a ValueError naming the ones there are."""
        check_choice("controller", name, tuple(cls.controllers))
        return cls.controllers[name]

    @classmethod
    def split_observation(cls, flat: np.ndarray) -> dict[str, np.ndarray]:
        """The named fields of flat observations (..., width), in `observation_fields` order."""
        cuts = np.cumsum([f.width for f in cls.observation_fields])[:-1]
        return dict(zip((f.name for f in cls.observation_fields), np.split(flat, cuts, axis=-1)))

    @classmethod
    def check_tables(cls) -> None:
        """ValueError unless the tables are consistent: unique field names, and controllers that read
        only observation keys and `PRIVILEGED_KEYS`."""
        for kind, fields in (("action", cls.action_fields), ("observation", cls.observation_fields)):
            names = [f.name for f in fields]
            if not names or len(set(names)) != len(names):
                raise ValueError(f"task {cls.name!r} needs {kind} fields with distinct names, got {names}")
        known = {f.name for f in cls.observation_fields} | set(PRIVILEGED_KEYS)
        for name, controller in cls.controllers.items():
            unknown = sorted(set(controller.reads) - known)
            if unknown:
                raise ValueError(
                    f"controller {name!r} of task {cls.name!r} reads {unknown}, which are neither observation keys "
                    f"nor privileged keys {list(PRIVILEGED_KEYS)}"
                )
