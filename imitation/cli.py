"""The `thymio-swarm` command (also `python -m imitation`): collect, train, evaluate, plot, export, reproduce.

thymio-swarm reproduce all --quick          # the whole grid, small, in a few minutes
thymio-swarm reproduce c1 d1 --preset fast  # two experiments at full size
thymio-swarm reproduce c10 d10 r10          # and the MAPPO baseline on their rows
thymio-swarm reproduce all-2d               # the 2-D grid: four tasks at N and 2N, in under an hour
thymio-swarm collect --task distribute --n-robots 5 --avg-gap 8
thymio-swarm train --dataset runs/datasets/<name> --model communication --input prox_values
thymio-swarm evaluate --model runs/models/<name>/model.pt --avg-gap 8

Exit status: 0 on success; 2 with one line on stderr for bad input, a missing, corrupt or foreign
file, a folder another process is collecting into, a failed worker, or a disk that refuses a write
(read-only, full, no permission). What each command guarantees on a crash: docs/cli.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import signal
import sys
from pathlib import Path
from typing import NoReturn, TextIO

import torch

from thymio_swarm_env import __version__
from thymio_swarm_env.tasks import get_task
from thymio_swarm_env.tasks.arguments import check_int
from thymio_swarm_env.tasks.layouts import STARTS, ArenaSpec
from thymio_swarm_env.tasks.rows import RowSpec

from .arena_models import ARENA_KINDS
from .collect import CollectError, collect
from .dagger import SELECTIONS, DaggerConfig, dagger
from .dataset import ARENA_TASKS, DatasetConfig, DatasetError, load_dataset
from .experiments.grid import PRESETS as RUN_PRESETS
from .experiments.ray_backend import RayBackendError, RayRunner, require_ray
from .experiments.run import reproduce, resolve_names
from .experts import CONTROLLERS
from .features import INPUTS, LINKS
from .files import WRITE_ERRNOS, FolderLocked, write_atomic
from .models import MODEL_KINDS
from .rollouts import TASKS
from .seeds import check_seed
from .training import CheckpointError, train

DEFAULT_ROOT = Path("runs")
#: The largest seed `train` takes: torch seeds its generators with 64-bit integers (and validation with seed + 1).
MAX_SEED = 2**63 - 1


def _int_or_range(text: str, name: str, integer: bool) -> int | float | tuple[int, int]:
    try:
        if "-" in text[1:]:  # a range LO-HI (a leading '-' is a sign)
            lo, hi = (int(v) for v in text.split("-"))
            return (lo, hi)
        return int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise argparse.ArgumentTypeError(
            f"{name} must be {kind} or an integer range LO-HI (e.g. 5-10), got {text!r}"
        ) from None


def _seeds(text: str) -> list[int]:
    """A seed or an inclusive range LO-HI of seeds, for `reproduce --seeds`."""
    match = re.fullmatch(r"([0-9]+)(?:-([0-9]+))?", text.strip())
    first, last = (int(match[1]), int(match[2] or match[1])) if match else (0, -1)
    if first > last:
        raise argparse.ArgumentTypeError(f"--seeds takes integers or ranges LO-HI with LO <= HI (e.g. 0-2), got {text!r}")
    try:
        return list(range(check_seed(first), check_seed(last) + 1))
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _path(text: str) -> Path:
    """A path argument: any characters the system takes, but not none (an empty path would mean the
    current folder without saying so) and not bytes that are not UTF-8, which the system takes but
    torch's memory maps and files do not."""
    if not text:
        raise argparse.ArgumentTypeError("a path must not be empty (use . for the current folder)")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"a path cannot hold a NUL byte, got {text!r}")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise argparse.ArgumentTypeError(f"a path must be UTF-8 (torch opens no other), got {text!r}") from None
    return Path(text)


def _rows(args: argparse.Namespace) -> RowSpec:
    given = [f"--{k.replace('_', '-')}" for k in ARENA_OPTIONS if getattr(args, k, None) is not None]
    if given:
        raise ValueError(f"{', '.join(given)} set a 2-D layout: a row task takes --n-robots and --avg-gap")
    return RowSpec(5 if args.n_robots is None else args.n_robots, 8.0 if args.avg_gap is None else args.avg_gap)


