"""The quick grid on a local Ray instance against the local process pool, on the same machine.

Runs `thymio-swarm reproduce all --quick --jobs J` twice in fresh folders, back to back in the
same time window: with the local backend, then with `--backend ray` (a local Ray instance of J
CPUs), or the other way round with `--ray-first`. Prints the wall time of each, the load average before and after (on a shared machine the
figures are only comparable within one run), and whether every experiment's figures are the same
on both backends (everything in results.json but the wall times). Writes
benchmarks/results/ray_quick_grid.json (ray_quick_grid_ray_first.json).

    python benchmarks/ray_quick_grid.py                 # the whole quick grid twice: about 2 x 5 min on 2 cores
    python benchmarks/ray_quick_grid.py --experiments d1 c1 v1 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results_file import write_results

from thymio_swarm_env import __version__

TIMINGS = ("seconds", "collect_seconds")


def figures(root: Path) -> dict[str, dict]:
    """Every experiment's results.json under `root`, without its wall times."""
    out = {}
    for path in sorted((root / "experiments").glob("*/results.json")):
        r = json.loads(path.read_text())
        for key in TIMINGS:
            r.pop(key, None)
        r["train"].pop("seconds", None)
        out[r["experiment"]] = r
    return out


def timed(argv: list[str]) -> dict:
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "imitation", *argv], check=True, stdout=subprocess.DEVNULL)
    return {"seconds": time.perf_counter() - t0, "load_before": load, "load_after": os.getloadavg()[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiments", nargs="+", default=["all"], help="experiment names (default all)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="experiments at once (default: cores)")
    parser.add_argument("--ray-first", action="store_true", help="run the Ray backend first (default: local first)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for backend in ("ray", "local") if args.ray_first else ("local", "ray"):
            root = Path(tmp) / backend
            argv = ["reproduce", *args.experiments, "--quick", "--root", str(root), "--jobs", str(args.jobs)]
            runs[backend] = timed([*argv, "--backend", backend])
            print(
                f"{backend:5s}: {runs[backend]['seconds']:7.1f} s   load average "
                f"{runs[backend]['load_before']:.1f} -> {runs[backend]['load_after']:.1f}"
            )
        same = figures(Path(tmp) / "local") == figures(Path(tmp) / "ray")
        n = len(figures(Path(tmp) / "ray"))
    ratio = runs["ray"]["seconds"] / runs["local"]["seconds"]
    print(f"ray / local wall time: {ratio:.2f}; figures of the {n} experiments identical: {same}")
    record = {"experiments": args.experiments, "ray_first": args.ray_first, "jobs": args.jobs, "cores": os.cpu_count(),
              "runs": runs, "ray_over_local": ratio, "identical_figures": same, "n_experiments": n,
              "machine": platform.node(), "package_version": __version__}  # fmt: skip
    write_results(record, name="ray_quick_grid_ray_first" if args.ray_first else "ray_quick_grid")


if __name__ == "__main__":
    main()
