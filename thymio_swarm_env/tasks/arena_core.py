"""The batched core of the 2-D tasks: B arenas of robots in one `World`, stepped together.

The 2-D sibling of `RowsCore` (tasks/core.py), with the same conventions: the `Task` tables
(tasks/task.py), one settings object validated once (`ArenaConfig`, as `EnvConfig`), the seeding
rule (run r's start depends only on (seed, r); arena b draws the runs first_run + b, first_run + b
+ B, ...), per-robot arrays padded to the largest arena, M robots, with `mask` marking the real
ones, and partial resets.

Arena b is the rectangle [0, w_b] x [0, h_b] of its own frame, placed at x = b * stride in the
world. Its four walls are static boxes `WALL_CM` thick (so that arenas of different sizes share one
world; a box face is a wall to the sensors, the contacts and communication, which the walls block),
and the arenas lie `CELL_GAP_CM` apart. Every robot is an agent: agent slot j is robot j.

One environment step is one simulator step of 0.1 s, as for the rows. A partial reset moves the
robots of the arenas it resets where their geometry (N, size, obstacles) is unchanged; otherwise it
rebuilds the world, keeping the other arenas' poses, broadcasts and LEDs, and the noise generator.
With noise on, an arena's trajectory depends on the batch it is stepped in (not with noise off).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numba
import numpy as np

from ..sim import World
from ..sim.arena import ConvexPolygon, Obstacle, Rectangle
from ..sim.robot import COMM_MAX, MAX_PAYLOAD, MAX_WHEEL_SPEED_CM_S, N_SENSORS, PROX_MAX
from .arguments import check_int
from .batched import BatchedCore, field_bounds, split_fields
from .config import build_task, check_settings
from .layouts import ArenaSpec, Layout, task_rng
from .rows import DT, MESSAGE_SCALE
from .task import ActionField, ObservationField, Task

#: Thickness of the boxes that make an arena's walls, and the free space between two arenas (cm).
WALL_CM = 10.0
CELL_GAP_CM = 60.0
#: LED codes of the 2-D tasks: -1 off, then red, blue, green; the RGB of each, indexed by code.
OFF, RED, BLUE, GREEN = -1, 0, 1, 2
LED_RGB = np.array([(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.8, 0.0), (0.0, 0.0, 0.0)])

#: The wheel targets (left, right) of every 2-D task.
LEFT_FIELD = ActionField("left", -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S, False, "cm/s")
RIGHT_FIELD = ActionField("right", -MAX_WHEEL_SPEED_CM_S, MAX_WHEEL_SPEED_CM_S, False, "cm/s")
#: The payload broadcast in a step.
ARENA_MESSAGE_FIELD = ActionField("message", 0, MAX_PAYLOAD, True, "payload")
#: What a Thymio senses in an arena: proximity readings, communication intensities, and per
#: receiving sensor the payload with the strongest intensity there and that intensity.
ARENA_SENSING = (
    ObservationField("prox_values", N_SENSORS, 0, PROX_MAX, "prox_values"),
    ObservationField("prox_comm", N_SENSORS, 0, COMM_MAX, "prox_comm"),
    ObservationField("message_payload", N_SENSORS, 0, MAX_PAYLOAD, "message_payload"),
    ObservationField("message_intensity", N_SENSORS, 0, COMM_MAX, "message_intensity"),
)
#: What a robot knows of itself: the payload it broadcast in the last step (its one register).
SENT_FIELD = ObservationField("sent", 1, 0, MAX_PAYLOAD, "sent")

#: Per-robot fields of every 2-D task's state, (name, width, low, high), before the task's own.
COMMON_STATE: tuple[tuple[str, int, float, float], ...] = (
    ("positions", 2, -np.inf, np.inf),
    ("angles", 1, -np.pi, np.pi),
    ("colours", 1, OFF, GREEN),
    ("messages", 1, 0, MAX_PAYLOAD),
    ("present", 1, 0, 1),
)
#: Privileged controller inputs every 2-D task offers beside its state fields: the arena's
#: (width, height) and N, per robot.
ARENA_PRIVILEGED = ("arena", "n_robots")


@dataclass(frozen=True)
class ArenaConfig:
    """The settings of a 2-D task's episodes, shared by its PettingZoo env and `make_vec_env`.

    Attributes:
        layout: how starts are drawn (`ArenaSpec`: ``n_robots``, ``width``, ``height``, ``obstacles``,
            ``start``); None takes the task's default.
        max_cycles: steps after which an episode is truncated; None takes the task's default.
        sensor_noise: as in `EnvConfig`, and so are motor_noise, initial_message, first_run,
            terminate_when_solved, clip_actions, flat_observation and flat_action.
    """

    layout: ArenaSpec | None = None
    max_cycles: int | None = None
    sensor_noise: bool = True
    motor_noise: bool = True
    initial_message: Literal["zero", "random"] = "zero"
    first_run: int = 0
    terminate_when_solved: bool | None = None
    clip_actions: bool = False
    flat_observation: bool = False
    flat_action: bool = False

    def __post_init__(self) -> None:
        if self.layout is not None and not isinstance(self.layout, ArenaSpec):
            raise ValueError(f"layout must be an ArenaSpec, got {type(self.layout).__name__}")
        check_settings(self, task_max_cycles=True)

    def for_task(self, task: type[ArenaTask]) -> ArenaConfig:
        """This config with the task's defaults where it says None."""
        return dataclasses.replace(
            self,
            layout=self.layout or task.default_layout,
            terminate_when_solved=task.terminate_when_solved if self.terminate_when_solved is None else self.terminate_when_solved,
            max_cycles=task.max_cycles if self.max_cycles is None else self.max_cycles,
        )


