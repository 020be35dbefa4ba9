"""Many independent rows of Thymio II robots as one batched torchrl environment.

Stepping one small world per row costs about 0.6 ms per step in Python overheads, so the rows of a
batch share one `World`: row b lies on the line y = b * ROW_STRIDE_Y_CM, far beyond the 48 cm reach of
the sensors and messages, so the rows cannot see or hear each other, and one vectorised world step
advances them all. Every tensor has the batch shape (B,) for rows and (B, n_max) for robots, padded
to `n_max` robots with `mask` marking real robots and `inner` the agents (SPEC 3).

Positions are reported in each row's own frame (the row on the x-axis), so row b's offset never shows.

Seeding: the initial row of run r depends only on (seed, r), so a controller evaluated with the same
seed and first run sees the same rows whatever the batch size; the noise of the world that holds
runs r ... r+B-1 comes from (seed, r, B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from thymio_swarm_env.sim import World
from thymio_swarm_env.sim.robot import MAX_PAYLOAD
from thymio_swarm_env.sim.robot import MAX_WHEEL_SPEED_CM_S as MAX_SPEED_CM_S
from thymio_swarm_env.tasks.rows import DT, NO_COLOUR, draw_gaps, goal_colours, goal_positions, row_from_gaps

#: 4 s at dt = 0.1 (SPEC 3.4).
DEFAULT_MAX_STEPS = 40
#: A robot within this distance of its goal has reached it (SPEC 3.4).
GOAL_TOLERANCE_CM = 0.1
#: Distance between rows sharing one world: more than a 48 cm reach plus two hull radii.
ROW_STRIDE_Y_CM = 200.0
TASKS = ("distribute", "colour")
#: LED colour (r, g, b) of colour c at row c + 1: green for none, as the thesis showed it, red, blue.
_LED = np.array([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)])

IntRange = tuple[int, int]


@dataclass(frozen=True)
class RowConfig:
    """How initial rows are drawn (SPEC 3.1).

    Attributes:
        n_robots: a fixed number of robots (>= 3), or an inclusive range (lo, hi) drawn uniformly per run.
        avg_gap: a fixed mean free gap in cm (>= 0), or an inclusive integer range drawn per run.
    """

    n_robots: int | IntRange = 5
    avg_gap: float | IntRange = 8.0

    def __post_init__(self) -> None:
        n = self.n_robots
        if isinstance(n, tuple):
            if len(n) != 2 or not all(isinstance(v, int) for v in n) or not 3 <= n[0] <= n[1]:
                raise ValueError(f"n_robots range must be two integers 3 <= lo <= hi, got {n}")
        elif not isinstance(n, (int, np.integer)) or n < 3:
            raise ValueError(f"n_robots must be an integer >= 3 (two ends and at least one agent), got {n!r}")
        g = self.avg_gap
        if isinstance(g, tuple):
            if len(g) != 2 or not all(isinstance(v, int) for v in g) or not 0 <= g[0] <= g[1]:
                raise ValueError(f"avg_gap range must be two integers 0 <= lo <= hi, got {g}")
        elif not isinstance(g, (int, float)) or not math.isfinite(g) or g < 0:
            raise ValueError(f"avg_gap must be a finite number of cm >= 0, got {g!r}")

    @property
    def n_max(self) -> int:
        """The largest number of robots a row can have."""
        return self.n_robots[1] if isinstance(self.n_robots, tuple) else int(self.n_robots)

    def label(self) -> str:
        """A short name, e.g. 'n5_gap8' or 'n5-10_gap5-24'."""

        def part(v: float | IntRange) -> str:
            return f"{v[0]}-{v[1]}" if isinstance(v, tuple) else f"{v:g}"

        return f"n{part(self.n_robots)}_gap{part(self.avg_gap)}"

    def draw(self, seed: int, run_id: int) -> np.ndarray:
        """The x positions (N,) of run `run_id`'s initial row; the same (seed, run_id) gives the same row."""
        rng = np.random.default_rng([int(seed), int(run_id)])
        n = (
            int(rng.integers(self.n_robots[0], self.n_robots[1] + 1))
            if isinstance(self.n_robots, tuple)
            else int(self.n_robots)
        )
        gap = (
            float(rng.integers(self.avg_gap[0], self.avg_gap[1] + 1))
            if isinstance(self.avg_gap, tuple)
            else float(self.avg_gap)
        )
        return row_from_gaps(draw_gaps(rng, n, gap))


