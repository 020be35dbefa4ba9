"""The experiment grids: the thesis's (docs/experiment-grid.md) and the 2-D one (docs/reproduction-2d.md),
the experiments by name, and the presets that size a reproduction."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace

from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.layouts import ArenaSpec
from thymio_swarm_env.tasks.rows import RowSpec

from .. import seeds
from ..dagger import DaggerConfig
from ..dataset import DatasetConfig
from ..features import INPUTS
from ..mappo import Budget
from ..seeds import MAX_ROUNDS
from ..training import BEYOND, FAST, QUICK, THESIS, THESIS_BPTT, TrainConfig, TrainingPreset

VARIABLE_N = (5, 10)
VARIABLE_GAP = (5, 24)


@dataclass(frozen=True)
class Experiment:
    """One cell of the grid: a network, its input and the rows of its dataset."""

    name: str
    model: str
    input: str
    rows: RowSpec

    @property
    def task(self) -> str:
        """The experiment's task."""
        return "colour" if self.model == "colour" else "distribute"

    def describe(self) -> str:
        """A one-line description, e.g. 'communication, prox_values, n5_gap8'."""
        return f"{self.model}, {self.input}, {self.rows.label()}"


def _grid() -> dict[str, Experiment]:
    grid: dict[str, Experiment] = {}
    # The first table of docs/experiment-grid.md (sensing inputs): N = 5, rows avg_gap 8 / 13 / 24, columns the inputs.
    for j, input_name in enumerate(INPUTS):
        for i, gap in enumerate((8, 13, 24)):
            k = 3 * j + i + 1
            for prefix, model in (("d", "distributed"), ("c", "communication")):
                grid[f"{prefix}{k}"] = Experiment(f"{prefix}{k}", model, input_name, RowSpec(5, float(gap)))
    # The second table (row settings): all_sensors, rows avg_gap 8 / 20 / variable, columns N 5 / 8 / variable; colour v1 ... v9.
    for j, n in enumerate((5, 8, VARIABLE_N)):
        for i, gap in enumerate((8.0, 20.0, VARIABLE_GAP)):
            rows = RowSpec(n, gap)
            k = 3 * j + i
            grid[f"d{10 + k}"] = Experiment(f"d{10 + k}", "distributed", "all_sensors", rows)
            grid[f"c{10 + k}"] = Experiment(f"c{10 + k}", "communication", "all_sensors", rows)
            grid[f"v{1 + k}"] = Experiment(f"v{1 + k}", "colour", "messages", rows)
    return grid


EXPERIMENTS = _grid()
#: The experiments with variable N whose models also run the scaling study (docs/evaluation.md#scaling).
SCALING = ("d18", "c18", "v9")


# ---------------------------------------------------------------------- the 2-D grid
#: The controllers of a 2-D experiment, in the report's order: the task's omniscient expert, its
#: hand-written protocol, its silent controller (where it has one), the communication network, its
#: no-communication twin and MAPPO.
ARENA_CONTROLLERS = ("expert", "hand-written", "silent", "communication", "twin", "mappo")
#: The jobs of a 2-D experiment, each with a folder and a results.json of its own, so that they run
#: in parallel and are reused one by one: the task's own controllers, the two networks, MAPPO.
ARENA_PARTS = ("controllers", "communication", "twin", "mappo")
#: The two settings of N of a 2-D experiment: the training layout, and twice as many robots on
#: twice the area (`doubled`).
ARENA_SETTINGS = ("N", "2N")
#: The name that stands for every 2-D experiment in `reproduce`'s list.
ALL_2D = "all-2d"


def doubled(spec: ArenaSpec) -> ArenaSpec:
    """`spec` with twice the robots on twice the area, so that the density stays: both sides x √2,
    or for a "chain" start, which stretches the swarm along x, the length doubled instead."""
    def scale(value: float | tuple[float, float], factor: float) -> float | tuple[float, float]:
        return tuple(factor * v for v in value) if isinstance(value, tuple) else factor * value

    n = spec.n_robots
    twice = (2 * n[0], 2 * n[1]) if isinstance(n, tuple) else 2 * n
    if spec.start == "chain":
        return replace(spec, n_robots=twice, width=scale(spec.width, 2.0))
    return replace(spec, n_robots=twice, width=scale(spec.width, math.sqrt(2)), height=scale(spec.height, math.sqrt(2)))