LAYOUT_KEYS = ("n_robots", "width", "height", "obstacles", "start")


def arena_task_and_config(task: type[ArenaTask], config: ArenaConfig | None, kwargs: Mapping[str, Any]) -> tuple[ArenaTask, ArenaConfig]:
    """The task built with its options and the config, from a view's keywords: a ready `config`, or
    its fields as keywords (``n_robots``, ``width``, ``height``, ``obstacles``, ``start`` make the
    layout, over the task's default one); the other keywords are the task's options."""
    names = {f.name for f in dataclasses.fields(ArenaConfig)} - {"layout"}
    if config is not None:
        if not isinstance(config, ArenaConfig):
            raise ValueError(f"config must be an ArenaConfig, got {type(config).__name__}")
        both = sorted(set(kwargs) & (names | set(LAYOUT_KEYS)))
        if both:
            raise ValueError(f"give the settings {both} in config or as keywords, not both")
        options = dict(kwargs)
    else:
        layout = None
        given = {k: kwargs[k] for k in LAYOUT_KEYS if k in kwargs}
        if given:
            layout = dataclasses.replace(task.default_layout, **given)
        config = ArenaConfig(layout=layout, **{k: v for k, v in kwargs.items() if k in names})
        options = {k: v for k, v in kwargs.items() if k not in names and k not in LAYOUT_KEYS}
    built = build_task(task, options, "ArenaConfig (n_robots, width, height, obstacles, start, max_cycles, ...)")
    return built, config.for_task(task)


