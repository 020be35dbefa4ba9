"""The wait before the first simulator step: fresh processes, with numba's cache cold and warm.

    python benchmarks/first_step.py [--repeats 3] [--scenes world arena vec_env] [--venv] [--read-only]
        [--workers 2] [--baseline-src DIR]

Every run is a new Python process that imports the package and takes the first step of one scene:

* "world": a `World` of 10 robots in a row, communication on, stepped once;
* "arena": Enki's arena scene of benchmarks/arena_speed.py with 10 robots (walls, 4 boxes and 4
  discs, communication on), stepped once;
* "vec_env": `make_vec_env("distribute", 4, n_robots=5)`, reset and one random step (this part
  also imports torchrl and tensordict).

It reports the wall and CPU seconds of the import and of the first step (building the scene
included), how many of the package's kernels it compiled (the rest came from numba's cache) and
whether it printed the notice that it was compiling.

Cases, each scene run `--repeats` times (the medians are printed):

* "cold": a fresh, empty `NUMBA_CACHE_DIR` for every run: what the first run after an install
  pays (the kernels are compiled);
* "warm": a process after one cold run that filled that folder: what every later command pays;
* "workers": a warm "world" process that then steps a world in each of `--workers` spawned pool
  workers (multiprocessing's "spawn", as Ray and the dataset pool start theirs), each reporting
  what it compiled;
* "read-only" (`--read-only`): the package copied into a folder made read-only, no
  `NUMBA_CACHE_DIR`, and a fresh `XDG_CACHE_HOME`: numba cannot write beside the sources and
  falls back to the user's cache folder; a cold run then a warm one ("world");
* `--venv`: the cold and warm cases ("world") run with the Python of a fresh virtual environment
  made with `--system-site-packages` (the package from this tree on `PYTHONPATH`).

`--baseline-src DIR` (another source tree, for example `git archive <commit> | tar -x -C DIR`)
runs the cold and warm cases of every scene for it too, run by run alternating with this tree's,
so that the two are compared at the same load. Only one process compiles at a time.

Results go to benchmarks/results/first_step.json, with the machine's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

from results_file import RESULTS_DIR, write_results

ROOT = Path(__file__).resolve().parent.parent

#: The first step of each scene (see above), run after the import; `np` and `thymio_swarm_env` are there.
SCENES = {
    "world": """
from thymio_swarm_env.sim import World
world = World(seed=0)
world.add_robots([[12.0 * i, 0.0] for i in range(10)])
world.comm_enabled[:] = True
world.motor_targets[:] = 5.0
world.step(0.1)
""",
    "arena": """