@dataclass(frozen=True)
class ArenaExperiment:
    """One 2-D experiment: a task (tasks/arena_core.py), trained at its default layout and evaluated
    there and at `doubled` of it, with the names of the task's own controllers in its table."""

    name: str
    hand_written: str
    silent: str | None = None
    expert: str = "omniscient"

    @property
    def task(self) -> str:
        """The task (the experiment is named after it)."""
        return self.name

    def layouts(self) -> dict[str, ArenaSpec]:
        """The layout of each setting of `ARENA_SETTINGS`."""
        base = get_task(self.task).default_layout
        return {"N": base, "2N": doubled(base)}

    def own_controllers(self) -> dict[str, str]:
        """The task's own controllers that the experiment scores, by their row of `ARENA_CONTROLLERS`."""
        out = {"expert": self.expert, "hand-written": self.hand_written}
        return out | ({"silent": self.silent} if self.silent else {})

    def controllers(self) -> tuple[str, ...]:
        """Its rows of `ARENA_CONTROLLERS`."""
        return tuple(c for c in ARENA_CONTROLLERS if c != "silent" or self.silent)

    def describe(self) -> str:
        """A one-line description, e.g. 'majority, N = 9 on 100 x 100 cm and 18 on 141 x 141 cm'."""
        lay = self.layouts()
        return f"{self.task}, N = " + " and ".join(f"{s.n_robots} on {_side(s.width)} x {_side(s.height)} cm" for s in lay.values())


def _side(value: float | tuple[float, float]) -> str:
    return "-".join(f"{v:.0f}" for v in value) if isinstance(value, tuple) else f"{value:.0f}"


ARENA_EXPERIMENTS = {
    e.name: e
    for e in (
        ArenaExperiment("spread", hand_written="repel"),
        ArenaExperiment("majority", hand_written="gossip", silent="silent"),
        ArenaExperiment("majority_moving", hand_written="gossip", silent="silent"),
        ArenaExperiment("hops", hand_written="relay", silent="silent"),
    )
}


def arena_job(name: str, part: str) -> str:
    """The job (and folder under experiments/) of part `part` of 2-D experiment `name`: 'hops/twin'."""
    return f"{name}/{part}"


#: Every job of the 2-D grid, in its order.
ARENA_JOBS = tuple(arena_job(n, p) for n in ARENA_EXPERIMENTS for p in ARENA_PARTS)


def split_job(job: str) -> tuple[ArenaExperiment, str]:
    """The 2-D experiment and part of a job of `ARENA_JOBS`."""
    name, part = job.split("/")
    return ARENA_EXPERIMENTS[name], part


def _check_rounds_for(pairs: object, names: Iterable[str], what: str, each: str) -> None:
    """Check a `dagger_rounds_for`: a tuple of (name of `names`, rounds 0 ... MAX_ROUNDS - 1) tuples,
    each name once, or a ValueError that says so (`what` names a name, `each` its kind)."""
    allowed = f"a tuple of ({what}, rounds 0 ... {MAX_ROUNDS - 1}) tuples, each {each} once"
    names = set(names)

    def good(pair: object) -> bool:
        return (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], str) and pair[0] in names
                and type(pair[1]) is int and 0 <= pair[1] < MAX_ROUNDS)  # fmt: skip

    bad = next((p for p in pairs if not good(p)), None) if isinstance(pairs, tuple) else pairs
    if bad is not None:
        where = "" if bad is pairs else f"{bad!r} in "
        raise ValueError(f"dagger_rounds_for must be {allowed}, got {where}{pairs!r}")
    if len({name for name, _ in pairs}) != len(pairs):
        raise ValueError(f"dagger_rounds_for must be {allowed}, got {pairs!r}")


def _own_rounds(dagger_rounds: int, dagger_rounds_for: Iterable[Sequence], name: str) -> int:
    """Experiment `name`'s DAgger rounds: its own from `dagger_rounds_for`, else the preset's."""
    return {n: k for n, k in dagger_rounds_for}.get(name, dagger_rounds)