class ArenaTask(Task):
    """A 2-D task: the `Task` tables, and rules over an `ArenaCore`.

    A subclass sets the `Task` class attributes and `default_layout`, `state_fields` (its own
    per-robot state, after `COMMON_STATE`), and implements `apply`, `rewards` and `solved`;
    `reset_rows` sets its per-arena state (`state_arrays` reads it back for the state).
    Controllers read observation keys, the state fields by name and `ARENA_PRIVILEGED`.
    """

    default_layout: ClassVar[ArenaSpec] = ArenaSpec()
    state_fields: ClassVar[tuple[tuple[str, int, float, float], ...]] = ()
    max_cycles: ClassVar[int] = 200

    def reset_rows(self, core: ArenaCore, rows: np.ndarray) -> None:
        """Per-task state of the arenas `rows` (B,) bool at reset (`core.task_rngs[b]` draws it)."""

    def observed(self, core: ArenaCore) -> None:
        """Per-task state that follows the sensing (after every reset and step, before the rewards)."""

    def apply(self, core: ArenaCore, values: np.ndarray) -> None:  # type: ignore[override]
        """Set the world's inputs from `values` (K, fields) for the robots `core.robots`: by
        default the fields named left, right, colour and message, where the task has them."""
        w, idx = core.world, core.robots
        names = [f.name for f in self.action_fields]
        if "left" in names:
            w.motor_targets[idx] = values[:, [names.index("left"), names.index("right")]]
        if "message" in names:
            w.comm_tx[idx] = values[:, names.index("message")].astype(np.int64)
        if "colour" in names:
            core.set_colours(values[:, names.index("colour")].astype(np.int64))

    def rewards(self, core: ArenaCore, before: np.ndarray) -> np.ndarray:  # type: ignore[override]
        """Per-robot rewards (B, M) of the step just taken (0 for padding); `before` holds the
        positions (B, M, 2) before it."""
        raise NotImplementedError

    def solved(self, core: ArenaCore) -> np.ndarray:  # type: ignore[override]
        raise NotImplementedError

    def state_arrays(self, core: ArenaCore) -> dict[str, np.ndarray]:
        """The task's state fields, (B, M, width) or (B, M), by name."""
        return {name: getattr(core, name) for name, *_ in self.state_fields}

    @classmethod
    def check_tables(cls) -> None:
        """`Task.check_tables`, with the 2-D privileged keys (state fields, `ARENA_PRIVILEGED`)."""
        for kind, fields in (("action", cls.action_fields), ("observation", cls.observation_fields)):
            names = [f.name for f in fields]
            if not names or len(set(names)) != len(names):
                raise ValueError(f"task {cls.name!r} needs {kind} fields with distinct names, got {names}")
        known = {f.name for f in cls.observation_fields} | set(cls.privileged_keys())
        for name, controller in cls.controllers.items():
            unknown = sorted(set(controller.reads) - known)
            if unknown:
                raise ValueError(f"controller {name!r} of task {cls.name!r} reads {unknown}, which are neither observation nor privileged keys")

    @classmethod
    def privileged_keys(cls) -> tuple[str, ...]:
        return tuple(n for n, *_ in COMMON_STATE + cls.state_fields) + ARENA_PRIVILEGED


def _walls(x0: float, width: float, height: float) -> list[Rectangle]:
    t = WALL_CM
    return [
        Rectangle(x0 - t / 2, height / 2, t, height + 2 * t),
        Rectangle(x0 + width + t / 2, height / 2, t, height + 2 * t),
        Rectangle(x0 + width / 2, -t / 2, width, t),
        Rectangle(x0 + width / 2, height + t / 2, width, t),
    ]


def _shifted(obstacle: Obstacle, dx: float) -> Obstacle:
    """`obstacle` moved by dx along x (from an arena's frame to the world's)."""
    if isinstance(obstacle, ConvexPolygon):
        return ConvexPolygon(tuple((x + dx, y) for x, y in obstacle.vertices), obstacle.height)
    return dataclasses.replace(obstacle, x=obstacle.x + dx)


@numba.njit(cache=True)
def _strongest(receiver: np.ndarray, sender: np.ndarray, payload: np.ndarray, intensities: np.ndarray, n: int) -> tuple:
    best_payload = np.zeros((n, intensities.shape[1]), dtype=np.int64)
    best = np.zeros((n, intensities.shape[1]))
    best_sender = np.full((n, intensities.shape[1]), -1, dtype=np.int64)
    for e in range(len(receiver)):
        r = receiver[e]
        for s in range(intensities.shape[1]):
            # Strictly stronger wins: of equal intensities, the first event in the world's order.
            if intensities[e, s] > best[r, s]:
                best[r, s] = intensities[e, s]
                best_payload[r, s] = payload[e]
                best_sender[r, s] = sender[e]
    return best_payload, best, best_sender


