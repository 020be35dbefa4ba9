"""Failures of the disk, a file or a process, answered cleanly (imitation.files, collect, dataset,
training, cli): exit 2 with one line, no temporary files, no orphan workers.

Real files, real processes and real signals: a read-only or a full file system is a small tmpfs
mounted for the test (skipped, with the reason, where mounting is not allowed), a collection is a
forked process killed with SIGKILL.
"""

from __future__ import annotations

import errno
import fcntl
import json
import multiprocessing as mp
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from imitation.cli import main
from imitation.collect import collect
from imitation.dataset import DatasetConfig, DatasetError, load_dataset
from imitation.models import make_model, save_model
from thymio_swarm_env.tasks.rows import RowSpec

CONFIG = DatasetConfig("distribute", RowSpec(5, 8.0), runs=6, seed=2, batch_rows=3)
CONFIG_ARGS = ["--task", "distribute", "--runs", "6", "--seed", "2", "--batch-rows", "3"]


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory) -> Path:
    return collect(CONFIG, tmp_path_factory.mktemp("datasets"), progress=False, workers=1)


@pytest.fixture
def model_path(tmp_path) -> Path:
    torch.manual_seed(0)
    path = tmp_path / "model" / "model.pt"
    path.parent.mkdir()
    save_model(make_model("distributed", "all_sensors"), path)
    return path