@dataclass(frozen=True)
class ArenaSizes:
    """How a preset sizes the 2-D grid.

    Attributes:
        runs: demonstration episodes of each task's expert.
        eval_runs: episodes of `seeds.evaluation(seed)` each controller is scored on, at each N.
        epochs: epochs of the networks' behavioural cloning (None: the task's own, chosen on
            validation rows: `imitation.arena_training.ARENA_TRAINING`).
        dagger_rounds: DAgger rounds after it (0: behavioural cloning alone).
        dagger_rounds_for: (task, rounds) pairs that give named 2-D tasks their own number of
            DAgger rounds (0: none), each task once: rounds where they are measured to help,
            without paying for them in every task's networks (`rounds`).
        dagger_runs: episodes each DAgger round collects.
        dagger_epochs: epochs of each DAgger round, which trains on from the last round's weights
            (`arena_run.dagger_plan`).
        rl: MAPPO's budget (the rule of the row baselines, `imitation.mappo.Budget`).
        recorded: episodes of each evaluation whose positions, colours and messages are kept for
            the plots (`recording.npz` beside the results).
    """

    runs: int
    eval_runs: int
    epochs: int | None = None
    dagger_rounds: int = 0
    dagger_runs: int = 100
    dagger_epochs: int = 10
    dagger_rounds_for: tuple[tuple[str, int], ...] = ()
    rl: Budget = field(default_factory=Budget)
    recorded: int = 2

    def __post_init__(self) -> None:
        for name, low in (("runs", 3), ("eval_runs", 1), ("epochs", 1), ("dagger_rounds", 0), ("dagger_runs", 3),
                          ("dagger_epochs", 1), ("recorded", 1)):  # fmt: skip
            value = getattr(self, name)
            if name == "epochs" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.dagger_rounds >= MAX_ROUNDS:
            raise ValueError(f"dagger_rounds must be an integer in 0 ... {MAX_ROUNDS - 1}, got {self.dagger_rounds!r}")
        if not isinstance(self.rl, Budget):
            raise TypeError(f"rl must be a Budget (imitation.mappo), got {self.rl!r}")
        tasks = sorted({e.task for e in ARENA_EXPERIMENTS.values()})
        _check_rounds_for(self.dagger_rounds_for, tasks, f"2-D task of {tasks}", "task")

    def rounds(self, task: str) -> int:
        """The DAgger rounds of task `task`'s networks: its own from `dagger_rounds_for`, else `dagger_rounds`."""
        return _own_rounds(self.dagger_rounds, self.dagger_rounds_for, task)


#: The 2-D grid in under an hour on 2 cores for one seed (docs/reproduction-2d.md#presets): as many
#: demonstrations as the thesis grid's `fast`, the tasks' own epochs, and MAPPO with the row
#: baselines' budget of `fast` (150 iterations of 2560 env-steps).
ARENA_FAST = ArenaSizes(runs=1000, eval_runs=200, dagger_rounds=0, dagger_runs=200, rl=Budget())
#: `beyond`'s: `fast`'s, and spread's networks go on by 3 DAgger rounds of 100 episodes. On the 200
#: episodes of `seeds.dagger_validation(0)`, on which the round is chosen, they take the cloned
#: network's coverage from 18.09 cm to 18.02 cm (the expert's: 16.48 cm) for 505 CPU-s; after 30
#: epochs of cloning, from 18.41 to 18.21 cm. The other tasks' networks gained nothing measurable
#: (majority: 61 % -> 62.5 % solved in two rounds).
ARENA_BEYOND = replace(ARENA_FAST, dagger_runs=100, dagger_rounds_for=(("spread", 3),))
#: A smoke run of the 2-D grid in seconds (the tests'): its figures mean nothing.
ARENA_QUICK = ArenaSizes(runs=4, eval_runs=2, epochs=1, dagger_rounds=1, dagger_runs=3, dagger_epochs=1, rl=Budget(iterations=1, num_envs=2,
                         frames_per_batch=8, minibatch_size=8, validation_runs=2), recorded=1)  # fmt: skip