def strongest_per_sensor(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per robot and receiving sensor, the payload whose intensity there was strongest in the last
    step, that intensity, and its sender, (N, 7) each; 0 (sender -1) where nothing arrived."""
    return _strongest(
        world.comm_receiver.astype(np.int64), world.comm_sender.astype(np.int64), world.comm_payload.astype(np.int64),
        np.ascontiguousarray(world.comm_intensities, dtype=np.float64), world.n_robots,
    )


class ArenaCore(BatchedCore):
    """B arenas of Thymio II robots in one world: reset, act, step, observe, reward, end, state.

    Args:
        task: the task (its rules).
        config: the episodes' settings (`ArenaConfig`; its None fields take the task's defaults).
        num_envs: B, the arenas stepped together.
        seed: the seed of the starts and the noise (None: drawn from the operating system).
    """

    configure = staticmethod(arena_task_and_config)

    def __init__(self, task: ArenaTask, config: ArenaConfig, num_envs: int = 1, *, seed: int | None = None) -> None:
        self.task = task
        self.config = config = config.for_task(type(task))
        self.layout = config.layout
        self.num_envs = b = check_int("num_envs", num_envs, 1)
        self.n_max = m = self.layout.n_max
        self.n_agents = m
        self.max_cycles = config.max_cycles
        self.terminate_when_solved = config.terminate_when_solved
        self.stride = self.layout.max_width + 2 * WALL_CM + CELL_GAP_CM
        self._slots = np.arange(m)
        self.seed(seed)
        self.world: World | None = None
        self.layouts: list[Layout | None] = [None] * b
        self.task_rngs: list[np.random.Generator | None] = [None] * b
        self.n = np.zeros(b, dtype=np.int64)
        self.size = np.zeros((b, 2))
        self.run_id = np.zeros(b, dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.mask = np.zeros((b, m), dtype=bool)
        self.colours = np.full((b, m), OFF, dtype=np.int64)
        self.rewards = np.zeros((b, m))
        self.prox_values = np.zeros((b, m, N_SENSORS))
        self.prox_comm = np.zeros((b, m, N_SENSORS))
        self.message_payload = np.zeros((b, m, N_SENSORS), dtype=np.int64)
        self.message_intensity = np.zeros((b, m, N_SENSORS))
        self.sent = np.zeros((b, m, 1), dtype=np.int64)
        self.message_sender = np.full((b, m, N_SENSORS), -1, dtype=np.int64)
        self.solved = np.zeros(b, dtype=bool)
        self.terminated = np.zeros(b, dtype=bool)
        self.truncated = np.zeros(b, dtype=bool)
        self._origin = np.stack([np.arange(b) * self.stride, np.zeros(b)], axis=-1)

    # ------------------------------------------------------------------ seeding and layout
    @property
    def counts(self) -> ArenaSpec:
        return self.layout

    @property
    def agent_mask(self) -> np.ndarray:
        """(B, M) bool: agent slot j of arena b is a robot of it (every robot is an agent)."""
        return self.mask

    def _set_layout(self) -> None:
        offsets = np.concatenate([[0], np.cumsum(self.n)[:-1]])
        self.mask = self._slots[None, :] < self.n[:, None]
        self.flat = np.where(self.mask, offsets[:, None] + self._slots[None, :], 0)
        self.robots = self.flat[self.mask]
        self.agent_robots = self.robots
        self._dense = bool(self.mask.all())

    def per_slot(self, values: np.ndarray) -> np.ndarray:
        """A new (B, M, ...) array over the slots of `values` (N, ...) over the world's robots, 0 for padding."""
        if self._dense:
            return values.reshape(self.flat.shape + values.shape[1:]).copy()
        out = values[self.flat]
        out[~self.mask] = 0
        return out

    def positions(self) -> np.ndarray:
        """(B, M, 2) positions in each arena's own frame (cm), 0 for padding."""
        pos = self.per_slot(self.world.positions) - self._origin[:, None, :]
        pos[~self.mask] = 0.0
        return pos

    def angles(self) -> np.ndarray:
        """(B, M) headings wrapped to [-pi, pi), 0 for padding."""
        a = (self.per_slot(self.world.angles) + np.pi) % (2 * np.pi) - np.pi
        return np.where(self.mask, a, 0.0)

    def set_colours(self, codes: np.ndarray) -> None:
        """Show the LED colours `codes` (K,) (`OFF`, `RED`, `BLUE`, `GREEN`) on the robots `robots`."""
        self.colours[self.mask] = codes
        self.world.led_top[self.robots] = LED_RGB[codes]

    # ------------------------------------------------------------------ reset
    def reset(self, rows: np.ndarray | None = None) -> None:
        """Start new episodes in the arenas `rows` (B,) bool (all when None, and at the first reset)."""
        first = self.world is None
        drawn = self._runs_to_start(rows)
        if drawn is None:
            return
        rows, which, runs = drawn
        new = {int(r): self.layout.draw(self.seed_value, int(run)) for r, run in zip(which, runs)}
        same = not first and all(self.layouts[r].geometry() == new[r].geometry() for r in new)
        self.run_id[which] = runs
        old_flat, old = (None, None) if first else (self.flat, self.world)
        for r, lay in new.items():
            self.layouts[r] = lay
            self.task_rngs[r] = task_rng(self.seed_value, int(self.run_id[r]))
            self.n[r] = lay.n_robots
            self.size[r] = (lay.width, lay.height)
        if bool(rows.all()):
            self._build(int(self.world_seed(runs)), None)
        elif not same:
            self._build(None, (old, old_flat, rows))
        else:
            idx = self.flat[which][self.mask[which]]
            pos = np.concatenate([new[int(r)].positions + self._origin[r] for r in which])
            ang = np.concatenate([new[int(r)].angles for r in which])
            self.world.set_poses(idx, pos, ang)
            self.world.motor_targets[idx] = 0.0
        self._start(rows, runs)
        self.world.sense()
        self._finish_rows(rows, which)

    def _build(self, seed: int | None, keep: tuple | None) -> None:
        """A new world of every arena's walls, obstacles and robots, its noise seeded by `seed`; with
        `keep` (the old world, its slots and the arenas being reset), the other arenas keep their
        state and the noise generator goes on."""
        obstacles = []
        for b, lay in enumerate(self.layouts):
            x0 = float(self._origin[b, 0])
            obstacles += _walls(x0, lay.width, lay.height)
            obstacles += [_shifted(o, x0) for o in lay.obstacles]
        world = World(seed=seed or 0, sensor_noise=self.config.sensor_noise, motor_noise=self.config.motor_noise, obstacles=obstacles)
        if keep is not None:
            world.rng = keep[0].rng
        self._set_layout()
        pos = np.zeros((self.num_envs, self.n_max, 2))
        ang = np.zeros((self.num_envs, self.n_max))
        for b, lay in enumerate(self.layouts):
            pos[b, : lay.n_robots] = lay.positions + self._origin[b]
            ang[b, : lay.n_robots] = lay.angles
        if keep is not None:
            old, old_flat, rows = keep
            kept = self.mask & ~rows[:, None]
            pos[kept] = old.positions[old_flat[kept]]
            ang[kept] = old.angles[old_flat[kept]]
        world.add_robots(pos[self.mask], ang[self.mask])
        world.comm_enabled[:] = True
        if keep is not None:
            world.comm_tx[self.flat[kept]] = old.comm_tx[old_flat[kept]]
            world.led_top[self.flat[kept]] = old.led_top[old_flat[kept]]
            world.motor_targets[self.flat[kept]] = old.motor_targets[old_flat[kept]]
        self.world = world

    def _start(self, rows: np.ndarray, runs: np.ndarray) -> None:
        w = self.world
        reset = self.mask & rows[:, None]
        self.colours[rows] = OFF
        tx = np.zeros((self.num_envs, self.n_max), dtype=np.int64)
        if self.config.initial_message == "random":
            rng = self.message_rng(runs)
            tx[reset] = (rng.uniform(0.0, 1.0, int(reset.sum())) * MESSAGE_SCALE).astype(np.int64)
        w.comm_tx[self.flat[reset]] = tx[reset]
        self.task.reset_rows(self, rows)
        w.led_top[self.flat[reset]] = LED_RGB[self.colours[reset]]

    # ------------------------------------------------------------------ acting and stepping
    def step(self, values: np.ndarray) -> None:
        """Apply the agents' checked actions (B, M, fields), advance the world by 0.1 s, observe."""
        self.task.apply(self, values[self.mask])
        before = self.positions()
        self.world.step(DT)
        self.steps += 1
        self._observe(np.ones(self.num_envs, dtype=bool))
        self.rewards = np.where(self.mask, self.task.rewards(self, before), 0.0)
        self.solved = self.task.solved(self)
        self.terminated = self.solved & self.terminate_when_solved
        self.truncated = self.steps >= self.max_cycles

    def _observe(self, rows: np.ndarray) -> None:
        w = self.world
        payload, strength, sender = strongest_per_sensor(w)
        # Privileged (the task's rules may read it, the agents do not): the slot, in its own arena,
        # of the robot heard strongest at each sensor, -1 for none (messages never cross arenas).
        slot_of = np.r_[self._slots[None, :].repeat(self.num_envs, 0)[self.mask], -1]
        new = {
            "message_sender": np.where(self.mask[..., None], slot_of[self.per_slot(sender)], -1),
            "prox_values": self.per_slot(w.prox_values),
            "prox_comm": self.per_slot(w.prox_comm),
            "message_payload": self.per_slot(payload),
            "message_intensity": self.per_slot(strength),
            "sent": self.per_slot(w.comm_tx)[..., None],
        }
        for name, value in new.items():
            if rows.all():
                setattr(self, name, value)
            else:
                getattr(self, name)[rows] = value[rows]
        self.task.observed(self)

    # ------------------------------------------------------------------ state
    @property
    def state_fields(self) -> tuple[tuple[str, int, float, float], ...]:
        return COMMON_STATE + self.task.state_fields

    def state(self) -> np.ndarray:
        """The global state (B, S) float32: each per-robot field of `state_fields` for robots
        0 ... M-1, field-major, padded with 0 (``present`` 0 beyond N), then the arena's (width, height)."""
        fields = {
            "positions": self.positions(),
            "angles": self.angles(),
            "colours": np.where(self.mask, self.colours, 0),
            "messages": self.per_slot(self.world.comm_tx),
            "present": self.mask,
            **self.task.state_arrays(self),
        }
        b, m = self.num_envs, self.n_max
        parts = [np.reshape(np.where(self.mask.reshape(b, m, *([1] * (w > 1))), fields[n], 0), (b, m * w)) for n, w, _, _ in self.state_fields]
        return np.concatenate([*parts, self.size], axis=1).astype(np.float32)

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (S,) float32 of `state()`."""
        low, high = field_bounds(self.state_fields, self.n_max)
        return np.concatenate([low, np.zeros(2)]).astype(np.float32), np.concatenate([high, np.full(2, np.inf)]).astype(np.float32)

    def state_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.state_bounds()

    def split_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The named fields of `state()` vectors (..., S): (..., M, w) for fields of width w > 1,
        (..., M) for the others, and ``arena`` (..., 2)."""
        out, start = split_fields(state, self.state_fields, self.n_max)
        out["arena"] = state[..., start : start + 2]
        return out

    def privileged(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The privileged controller inputs (..., M, ...) from `state()` vectors (..., S)."""
        s = self.split_state(state)
        present = s["present"] > 0
        s["arena"] = np.broadcast_to(s["arena"][..., None, :], (*present.shape, 2))
        s["n_robots"] = np.broadcast_to(present.sum(-1, keepdims=True), present.shape).astype(np.int64)
        return s