class RowsEnv(EnvBase):
    """`num_rows` independent rows of Thymio II robots, stepped together as one torchrl environment.

    Observation keys (B = num_rows, M = n_max): `prox_values`, `prox_comm` (B, M, 7) raw readings;
    `messages` (B, M, 2) int payloads received from behind and from the front; `position` (B, M, 2)
    in the row's frame; `angle`, `goal`, `distance` (|x - goal|) (B, M); `goal_colour` (B, M) int;
    `index` (B, M); `mask` (real robot), `inner` (agent) (B, M) bool;
    `n_robots`, `run_id`, `step` (B,) int; `solved` (B,) bool: every agent within 0.1 cm of its
    goal (distribute) or showing its goal colour (colour).

    Actions (B, M), read for the agents only: `speed` in cm/s and `message` (payload 0 ... 2047) for
    task "distribute"; `colour` (0 red, 1 blue, -1 none) and `message` for task "colour".

    An episode lasts `max_steps` steps for every row (truncation); `solved` tells when the task was
    done. With `terminate_when_solved` the episode also ends (terminated) for every row once each row
    has been solved at some step: the thesis stopped a run once it was solved, and rows that share a
    world end together, at the slowest one.

    Before the first observation every robot broadcasts once without moving (the ends their
    `end_payload`, the agents 0, or a random payload int(U(0,1) * 1024) with
    `initial_message="random"`, as the communication network starts from random messages, SPEC 5.3),
    so that the first observation already has communication readings.
    """

    def __init__(
        self,
        task: Literal["distribute", "colour"],
        rows: RowConfig,
        num_rows: int,
        seed: int,
        *,
        first_run: int = 0,
        max_steps: int = DEFAULT_MAX_STEPS,
        n_max: int | None = None,
        sensor_noise: bool = True,
        motor_noise: bool = True,
        end_payload: int = 0,
        initial_message: Literal["zero", "random"] = "zero",
        terminate_when_solved: bool = False,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if not isinstance(num_rows, int) or num_rows < 1:
            raise ValueError(f"num_rows must be an integer >= 1, got {num_rows!r}")
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if initial_message not in ("zero", "random"):
            raise ValueError(f"initial_message must be 'zero' or 'random', got {initial_message!r}")
        if not 0 <= end_payload <= MAX_PAYLOAD:
            raise ValueError(f"end_payload must be in 0 ... {MAX_PAYLOAD}, got {end_payload}")
        n_max = rows.n_max if n_max is None else n_max
        if n_max < rows.n_max:
            raise ValueError(f"n_max must be >= the largest row ({rows.n_max}), got {n_max}")
        super().__init__(batch_size=torch.Size([num_rows]))
        self.task = task
        self.rows = rows
        self.seed_value = int(seed)
        self.next_run = int(first_run)
        self.max_steps = max_steps
        self.n_max = n_max
        self.sensor_noise = sensor_noise
        self.motor_noise = motor_noise
        self.end_payload = int(end_payload)
        self.initial_message = initial_message
        self.terminate_when_solved = bool(terminate_when_solved)
        self.world: World | None = None
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, m = self.batch_size[0], self.n_max
        robot = (b, m)
        self.observation_spec = Composite(
            prox_values=Unbounded((*robot, 7)),
            prox_comm=Unbounded((*robot, 7)),
            messages=Bounded(0, MAX_PAYLOAD, (*robot, 2), dtype=torch.int64),
            position=Unbounded((*robot, 2)),
            angle=Unbounded(robot),
            goal=Unbounded(robot),
            distance=Unbounded(robot),
            goal_colour=Bounded(0, 1, robot, dtype=torch.int64),
            index=Unbounded(robot, dtype=torch.int64),
            mask=Categorical(2, robot, dtype=torch.bool),
            inner=Categorical(2, robot, dtype=torch.bool),
            n_robots=Unbounded((b,), dtype=torch.int64),
            run_id=Unbounded((b,), dtype=torch.int64),
            step=Unbounded((b,), dtype=torch.int64),
            solved=Categorical(2, (b,), dtype=torch.bool),
            shape=(b,),
        )
        actions = {"message": Bounded(0, MAX_PAYLOAD, robot, dtype=torch.int64)}
        if self.task == "distribute":
            actions["speed"] = Bounded(-MAX_SPEED_CM_S, MAX_SPEED_CM_S, robot)
        else:
            actions["colour"] = Bounded(NO_COLOUR, 1, robot, dtype=torch.int64)
        self.action_spec = Composite(**actions, shape=(b,))
        self.reward_spec = Unbounded((b, 1))
        flag = Categorical(2, (b, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(b,))

    # ------------------------------------------------------------------ torchrl API
    def _set_seed(self, seed: int | None) -> None:
        # Seeding restarts the run counter: the same seed gives the same rows in the same order.
        self.seed_value = int(seed) if seed is not None else 0
        self.next_run = 0

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
            partial = tensordict["_reset"]
            if not bool(partial.all()):
                raise RuntimeError("RowsEnv resets all rows together; its episodes all have the same length")
        b = self.batch_size[0]
        first = self.next_run
        self.next_run += b
        self.run_ids = np.arange(first, first + b)
        xs = [self.rows.draw(self.seed_value, int(r)) for r in self.run_ids]
        self.n = np.array([len(x) for x in xs])
        m = self.n_max
        self.mask = np.arange(m)[None, :] < self.n[:, None]
        self.inner = self.mask & (np.arange(m)[None, :] > 0) & (np.arange(m)[None, :] < self.n[:, None] - 1)
        offsets = np.concatenate([[0], np.cumsum(self.n)[:-1]])
        # Flat world index of every (row, robot) slot; padding points at robot 0 and is masked out.
        self.flat = np.where(self.mask, offsets[:, None] + np.arange(m)[None, :], 0)
        self.row_y = (np.arange(b) * ROW_STRIDE_Y_CM)[:, None]
        self.goal = np.zeros((b, m))
        self.goal_colour = np.zeros((b, m), dtype=np.int64)
        for i, x in enumerate(xs):
            self.goal[i, : len(x)] = goal_positions(x)
            self.goal_colour[i, : len(x)] = goal_colours(len(x))
        self.world = World(
            seed=np.random.SeedSequence([self.seed_value, first, b]).generate_state(1)[0],
            sensor_noise=self.sensor_noise,
            motor_noise=self.motor_noise,
        )
        positions = np.concatenate(
            [np.column_stack([x, np.full(len(x), i * ROW_STRIDE_Y_CM)]) for i, x in enumerate(xs)]
        )
        w = self.world
        # The ends are walls (SPEC 3.2): fixed robots, which a robot running into cannot push.
        w.add_robots(positions, np.zeros(len(positions)), fixed=(self.mask & ~self.inner)[self.mask])
        w.comm_enabled[:] = True
        tx = np.zeros((b, m), dtype=np.int64)
        tx[self.mask & ~self.inner] = self.end_payload
        if self.initial_message == "random":
            rng = np.random.default_rng([self.seed_value, first, b, 1])
            tx[self.inner] = (rng.uniform(0.0, 1.0, int(self.inner.sum())) * 1024).astype(np.int64)
        w.comm_tx[self.flat[self.mask]] = tx[self.mask]
        self.colour = np.where(self.inner, NO_COLOUR, self.goal_colour)
        self.colour[~self.mask] = NO_COLOUR
        self._show_colours()
        # The initial broadcast: sense and communicate at the initial poses without moving.
        w.sense()
        self.step_count = 0
        out = self._observe()
        self.solved_once = out["solved"].numpy().copy()
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self.world
        if w is None:
            raise RuntimeError("call reset() before step()")
        agents = self.flat[self.inner]
        message = tensordict["message"].numpy()
        if np.any((message < 0) | (message > MAX_PAYLOAD)):
            raise ValueError(f"message must be a payload in 0 ... {MAX_PAYLOAD}")
        w.comm_tx[agents] = message[self.inner]
        if self.task == "distribute":
            speed = np.clip(
                tensordict["speed"].detach().numpy().astype(float), -MAX_SPEED_CM_S, MAX_SPEED_CM_S
            )
            w.motor_targets[agents] = speed[self.inner][:, None]
        else:
            colour = tensordict["colour"].numpy()
            if np.any((colour < NO_COLOUR) | (colour > 1)):
                raise ValueError("colour must be 0 (red), 1 (blue) or -1 (none)")
            self.colour = np.where(self.inner, colour, self.colour)
            self._show_colours()
        w.step(DT)
        self.step_count += 1
        out = self._observe()
        b = self.batch_size[0]
        if self.task == "distribute":
            reward = -np.where(self.inner, out["distance"].numpy(), 0.0).sum(1) / self.inner.sum(1)
        else:
            reward = -(self.inner & (self.colour != self.goal_colour)).sum(1) / self.inner.sum(1)
        out["reward"] = torch.as_tensor(reward, dtype=torch.float32).reshape(b, 1)
        truncated = torch.full((b, 1), self.step_count >= self.max_steps)
        self.solved_once |= out["solved"].numpy()
        terminated = torch.full((b, 1), self.terminate_when_solved and bool(self.solved_once.all()))
        out["truncated"] = truncated & ~terminated
        out["terminated"] = terminated
        out["done"] = truncated | terminated
        return out

    # ------------------------------------------------------------------ helpers
    def _show_colours(self) -> None:
        self.world.led_top[self.flat[self.mask]] = _LED[self.colour[self.mask] + 1]

    def _observe(self) -> TensorDict:
        w = self.world
        f, mask = self.flat, self.mask
        pad = ~mask
        prox = w.prox_values[f]
        comm = w.prox_comm[f]
        behind, front = w.received_messages()
        messages = np.stack([behind[f], front[f]], axis=-1)
        pos = w.positions[f] - np.stack([np.zeros_like(self.row_y), self.row_y], axis=-1)
        for arr in (prox, comm, messages, pos):
            arr[pad] = 0
        angle = np.where(mask, w.angles[f], 0.0)
        distance = np.where(mask, np.abs(pos[..., 0] - self.goal), 0.0)
        if self.task == "distribute":
            solved = ~np.any(self.inner & (distance >= GOAL_TOLERANCE_CM), axis=1)
        else:
            solved = ~np.any(self.inner & (self.colour != self.goal_colour), axis=1)
        b, m = mask.shape
        as_f = lambda a: torch.as_tensor(a, dtype=torch.float32)
        as_i = lambda a: torch.as_tensor(a, dtype=torch.int64)
        return TensorDict(
            {
                "prox_values": as_f(prox),
                "prox_comm": as_f(comm),
                "messages": as_i(messages),
                "position": as_f(pos),
                "angle": as_f(angle),
                "goal": as_f(self.goal),
                "distance": as_f(distance),
                "goal_colour": as_i(self.goal_colour),
                "index": as_i(np.where(mask, np.arange(m)[None, :], 0)),
                "mask": torch.as_tensor(mask),
                "inner": torch.as_tensor(self.inner),
                "n_robots": as_i(self.n),
                "run_id": as_i(self.run_ids),
                "step": torch.full((b,), self.step_count, dtype=torch.int64),
                "solved": torch.as_tensor(solved),
            },
            batch_size=[b],
        )