@dataclass(frozen=True)
class Preset:
    """A reproduction's recipe: demonstration runs, how the networks train (`training`, and
    `dagger`), closed-loop runs, the scaling study, and the MAPPO baselines' budget (`rl`).

    `full_episodes` records "distribute" demonstrations for the whole episode instead of stopping
    once solved as the thesis did: the networks then also see the expert hold the goal, which the
    thesis's data never shows them. "R²" is always computed on the steps the thesis recorded.

    The fields after `response_samples` go beyond the thesis's recipe (docs/reproduction.md#the-beyond-preset);
    their defaults leave it as it is:

    * `dagger` trains the networks of task "distribute" by DAgger (`imitation.dagger`) after
      behavioural cloning, with this schedule (None: behavioural cloning alone). (The colour
      network's robots stand still and it reads only messages, which training regenerates, so a
      round would add rows, not states: it trains as before.) `dagger_rounds_for` gives named
      experiments of task "distribute" another number of rounds, as (name, rounds) pairs (0: none):
      more rounds where they are measured to help, without paying for them in all 36 networks.
    * `long_rows`: the scaling experiments of `long_experiments` (of d18, c18, v9) also train a second network, on
      demonstrations of these rows (N up to 50) with `long_steps` steps each, and run the scaling
      study with it; their grid cell is still the network of the grid's rows. With `long_init`
      that network starts from the grid cell's weights (a curriculum: short rows, then long);
      `long_epochs` (None: the training preset's) sets its epochs. It trains by behavioural
      cloning, without DAgger rounds.
    * `scaling_steps`: the scaling study's figures after each of these numbers of steps (the first
      is the one the tables give).

    `rl` sizes the MAPPO baselines (`imitation.experiments.rl_baseline`); it changes no imitation result.
    `arena` sizes the 2-D grid (`ARENA_EXPERIMENTS`), whose results record it themselves; it changes
    no result of the thesis's grid.
    """

    name: str
    runs: int
    training: TrainingPreset
    eval_runs: int
    scaling_ns: tuple[int, ...]
    scaling_runs: int
    full_episodes: bool = False
    response_samples: int = 100
    dagger: DaggerConfig | None = None
    dagger_rounds_for: tuple[tuple[str, int], ...] = ()
    long_rows: RowSpec | None = None
    long_steps: int = 40
    long_init: bool = False
    long_epochs: int | None = None
    long_experiments: tuple[str, ...] = ("d18", "c18", "v9")
    scaling_steps: tuple[int, ...] = (40,)
    rl: Budget = field(default_factory=Budget)
    arena: ArenaSizes = ARENA_FAST

    def __post_init__(self) -> None:
        if not isinstance(self.training, TrainingPreset):
            raise TypeError(f"training must be a TrainingPreset (imitation.training), got {self.training!r}")
        if self.dagger is not None and not isinstance(self.dagger, DaggerConfig):
            raise TypeError(f"dagger must be a DaggerConfig (imitation.dagger) or None, got {self.dagger!r}")
        if not isinstance(self.rl, Budget):
            raise TypeError(f"rl must be a Budget (imitation.mappo), got {self.rl!r}")
        if not isinstance(self.arena, ArenaSizes):
            raise TypeError(f"arena must be ArenaSizes (imitation.experiments.grid), got {self.arena!r}")
        if type(self.long_steps) is not int or self.long_steps < 2:
            raise ValueError(f"long_steps must be an integer >= 2, got {self.long_steps!r}")
        steps = self.scaling_steps
        if (
            not isinstance(steps, tuple)
            or not steps
            or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in steps)
            or list(steps) != sorted(set(steps))
        ):
            raise ValueError(f"scaling_steps must be a non-empty increasing tuple of integers >= 1, got {steps!r}")
        distribute = [name for name, e in EXPERIMENTS.items() if e.task == "distribute"]
        _check_rounds_for(self.dagger_rounds_for, distribute, "experiment of task 'distribute'", "experiment")
        if self.dagger_rounds_for and self.dagger is None:
            raise ValueError(f"dagger_rounds_for needs a DAgger schedule: dagger is None, got {self.dagger_rounds_for!r}")
        if self.long_epochs is not None and (type(self.long_epochs) is not int or self.long_epochs < 1):
            raise ValueError(f"long_epochs must be an integer >= 1 or None (the training preset's), got {self.long_epochs!r}")
        if not isinstance(self.long_experiments, tuple) or not set(self.long_experiments) <= set(SCALING):
            raise ValueError(f"long_experiments must be a tuple of scaling experiments {SCALING}, got {self.long_experiments!r}")
        if type(self.long_init) is not bool:
            raise ValueError(f"long_init must be True or False, got {self.long_init!r}")
        if self.long_rows is not None and not isinstance(self.long_rows, RowSpec):
            raise ValueError(f"long_rows must be a RowSpec or None, got {self.long_rows!r}")

    def train_config(self, exp: Experiment, seed: int) -> TrainConfig:
        """How experiment `exp`'s network trains in a reproduction seeded `seed`."""
        return self.training.config(exp.model, exp.input, seed=seed)

    def dagger_for(self, name: str) -> DaggerConfig | None:
        """Experiment `name`'s DAgger schedule, with its own number of rounds; None where it trains
        by behavioural cloning alone (always the colour network, which DAgger does not train)."""
        if self.dagger is None or EXPERIMENTS[name].task != "distribute":
            return None
        rounds = _own_rounds(self.dagger.rounds, self.dagger_rounds_for, name)
        return replace(self.dagger, rounds=rounds) if rounds else None

    def rounds_for(self, name: str) -> int:
        """The DAgger rounds of experiment `name` (0 where it trains by behavioural cloning alone)."""
        plan = self.dagger_for(name)
        return 0 if plan is None else plan.rounds

    def record(self) -> dict:
        """The preset as results record it (and `run.finished` compares), in the flat form results
        have held since before the preset composed its parts: the fields beyond the thesis's recipe
        only where they are not at their defaults, so that a preset without them records what it
        recorded before they existed, and its results stay reusable. The RL budget is left out:
        the baselines record their whole PPO configuration, and the 2-D experiments their sizes."""
        values = {"name": self.name, "runs": self.runs, "train": self.training.name, "eval_runs": self.eval_runs,
                  "scaling_ns": self.scaling_ns, "scaling_runs": self.scaling_runs, "full_episodes": self.full_episodes,
                  "response_samples": self.response_samples, **_dagger_record(self.dagger, self.eval_runs)}  # fmt: skip
        for f in fields(self):
            if f.name in BEYOND_FIELDS and getattr(self, f.name) != f.default:
                value = getattr(self, f.name)
                values[f.name] = asdict(value) if isinstance(value, RowSpec) else value
        return values


