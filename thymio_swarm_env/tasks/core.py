"""The batched core of the row tasks: B rows of robots in one `World`, stepped together.

Rows lie on the lines y = b * ROW_STRIDE_Y_CM, far beyond the reach of sensors and messages, so
they cannot see or hear each other and one vectorised world step advances them all. Row b holds
n[b] robots; arrays over robots are padded to the largest row, M robots, with `mask` marking the
real ones and `inner` the agents. Agent slot j (0 ... M-3) is the robot with row index j + 1.

The core does what both front ends need and nothing about their formats: draw the rows, reset any
subset of them, apply actions, step, sense, and keep per row and robot the observations, per-agent
rewards, solved / terminated / truncated and the global state. A task (`Task`, in
tasks/task.py; one module per task) says what an action does, the rewards and the success test.

One environment step is one simulator step of 0.1 s: the actions set before the step move the
robots and are broadcast during it, and the observation after it pairs the sensing of the new
configuration with the messages sent in the step (docs/simulator.md).

Seeding: run r's initial row comes from (seed, r) (tasks/rows.py). Row b draws the runs
first_run + b, first_run + b + B, ... in the order its resets come. When every row is reset at
once, the world is rebuilt and its noise comes from (seed, run of row 0, B); a partial reset moves
the robots of the rows it resets and the noise goes on, so with noise on a row's trajectory depends
on the batch it is stepped in (with noise off it does not).
"""

from __future__ import annotations

import numpy as np

from ..sim import World
from ..sim.robot import COMM_MAX, MAX_PAYLOAD, N_SENSORS, PROX_MAX
from .arguments import check_int
from .batched import BatchedCore, RobotCounts, field_bounds, split_fields
from .config import EnvConfig, task_and_config
from .rows import DT, LED_TABLE, MESSAGE_SCALE, NO_COLOUR, ROW_STRIDE_Y_CM, goal_colours, goal_positions
from .task import ActionField, ObservationField, Task

#: Named per-robot arrays of the global state, with their widths and bounds, in the order of `state()`.
STATE_FIELDS: tuple[tuple[str, int, float, float], ...] = (
    ("positions", 2, -np.inf, np.inf),
    ("angles", 1, -np.pi, np.pi),
    ("goals", 1, -np.inf, np.inf),
    ("goal_colours", 1, 0, 1),
    ("colours", 1, NO_COLOUR, 1),
    ("messages", 1, 0, MAX_PAYLOAD),
    ("present", 1, 0, 1),
)
STATE_WIDTH = sum(w for _, w, _, _ in STATE_FIELDS)


#: The message every agent of a row task broadcasts in a step.
MESSAGE_FIELD = ActionField("message", 0, MAX_PAYLOAD, True, "payload")
#: What an agent of a row task observes: its proximity readings, the communication intensities
#: at its sensors and the raw payloads received from behind and from the front (0 if none).
ROW_OBSERVATION = (
    ObservationField("prox_values", N_SENSORS, 0, PROX_MAX, "prox_values"),
    ObservationField("prox_comm", N_SENSORS, 0, COMM_MAX, "prox_comm"),
    ObservationField("messages", 2, 0, MAX_PAYLOAD, "messages"),
)


