"""The sdist and the wheel build with complete metadata, and the wheel installs and runs in a fresh venv.

The venv sees the machine's site-packages (so torch and the other dependencies are not downloaded
again) but gets the package itself only from the wheel: the test runs outside the repository, with
no PYTHONPATH, and checks that the code it imports is the wheel's.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tarfile
import tomllib
import venv
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _python_block(page: Path) -> str:
    """The first fenced python block of a docs page: the env example users copy."""
    return re.search(r"```python\n(.*?)```", page.read_text(), re.DOTALL).group(1)


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    # --no-isolation: build with the installed setuptools instead of fetching one.
    subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(ROOT)],
                   check=True, capture_output=True, text=True, cwd=out)  # fmt: skip
    return out


def test_wheel_metadata_is_complete(dist: Path) -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    (wheel,) = dist.glob("thymio_swarm-*.whl")
    with zipfile.ZipFile(wheel) as z:
        meta = Parser().parsestr(z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))).decode())
        names = z.namelist()
    assert meta["Name"] == "thymio-swarm" and meta["Version"] == project.get("version", meta["Version"])
    assert meta["Summary"] and meta["License-Expression"] == "MIT" and meta["Requires-Python"] == ">=3.11"
    assert meta.get_all("Project-URL") and len(meta.get_all("Classifier")) >= 5
    assert set(meta.get_all("Provides-Extra")) == set(project["optional-dependencies"]) >= {"dev", "ray", "docs"}
    assert any(r.startswith("torch") and "<=2.13.0" in r for r in meta.get_all("Requires-Dist"))
    assert meta.get_payload().startswith("# thymio-swarm")  # the README as the long description
    assert any(n.endswith("licenses/LICENSE") for n in names)
    assert any(n.endswith("entry_points.txt") for n in names)
    for package in ("thymio_swarm_env/sim/world.py", "thymio_swarm_env/tasks/distribute.py", "imitation/cli.py"):
        assert package in names, package
    (sdist,) = dist.glob("thymio_swarm-*.tar.gz")
    with tarfile.open(sdist) as t:
        members = {m.split("/", 1)[1] for m in t.getnames() if "/" in m}
    assert {"pyproject.toml", "README.md", "LICENSE", "thymio_swarm_env/__init__.py"} <= members


def test_wheel_installs_and_runs_in_a_fresh_venv(dist: Path, tmp_path: Path) -> None:
    (wheel,) = dist.glob("thymio_swarm-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python, bindir = env_dir / "bin" / "python", env_dir / "bin"
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    clean["PATH"] = f"{bindir}{os.pathsep}{clean.get('PATH', '')}"
    # The machine's pip, run by the venv's python, installs into the venv; --no-deps: the
    # dependencies come from the machine's site-packages, so nothing is downloaded.
    subprocess.run([python, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)],
                   check=True, capture_output=True, text=True, env=clean, cwd=tmp_path)  # fmt: skip
    example = _python_block(ROOT / "docs" / "index.md")
    check = (
        "\nimport thymio_swarm_env as p\n"
        "print('from', p.__file__)\n"
        "print('worst', max(info['distance_to_goal'] for info in infos.values()))\n"
    )
    # The two run side by side: each imports torch, and the example may compile the simulator's
    # kernels where this machine has not cached them yet.
    run = subprocess.Popen([python, "-c", example + check], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=clean, cwd=tmp_path)  # fmt: skip
    cli = subprocess.run([bindir / "thymio-swarm", "--help"], check=False, capture_output=True, text=True,
                         env=clean, cwd=tmp_path, timeout=300)  # fmt: skip
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    lines = dict(line.split(" ", 1) for line in out.splitlines())
    assert Path(lines["from"]).is_relative_to(env_dir), lines["from"]
    assert float(lines["worst"]) < 0.1  # the omniscient expert solves the row: every robot within 0.1 cm
    assert cli.returncode == 0, cli.stderr
    assert "reproduce" in cli.stdout and "collect" in cli.stdout
