"""The compiled kernels: their searches and sorts against plain references, one specialisation
each, and the cache that spares later processes the compilation."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from thymio_swarm_env.sim import contacts, geometry

ROOT = Path(__file__).resolve().parent.parent


def brute_force_pairs(positions: np.ndarray, radius: float) -> set[tuple[int, int]]:
    d = np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1))
    i, j = np.nonzero((d <= radius) & ~np.eye(len(positions), dtype=bool))
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize(
    "case",
    ["dense", "grid", "sweep", "crowded"],
)
def test_neighbour_pairs_are_every_pair_within_the_radius(case):
    rng = np.random.default_rng(5)
    if case == "dense":  # every pair tested
        positions = rng.uniform(0, 80, (40, 2))
    elif case == "grid":  # a grid of cells
        positions = rng.uniform(0, 300, (200, 2))
    elif case == "sweep":  # rows far apart: a sweep along y, with ties in y
        positions = np.c_[rng.uniform(0, 60, 120), np.repeat(np.arange(12) * 3000.0, 10)]
    else:  # far more pairs than the first guess of room (4 per robot): the second search
        positions = rng.uniform(0, 40, (300, 2))
    radius = 25.0
    owner, target = geometry.neighbour_pairs(positions, radius)
    found = list(zip(owner.tolist(), target.tolist()))
    assert len(found) == len(set(found))
    assert set(found) == brute_force_pairs(positions, radius)
    half = len(owner) // 2
    assert np.all(owner[:half] < target[:half])
    assert np.array_equal(owner[half:], target[:half]) and np.array_equal(target[half:], owner[:half])


def test_the_sweep_order_is_numpys_stable_argsort():
    rng = np.random.default_rng(2)
    for n in (0, 1, 2, 7, 64, 1000):
        keys = rng.integers(0, 6, n).astype(float)  # many ties
        keys[: n // 3] *= -0.0  # -0.0 and 0.0 tie too
        positions = np.c_[rng.uniform(size=n), keys]
        assert np.array_equal(geometry._stable_order(positions, 1), np.argsort(keys, kind="stable"))


def test_the_separation_order_is_by_pair():
    rng = np.random.default_rng(3)
    n, m = 50, 400
    a = rng.integers(0, n, m)
    b = rng.integers(0, n, m)
    order = contacts._by_pair(a, b, m, n)
    assert np.array_equal(order, np.lexsort((b, a)))


def run_python(code: str, **env: str) -> subprocess.CompletedProcess:
    environ = os.environ | {"PYTHONPATH": str(ROOT)} | env
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True, timeout=600, check=True)


#: `warm_up`, then worlds and envs of many kinds; prints the signatures each kernel was compiled
#: for after the warm-up and at the end, and how many kernels this process compiled.
SCENARIOS = r"""
import json, sys
import numpy as np, torch
import thymio_swarm_env
from numba.core.registry import CPUDispatcher
from thymio_swarm_env.sim import kernels
from thymio_swarm_env.sim.arena import Circle, Rectangle
from thymio_swarm_env.sim.world import World
kernels.warm_up()
def compiled_signatures():
    found = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("thymio_swarm_env.sim."):
            for attr, value in vars(module).items():
                if isinstance(value, CPUDispatcher) and value.__module__ == name:
                    found[f"{name}.{attr}"] = [str(s) for s in value.signatures]
    return found
after_warm_up = compiled_signatures()
rng = np.random.default_rng(0)
worlds = [World(seed=1), World(seed=2, comm_angular_weights=True, sensor_noise=False, motor_noise=False),
          World(120, 80, seed=3, obstacles=[Rectangle(60, 40, 10, 20), Circle(25, 20, 5)]), World(60, seed=4)]
for w, pos in zip(worlds, [rng.uniform(0, 60, (30, 2)), rng.uniform(0, 40, (3, 2)), [[10, 10], [100, 70], [15, 12]],
                           [[0, 0], [0, 0.5]]]):
    w.add_robots(pos, rng.uniform(-3, 3, len(pos)), fixed=[True] + [False] * (len(pos) - 1))
    w.comm_enabled[:] = True
    for s in range(6):
        w.motor_targets = rng.uniform(-20, 20, (w.n_robots, 2)) if s % 3 else np.zeros((w.n_robots, 2))
        w.step(0.1)
    w.set_poses([0], [[5.0, 5.0]])
    w.step(0.1)
big = World(seed=5)
big.add_robots(rng.uniform(0, 400, (300, 2)))
big.step(0.1)
for task in ("distribute", "colour"):
    env = thymio_swarm_env.make_vec_env(task, 3, seed=0)
    td = env.reset()
    for _ in range(3):
        td = env.rand_step(td)["next"]
signatures = compiled_signatures()
print(json.dumps({"signatures": signatures, "after_warm_up": after_warm_up, "compiled": kernels.compiling_notice.compiled}))
"""


def test_each_kernel_is_compiled_once_the_warm_up_readies_them_all_and_a_later_process_loads_them():
    first = json.loads(run_python(SCENARIOS).stdout.splitlines()[-1])
    # One specialisation per kernel: what the arguments' types are never depends on the scene
    # (an array of one element is contiguous to numba, a longer slice is not), so no later
    # process compiles a kernel again because its first step looked different.
    many = {name: sigs for name, sigs in first["signatures"].items() if len(sigs) > 1}
    assert not many
    # The kernels called from Python (those called only from other kernels live in their code).
    assert len([s for s in first["signatures"].values() if s]) >= 12
    # The warm-up readied every kernel that all these worlds and envs step with: workers forked
    # after it compile and load nothing.
    assert first["after_warm_up"] == first["signatures"]
    later = run_python(SCENARIOS)
    assert json.loads(later.stdout.splitlines()[-1])["compiled"] == 0
    assert "compiling the simulator's kernels" not in later.stderr


def test_a_compilation_says_so_once_and_the_next_process_loads_the_cache(tmp_path):
    code = (
        "import numpy as np\n"
        "from thymio_swarm_env.sim import kernels, proximity\n"
        "proximity.proximity_response(np.full((1, 7, 5), 30.0))\n"
        "proximity.noisy_readings(np.zeros((1, 7)), np.empty(0))\n"
        "print(kernels.compiling_notice.compiled, kernels.cache_dir())\n"
    )
    first = run_python(code, NUMBA_CACHE_DIR=str(tmp_path))
    compiled, where = first.stdout.split()
    assert int(compiled) == 2
    notices = [line for line in first.stderr.splitlines() if "compiling the simulator's kernels" in line]
    assert len(notices) == 1 and where in notices[0]
    assert Path(where).parent == tmp_path / "thymio_swarm_env"
    assert any(Path(where).glob("proximity.proximity_response-*.nbi"))
    later = run_python(code, NUMBA_CACHE_DIR=str(tmp_path))
    assert later.stdout.split()[0] == "0" and "compiling" not in later.stderr