def _layout(args: argparse.Namespace, task: str) -> ArenaSpec:
    """The 2-D layout of the options, over the task's default one."""
    if args.avg_gap is not None:
        raise ValueError("--avg-gap sets a row's gaps: a 2-D task takes --n-robots, --width, --height, --obstacles and --start")
    given = {k: getattr(args, k) for k in ("n_robots", *ARENA_OPTIONS) if getattr(args, k, None) is not None}
    return dataclasses.replace(get_task(task).default_layout, **given)


def _add_rows(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n-robots", type=lambda t: _int_or_range(t, "--n-robots", True), default=None,
                   help="robots per row, ends included: an integer >= 3, or a range LO-HI drawn per run (default 5); "
                        "for a 2-D task, robots per arena (default: the task's)")  # fmt: skip
    p.add_argument("--avg-gap", type=lambda t: _int_or_range(t, "--avg-gap", False), default=None,
                   help="mean free gap between robots in cm, or an integer range LO-HI drawn per run (default 8)")  # fmt: skip


#: The options of a 2-D layout beside --n-robots (tasks/layouts.py, `ArenaSpec`).
ARENA_OPTIONS = ("width", "height", "obstacles", "start")


def _add_arena(p: argparse.ArgumentParser) -> None:
    p.add_argument("--width", type=lambda t: _int_or_range(t, "--width", False), default=None,
                   help="2-D tasks: the arena's width in cm, or an integer range LO-HI drawn per run (default: the task's)")
    p.add_argument("--height", type=lambda t: _int_or_range(t, "--height", False), default=None,
                   help="2-D tasks: the arena's height in cm, or a range LO-HI (default: the task's)")
    p.add_argument("--obstacles", type=lambda t: _int_or_range(t, "--obstacles", True), default=None,
                   help="2-D tasks: random disc obstacles, an integer >= 0 or a range LO-HI (default: the task's)")
    p.add_argument("--start", choices=STARTS, default=None, help="2-D tasks: how the robots start (default: the task's)")


def _printable(text: str, stream: TextIO) -> str:
    """`text` as `stream` can write it: characters its encoding lacks, such as the undecodable bytes of
    a path (lone surrogates), written as backslash escapes instead of failing."""
    encoding = getattr(stream, "encoding", None) or "utf-8"
    return text.encode(encoding, "backslashreplace").decode(encoding, "replace")


