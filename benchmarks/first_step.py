"""The wait before the first simulator step: fresh processes, with numba's cache cold and warm.

    python benchmarks/first_step.py [--repeats 3] [--venv] [--read-only] [--workers 2]

Every run is a new Python process that imports the package, steps a `World` of 10 robots once
(communication on) and then makes a batched env (`make_vec_env("distribute", 4)`), resets it and
takes one random step. It reports the wall and CPU seconds of each part, how many of the package's
kernels it compiled (the rest came from numba's cache) and whether it printed the notice that it
was compiling.

Cases, each run `--repeats` times (the medians are printed):

* "cold": a fresh, empty `NUMBA_CACHE_DIR` for every run: what the first run after an install
  pays (the kernels are compiled);
* "warm": a process after one cold run that filled that folder: what every later command pays;
* "workers": a warm process that then steps a world in each of `--workers` spawned pool workers
  (multiprocessing's "spawn", as Ray and the dataset pool start theirs), each reporting what it
  compiled;
* "read-only" (`--read-only`): the package copied into a folder made read-only, no
  `NUMBA_CACHE_DIR`, and a fresh `XDG_CACHE_HOME`: numba cannot write beside the sources and
  falls back to the user's cache folder; a cold run then a warm one;
* `--venv`: the cold and warm cases run with the Python of a fresh virtual environment made with
  `--system-site-packages` (the package from this tree on `PYTHONPATH`).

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

#: What each run does, in a fresh interpreter; prints one JSON line.
CHILD = r"""
import json, os, resource, sys, time
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
w0, c0 = time.perf_counter(), cpu()
import thymio_swarm_env
from thymio_swarm_env.sim import kernels
from thymio_swarm_env.sim.world import World
w1, c1 = time.perf_counter(), cpu()
world = World(seed=0)
world.add_robots([[12.0 * i, 0.0] for i in range(10)])
world.comm_enabled[:] = True
world.motor_targets[:] = 5.0
world.step(0.1)
w2, c2 = time.perf_counter(), cpu()
compiled_world = kernels.compiling_notice.compiled
env = thymio_swarm_env.make_vec_env("distribute", 4, seed=0, n_robots=5)
env.rand_step(env.reset())
w3, c3 = time.perf_counter(), cpu()
out = {
    "import_s": w1 - w0, "world_step_s": w2 - w1, "vec_env_step_s": w3 - w2, "total_s": w3 - w0,
    "import_cpu_s": c1 - c0, "world_step_cpu_s": c2 - c1, "vec_env_step_cpu_s": c3 - c2, "total_cpu_s": c3 - c0,
    "compiled_to_world_step": compiled_world, "compiled": kernels.compiling_notice.compiled,
    "module": thymio_swarm_env.__file__,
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


def run_child(python: str, source: Path, env_extra: dict[str, str], drop: tuple[str, ...] = (), workers: int = 0) -> dict:
    """One fresh process: its figures, and whether it printed the compiling notice."""
    helper = Path(tempfile.mkdtemp(prefix="first_step_helper_"))
    (helper / "first_step_worker.py").write_text(WORKER)
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env |= env_extra | {"PYTHONPATH": f"{source}{os.pathsep}{helper}", "FIRST_STEP_WORKERS": str(workers)}
    proc = subprocess.run([python, "-c", CHILD], check=False, env=env, capture_output=True, text=True, timeout=900)
    shutil.rmtree(helper, ignore_errors=True)
    line = next((x for x in proc.stdout.splitlines() if x.startswith("FIRST_STEP ")), None)
    if proc.returncode or line is None:
        raise SystemExit(f"child failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    result = json.loads(line.removeprefix("FIRST_STEP "))
    result["notice"] = [x for x in proc.stderr.splitlines() if "compiling the simulator's kernels" in x]
    return result


def summary(runs: list[dict]) -> dict:
    """Medians of the numeric figures of the runs."""
    keys = [k for k, v in runs[0].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {k: statistics.median(r[k] for r in runs) for k in keys}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (the median is kept)")
    parser.add_argument("--venv", action="store_true", help="also run the cold and warm cases in a fresh venv")
    parser.add_argument("--read-only", action="store_true", help="also run from a read-only copy of the package")
    parser.add_argument("--workers", type=int, default=2, help="pool workers of the 'workers' case (0: skip it)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "first_step.json")
    args = parser.parse_args()
    if args.repeats < 1 or args.workers < 0:
        parser.error("--repeats must be >= 1 and --workers >= 0")
    load_before = os.getloadavg()
    scratch = Path(tempfile.mkdtemp(prefix="first_step_"))
    pythons = {"": sys.executable}
    if args.venv:
        venv.create(scratch / "venv", system_site_packages=True, with_pip=False)
        pythons["venv "] = str(scratch / "venv" / "bin" / "python")
    cases: dict[str, list[dict]] = {}
    try:
        for label, python in pythons.items():
            for repeat in range(args.repeats):
                cache = scratch / f"cache-{label.strip() or 'base'}-{repeat}"
                cold = run_child(python, ROOT, {"NUMBA_CACHE_DIR": str(cache)})
                warm = run_child(python, ROOT, {"NUMBA_CACHE_DIR": str(cache)})
                cases.setdefault(f"{label}cold", []).append(cold)
                cases.setdefault(f"{label}warm", []).append(warm)
                if args.workers and not label:
                    workers = run_child(python, ROOT, {"NUMBA_CACHE_DIR": str(cache)}, workers=args.workers)
                    cases.setdefault("workers", []).append(workers)
                print(f"{label}run {repeat + 1}: cold {cold['total_s']:.1f} s, warm {warm['total_s']:.1f} s", flush=True)
        if args.read_only:
            copy = scratch / "read-only"
            shutil.copytree(ROOT / "thymio_swarm_env", copy / "thymio_swarm_env", ignore=shutil.ignore_patterns("__pycache__"))
            for path in sorted(copy.rglob("*"), reverse=True):
                path.chmod(0o555 if path.is_dir() else 0o444)
            copy.chmod(0o555)
            home = scratch / "xdg-cache"
            extra = {"XDG_CACHE_HOME": str(home), "PYTHONDONTWRITEBYTECODE": "1"}
            for name in ("read-only cold", "read-only warm"):
                cases[name] = [run_child(sys.executable, copy, extra, drop=("NUMBA_CACHE_DIR",))]
            cases["read-only cold"][0]["cache_files_in_user_cache"] = sum(1 for _ in home.rglob("*.nbi"))
            cases["read-only cold"][0]["cache_files_beside_sources"] = sum(1 for _ in copy.rglob("*.nbi"))
    finally:
        for path in scratch.rglob("*"):
            if path.is_dir():
                path.chmod(0o755)
        shutil.rmtree(scratch, ignore_errors=True)
    load_after = os.getloadavg()

    print(f"\n{'case':<16} {'runs':>4} {'import':>8} {'World.step':>11} {'vec env':>9} {'total':>8} {'CPU':>7} {'compiled':>9} notice")
    for name, runs in cases.items():
        m = summary(runs)
        notice = sum(1 for r in runs if r["notice"])
        print(
            f"{name:<16} {len(runs):>4} {m['import_s']:>7.2f}s {m['world_step_s']:>10.2f}s {m['vec_env_step_s']:>8.2f}s "
            f"{m['total_s']:>7.2f}s {m['total_cpu_s']:>6.1f}s {m['compiled']:>9.0f} {notice}/{len(runs)}"
        )
        if "workers_compiled" in runs[0]:
            print(f"{'':<16} kernels compiled by each pool worker: {[r['workers_compiled'] for r in runs]}")
    print(f"load average (1, 5, 15 min) before {load_before}, after {load_after}")
    report = {
        "benchmark": "first_step",
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "config": vars(args) | {"out": str(args.out)},
        "load_average": {"before": load_before, "after": load_after},
        "medians": {name: summary(runs) for name, runs in cases.items()},
        "runs": cases,
    }
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
