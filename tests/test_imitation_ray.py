"""`reproduce --backend ray`: experiments as Ray tasks on a real Ray instance, started by the tests."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from imitation.cli import main
from imitation.experiments.grid import Preset
from imitation.experiments.run import reproduce
from imitation.training import QUICK

TINY = Preset("tiny", runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 7), scaling_runs=2)
#: Wall-clock times, which differ from run to run; every other figure must not.
TIMINGS = ("seconds", "collect_seconds")


def _figures(root: Path, name: str) -> dict:
    r = json.loads((root / "experiments" / name / "results.json").read_text())
    for key in TIMINGS:
        r.pop(key)
    r["train"].pop("seconds")
    return r


def _files(folder: Path) -> dict:
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    # "local": a fresh instance, never a cluster that another `ray start` on this machine left running.
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_figures(tmp_path_factory) -> dict:
    """d1 and its twin c1 on the local backend, the reference of the Ray runs."""
    root = tmp_path_factory.mktemp("local")
    reproduce(["d1", "c1"], TINY, root, progress=False, jobs=1)
    return {name: _figures(root, name) for name in ("d1", "c1")}


def test_twins_on_ray_give_the_local_figures_from_one_dataset(ray_instance, local_figures, tmp_path):
    from imitation.experiments.ray_backend import RayRunner

    reproduce(["d1", "c1"], TINY, tmp_path, progress=False, jobs=2, runner=RayRunner())
    for name in ("d1", "c1"):
        assert _figures(tmp_path, name) == local_figures[name]
    # The twins trained on one dataset, collected once, by one task.
    assert [p.name for p in (tmp_path / "datasets").iterdir()] == [local_figures["d1"]["dataset"]]
    assert sorted(p.name.split(".")[0] for p in (tmp_path / "ray" / "attempts").iterdir()) == ["c1", "d1"]
    # Run again (as after an interrupted driver): nothing is submitted, nothing is rewritten.
    before = _files(tmp_path / "experiments") | _files(tmp_path / "datasets")
    reproduce(["d1", "c1"], TINY, tmp_path, progress=False, jobs=2, runner=RayRunner())
    assert _files(tmp_path / "experiments") | _files(tmp_path / "datasets") == before
    assert len(list((tmp_path / "ray" / "attempts").iterdir())) == 2


def test_a_worker_killed_mid_experiment_is_retried_to_the_same_figures(ray_instance, local_figures, tmp_path):
    from imitation.experiments.ray_backend import RayRunner

    killed: list[int] = []

    def kill_once_training_started() -> None:
        # The experiment's task records its pid when it starts; it is killed once its training has begun.
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            attempts = list((tmp_path / "ray" / "attempts").glob("d1.*.json"))
            if attempts and (tmp_path / "experiments" / "d1" / "model" / "train_config.json").exists():
                pid = json.loads(attempts[0].read_text())["pid"]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_once_training_started, daemon=True)
    killer.start()
    reproduce(["d1"], TINY, tmp_path, progress=False, jobs=1, runner=RayRunner())
    killer.join()
    assert killed, "the experiment finished before its worker could be killed"
    pids = {json.loads(p.read_text())["pid"] for p in (tmp_path / "ray" / "attempts").glob("d1.*.json")}
    assert killed[0] in pids and len(pids) == 2  # the killed attempt and its retry, in another process
    assert _figures(tmp_path, "d1") == local_figures["d1"]


def test_backend_ray_without_ray_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # fault injection: `import ray` fails
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "v1", "--quick", "--root", str(tmp_path / "r"), "--backend", "ray"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1
    assert 'pip install "thymio-swarm[ray]"' in err and not (tmp_path / "r").exists()


def test_address_needs_the_ray_backend(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "v1", "--quick", "--root", str(tmp_path / "r"), "--address", "localhost:6379"])
    assert (
        exit_info.value.code == 2
        and "--address and --cpus-per-task need --backend ray" in capsys.readouterr().err
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: The command line, in its own process, with the tiny preset added to the grid's presets.
DRIVER = (
    "import sys; from imitation.experiments.grid import PRESETS, Preset; from imitation.training import QUICK; "
    "from imitation.cli import main; "
    "PRESETS['tiny'] = Preset('tiny', runs=12, training=QUICK, eval_runs=4, scaling_ns=(5, 7), scaling_runs=2); "
    "sys.exit(main(sys.argv[1:]))"
)


def test_a_sweep_joins_a_cluster_at_its_address(local_figures, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    port = _free_port()
    # --block keeps `ray start` in the foreground: ending its process group stops this head and only it.
    head = subprocess.Popen(
        [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
         "--disable-usage-stats", "--block"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        root = tmp_path / "runs"
        argv = ["reproduce", "d1", "--preset", "tiny", "--seeds", "0", "1", "--root", str(root), "--backend", "ray",
                "--address", f"127.0.0.1:{port}"]  # fmt: skip
        deadline = time.monotonic() + 60
        while True:  # the head takes a few seconds to listen
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and head.poll() is None, "the Ray head did not start"
                time.sleep(0.5)
        run = subprocess.run(
            [sys.executable, "-c", DRIVER, *argv], capture_output=True, text=True, timeout=300, check=False
        )
        assert run.returncode == 0, run.stderr
        # Seed 0 of a sweep is the single-seed run; seed 1 is its own replicate, in the sweep's report.
        assert _figures(root / "seed-0", "d1") == local_figures["d1"]
        seed1 = _figures(root / "seed-1", "d1")
        assert seed1["seed"] == 1 and seed1["thesis_r2"] != local_figures["d1"]["thesis_r2"]
        assert json.loads((root / "report.json").read_text())["seeds"] == [0, 1]
        # With an address the driver joins that cluster or fails: it never starts an instance of its own.
        for s in (0, 1):
            assert len(list((root / f"seed-{s}" / "ray" / "attempts").glob("d1.*.json"))) == 1
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()


def test_no_cluster_at_the_address_is_one_line_and_exit_2(tmp_path, capsys):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    argv = ["reproduce", "v1", "--quick", "--root", str(tmp_path / "r"), "--backend", "ray",
            "--address", f"127.0.0.1:{_free_port()}"]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert (
        exit_info.value.code == 2 and "no Ray cluster answers at 127.0.0.1:" in err and err.count("\n") == 1
    )