def _fails(argv: list[str], capsys) -> str:
    """Run the command line; it must exit 2 with one error line on stderr (after any progress bar),
    which is returned."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    line = err.splitlines()[-1]
    assert line.startswith(f"thymio-swarm {argv[0]}: error: ") and "Traceback" not in err, err
    return line


def _mount_tmpfs(path: Path, options: str) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                              check=False, capture_output=True, text=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"cannot run mount here ({err}): a small file system needs root with CAP_SYS_ADMIN")
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}): needs root with CAP_SYS_ADMIN")
    return path


def _unmount(path: Path) -> None:
    if subprocess.run(["umount", str(path)], check=False, capture_output=True).returncode:
        subprocess.run(["umount", "-l", str(path)], check=False, capture_output=True)


@pytest.fixture
def read_only(tmp_path):
    """A folder no process may write into: a read-only tmpfs as root (root ignores permissions)."""
    path = tmp_path / "read_only"
    if os.geteuid() == 0:
        _mount_tmpfs(path, "ro,size=64k")
        yield path
        _unmount(path)
    else:
        path.mkdir()
        path.chmod(0o555)
        yield path
        path.chmod(0o755)


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs; `fill(free)` fills it up to `free` bytes left."""
    path = _mount_tmpfs(tmp_path / "disk", "size=1m")
    filler = path / "filler"

    def fill(free: int) -> None:
        filler.unlink(missing_ok=True)
        stat = os.statvfs(path)
        size = stat.f_bavail * stat.f_frsize - free
        with open(filler, "wb") as f:
            f.write(b"\0" * size)

    yield path, fill, filler
    _unmount(path)


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _train_args(dataset: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--dataset", str(dataset), "--model", "distributed", "--preset", "quick", "--out", str(out), *extra]


# ---------------------------------------------------------------------- read-only and full disks
def test_read_only_folder_is_one_line_for_every_writing_command(read_only, dataset_path, model_path, capsys):
    problem = "Permission denied" if os.geteuid() else "Read-only file system"
    err = _fails(["collect", *CONFIG_ARGS, "--root", str(read_only / "datasets")], capsys)
    assert f"cannot write to {read_only / 'datasets'}: {problem}" in err
    err = _fails(["train", "--dataset", str(dataset_path), "--model", "distributed", "--epochs", "1",
                  "--out", str(read_only / "model")], capsys)  # fmt: skip
    assert f"cannot write to {read_only / 'model'}: {problem}" in err
    err = _fails(["evaluate", "--model", str(model_path), "--runs", "2", "--max-steps", "3",
                  "--out", str(read_only / "evaluation")], capsys)  # fmt: skip
    assert f"cannot write to {read_only / 'evaluation'}: {problem}" in err
    err = _fails(["export", "--model", str(model_path), "--out", str(read_only / "model.onnx")], capsys)
    assert f"cannot write to {read_only}: {problem}" in err
    assert _files(read_only) == []


def _collect_child(argv: list[str], stderr: str) -> None:
    """A forked process running the command line, its stderr into a file."""
    torch.set_num_threads(1)
    sys.stderr = open(stderr, "w")  # noqa: SIM115 (the process ends with the command)
    os.dup2(sys.stderr.fileno(), 2)
    sys.exit(main(argv))


def test_full_disk_while_collecting_is_an_error_not_sigbus_and_resumes(small_disk, dataset_path, tmp_path):
    disk, fill, filler = small_disk
    # Room for one chunk (140 kB on a tmpfs, which rounds each file up to 4 kB pages), not for two.
    fill(200_000)
    err = tmp_path / "stderr"
    child = mp.get_context("fork").Process(
        target=_collect_child, args=(["collect", *CONFIG_ARGS, "--workers", "2", "--root", str(disk)], str(err))
    )
    child.start()
    child.join(60)
    assert child.exitcode == 2, f"exit {child.exitcode} (-7 is SIGBUS): {err.read_text()}"
    line = err.read_text().splitlines()[-1]  # after the progress bar
    assert line.startswith("thymio-swarm collect: error: ")
    assert f"cannot write to {disk}: No space left on device" in line
    # Nothing half-written: at most finished chunks (kept for resuming) and the lock.
    left = [f for f in _files(disk) if f != "filler"]
    partial = f"{CONFIG.name}.partial"
    assert all(f == partial or f == f"{partial}/lock" or f.startswith(f"{partial}/chunk_") for f in left), left
    filler.unlink()
    resumed = load_dataset(collect(CONFIG, disk, progress=False, workers=1))
    assert resumed.meta["checksum_sha256"] == load_dataset(dataset_path).meta["checksum_sha256"]
    assert _files(disk) == sorted(str(p.relative_to(disk)) for p in resumed.path.parent.rglob("*"))
    assert not (disk / partial).exists()


def test_full_disk_while_assembling_removes_the_staging_folder(small_disk, capsys):
    disk, fill, _ = small_disk
    fill(400_000)  # the two chunks fit (280 kB), the assembled copy beside them (250 kB) does not
    err = _fails(["collect", *CONFIG_ARGS, "--workers", "1", "--root", str(disk)], capsys)
    assert f"cannot write to {disk}: No space left on device" in err
    assert not (disk / f"{CONFIG.name}.tmp").exists() and not (disk / CONFIG.name).exists()
    assert sorted(p.name for p in (disk / f"{CONFIG.name}.partial").iterdir()) == ["chunk_00000", "chunk_00001", "lock"]


def test_full_disk_while_training_leaves_no_temporary_file_and_resumes(small_disk, dataset_path, tmp_path, capsys):
    disk, fill, filler = small_disk
    straight, out = tmp_path / "straight", disk / "model"
    assert main(_train_args(dataset_path, straight, "--epochs", "2")) == 0
    page = 4096  # a tmpfs gives each file whole pages
    one_epoch = sum(-(-f.stat().st_size // page) * page for f in straight.iterdir())
    fill(one_epoch + page)  # room for the files of the first epoch, not for their replacements
    err = _fails(_train_args(dataset_path, out, "--epochs", "2"), capsys)
    assert f"cannot write to {out}: No space left on device" in err
    assert not [f for f in _files(out) if f.endswith(".tmp")], _files(out)
    filler.unlink()
    assert main(_train_args(dataset_path, out, "--epochs", "2", "--resume")) == 0
    a = torch.load(straight / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(out / "model.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------------- processes: kill -9 and locks
def _children(pid: int) -> list[int]:
    """Live processes whose parent is `pid` (zombies are dead)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            state, ppid = stat.rsplit(")", 1)[1].split()[:2]
            if int(ppid) == pid and state != "Z":
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


LONG = ["--task", "distribute", "--runs", "3000", "--batch-rows", "10", "--seed", "9"]


def _start_long_collect(root: Path, tmp_path: Path, workers: int) -> mp.Process:
    child = mp.get_context("fork").Process(
        target=_collect_child,
        args=(["collect", *LONG, "--workers", str(workers), "--root", str(root)], str(tmp_path / "stderr")),
    )
    child.start()
    return child


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_kill_9_of_collect_kills_its_workers(tmp_path):
    child = _start_long_collect(tmp_path / "datasets", tmp_path, workers=2)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 30
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = _children(child.pid)
            time.sleep(0.05)
        assert len(workers) == 2, "the collection did not start its two workers"
        partial = next((tmp_path / "datasets").glob("*.partial"))
        time.sleep(0.5)  # let them work
        os.kill(child.pid, signal.SIGKILL)
        child.join(10)
        deadline = time.monotonic() + 3
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(w) for w in workers), "workers outlived the collection killed with SIGKILL"
        before = _files(partial)
        time.sleep(0.5)
        assert _files(partial) == before  # nobody writes into .partial any more
    finally:
        for pid in [*workers, child.pid]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        child.join(10)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_a_worker_killed_with_sigkill_ends_the_collection_with_one_line(tmp_path):
    child = _start_long_collect(tmp_path / "datasets", tmp_path, workers=2)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 30
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = _children(child.pid)
            time.sleep(0.05)
        assert len(workers) == 2, "the collection did not start its two workers"
        os.kill(workers[0], signal.SIGKILL)
        child.join(20)  # the other worker still has seconds of work: the death must not wait for it
        assert child.exitcode == 2
        line = (tmp_path / "stderr").read_text().splitlines()[-1]
        assert f"a collecting process (pid {workers[0]}) died with exit code -9 without reporting" in line
        assert not _alive(workers[1])  # stopped by the collection, not left running
        # ... and stopped at once, not after finishing its share of the 300 chunks.
        assert len(list((tmp_path / "datasets").glob("*.partial/chunk_*"))) < 150
    finally:
        for pid in [*workers, child.pid]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        child.join(10)


def _interrupt(argv: list[str], ready: Callable[[], bool]) -> tuple[int, list[str]]:
    """Run the command line in a process group of its own, send the group SIGINT (what Ctrl-C does)
    once `ready()`, and return the exit status and the lines of stderr that are not progress bars."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH")]))}
    # A shell's background job (`pytest ... &`) starts with SIGINT ignored, and Python keeps an
    # ignored SIGINT ignored: the child gets the terminal's default, as a command typed at a prompt has.
    child = subprocess.Popen([sys.executable, "-m", "imitation.cli", *argv], stderr=subprocess.PIPE, text=True,
                             env=env, start_new_session=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not ready() and time.monotonic() < deadline and child.poll() is None:
            time.sleep(0.05)
        assert child.poll() is None and ready(), "the command ended, or did not get going, before the interrupt"
        time.sleep(0.5)
        os.killpg(child.pid, signal.SIGINT)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    assert "Traceback" not in err, err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip() and "|" not in line]
    return child.returncode, lines


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_ctrl_c_of_collect_is_one_line_stops_its_workers_and_keeps_its_chunks(tmp_path):
    root = tmp_path / "datasets"
    argv = ["collect", *LONG, "--workers", "2", "--root", str(root)]
    code, lines = _interrupt(argv, lambda: any(root.glob("*.partial/chunk_*")))
    assert code == 130
    assert lines == ["thymio-swarm collect: interrupted; the same command resumes from the finished chunks"]
    assert not any(_alive(pid) for pid in _processes_naming(root)), "a collecting process outlived the interrupt"
    (partial,) = root.glob("*.partial")
    assert any(partial.glob("chunk_*"))  # the finished chunks are kept for the rerun


