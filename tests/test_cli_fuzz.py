"""A fuzz test of the command line's argument parsing (imitation.cli): any arguments end in help
(exit 0), one line on stderr with exit 2, or the command's work, never a traceback or another status.

The arguments are generated from the parser itself, so every option of every command is drawn, each
with values good and bad. So that the test takes seconds, the work each command starts once its
arguments are checked is replaced by a fault, `Reached`: the simulation of `collect`, the training of
`train`, the closed-loop runs of `evaluate`, the drawing of `plot`, the ONNX export of `export` and the
runner of `reproduce`. What those functions check themselves (e.g. `collect`'s worker count,
`closed_loop`'s runs) is tested by tests/test_imitation_cli.py, not here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from imitation import cli
from imitation.collect import collect
from imitation.dataset import DatasetConfig
from imitation.models import make_model, save_model
from thymio_swarm_env.tasks.rows import RowSpec


class Reached(BaseException):
    """The command got through its checks to its work (a BaseException: no handler of the command
    line takes it for an error)."""


def _reached(*args, **kwargs):
    raise Reached


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A real dataset, model and results file, for the options that read one."""
    root = tmp_path_factory.mktemp("fuzz")
    dataset = collect(DatasetConfig("distribute", RowSpec(5, 8.0), runs=3, batch_rows=3, max_steps=3), root / "datasets",
                      progress=False, workers=1)  # fmt: skip
    torch.manual_seed(0)
    model = root / "model" / "model.pt"
    model.parent.mkdir()
    save_model(make_model("distributed", "all_sensors"), model)
    results = root / "evaluation" / "results.json"
    results.parent.mkdir()
    p = {k: [1.0, 0.5] for k in ("p10", "p25", "p50", "p75", "p90")}
    results.write_text('{"closed_loop": {"manual": {"honest": %s, "original": %s}}}' % ((str(p).replace("'", '"'),) * 2))
    return {"dataset": dataset, "model": model, "results": results, "root": root / "out"}


NUMBERS = ["0", "1", "2", "3", "5", "7", "40", "-1", "-0", "1.5", "1e3", "nan", "inf", "-inf", "2e-7",
           "99999999999999999999999", "5-10", "10-5", "3-3", "0-", "-", "--", "0x10", "1_000", "٣", "５", " 4"]  # fmt: skip
TEXT = ["", " ", "x", "all", "d1", "c18", "r10", "rl", "v9", "d19", "é", "\udcff", "a\nb", "--help", "-h", "-1e9"]


def _paths(files: dict[str, Path]) -> list[str]:
    root = files["root"]
    return [str(files["dataset"]), str(files["model"]), str(files["results"]), str(files["dataset"] / "data"),
            str(root / "new"), str(root / "\udcff\udcfe"), str(root / ("n" * 300)), str(root / "a\nb"), "",
            "/proc/self/mem", "/dev/null", "/nonexistent/x", str(files["model"].parent), str(root / "é ü")]  # fmt: skip


@st.composite
def command_lines(draw, files: dict[str, Path]) -> list[str]:
    """A command and a draw of its options and positionals, each with a value of the right kind or not."""
    parser = cli._parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    name = draw(st.sampled_from(sorted(sub.choices)))
    command = sub.choices[name]
    paths = _paths(files)

    good_by_dest = {"dataset": [str(files["dataset"])], "model": [str(files["model"])], "init": [str(files["model"])],
                    "results": [str(files["results"])], "out": [str(files["root"] / "out")], "root": [str(files["root"])],
                    "experiments": ["d1", "c1", "r10", "all"], "n_robots": ["5", "5-7"], "avg_gap": ["8", "5-24", "10.5"],
                    "seeds": ["0", "0-1"], "address": ["127.0.0.1:1"]}  # fmt: skip

    def value(action: argparse.Action) -> str:
        """Most often a value that passes (so that draws reach the checks behind), else any."""
        good = [str(c) for c in action.choices] if action.choices else good_by_dest.get(action.dest, [])
        good = good or {int: ["1", "2", "3"], float: ["0.5", "1"]}.get(action.type, ["1"])
        if draw(st.integers(0, 9)) < 6:
            return draw(st.sampled_from(good))
        pool = NUMBERS + TEXT + (paths if action.type is cli._path else [])
        return draw(st.sampled_from(pool) | st.text(max_size=5))

    argv = [name]
    actions = [a for a in command._actions if not isinstance(a, argparse._HelpAction)]
    for action in draw(st.lists(st.sampled_from(actions), max_size=4)):
        if not action.option_strings:  # a positional
            argv += [value(action) for _ in range(draw(st.integers(1, 2)))]
        elif action.nargs == 0:
            argv.append(draw(st.sampled_from(action.option_strings)))
        else:
            argv.append(draw(st.sampled_from(action.option_strings)))
            argv += [value(action) for _ in range(draw(st.integers(1, 2)) if action.nargs == "+" else 1)]
    # The required arguments, most of the time, so that draws get past argparse into the checks.
    if draw(st.integers(0, 3)):
        for action in command._actions:
            if action.required and action.option_strings and not set(action.option_strings) & set(argv):
                argv += [action.option_strings[0], value(action)]
            elif not action.option_strings and action.nargs in (None, "+") and len(argv) == 1:
                argv.append(value(action))
    return argv


@pytest.fixture
def no_work(monkeypatch, tmp_path):
    # In an empty folder: a command's default paths (`reproduce`'s runs/quick, say) must not find
    # the outputs of an earlier run in the checkout, which would end its work at once, with 0.
    monkeypatch.chdir(tmp_path)
    import imitation.evaluation
    import imitation.experiments.run
    import imitation.export
    import imitation.plots
    from imitation.experiments.ray_backend import RayRunner

    for owner, attribute in [(imitation.collect, "_collect_missing"), (cli, "train"), (cli, "dagger"),
                             (imitation.evaluation, "closed_loop"), (imitation.plots, "plot_results"),
                             (imitation.export, "export_onnx"), (imitation.experiments.run, "run_local"),
                             (imitation.experiments.run, "run_rl_experiment"), (RayRunner, "__call__")]:  # fmt: skip
        monkeypatch.setattr(owner, attribute, _reached)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(data=st.data())
def test_any_arguments_end_in_help_one_line_or_the_work(files, no_work, capsys, data):
    argv = data.draw(command_lines(files))
    try:
        code = cli.main(argv)
    except Reached:
        event(f"{argv[0]}: reached its work")
        return
    except SystemExit as exit_info:
        code = exit_info.code
    out, err = capsys.readouterr()
    assert code in (0, 2), (argv, err)
    if code == 0:
        assert "usage: thymio-swarm" in out  # only --help ends well without reaching the work
        return
    lines = err.splitlines()
    event(f"{argv[0]}: {'argparse' if '(see thymio-swarm' in err else 'checked'} error")
    assert len(lines) == 1 and lines[0].startswith("thymio-swarm"), (argv, err)
    assert ": error: unexpected " not in lines[0], (argv, lines[0])