from thymio_swarm_env.sim import Circle, Rectangle, World
side, n = 140.0, 10
obstacles = [Rectangle(10.0 + k * (side - 20) / 3, 8.0, 10.0, 10.0) for k in range(4)]
obstacles += [Circle(10.0 + k * (side - 20) / 3, side - 8.0, 4.0) for k in range(4)]
world = World(side, side, seed=0, obstacles=obstacles)
i = np.arange(n)
world.add_robots(np.column_stack([30.0 + 20.0 * (i % 4), 30.0 + 20.0 * (i // 4)]), 0.0)
world.comm_enabled[:] = True
world.motor_targets[:] = np.column_stack([5.0 - 10.0 * (i % 2), -5.0 + 10.0 * (i % 2)])
world.step(0.1)
""",
    "vec_env": """
env = thymio_swarm_env.make_vec_env("distribute", 4, seed=0, n_robots=5)
env.rand_step(env.reset())
""",
}

#: What each run does, in a fresh interpreter; prints one JSON line.
CHILD = r"""
import json, os, resource, sys, time
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
load = os.getloadavg()[0]
w0, c0 = time.perf_counter(), cpu()
import numpy as np
import thymio_swarm_env
from thymio_swarm_env.sim import kernels
w1, c1 = time.perf_counter(), cpu()
exec(os.environ["FIRST_STEP_SCENE"])
w2, c2 = time.perf_counter(), cpu()
out = {
    "import_s": w1 - w0, "step_s": w2 - w1, "total_s": w2 - w0,
    "import_cpu_s": c1 - c0, "step_cpu_s": c2 - c1, "total_cpu_s": c2 - c0,
    "compiled": kernels.compiling_notice.compiled, "load_1min": load, "module": thymio_swarm_env.__file__,
}
workers = int(os.environ.get("FIRST_STEP_WORKERS", "0"))
if workers:
    import multiprocessing as mp
    import first_step_worker
    with mp.get_context("spawn").Pool(workers) as pool:
        w4 = time.perf_counter()
        out["workers_compiled"] = pool.map(first_step_worker.step_once, range(workers))
        out["workers_s"] = time.perf_counter() - w4
print("FIRST_STEP " + json.dumps(out))
"""

#: A pool worker's task (a module, so that spawned workers can import it).
WORKER = '''
def step_once(seed):
    """Step a world once in this worker; how many of the package's kernels it compiled."""
    from thymio_swarm_env.sim import kernels
    from thymio_swarm_env.sim.world import World
    world = World(seed=seed)
    world.add_robots([[12.0 * i, 0.0] for i in range(10)])
    world.comm_enabled[:] = True
    world.step(0.1)
    return kernels.compiling_notice.compiled
'''


def run_child(
    python: str, source: Path, env_extra: dict[str, str], scene: str = "world", drop: tuple[str, ...] = (), workers: int = 0
) -> dict:
    """One fresh process taking the first step of `scene`: its figures, and whether it printed the
    compiling notice."""
    helper = Path(tempfile.mkdtemp(prefix="first_step_helper_"))
    (helper / "first_step_worker.py").write_text(WORKER)
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env |= env_extra | {"PYTHONPATH": f"{source}{os.pathsep}{helper}", "FIRST_STEP_WORKERS": str(workers)}
    env["FIRST_STEP_SCENE"] = SCENES[scene]
    # Run in the helper folder: `python -c` puts the working directory first on the path, where
    # another checkout of the package would shadow `source`.
    proc = subprocess.run(
        [python, "-c", CHILD], check=False, env=env, capture_output=True, text=True, timeout=900, cwd=helper
    )
    shutil.rmtree(helper, ignore_errors=True)
    line = next((x for x in proc.stdout.splitlines() if x.startswith("FIRST_STEP ")), None)
    if proc.returncode or line is None:
        raise SystemExit(f"child failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    result = json.loads(line.removeprefix("FIRST_STEP "))
    if not Path(result["module"]).resolve().is_relative_to(Path(source).resolve()):
        raise SystemExit(f"child imported {result['module']}, not the package of {source}")
    result["notice"] = [x for x in proc.stderr.splitlines() if "compiling the simulator's kernels" in x]
    return result


def summary(runs: list[dict]) -> dict:
    """Medians of the numeric figures of the runs."""
    keys = [k for k, v in runs[0].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {k: statistics.median(r[k] for r in runs) for k in keys}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (the median is kept)")
    parser.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES), help="scenes to time")
    parser.add_argument("--venv", action="store_true", help="also run the cold and warm cases in a fresh venv")
    parser.add_argument("--read-only", action="store_true", help="also run from a read-only copy of the package")
    parser.add_argument("--workers", type=int, default=2, help="pool workers of the 'workers' case (0: skip it)")
    parser.add_argument("--baseline-src", type=Path, help="also time this source tree's cold and warm cases")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "first_step.json")
    args = parser.parse_args()
    if args.repeats < 1 or args.workers < 0:
        parser.error("--repeats must be >= 1 and --workers >= 0")
    if args.baseline_src is not None and not (args.baseline_src / "thymio_swarm_env" / "sim").is_dir():
        parser.error(f"--baseline-src: no thymio_swarm_env/sim in {args.baseline_src}")
    load_before = os.getloadavg()
    scratch = Path(tempfile.mkdtemp(prefix="first_step_"))
    pythons = {"": sys.executable}
    if args.venv:
        venv.create(scratch / "venv", system_site_packages=True, with_pip=False)
        pythons["venv "] = str(scratch / "venv" / "bin" / "python")
    trees = {"": ROOT} | ({"baseline ": args.baseline_src.resolve()} if args.baseline_src else {})
    cases: dict[str, list[dict]] = {}
    try:
        for repeat in range(args.repeats):
            for scene in args.scenes:
                for tree, source in trees.items():
                    cache = {"NUMBA_CACHE_DIR": str(scratch / f"cache-{tree.strip() or 'ours'}-{scene}-{repeat}")}
                    cold = run_child(sys.executable, source, cache, scene)
                    warm = run_child(sys.executable, source, cache, scene)
                    cases.setdefault(f"{tree}{scene} cold", []).append(cold)
                    cases.setdefault(f"{tree}{scene} warm", []).append(warm)
                    print(
                        f"run {repeat + 1}, {tree}{scene}: cold {cold['step_cpu_s']:.1f} CPU-s ({cold['step_s']:.1f} s), "
                        f"warm {warm['step_cpu_s']:.2f} CPU-s, load {cold['load_1min']:.1f}",
                        flush=True,
                    )
                    if args.workers and not tree and scene == "world":
                        workers = run_child(sys.executable, source, cache, scene, workers=args.workers)
                        cases.setdefault("workers", []).append(workers)
            for label, python in pythons.items():
                if label:
                    cache = {"NUMBA_CACHE_DIR": str(scratch / f"cache-venv-{repeat}")}
                    cases.setdefault(f"{label}world cold", []).append(run_child(python, ROOT, cache))
                    cases.setdefault(f"{label}world warm", []).append(run_child(python, ROOT, cache))
        if args.read_only:
            copy = scratch / "read-only"
            shutil.copytree(ROOT / "thymio_swarm_env", copy / "thymio_swarm_env", ignore=shutil.ignore_patterns("__pycache__"))
            for path in sorted(copy.rglob("*"), reverse=True):
                path.chmod(0o555 if path.is_dir() else 0o444)
            copy.chmod(0o555)
            home = scratch / "xdg-cache"
            extra = {"XDG_CACHE_HOME": str(home), "PYTHONDONTWRITEBYTECODE": "1"}
            for name in ("read-only world cold", "read-only world warm"):
                cases[name] = [run_child(sys.executable, copy, extra, drop=("NUMBA_CACHE_DIR",))]
            cases["read-only world cold"][0]["cache_files_in_user_cache"] = sum(1 for _ in home.rglob("*.nbi"))
            cases["read-only world cold"][0]["cache_files_beside_sources"] = sum(1 for _ in copy.rglob("*.nbi"))
    finally:
        for path in scratch.rglob("*"):
            if path.is_dir():
                path.chmod(0o755)
        shutil.rmtree(scratch, ignore_errors=True)
    load_after = os.getloadavg()

    print(
        f"\n{'case':<24} {'runs':>4} {'import':>8} {'step':>8} {'step CPU':>9} {'total':>8} {'CPU':>7} "
        f"{'compiled':>9} {'load':>5} notice"
    )
    for name, runs in cases.items():
        m = summary(runs)
        notice = sum(1 for r in runs if r["notice"])
        print(
            f"{name:<24} {len(runs):>4} {m['import_s']:>7.2f}s {m['step_s']:>7.2f}s {m['step_cpu_s']:>8.2f}s "
            f"{m['total_s']:>7.2f}s {m['total_cpu_s']:>6.1f}s {m['compiled']:>9.0f} {m['load_1min']:>5.1f} {notice}/{len(runs)}"
        )
        if "workers_compiled" in runs[0]:
            print(f"{'':<24} kernels compiled by each pool worker: {[r['workers_compiled'] for r in runs]}")
    print(f"load average (1, 5, 15 min) before {load_before}, after {load_after}")
    report = {
        "benchmark": "first_step",
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "load_average": {"before": load_before, "after": load_after},
        "medians": {name: summary(runs) for name, runs in cases.items()},
        "runs": cases,
    }
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