class RowsCore(BatchedCore):
    """B rows of Thymio II robots in one world: reset, act, step, observe, reward, end, state.

    Args:
        task: the task (its rules).
        config: the episodes' settings; its `terminate_when_solved` None takes the task's default.
        num_envs: B, the rows stepped together.
        seed: the seed of the rows and the noise (None: drawn from the operating system).
    """

    agent_offset = 1
    configure = staticmethod(task_and_config)

    def __init__(self, task: Task, config: EnvConfig, num_envs: int = 1, *, seed: int | None = None) -> None:
        self.task = task
        self.config = config = config.for_task(task.terminate_when_solved)
        self.rows = rows = config.rows
        self.num_envs = check_int("num_envs", num_envs, 1)
        self.first_run = config.first_run
        self.max_cycles = config.max_cycles
        self.end_message = config.end_message
        self.initial_message = config.initial_message
        self.sensor_noise = config.sensor_noise
        self.motor_noise = config.motor_noise
        self.terminate_when_solved = config.terminate_when_solved
        self.n_max = rows.n_max
        self.n_agents = self.n_max - 2
        b, m = self.num_envs, self.n_max
        self._slots = np.arange(m)
        self.seed(seed)
        self.world: World | None = None
        self.n = np.zeros(b, dtype=np.int64)
        self.run_id = np.zeros(b, dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.mask = np.zeros((b, m), dtype=bool)
        self.inner = np.zeros((b, m), dtype=bool)
        self.goals = np.zeros((b, m))
        self.goal_colours = np.zeros((b, m), dtype=np.int64)
        self.colours = np.full((b, m), NO_COLOUR, dtype=np.int64)
        self.distances = np.zeros((b, m))
        self.rewards = np.zeros((b, m))
        self.prox_values = np.zeros((b, m, N_SENSORS))
        self.prox_comm = np.zeros((b, m, N_SENSORS))
        self.messages = np.zeros((b, m, 2), dtype=np.int64)
        self.solved = np.zeros(b, dtype=bool)
        self.terminated = np.zeros(b, dtype=bool)
        self.truncated = np.zeros(b, dtype=bool)
        self._row_y = np.arange(b) * ROW_STRIDE_Y_CM
        self._positions: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ seeding and layout
    @property
    def counts(self) -> RobotCounts:
        return self.rows

    @property
    def agent_mask(self) -> np.ndarray:
        """(B, M-2) bool: agent slot j of row b is a robot of the row (index j + 1 <= N - 2)."""
        return self.inner[:, 1:-1]

    def _layout(self) -> None:
        """World index of every (row, robot) slot, from the rows' sizes; padding points at robot 0."""
        offsets = np.concatenate([[0], np.cumsum(self.n)[:-1]])
        self.mask = self._slots[None, :] < self.n[:, None]
        self.inner = self.mask & (self._slots[None, :] > 0) & (self._slots[None, :] < self.n[:, None] - 1)
        self.flat = np.where(self.mask, offsets[:, None] + self._slots[None, :], 0)
        self.robots = self.flat[self.mask]
        self.agent_robots = self.flat[:, 1:-1][self.agent_mask]
        self._dense = bool(self.mask.all())

    def _per_slot(self, values: np.ndarray) -> np.ndarray:
        """A new (B, M, ...) array over the slots of `values` (N, ...) over the world's robots."""
        if self._dense:
            # Every row full: the slots are the world's robots in order, and copying them whole is
            # several times cheaper than gathering them through `flat`.
            return values.reshape(self.flat.shape + values.shape[1:]).copy()
        return values[self.flat]

    def positions(self) -> np.ndarray:
        """(B, M, 2) positions in each row's own frame (the row on the x-axis), 0 for padding
        (read-only)."""
        w = self.world
        cached = self._positions
        # A step observes, rewards and reports the state from the same poses: computed once. The
        # world publishes new (read-only) arrays whenever a pose changes, and `_layout` a new
        # `flat`, so the two arrays themselves say whether the cache holds.
        if cached is None or cached[0] is not w.positions or cached[1] is not self.flat:
            pos = self._per_slot(w.positions) - np.stack([np.zeros_like(self._row_y), self._row_y], axis=-1)[:, None, :]
            pos[~self.mask] = 0.0
            pos.flags.writeable = False
            cached = self._positions = (w.positions, self.flat, pos)
        return cached[2]

    def angles(self) -> np.ndarray:
        """(B, M) headings wrapped to [-pi, pi), 0 for padding."""
        a = (self._per_slot(self.world.angles) + np.pi) % (2 * np.pi) - np.pi
        return np.where(self.mask, a, 0.0)

    # ------------------------------------------------------------------ reset
    def reset(self, rows: np.ndarray | None = None, given: dict[int, np.ndarray] | None = None) -> None:
        """Start new episodes in `rows` (B,) bool (all when None). The first reset starts every row,
        whatever `rows` says: there is no episode yet to keep going.

        Args:
            given: explicit initial x (N,) of some rows, by row index, instead of the drawn ones
                (the run counter still advances).
        """
        b = self.num_envs
        drawn = self._runs_to_start(rows)
        if drawn is None:
            return
        rows, which, runs = drawn
        xs = {int(r): self.rows.draw(self.seed_value, int(run)) for r, run in zip(which, runs)}
        xs.update(given or {})
        new_n = self.n.copy()
        new_n[which] = [len(xs[int(r)]) for r in which]
        self.run_id[which] = runs
        full = bool(rows.all())
        move = not full and np.array_equal(new_n, self.n)
        if full:
            self.world = World(seed=self.world_seed(runs), sensor_noise=self.sensor_noise, motor_noise=self.motor_noise)
            self.n = new_n
            self._layout()
            self._add_rows(np.arange(b), xs)
        elif not move:
            self._rebuild(which, xs, new_n)
        self._start_rows(rows, which, runs, xs)
        if move:
            # Moving the robots senses the world, with the broadcasts just set: once, which is
            # most of what a partial reset costs.
            self._move_rows(which, xs)
        else:
            self.world.sense()
        self._finish_rows(rows, which)

    def _row_positions(self, row: int, x: np.ndarray) -> np.ndarray:
        return np.column_stack([x, np.full(len(x), self._row_y[row])])

    def _add_rows(self, which: np.ndarray, xs: dict[int, np.ndarray]) -> None:
        positions = np.concatenate([self._row_positions(r, xs[int(r)]) for r in which])
        # The ends are passive walls: fixed robots, which a robot running into cannot push.
        ends = (self.mask & ~self.inner)[self.mask]
        self.world.add_robots(positions, np.zeros(len(positions)), fixed=ends)
        self.world.comm_enabled[:] = True

    def _move_rows(self, which: np.ndarray, xs: dict[int, np.ndarray]) -> None:
        idx = self.flat[which][self.mask[which]]
        positions = np.concatenate([self._row_positions(r, xs[int(r)]) for r in which])
        self.world.set_poses(idx, positions, np.zeros(len(idx)))
        self.world.motor_targets[idx] = 0.0

    def _rebuild(self, which: np.ndarray, xs: dict[int, np.ndarray], new_n: np.ndarray) -> None:
        """A new world for rows of new sizes: the other rows keep their poses and broadcasts, and the
        noise generator goes on."""
        old, old_flat, old_mask = self.world, self.flat, self.mask
        keep = np.ones(self.num_envs, dtype=bool)
        keep[which] = False
        positions, angles = old.positions[old_flat].copy(), old.angles[old_flat].copy()
        tx, led = old.comm_tx[old_flat].copy(), old.led_top[old_flat].copy()
        self.n = new_n
        self._layout()
        world = World(seed=0, sensor_noise=self.sensor_noise, motor_noise=self.motor_noise)
        world.rng = old.rng
        all_pos = np.zeros((self.num_envs, self.n_max, 2))
        all_ang = np.zeros((self.num_envs, self.n_max))
        all_pos[keep] = positions[keep]
        all_ang[keep] = angles[keep]
        for r in which:
            all_pos[r, : new_n[r]] = self._row_positions(r, xs[int(r)])
        self.world = world
        world.add_robots(all_pos[self.mask], all_ang[self.mask], fixed=(self.mask & ~self.inner)[self.mask])
        world.comm_enabled[:] = True
        kept = self.mask & keep[:, None]
        world.comm_tx[self.flat[kept]] = tx[kept & old_mask]
        world.led_top[self.flat[kept]] = led[kept & old_mask]

    def _start_rows(self, rows: np.ndarray, which: np.ndarray, runs: np.ndarray, xs: dict[int, np.ndarray]) -> None:
        w = self.world
        self.goals[which] = 0.0
        self.goal_colours[which] = 0
        for r in which:
            x = xs[int(r)]
            self.goals[r, : len(x)] = goal_positions(x)
            self.goal_colours[r, : len(x)] = goal_colours(len(x))
        self.colours[which] = NO_COLOUR
        self.task.reset_rows(self, rows)
        # Every robot has broadcast once before the first observation: the ends end_message, the
        # agents 0 ("nothing to say") or random payloads, so that prox_comm is informative at once.
        reset_mask = self.mask & rows[:, None]
        tx = np.zeros((self.num_envs, self.n_max), dtype=np.int64)
        tx[reset_mask & ~self.inner] = self.end_message
        if self.initial_message == "random":
            agents = reset_mask & self.inner
            rng = self.message_rng(runs)
            tx[agents] = (rng.uniform(0.0, 1.0, int(agents.sum())) * MESSAGE_SCALE).astype(np.int64)
        w.comm_tx[self.flat[reset_mask]] = tx[reset_mask]
        w.led_top[self.flat[reset_mask]] = LED_TABLE[self.colours[reset_mask]]

    # ------------------------------------------------------------------ acting and stepping
    def step(self, values: np.ndarray) -> None:
        """Apply the agents' checked actions (B, M-2, fields), advance the world by 0.1 s, observe."""
        self.task.apply(self, values[self.agent_mask])
        before = self.distances
        self.world.step(DT)
        self.steps += 1
        self._observe(np.ones(self.num_envs, dtype=bool))
        self.rewards = self.task.rewards(self, before)
        self.solved = self.task.solved(self)
        self.terminated = self.solved & self.terminate_when_solved
        self.truncated = self.steps >= self.max_cycles

    def _observe(self, rows: np.ndarray) -> None:
        """Read the sensing of `rows` (B,) bool from the world (all rows after a step)."""
        w = self.world
        pad = ~self.mask
        behind, front = w.received_messages()
        prox, comm = self._per_slot(w.prox_values), self._per_slot(w.prox_comm)
        messages = np.stack([self._per_slot(behind), self._per_slot(front)], axis=-1)
        x = self.positions()[..., 0]
        distances = np.where(self.mask, np.abs(x - self.goals), 0.0)
        for a in (prox, comm, messages):
            a[pad] = 0
        if rows.all():
            self.prox_values, self.prox_comm, self.messages, self.distances = prox, comm, messages, distances
        else:
            for mine, new in ((self.prox_values, prox), (self.prox_comm, comm), (self.messages, messages)):
                mine[rows] = new[rows]
            self.distances = np.where(rows[:, None], distances, self.distances)

    # ------------------------------------------------------------------ state
    def state(self) -> np.ndarray:
        """The global state (B, 8 M) float32: each field of `STATE_FIELDS` for robots 0 ... M-1,
        field-major, padded with 0 and ``present`` = 0 beyond N."""
        b, m = self.num_envs, self.n_max
        fields = {
            "positions": self.positions(),
            "angles": self.angles(),
            "goals": self.goals,
            "goal_colours": self.goal_colours,
            "colours": np.where(self.mask, self.colours, 0),
            "messages": np.where(self.mask, self._per_slot(self.world.comm_tx), 0),
            "present": self.mask,
        }
        # Each field cast straight into its columns: no float32 temporaries to concatenate.
        out = np.empty((b, STATE_WIDTH * m), dtype=np.float32)
        start = 0
        for name, w, _, _ in STATE_FIELDS:
            out[:, start : start + w * m] = np.reshape(fields[name], (b, m * w))
            start += w * m
        return out

    def state_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.state_bounds(self.n_max)

    @staticmethod
    def state_bounds(n_max: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (8 n_max,) float32 of `state()`."""
        low, high = field_bounds(STATE_FIELDS, n_max)
        return low.astype(np.float32), high.astype(np.float32)


def split_state(state: np.ndarray, n_max: int) -> dict[str, np.ndarray]:
    """The named fields of `state()` vectors (..., 8 n_max): (..., n_max, 2) for ``positions``,
    (..., n_max) for the others."""
    return split_fields(state, STATE_FIELDS, n_max)[0]
