"""A killed `reproduce` leaves no process behind, whatever the moment of the kill (imitation.experiments.run).

Real processes and real signals: `thymio-swarm reproduce d3 c3 --quick --jobs 2` runs in a session of
its own, its parent gets SIGKILL or SIGTERM while a pool worker is still starting (spawn re-imports
torch for seconds), while the datasets are collected, or while the networks train, and 10 s later no
process of that session may be left.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the processes")

REPO = Path(__file__).resolve().parents[1]


def _stat(pid: str) -> list[str] | None:
    """state, ppid, pgrp, session, ... of a process, or None if it is gone."""
    try:
        return (Path("/proc") / pid / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _session(sid: int) -> list[int]:
    """The live processes (not zombies) of session `sid`: a worker orphaned to init keeps it."""
    found = []
    for entry in Path("/proc").iterdir():
        stat = _stat(entry.name) if entry.name.isdigit() else None
        if stat is not None and int(stat[3]) == sid and stat[0] != "Z":
            found.append(int(entry.name))
    return found


def _described(pids: list[int]) -> list[str]:
    """Each process as pid, state and the start of its command line."""
    out = []
    for pid in pids:
        try:
            cmdline = (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            cmdline = "?"
        out.append(f"{pid} ({(_stat(str(pid)) or ['gone'])[0]}) {cmdline[:90]}")
    return out


def _spawned_workers(parent: int) -> list[int]:
    """The pool workers that `parent` has spawned so far (running or still importing)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(entry.name)) is not None and int(stat[1]) == parent:
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmdline:
                found.append(int(entry.name))
    return found


def _kill_at(root: Path, moment: Callable[[int], bool], sig: signal.Signals) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    argv = [sys.executable, "-m", "imitation.cli", "reproduce", "d3", "c3", "--quick", "--jobs", "2", "--root", str(root)]
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                             start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while not moment(child.pid) and time.monotonic() < deadline and child.poll() is None:
            time.sleep(0.02)
        assert child.poll() is None and moment(child.pid), "reproduce ended, or never got to the moment of the kill"
        os.kill(child.pid, sig)
        assert child.wait(10) == -sig
        deadline = time.monotonic() + 10
        # Processes of the session are only started by processes of the session: once none is left,
        # none can appear.
        while (left := _session(child.pid)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"processes {_described(left)} of a reproduce killed with {sig.name} are still running 10 s later"
    finally:
        for pid in _session(child.pid):
            os.kill(pid, signal.SIGKILL)
        child.wait(10)


def _starting(parent: int) -> bool:
    return len(_spawned_workers(parent)) == 2


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_reproduce_killed_while_its_workers_start_leaves_no_process(tmp_path, sig):
    _kill_at(tmp_path / "runs", _starting, sig)
    # Nothing went on writing after the parent died.
    assert not list((tmp_path / "runs").glob("experiments/*/results.json"))


def test_reproduce_killed_while_collecting_leaves_no_process(tmp_path):
    root = tmp_path / "runs"
    _kill_at(root, lambda _: any(root.glob("datasets/*.partial/chunk_*")), signal.SIGKILL)


def test_reproduce_terminated_while_training_leaves_no_process(tmp_path):
    root = tmp_path / "runs"
    _kill_at(root, lambda _: any(root.glob("experiments/*/model/train_config.json")), signal.SIGTERM)