def _print(*values: object) -> None:
    print(_printable(" ".join(str(v) for v in values), sys.stdout))


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line as every other error of the command is."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def exit(self, status: int = 0, message: str | None = None) -> NoReturn:
        # One line whatever the message holds: a path may hold a line break of any kind.
        if message:
            message = _printable(" ".join(message.splitlines()), sys.stderr) + "\n"
        super().exit(status, message)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="thymio-swarm",
        description="Imitation learning of communication-aware Thymio II controllers (docs/networks.md, docs/evaluation.md).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("collect", help="collect expert demonstrations into a dataset folder",
                       description="Collect demonstrations with a torchrl collector and store them as a memory-mapped dataset.")  # fmt: skip
    p.add_argument("--task", choices=(*TASKS, *ARENA_TASKS), required=True,
                   help="the task to demonstrate: a row task, or a 2-D task (docs/dataset.md#2-d-datasets)")
    _add_rows(p)
    _add_arena(p)
    p.add_argument(
        "--controller",
        default="omniscient",
        help=f"the demonstrating controller: {' or '.join(CONTROLLERS)} for a row task, a name of a 2-D task's "
             "table (omniscient, gossip, ...) (default omniscient)",
    )
    p.add_argument("--runs", type=int, default=1000, help="number of runs, >= 3 (default 1000)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seeds the rows, the noise and the train/val/test split (default 0)",
    )
    p.add_argument("--max-steps", type=int, default=None,
                   help="steps of 0.1 s per run (default 40; a 2-D task's whole episode, its max_cycles)")
    p.add_argument(
        "--batch-rows",
        type=int,
        default=100,
        help="rows simulated together, one chunk of the collection (default 100)",
    )
    p.add_argument(
        "--root",
        type=_path,
        default=DEFAULT_ROOT / "datasets",
        help="folder of datasets (default runs/datasets)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing dataset of the same configuration"
    )
    p.add_argument("--workers", type=int, default=None,
                   help="processes that simulate the chunks; the dataset is the same for any number "
                        "(default: the idle cores, 1 or 2)")  # fmt: skip

    p = sub.add_parser("train", help="train a network on a dataset",
                       description="Behavioural cloning of the expert; writes losses.csv, checkpoint.pt and the best model.pt.")  # fmt: skip
    p.add_argument("--dataset", type=_path, required=True, help="a dataset folder made by `collect`")
    p.add_argument("--model", choices=(*MODEL_KINDS, *ARENA_KINDS), required=True,
                   help="the network to train: a row network, or for a 2-D dataset arena-comm (the pooled-message "
                        "network) or arena-silent (its no-communication twin)")  # fmt: skip
    p.add_argument("--bptt", type=int, default=None, metavar="K",
                   help="2-D networks: cut the messages' gradient every K steps (default: whole episodes)")
    p.add_argument("--input", choices=(*INPUTS, "messages"), default=None,
                   help="the sensing the network reads (default all_sensors; the colour network reads messages)")  # fmt: skip
    p.add_argument(
        "--preset",
        choices=tuple(RUN_PRESETS),
        default="thesis",
        help="hyper-parameters (default thesis, as in docs/networks.md#training-settings; thesis-bptt: the same over whole runs)",
    )
    p.add_argument("--epochs", type=int, help="override the preset's number of epochs")
    p.add_argument("--batch-size", type=int, help="override the preset's batch size")
    p.add_argument("--lr", type=float, help="override the preset's learning rate")
    p.add_argument("--unroll", type=int, default=None,
                   help="steps per training sequence of the communicating networks, 0 = whole runs "
                        "(default: the preset's; 2 for thesis, as the thesis; whole runs for thesis-bptt)")  # fmt: skip
    p.add_argument("--quantise", action=argparse.BooleanOptionalAction, default=None,
                   help="quantise messages in training as the robots do, int(m*1024)/1024 with a straight-through "
                        "gradient (default: off for the thesis presets, on for fast and quick)")  # fmt: skip
    p.add_argument(
        "--seed", type=int, default=0, help="seeds weights, shuffling and initial messages (default 0)"
    )
    p.add_argument(
        "--out", type=_path, help="output folder (default runs/models/<dataset>_<model>_<input>_<preset>)"
    )
    p.add_argument("--hidden", type=int, default=None, metavar="H",
                   help="units in each of the two hidden layers (default 10, the thesis's)")
    p.add_argument("--init", type=_path, default=None, metavar="MODEL",
                   help="start from the weights of this model.pt of the same network (a curriculum), not random ones")
    p.add_argument("--links", choices=LINKS, default=None,
                   help="how the communicating networks' unroll passes messages: 'chain' from every neighbour (the "
                        "thesis), 'sensed' only where the demonstration's robot heard it (default: the preset's)")
    p.add_argument("--end-message", type=int, default=None, metavar="P",
                   help="payload 0 ... 2047 the end robots broadcast, in training and wherever the model runs "
                        "(default: the preset's; 0 in the thesis)")
    p.add_argument("--resume", action="store_true", help="continue from the output folder's checkpoint.pt")
    p.add_argument("--dagger-rounds", type=int, default=0, metavar="K",
                   help="after training, K rounds of DAgger (imitation.dagger): run the model, label its states with the "
                        "omniscient expert, aggregate, retrain; a stopped run resumes by itself (default 0: none)")
    p.add_argument("--dagger-runs", type=int, metavar="R", help="runs collected per DAgger round (default: the dataset's runs)")
    p.add_argument("--dagger-beta0", type=float, default=0.5, metavar="B0",
                   help="DAgger's beta_k = beta0 * decay^(k-1), the chance that the expert drives a row at a step (default 0.5)")
    p.add_argument("--dagger-decay", type=float, default=0.5, metavar="D", help="decay of DAgger's beta per round (default 0.5)")
    p.add_argument("--dagger-warm-start", action="store_true",
                   help="each DAgger round trains on from the previous round's model instead of from random weights")
    p.add_argument("--dagger-round-epochs", type=int, metavar="E",
                   help="epochs of each DAgger round after the first training (default: --epochs, or the preset's)")
    p.add_argument("--dagger-select", choices=SELECTIONS, default=DaggerConfig.select,
                   help="keep the last DAgger round's model, or the round's that does best in closed loop on "
                        "validation rows apart from every round's and evaluation's (default: last)")
    p.add_argument("--dagger-validation-runs", type=int, default=DaggerConfig.validation_runs, metavar="V",
                   help=f"validation rows of --dagger-select best (default {DaggerConfig.validation_runs})")

    p = sub.add_parser("evaluate", help="run a trained model and the experts in closed loop on the same rows",
                       description="Closed-loop evaluation on the same initial rows for every controller; writes results.json and plots.")  # fmt: skip
    p.add_argument("--model", type=_path, required=True, help="a model.pt made by `train` (a row or a 2-D network)")
    _add_rows(p)
    _add_arena(p)
    p.add_argument("--runs", type=int, default=200, help="closed-loop runs per controller (default 200)")
    p.add_argument("--seed", type=int, default=10_000, help="seeds the evaluation rows (default 10000)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="steps per run (default 40; a 2-D evaluation runs the task's whole episode)")
    p.add_argument("--out", type=_path, help="output folder (default: next to the model, evaluation/)")

    p = sub.add_parser("plot", help="redraw the plots of an evaluation or experiment from its results.json",
                       description="Redraw distance-over-time, wrong-colour and scaling plots from a results.json.")  # fmt: skip
    p.add_argument("results", type=_path, help="a results.json written by `evaluate` or `reproduce`")

    p = sub.add_parser("export", help="export a trained model's per-robot step to ONNX",
                       description="Export the per-robot control step of a model.pt to ONNX, as the thesis ran it on the robots.")  # fmt: skip
    p.add_argument("--model", type=_path, required=True, help="a model.pt made by `train`")
    p.add_argument("--out", type=_path, help="the .onnx file (default: model.onnx next to the model)")

    p = sub.add_parser("reproduce", help="run experiments of the thesis's grid by name and write a report",
                       description="Collect, train and evaluate experiments of docs/experiment-grid.md and write <root>/report.md "
                                   "with our figures beside the thesis's (docs/thesis-results.md).")  # fmt: skip
    p.add_argument("experiments", nargs="+", metavar="NAME", help="d1 ... d18, c1 ... c18, v1 ... v9, or all; "
                   "the MAPPO baselines r10, r18, rv9, or rl for the three (docs/imitation.md); the 2-D experiments "
                   "spread, majority, majority_moving, hops, or all-2d (docs/reproduction-2d.md)")
    p.add_argument("--preset", choices=tuple(RUN_PRESETS), default="fast",
                   help="sizes: thesis (the thesis's hyper-parameters and data), thesis-bptt (the same, the communicating networks "
                        "unrolled over whole runs), thesis-fixed (thesis-bptt on whole-episode data), fast (default: "
                        "whole-episode data, faster training), beyond (fast with DAgger and long-row "
                        "networks for the scaling study), quick (a few minutes)")  # fmt: skip
    p.add_argument("--quick", action="store_true", help="shorthand for --preset quick")
    seeding = p.add_mutually_exclusive_group()
    seeding.add_argument("--seed", type=int, default=0, help="seeds everything (default 0)")
    seeding.add_argument("--seeds", nargs="+", type=_seeds, metavar="SEED",
                         help="run every experiment once per seed, under <root>/seed-<seed>/, and report means with "
                              "95 %% confidence intervals: seeds or ranges LO-HI, e.g. 0 1 2 or 0-2")  # fmt: skip
    p.add_argument("--force", action="store_true",
                   help="run again the experiments that finished under the root (default: reuse them)")  # fmt: skip
    p.add_argument("--no-batch-seeds", dest="batch_seeds", action="store_false",
                   help="with --seeds: run each (experiment, seed) on its own instead of training an experiment's "
                        "seeds together as one batched network (docs/networks.md#training-seeds-together)")  # fmt: skip
    p.add_argument("--root", type=_path, help="output folder (default runs/<preset>)")
    p.add_argument("--jobs", type=int, default=None,
                   help="experiments run at once (default: the number of cores; with --address, the cluster's "
                        "CPUs over --cpus-per-task)")  # fmt: skip
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: processes on this machine (default); ray: Ray tasks, on a local Ray instance or "
                        "the cluster at --address (pip install \"thymio-swarm[ray]\"; docs/cluster.md)")  # fmt: skip
    p.add_argument("--address", metavar="HOST:PORT",
                   help="with --backend ray: join the Ray cluster whose head is there (default: start a local "
                        "instance); the root must be a folder that every node shares")  # fmt: skip
    p.add_argument("--cpus-per-task", type=int, default=1,
                   help="with --backend ray: CPUs that Ray reserves for each experiment (default 1)")  # fmt: skip
    return parser


def _cmd_collect(args: argparse.Namespace) -> None:
    config = DatasetConfig(
        args.task,
        _layout(args, args.task) if args.task in ARENA_TASKS else _rows(args),
        args.controller,
        args.runs,
        args.seed,
        args.max_steps,
        batch_rows=args.batch_rows,
    )
    args.writes_to = args.root
    path = collect(config, args.root, force=args.force, workers=args.workers)
    _print(path)


def _outside_datasets(path: Path, option: str) -> Path:
    """`path`, an output of `option`, if neither it nor a folder above it is a dataset (whose checksum
    a file written there would break); else ValueError."""
    for folder in (path, *path.absolute().parents):
        if (folder / "meta.json").is_file() and (folder / "data").is_dir():
            raise ValueError(f"{option} {path} is inside the dataset {folder}: write outputs outside datasets")
    return path


def _load_model(path: Path):
    """The model in `path`, as `models.load_model` reads it, checked to have only finite weights;
    ValueError (one line) for any file it is not."""
    from .arena_models import ARENA_KINDS, load_arena_model
    from .export import check_finite
    from .models import load_model

    try:
        model = load_arena_model(path) if _file_kind(path) in ARENA_KINDS else load_model(path)
    except (ValueError, FileNotFoundError):
        raise
    except Exception as err:  # noqa: BLE001 (whatever a damaged file makes torch or the network raise)
        raise ValueError(f"{path} is not a model file of this package ({type(err).__name__}: {err})") from None
    check_finite(model, path)
    return model


def _file_kind(path: Path) -> str | None:
    """The network kind a model file records, or None where it records none (the loaders then say why)."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 (the loader reports the file's problem)
        return None
    return payload.get("kind") if isinstance(payload, dict) else None


def _cmd_train(args: argparse.Namespace) -> None:
    # The core's rule for seeds, as collect and evaluate apply it.
    check_int("seed", args.seed, 0, MAX_SEED)
    dataset = load_dataset(args.dataset)
    if dataset.config.arena or args.model in ARENA_KINDS:
        _cmd_train_arena(args, dataset)
        return
    if args.bptt is not None:
        raise ValueError("--bptt is for the 2-D networks; the row networks take --unroll")
    input_name = args.input or ("messages" if args.model == "colour" else "all_sensors")
    config = RUN_PRESETS[args.preset].training.config(
        args.model, input_name, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
        seed=args.seed, quantise=args.quantise, hidden=args.hidden, init=None if args.init is None else str(args.init),
        links=args.links, end_message=args.end_message, **({} if args.unroll is None else {"unroll": args.unroll or None}),
    )  # fmt: skip
    out = (
        args.out
        or DEFAULT_ROOT / "models" / f"{dataset.meta['name']}_{args.model}_{input_name}_{args.preset}"
    )
    _outside_datasets(out, "--out")
    args.writes_to = out
    if args.dagger_rounds:
        plan = _dagger_plan(args, dataset)
        result = dagger(dataset, config, plan, out)
        final = result.rounds[result.selected]
        score = "" if final["validation"] is None else f", closed-loop validation {final['validation']:.4g}"
        _print(f"DAgger round {final['round']} of {plan.rounds}: best epoch {final['best_epoch']}, "
              f"validation loss {final['best_val_loss']:.5g}{score}: {final['model']}")
        return
    result = train(dataset, config, out, resume=args.resume)
    _print(
        f"best epoch {result.best_epoch}, validation loss {result.best_val_loss:.5g}, {result.seconds:.1f} s: {result.model_path}"
    )


def _cmd_train_arena(args: argparse.Namespace, dataset) -> None:
    """`train` of a 2-D network (imitation.arena_training, imitation.arena_dagger)."""
    from .arena_dagger import arena_dagger
    from .arena_training import ARENA_TRAINING, train_arena, twin

    task = dataset.task
    if not dataset.config.arena:
        raise ValueError(f"--model {args.model} is a 2-D network, but {args.dataset} holds {task!r} (row) demonstrations")
    if args.model not in ARENA_KINDS:
        raise ValueError(f"{args.dataset} holds 2-D {task!r} demonstrations: --model must be one of {ARENA_KINDS}")
    rows_only = {"--input": args.input, "--unroll": args.unroll, "--quantise": args.quantise, "--links": args.links,
                 "--end-message": args.end_message}  # fmt: skip
    given = [k for k, v in rows_only.items() if v is not None]
    if given:
        raise ValueError(f"{', '.join(given)} set the row networks' training; a 2-D network takes --epochs, --batch-size, "
                         "--lr, --hidden, --bptt, --seed and --init")  # fmt: skip
    changes = {k: v for k, v in {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "hidden": args.hidden,
                                 "bptt": args.bptt, "init": None if args.init is None else str(args.init)}.items() if v is not None}  # fmt: skip
    config = dataclasses.replace(ARENA_TRAINING[task], seed=args.seed, **changes)
    config = config if args.model == ARENA_KINDS[0] else twin(config)
    out = args.out or DEFAULT_ROOT / "models" / f"{dataset.meta['name']}_{args.model}"
    _outside_datasets(out, "--out")
    args.writes_to = out
    if args.dagger_rounds:
        plan = _dagger_plan(args, dataset)
        result = arena_dagger(dataset, config, plan, out)
        final = result.rounds[result.selected]
        score = "" if final["validation"] is None else f", closed-loop validation {final['validation']:.4g}"
        _print(f"DAgger round {final['round']} of {plan.rounds}: best epoch {final['best_epoch']}, "
               f"validation loss {final['best_val_loss']:.5g}{score}: {final['model']}")
        return
    result = train_arena(dataset, config, out, resume=args.resume)
    _print(f"best epoch {result.best_epoch}, validation loss {result.best_val_loss:.5g}, {result.seconds:.1f} s: {result.model_path}")


def _dagger_plan(args: argparse.Namespace, dataset) -> DaggerConfig:
    if args.dagger_rounds < 0:
        raise ValueError(f"--dagger-rounds must be an integer >= 0, got {args.dagger_rounds}")
    runs = dataset.config.runs if args.dagger_runs is None else args.dagger_runs
    return DaggerConfig(args.dagger_rounds, runs, args.dagger_beta0, args.dagger_decay, warm_start=args.dagger_warm_start,
                        round_epochs=args.dagger_round_epochs, select=args.dagger_select,
                        validation_runs=args.dagger_validation_runs)  # fmt: skip


def _cmd_evaluate_arena(args: argparse.Namespace, model) -> None:
    """`evaluate` of a 2-D network: it and every controller of its task's table on the same rows."""
    from .arena_evaluation import HEADLINE, controller, evaluate
    from .arena_models import arena_policy

    if args.max_steps is not None:
        raise ValueError("--max-steps: a 2-D evaluation runs the task's whole episode (its max_cycles)")
    check_int("runs", args.runs, 1)
    check_int("seed", args.seed, 0)
    layout = _layout(args, model.task)
    out = _outside_datasets(args.out or args.model.parent / "evaluation", "--out")
    policies = {name: controller(name) for name in get_task(model.task).controllers}
    policies[model.kind] = arena_policy(model)
    summaries = {name: evaluate(model.task, p, runs=args.runs, seed=args.seed, layout=layout).summary() for name, p in policies.items()}
    score = HEADLINE[model.task][0]
    results = {"model": str(args.model), "task": model.task, "layout": DatasetConfig(model.task, layout).to_json()["rows"],
               "runs": args.runs, "seed": args.seed, "headline": score, "package_version": __version__,
               "closed_loop": summaries}  # fmt: skip
    args.writes_to = out
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    for name, s in summaries.items():
        _print(f"{name}: {score} {s[score]:.4g}")
    _print(out / "results.json")


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from . import plots
    from .arena_models import ArenaNet
    from .evaluation import closed_loop, closed_loop_summary, make_controller

    model = _load_model(args.model)
    if isinstance(model, ArenaNet):
        _cmd_evaluate_arena(args, model)
        return
    if args.max_steps is None:
        args.max_steps = 40
    task = "colour" if model.kind == "colour" else "distribute"
    rows = _rows(args)
    sensing = model.input_name if task == "distribute" else "all_sensors"
    out = _outside_datasets(args.out or args.model.parent / "evaluation", "--out")
    # Everything is computed (and so every value checked) before the output folder is made.
    summaries = {}
    for name in ("omniscient", "manual", model.kind):
        ctrl = make_controller(name, task, model=model, sensing=sensing)
        td = closed_loop(ctrl, task, rows, args.runs, args.seed, max_steps=args.max_steps)
        summaries[name] = closed_loop_summary(name, td, task)
    results = {"model": str(args.model), "task": task, "rows": rows.label(), "runs": args.runs, "seed": args.seed,
               "max_steps": args.max_steps, "package_version": __version__, "closed_loop": summaries}  # fmt: skip
    args.writes_to = out
    out.mkdir(parents=True, exist_ok=True)
    # The plots first: a results.json exists only with every plot of it written.
    plots.plot_results(results, out)
    write_atomic(out / "results.json", json.dumps(results, indent=1))
    for name, s in summaries.items():
        key = "final_distance_median" if task == "distribute" else "final_wrong_fraction"
        _print(f"{name}: {key} {s[key]:.3f}")
    _print(out / "results.json")


#: `plot` refuses a results.json larger than this before parsing it (which takes about 10 times
#: its size in memory). The grid's are under 1 MB; `evaluate --max-steps 10**6` writes about 300 MB.
MAX_RESULTS_BYTES = 2**30


def _read_results(path: Path) -> dict:
    """A results.json of `evaluate` or `reproduce`, checked so that plotting it cannot fail halfway."""
    from . import plots

    if not path.is_file():
        raise FileNotFoundError(f"no results file at {path}: run `thymio-swarm evaluate` or `reproduce` first")
    size = path.stat().st_size
    if size > MAX_RESULTS_BYTES:
        raise ValueError(f"{path} is {size / 2**20:.0f} MB, more than the {MAX_RESULTS_BYTES // 2**20} MB that "
                         "`plot` reads: plot the CSV files beside it instead")  # fmt: skip
    try:
        results = json.loads(path.read_bytes())
    except (ValueError, RecursionError) as err:  # JSON, encodings, numbers of too many digits, nesting
        raise ValueError(f"{path} is not valid JSON ({type(err).__name__}: {err})") from None
    problem = plots.results_problem(results)
    if problem:
        raise ValueError(f"{path} is not a results file of `evaluate` or `reproduce`: {problem}")
    return results


def _cmd_plot(args: argparse.Namespace) -> None:
    from . import plots

    results = _read_results(args.results)
    args.writes_to = args.results.parent
    plots.plot_results(results, args.results.parent, progress=None)
    _print(args.results.parent)


def _cmd_export(args: argparse.Namespace) -> None:
    from .export import export_onnx

    out = _outside_datasets(args.out or args.model.with_suffix(".onnx"), "--out")
    model = _load_model(args.model)
    args.writes_to = out.parent
    _print(export_onnx(model, out))


def _cmd_reproduce(args: argparse.Namespace) -> None:
    preset = RUN_PRESETS["quick" if args.quick else args.preset]
    names = resolve_names(args.experiments)
    root = args.root or DEFAULT_ROOT / preset.name
    args.writes_to = root
    seeds = None if args.seeds is None else list(dict.fromkeys(s for group in args.seeds for s in group))
    runner = None
    if args.backend == "ray":
        require_ray()
        runner = RayRunner(address=args.address, cpus_per_task=args.cpus_per_task)
    elif args.address is not None or args.cpus_per_task != 1:
        raise ValueError("--address and --cpus-per-task need --backend ray")
    jobs = args.jobs if args.jobs is not None or runner is not None else os.cpu_count() or 1
    report = reproduce(names, preset, root, seed=args.seed, seeds=seeds, jobs=jobs, force=args.force, runner=runner,
                       batch_seeds=args.batch_seeds)  # fmt: skip
    _print(report)


COMMANDS = {"collect": _cmd_collect, "train": _cmd_train, "evaluate": _cmd_evaluate, "plot": _cmd_plot,
            "export": _cmd_export, "reproduce": _cmd_reproduce}  # fmt: skip


def _os_error_line(err: OSError, writes_to: Path | None) -> str:
    """One line for an error of the operating system: the folder (or file) and the problem."""
    problem = err.strerror or str(err) or type(err).__name__
    where = Path(err.filename) if err.filename else None
    if writes_to is not None and err.errno in WRITE_ERRNOS:
        detail = f" ({where})" if where is not None and where != Path(writes_to) else ""
        return f"cannot write to {writes_to}: {problem}{detail}"
    return f"{where}: {problem}" if where is not None else problem


def main(argv: list[str] | None = None) -> int:
    """Entry point of `thymio-swarm`; returns the exit status: 0, or 2 with one line on stderr for bad
    input, a bad file, a locked folder, a failed worker or a refused write, or 130 with one line on
    an interrupt."""
    parser = _parser()
    args = parser.parse_args(argv)
    # Every tensor here is small: one thread is fastest, and leaves the other core to the simulator.
    torch.set_num_threads(1)
    try:
        COMMANDS[args.command](args)
    except (ValueError, FileNotFoundError, DatasetError, CheckpointError, CollectError, FolderLocked,
            RayBackendError) as err:  # fmt: skip
        parser.exit(2, f"thymio-swarm {args.command}: error: {_one_line(err)}\n")
    except OSError as err:
        line = _os_error_line(err, getattr(args, "writes_to", None))
        parser.exit(2, f"thymio-swarm {args.command}: error: {line}\n")
    except KeyboardInterrupt:
        # Every output is written atomically, so what an interrupt leaves is what a kill leaves.
        hint = RESUMING.get(args.command, "nothing was left half-written")
        parser.exit(128 + signal.SIGINT, f"thymio-swarm {args.command}: interrupted; {hint}\n")
    except MemoryError:
        parser.exit(2, f"thymio-swarm {args.command}: error: out of memory: ask for fewer runs, rows or steps\n")
    except Exception as err:
        # A bug of this package, still one line; the traceback on request.
        if os.environ.get(TRACEBACK_VARIABLE):
            raise
        parser.exit(2, f"thymio-swarm {args.command}: error: unexpected {type(err).__name__}: {_one_line(err)} "
                       f"(a bug of thymio-swarm {__version__}; {TRACEBACK_VARIABLE}=1 shows where)\n")  # fmt: skip
    return 0


#: Set, it lets an unexpected error end in its traceback instead of one line.
TRACEBACK_VARIABLE = "THYMIO_SWARM_TRACEBACK"


#: What an interrupted command leaves to go on from (docs/cli.md#exit-status-and-what-survives-a-crash).
RESUMING = {
    "collect": "the same command resumes from the finished chunks",
    "train": "the same command with --resume goes on from the last finished epoch",
    "reproduce": "the same command resumes, reusing what is finished",
}


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split("\n"))


if __name__ == "__main__":
    sys.exit(main())