#: The DAgger schedule's fields that results record under these names, each left out at the value
#: given (which results of presets without it have always meant).
_DAGGER_RECORDED = {"rounds": ("dagger_rounds", 0), "runs": ("dagger_runs", 500),
                    "round_epochs": ("dagger_warm_epochs", None), "select": ("dagger_select", "last")}  # fmt: skip


def _dagger_record(plan: DaggerConfig | None, eval_runs: int) -> dict:
    """`plan` in the record's flat fields (`dagger_rounds`, ...): those results have always held,
    and the others (`dagger_beta0`, ...) only where they differ from what those results meant
    (DaggerConfig's defaults, warm starts exactly where `dagger_warm_epochs` is set, as many
    validation rows as evaluation rows)."""
    if plan is None:
        return {}
    implied = replace(DaggerConfig(), warm_start=plan.round_epochs is not None, validation_runs=eval_runs)
    out = {name: getattr(plan, key) for key, (name, default) in _DAGGER_RECORDED.items() if getattr(plan, key) != default}
    out.update({f"dagger_{f.name}": getattr(plan, f.name) for f in fields(plan)
                if f.name not in _DAGGER_RECORDED and getattr(plan, f.name) != getattr(implied, f.name)})  # fmt: skip
    return out


def relevant(record: dict, exp: Experiment) -> dict:
    """`record` (a `Preset.record()`, or one read back from a results.json) less the fields that
    cannot change experiment `exp`'s results: DAgger outside task "distribute", the scaling study
    outside `SCALING`, the long-row network outside its `long_experiments`. DAgger is compared by
    the experiment's own number of rounds (`Preset.rounds_for`), so naming an experiment in
    `dagger_rounds_for` redoes it alone. A preset whose long-row training changes redoes those
    experiments alone."""
    out = dict(record)
    dagger = [k for k in out if k.startswith("dagger_")]
    drop = ["dagger_rounds_for"]
    # An experiment's own number of rounds is what counts, however the preset states it.
    rounds = _own_rounds(record.get("dagger_rounds", 0), record.get("dagger_rounds_for", ()), exp.name)
    if exp.task == "distribute" and rounds:
        out["dagger_rounds"] = rounds
    else:
        drop += dagger
    if exp.name not in SCALING:
        drop += ["scaling_ns", "scaling_runs", "scaling_steps"]
    if record.get("long_rows") is None or exp.name not in record.get("long_experiments", Preset.long_experiments):
        drop += ["long_rows", "long_steps", "long_init", "long_epochs", "long_experiments"]
    for name in drop:
        out.pop(name, None)
    return out