def _processes_naming(root: Path) -> list[int]:
    """The live processes whose command line names `root`."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if str(root) in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def test_ctrl_c_of_train_is_one_line_and_says_how_to_resume(dataset_path, tmp_path):
    out = tmp_path / "model"
    argv = ["train", "--dataset", str(dataset_path), "--model", "distributed", "--epochs", "100000", "--out", str(out)]
    code, lines = _interrupt(argv, lambda: (out / "losses.csv").is_file())
    assert code == 130
    assert lines == ["thymio-swarm train: interrupted; the same command with --resume goes on from the last finished epoch"]
    assert not list(out.glob("*.tmp"))
    checkpoint = torch.load(out / "checkpoint.pt", weights_only=False)
    assert checkpoint["epoch"] >= 0


def test_ctrl_c_of_reproduce_with_two_workers_is_one_line(tmp_path):
    root = tmp_path / "runs"
    argv = ["reproduce", "d1", "c1", "d2", "c2", "--quick", "--jobs", "2", "--root", str(root)]
    code, lines = _interrupt(argv, lambda: any(root.glob("experiments/*/model/train_config.json")))
    assert code == 130
    assert lines == ["thymio-swarm reproduce: interrupted; the same command resumes, reusing what is finished"]


def test_second_collect_on_a_folder_is_refused_and_the_lock_dies_with_the_first(tmp_path, capsys):
    root = tmp_path / "datasets"
    child = _start_long_collect(root, tmp_path, workers=1)
    try:
        deadline = time.monotonic() + 30
        locks = []
        while not locks and time.monotonic() < deadline:
            locks = [p for p in root.glob("*.partial/lock") if p.read_text().strip() == str(child.pid)]
            time.sleep(0.05)
        assert locks, "the first collection did not take its lock"
        err = _fails(["collect", *LONG, "--workers", "1", "--root", str(root)], capsys)
        assert f"another process {child.pid} is collecting into {locks[0].parent}" in err
        os.kill(child.pid, signal.SIGKILL)
        child.join(10)
        fd = os.open(locks[0], os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free once its holder is dead
        finally:
            os.close(fd)
    finally:
        if _alive(child.pid):
            os.kill(child.pid, signal.SIGKILL)
        child.join(10)


def _wait_for_lock(lock: Path, pid: int, what: str) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if lock.is_file() and lock.read_text().strip() == str(pid):
            return
        time.sleep(0.05)
    raise AssertionError(f"the first {what} did not take {lock}")


def _lock_is_free(lock: Path) -> bool:
    fd = os.open(lock, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


@pytest.mark.parametrize("what", ["train", "reproduce"], ids=["training-folder", "experiment-folder"])
def test_second_writer_into_a_folder_is_refused_and_the_lock_dies_with_the_first(what, dataset_path, tmp_path, capsys):
    if what == "train":
        out = tmp_path / "model"
        argv = _train_args(dataset_path, out, "--epochs", "100000")
        doing = "training into"
    else:
        out = tmp_path / "runs" / "experiments" / "d1"
        argv = ["reproduce", "d1", "--quick", "--jobs", "1", "--root", str(tmp_path / "runs")]
        doing = "running an experiment in"
    child = mp.get_context("fork").Process(target=_collect_child, args=(argv, str(tmp_path / "stderr")))
    child.start()
    try:
        _wait_for_lock(out / ".lock", child.pid, what)
        err = _fails(argv, capsys)
        assert f"another process {child.pid} is {doing} {out} (it holds {out / '.lock'})" in err
        assert child.is_alive()  # the refused command did not disturb the first one
        os.kill(child.pid, signal.SIGKILL)
        child.join(10)
        assert _lock_is_free(out / ".lock")  # the kernel released it with its holder
    finally:
        if _alive(child.pid):
            os.kill(child.pid, signal.SIGKILL)
        child.join(10)
    if what == "train":
        assert main(_train_args(dataset_path, out, "--epochs", "1")) == 0  # the folder is usable again


# ---------------------------------------------------------------------- checkpoints and resume
def test_corrupt_or_missing_checkpoint_is_one_clear_line(dataset_path, tmp_path, capsys):
    out = tmp_path / "model"
    err = _fails(_train_args(dataset_path, out, "--epochs", "1", "--resume"), capsys)
    assert f"nothing to resume: {out} has no checkpoint.pt" in err
    assert not out.exists()  # refused before anything was written
    assert main(_train_args(dataset_path, out, "--epochs", "1")) == 0
    checkpoint = out / "checkpoint.pt"
    whole = checkpoint.read_bytes()
    for broken in (b"not a checkpoint", whole[: len(whole) // 2]):
        checkpoint.write_bytes(broken)
        err = _fails(_train_args(dataset_path, out, "--epochs", "2", "--resume"), capsys)
        assert f"{checkpoint} is not a readable checkpoint" in err
    assert not [f for f in _files(out) if f.endswith(".tmp")]


def test_resume_may_add_epochs_but_not_change_the_run(dataset_path, tmp_path, capsys):
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert main(_train_args(dataset_path, straight, "--epochs", "3")) == 0
    assert main(_train_args(dataset_path, resumed, "--epochs", "1")) == 0
    assert main(_train_args(dataset_path, resumed, "--epochs", "3", "--resume")) == 0
    a = torch.load(straight / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(resumed / "model.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (straight / "losses.csv").read_text().count("\n") == (resumed / "losses.csv").read_text().count("\n") == 4
    err = _fails(_train_args(dataset_path, resumed, "--epochs", "4", "--lr", "0.5", "--resume"), capsys)
    assert "belongs to another run (lr 0.01 -> 0.5)" in err
    err = _fails(_train_args(dataset_path, resumed, "--epochs", "2", "--resume"), capsys)
    assert "has trained 3 epochs already" in err


# ---------------------------------------------------------------------- the dataset manifest
def _edited(dataset_path: Path, tmp_path: Path, edit) -> Path:
    copy = tmp_path / "edited"
    shutil.copytree(dataset_path, copy)
    meta = json.loads((copy / "meta.json").read_text())
    edit(meta)
    (copy / "meta.json").write_text(json.dumps(meta))
    return copy


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: m.pop("config"), "the key 'config' is missing"),
        (lambda m: m.pop("checksum_sha256"), "the key 'checksum_sha256' is missing"),
        (lambda m: m["split"]["train"].append(99), "split 'train' holds 99, not a run index in [0, 6)"),
        (lambda m: m["split"].update(val=m["split"]["test"]), "is in more than one split"),
        (lambda m: m.update(shape=[6, 40]), "'shape' must be [runs 6, steps 40"),
        (lambda m: m["config"].update(task="colour"), "'name' is 'distribute_"),
        (lambda m: m["config"].update(runs="6"), "'config' is not a dataset configuration"),
        (lambda m: m.update(format_version=2), "has dataset format 2, this version reads format 3"),
    ],
)
def test_every_manifest_field_is_checked(dataset_path, tmp_path, edit, message):
    with pytest.raises(DatasetError) as info:
        load_dataset(_edited(dataset_path, tmp_path, edit), verify=False)
    assert message in str(info.value)
    assert "meta.json" in str(info.value) or "format" in str(info.value)


def test_checksum_covers_the_manifest(dataset_path, tmp_path, capsys):
    def to_colour(meta: dict) -> None:  # consistent with itself: only the checksum can tell
        meta["config"]["task"] = "colour"
        meta["name"] = DatasetConfig.from_json(meta["config"]).name

    edited = _edited(dataset_path, tmp_path, to_colour)
    err = _fails(["train", "--dataset", str(edited), "--model", "colour", "--out", str(tmp_path / "m")], capsys)
    assert f"{edited}: the data or meta.json do not match the checksum" in err
    assert not (tmp_path / "m").exists()


# ---------------------------------------------------------------------- plot, evaluate, model files
@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "is not valid JSON"),
        ("[1, 2]", "it holds a JSON list, not an object"),
        ('{"closed_loop": {"omniscient": {"final": 1}}}', "controller 'omniscient' has neither"),
        ('{"closed_loop": {"a": {"honest": {"p50": [1]}, "original": {}}}}', "lacks 'honest' percentiles"),
        ('{"closed_loop": {"a": {"wrong_mean": [1], "wrong_std": [1]}}, "scaling": {"n": [5]}}', "'scaling' lacks"),
    ],
)
def test_plot_of_a_foreign_results_file_names_the_file(tmp_path, capsys, content, message):
    path = tmp_path / "results.json"
    path.write_text(content)
    err = _fails(["plot", str(path)], capsys)
    assert str(path) in err and message in err
    assert _files(tmp_path) == ["results.json"]


def test_evaluate_checks_its_values_before_making_its_folder(model_path, tmp_path, capsys):
    out = tmp_path / "evaluation"
    err = _fails(["evaluate", "--model", str(model_path), "--runs", "0", "--out", str(out)], capsys)
    assert "runs must be an int >= 1, got 0" in err
    assert not out.exists()


def test_weights_of_another_network_are_one_line(model_path, tmp_path, capsys):
    payload = torch.load(model_path, weights_only=True)
    payload["input"] = "prox_values"  # 7 inputs, but the weights have 14
    bad = tmp_path / "bad.pt"
    torch.save(payload, bad)
    err = _fails(["export", "--model", str(bad)], capsys)
    assert f"{bad} does not match the distributed network reading prox_values" in err
    assert "net.0.weight is (10, 14) in the file, the network needs (10, 7)" in err
    assert not (tmp_path / "bad.onnx").exists()


def test_atomic_write_removes_its_temporary_file_when_the_disk_refuses(small_disk):
    from imitation.files import write_atomic

    disk, fill, _ = small_disk
    fill(0)
    with pytest.raises(OSError) as info:
        write_atomic(disk / "big", b"x" * 100_000)
    assert info.value.errno == errno.ENOSPC
    assert not (disk / "big").exists() and not (disk / "big.tmp").exists()


def test_full_disk_while_evaluating_leaves_no_results_file_without_its_plots(small_disk, model_path, capsys):
    disk, fill, _ = small_disk
    out = disk / "evaluation"
    fill(20_000)  # room for results.json (a few kB), not for the plots (tens of kB each)
    err = _fails(["evaluate", "--model", str(model_path), "--runs", "2", "--max-steps", "3", "--out", str(out)], capsys)
    assert f"cannot write to {out}: No space left on device" in err
    assert not (out / "results.json").exists()  # results.json is the last file written: it vouches for its plots
    assert not list(out.glob("*.tmp"))
