"""RL training speed: frames (row-steps) per second of examples/rl_mappo_distribute.py, collection and
PPO updates together, on the per-row torchrl wrapper and on `make_vec_env`.

Two ways, each in its own process, interleaved `--repeats` times:

* "pettingzoo" (the baseline): the example with ``--backend pettingzoo --num-envs 1``, one row
  through the per-row wrapper (`make_torchrl_env`), 2,000 frames per iteration, minibatches of 400,
  4 epochs: the way the example trained before `make_vec_env` existed.
* "vec": the example with its defaults (`make_vec_env`, 64 rows, 2,560 frames per iteration).

The example reports its own training time (wall and CPU, validation left out); the first iteration
(start-up) is left out of every way's figure.

    python benchmarks/rl_speed.py --repeats 3 --iterations 6

Prints a table (medians, and ratios to the baseline) and writes ``benchmarks/results/rl_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results_file import RESULTS_DIR, write_results

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "rl_mappo_distribute.py"


def run_example(iterations: int, *options: str) -> dict:
    """frames/s (wall and CPU) of the example with `options`, from the JSON it writes."""
    with tempfile.TemporaryDirectory() as out:
        _run([sys.executable, str(EXAMPLE), "--iterations", str(iterations), "--eval-every", "1000000",
              "--val-rows", "2", "--eval-rows", "2", "--out", out, *options])  # fmt: skip
        summary = json.loads((Path(out) / "rl_mappo_distribute.json").read_text())
    first, last = summary["curve"][0], summary["curve"][-1]  # the first iteration (start-up) left out
    frames = last["frames"] - first["frames"]
    return {
        "frames_per_s": frames / (last["seconds"] - first["seconds"]),
        "cpu_frames_per_s": frames / (last["cpu_seconds"] - first["cpu_seconds"]),
    }


def _run(command: list[str]) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    result = subprocess.run(command, check=False, cwd=ROOT, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{result.stderr[-3000:]}")
    return result.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=6, help="training iterations per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "rl_speed.json")
    args = parser.parse_args()

    ways = {
        "pettingzoo": lambda: run_example(
            args.iterations, "--backend", "pettingzoo", "--num-envs", "1", "--frames-per-batch", "2000", "--minibatch-size", "400"
        ),
        "vec": lambda: run_example(args.iterations),
    }
    runs: dict[str, list[dict]] = {name: [] for name in ways}
    loads = [os.getloadavg()[0]]
    start = time.perf_counter()
    for _ in range(args.repeats):
        for name, way in ways.items():
            runs[name].append(way())
            loads.append(os.getloadavg()[0])
    rows = []
    for name, results in runs.items():
        rows.append({
            "way": name,
            "frames_per_s": statistics.median(r["frames_per_s"] for r in results),
            "cpu_frames_per_s": statistics.median(r["cpu_frames_per_s"] for r in results),
            "runs": results,
        })  # fmt: skip
    base = rows[0]
    print(f"{'way':11} {'frames/s':>9} {'x':>6} {'CPU frames/s':>13} {'x':>6}")
    for r in rows:
        print(f"{r['way']:11} {r['frames_per_s']:9.0f} {r['frames_per_s'] / base['frames_per_s']:5.1f}x "
              f"{r['cpu_frames_per_s']:13.0f} {r['cpu_frames_per_s'] / base['cpu_frames_per_s']:5.1f}x")  # fmt: skip
    print(f"load average (1 min) during the runs: {min(loads):.1f} ... {max(loads):.1f}; {time.perf_counter() - start:.0f} s")
    meta = {"iterations": args.iterations, "repeats": args.repeats, "statistic": "median", "baseline": base["way"],
            "load_average_1min": loads, "cpus": os.cpu_count()}  # fmt: skip
    print(f"wrote {write_results({'meta': meta, 'results': rows}, args.out)}")


if __name__ == "__main__":
    main()