#: The fields of the record that go beyond the thesis's recipe, recorded only when set.
BEYOND_FIELDS = ("dagger_rounds_for", "long_rows", "long_steps", "long_init", "long_epochs", "long_experiments",
                 "scaling_steps")  # fmt: skip
_FULL_SCALING = (5, 8, 10, 15, 20, 30, 40, 50)
PRESETS = {
    p.name: p
    for p in (
        Preset("thesis", 1000, THESIS, 200, _FULL_SCALING, 100),
        Preset("thesis-bptt", 1000, THESIS_BPTT, 200, _FULL_SCALING, 100),
        # The thesis's hyper-parameters with both faults of its recipe fixed: whole-run unrolls, and
        # demonstrations that show the expert hold the goal.
        Preset("thesis-fixed", 1000, THESIS_BPTT, 200, _FULL_SCALING, 100, full_episodes=True),
        Preset("fast", 1000, FAST, 200, _FULL_SCALING, 100, full_episodes=True),
        Preset("quick", 200, QUICK, 50, (5, 10, 20, 50), 20, full_episodes=True, response_samples=20,
               rl=Budget(iterations=20), arena=ARENA_QUICK),
        # Beyond the thesis (docs/reproduction.md#the-beyond-preset), as measurements chose it: `fast`
        # with DAgger for the distribute networks (five rounds, each training on from the last, and the
        # best of them on validation rows; eight for d18 and c18, whose rows of 5 - 10 robots gain from
        # the later rounds on held-out rows, where the other 34 networks' gain would not pay for its
        # time), colour networks of 32 units (training preset `BEYOND`), and v9's scaling network
        # trained on to rows of up to 50 robots from v9's own.
        Preset(
            "beyond", 1000, BEYOND, 200, _FULL_SCALING, 100, full_episodes=True,
            dagger=DaggerConfig(rounds=5, runs=500, warm_start=True, round_epochs=20, select="best", validation_runs=200),
            dagger_rounds_for=(("d18", 8), ("c18", 8)), long_rows=RowSpec((5, 50), VARIABLE_GAP), long_steps=40,
            long_init=True, long_epochs=120, long_experiments=("v9",), scaling_steps=(40, 100, 200), arena=ARENA_BEYOND,
        ),
    )
}  # fmt: skip


def resolve(names: list[str] | tuple[str, ...]) -> list[str]:
    """Expand "all" and check the names, keeping the grid's order."""
    if not names:
        raise ValueError("name at least one experiment (d1 ... d18, c1 ... c18, v1 ... v9) or 'all'")
    wanted: set[str] = set()
    for name in names:
        if name == "all":
            wanted.update(EXPERIMENTS)
        elif name in EXPERIMENTS:
            wanted.add(name)
        else:
            raise ValueError(
                f"unknown experiment {name!r}: choose from d1 ... d18, c1 ... c18, v1 ... v9, or 'all'"
            )
    return [n for n in order() if n in wanted]


def order() -> list[str]:
    """Every experiment name in the grid's order: d1 ... d18, c1 ... c18, v1 ... v9."""
    return [f"{p}{k}" for p, top in (("d", 18), ("c", 18), ("v", 9)) for k in range(1, top + 1)]


def dataset_config(exp: Experiment, preset: Preset, seed: int) -> DatasetConfig:
    """The demonstrations an experiment trains on."""
    stop = False if preset.full_episodes else None
    return DatasetConfig(exp.task, exp.rows, runs=preset.runs, seed=seeds.demonstrations(seed), stop_when_done=stop)


def long_dataset_config(exp: Experiment, preset: Preset, seed: int) -> DatasetConfig | None:
    """The long-row demonstrations of a scaling experiment's second network (`Preset.long_rows`),
    or None where the preset has none or `exp` is not one of its `long_experiments`."""
    if preset.long_rows is None or exp.name not in preset.long_experiments:
        return None
    stop = False if preset.full_episodes else None
    return DatasetConfig(
        exp.task, preset.long_rows, runs=preset.runs, seed=seeds.demonstrations(seed), max_steps=preset.long_steps,
        stop_when_done=stop,
    )
