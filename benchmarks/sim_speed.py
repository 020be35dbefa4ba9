"""Simulator speed: `world.step(0.1)` per CPU second for a row of N robots, and where a step's time goes.

    python benchmarks/sim_speed.py [--repeats 7] [--seconds 0.5] [--sizes 5 10 50 200]
        [--baseline-src DIR] [--profile]

The row is Enki's benchmark row: N robots on the x-axis, centre spacing 20 cm, facing +x, sensor
and motor noise on, communication off and on. Two cases:

* "moving": every robot drives forward at 5 cm/s, so every step senses a new configuration. This
  is the work Enki does at every step, and the figure to compare with Enki's.
* "static": motors at 0. The world notices that nothing moved and only redraws the noise
  (task "colour" runs like this).

Each figure is the median over `--repeats` timed runs of at least `--seconds` of CPU time
(`time.process_time`) each, after a warm-up. Enki's figures (measured on this kind of machine for
the same row) are printed beside the moving ones.

`--baseline-src DIR` also times the simulator of another source tree (for example
`git archive <commit> | tar -x -C DIR`), alternating its runs with ours in the same process, and
prints the ratio. `--profile` splits one moving step (communication on) into its parts (sensing,
communication, noise, contacts, pymunk, the rest) for each size, for ours and the baseline.
Results go to benchmarks/results/sim_speed.json, with the load average of the machine.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import pymunk
import pymunk.batch
from results_file import RESULTS_DIR, write_results

import thymio_swarm_env
from thymio_swarm_env import sim

#: Enki, steps per second (comm off, comm on), from the issue that set the targets.
ENKI_STEPS_PER_S = {5: (44_000, 14_000), 10: (18_000, 5_000), 50: (3_800, 390), 200: (575, 28)}
#: Wheel speed of the robots in the "moving" case (cm/s).
MOVING_SPEED_CM_S = 5.0


def load_sim(src: Path) -> ModuleType:
    """The `thymio_swarm_env.sim` package of another source tree, imported under another name."""
    package = Path(src) / "thymio_swarm_env" / "sim"
    name = "baseline_sim"
    spec = importlib.util.spec_from_file_location(
        name, package / "__init__.py", submodule_search_locations=[str(package)]
    )
    if spec is None or spec.loader is None:
        raise SystemExit(f"--baseline-src: no simulator package in {package}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def make_row(n: int, comm: bool, moving: bool, seed: int = 0, simulator: ModuleType = sim):
    world = simulator.World(seed=seed, sensor_noise=True, motor_noise=True)
    world.add_robots(np.column_stack([np.arange(n) * 20.0, np.zeros(n)]))
    world.comm_enabled[:] = comm
    world.comm_tx[:] = np.arange(n) % 2048
    world.motor_targets[:] = MOVING_SPEED_CM_S if moving else 0.0
    return world


def steps_per_second(world, seconds: float) -> float:
    steps, start = 0, time.process_time()
    while (elapsed := time.process_time() - start) < seconds:
        for _ in range(10):
            world.step(0.1)
        steps += 10
    return steps / elapsed


def time_rows(sizes: list[int], repeats: int, seconds: float, baseline: ModuleType | None) -> list[dict]:
    rows = []
    for n in sizes:
        for comm in (False, True):
            for moving in (True, False):
                worlds = {"ours": make_row(n, comm, moving)}
                if baseline is not None:
                    worlds["baseline"] = make_row(n, comm, moving, simulator=baseline)
                runs: dict[str, list[float]] = {k: [] for k in worlds}
                for world in worlds.values():
                    steps_per_second(world, 0.1)  # warm-up
                for _ in range(repeats):  # alternated, so that both see the same load
                    for key, world in worlds.items():
                        runs[key].append(steps_per_second(world, seconds))
                median = statistics.median(runs["ours"])
                enki = ENKI_STEPS_PER_S.get(n, (None, None))[comm] if moving else None
                row = {
                    "n_robots": n,
                    "comm": comm,
                    "case": "moving" if moving else "static",
                    "steps_per_s": median,
                    "agent_steps_per_s": median * n,
                    "runs_steps_per_s": runs["ours"],
                    "enki_steps_per_s": enki,
                    "ratio_to_enki": median / enki if enki else None,
                }
                if baseline is not None:
                    base = statistics.median(runs["baseline"])
                    row |= {"baseline_steps_per_s": base, "runs_baseline": runs["baseline"], "speedup": median / base}
                rows.append(row)
    return rows


class CallRecorder:
    """Records the calls of the wrapped functions during a few steps, as a tree (a call and the
    wrapped calls it made), so that each can be timed afterwards on its own.

    Timing a call inside the step would need two reads of the CPU clock per call, each costing
    about a microsecond (a system call), as much as some of the parts; instead each recorded call
    is replayed in a loop of many, with the clock read around the loop.
    """

    def __init__(self) -> None:
        self.roots: list[dict] = []
        self._stack: list[dict] = []
        self.recording = False

    def wrap(self, part: str, fn):
        @functools.wraps(fn)
        def recorded(*args, **kwargs):
            if not self.recording:
                return fn(*args, **kwargs)
            node = {"part": part, "fn": fn, "args": args, "kwargs": kwargs, "children": []}
            (self._stack[-1]["children"] if self._stack else self.roots).append(node)
            self._stack.append(node)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()

        return recorded

    def exclusive_times(self, min_seconds: float = 0.01) -> dict[str, float]:
        """Total CPU seconds of each part over the recorded calls, each call's time less the time
        of the wrapped calls it made."""
        self.recording = False
        totals: dict[str, float] = {}

        def replay(node: dict) -> float:
            fn, args, kwargs = node["fn"], node["args"], node["kwargs"]
            # (once untimed: arrays made read-only since the call compile a kernel for that type)
            fn(*args, **kwargs)
            reps, start = 0, time.process_time()
            while (elapsed := time.process_time() - start) < min_seconds:
                for _ in range(10):
                    fn(*args, **kwargs)
                reps += 10
            return elapsed / reps

        def visit(node: dict) -> float:
            own = replay(node)
            children = sum(visit(child) for child in node["children"])
            totals[node["part"]] = totals.get(node["part"], 0.0) + max(own - children, 0.0)
            return own

        for root in self.roots:
            visit(root)
        return totals


#: The functions of each part, by module (a name absent from a version is skipped): the compiled
#: kernels of this version and the numpy functions of the earlier one.
PARTS = {
    "sensing (frames, neighbours, culls, rays, response)": {
        "geometry": ["sensor_frames", "neighbour_pairs", "cone_culls", "ray_distances"],
        "proximity": ["proximity_response", "ray_distances"],
        "world": ["neighbour_pairs", "cone_may_reach"],
        "World": ["sensor_frames"],
    },
    "communication": {"communication": ["transmit"]},
    "noise and readings": {
        "proximity": ["noisy_readings"],
        "communication": ["noisy_events"],
        "World": ["_noisy"],
    },
    "contacts (separation)": {"contacts": ["separate"], "world": ["_separation"]},
}
PYMUNK_PART = "pymunk (step, batch transfers)"


def profile_step(simulator: ModuleType, n: int, steps: int = 5) -> dict[str, float]:
    """CPU microseconds per moving step (communication on) spent in each part; what the parts leave
    of the CPU time of a whole step is "the rest"."""
    recorder = CallRecorder()
    modules = {
        name: sys.modules[f"{simulator.__name__}.{name}"]
        for name in ("geometry", "proximity", "communication", "world", "contacts")
        if f"{simulator.__name__}.{name}" in sys.modules
    }
    world_cls = modules["world"].World
    patched: list[tuple[object, str, object]] = []

    def patch(owner: object, name: str, part: str) -> None:
        if name in vars(owner):
            patched.append((owner, name, getattr(owner, name)))
            setattr(owner, name, recorder.wrap(part, getattr(owner, name)))

    for part, names in PARTS.items():
        for where, functions in names.items():
            owner = world_cls if where == "World" else modules.get(where)
            for name in functions if owner is not None else ():
                patch(owner, name, part)
    for name in ("get_space_arbiters", "get_space_bodies", "set_space_bodies"):
        patch(pymunk.batch, name, PYMUNK_PART)
    patch(pymunk.Space, "step", PYMUNK_PART)
    try:
        world = make_row(n, True, True, simulator=simulator)
        for _ in range(20):
            world.step(0.1)
        recorder.recording = True
        for _ in range(steps):
            world.step(0.1)
        parts = {k: v / steps * 1e6 for k, v in recorder.exclusive_times().items()}
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)
    world = make_row(n, True, True, simulator=simulator)
    total = 1e6 / statistics.median(steps_per_second(world, 0.3) for _ in range(5))
    parts["the rest (validation, motion, caching, Python)"] = total - sum(parts.values())
    parts["total"] = total
    return parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 50, 200], help="row sizes N")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per figure (the median is kept)")
    parser.add_argument("--seconds", type=float, default=0.5, help="minimum CPU time of one timed run")
    parser.add_argument("--baseline-src", type=Path, help="also time the simulator of this source tree")
    parser.add_argument("--profile", action="store_true", help="split a moving step into its parts instead")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "sim_speed.json")
    args = parser.parse_args()
    baseline = load_sim(args.baseline_src) if args.baseline_src else None
    load_before = os.getloadavg()

    report: dict = {
        "benchmark": "sim_speed",
        "version": thymio_swarm_env.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "repeats": args.repeats,
        "seconds_per_run": args.seconds,
        "baseline_src": str(args.baseline_src) if args.baseline_src else None,
    }
    if args.profile:
        profiles = {}
        for n in args.sizes:
            profiles[n] = {"ours": profile_step(sim, n)}
            if baseline is not None:
                profiles[n]["baseline"] = profile_step(baseline, n)
        for n, by_version in profiles.items():
            print(f"N = {n}, moving row, communication on: CPU us per step")
            names = list(dict.fromkeys(k for parts in by_version.values() for k in parts))
            print(f"  {'part':<50}" + "".join(f"{v:>12}" for v in by_version))
            for name in names:
                print(f"  {name:<50}" + "".join(f"{parts.get(name, 0.0):>12.1f}" for parts in by_version.values()))
        report["profiles"] = profiles
    else:
        rows = time_rows(args.sizes, args.repeats, args.seconds, baseline)
        header = f"{'N':>4} {'comm':>5} {'case':>7} {'steps/s':>10} {'agent-steps/s':>14} {'Enki steps/s':>13} {'vs Enki':>8}"
        if baseline is not None:
            header += f" {'baseline':>10} {'speed-up':>9}"
        print(header)
        for r in rows:
            enki = f"{r['enki_steps_per_s']:,}" if r["enki_steps_per_s"] else "-"
            ratio = f"{r['ratio_to_enki']:.2f}x" if r["ratio_to_enki"] else "-"
            line = (
                f"{r['n_robots']:>4} {'on' if r['comm'] else 'off':>5} {r['case']:>7} {r['steps_per_s']:>10,.0f} "
                f"{r['agent_steps_per_s']:>14,.0f} {enki:>13} {ratio:>8}"
            )
            if baseline is not None:
                line += f" {r['baseline_steps_per_s']:>10,.0f} {r['speedup']:>8.2f}x"
            print(line)
        report["results"] = rows
    report["load_average"] = {"before": load_before, "after": os.getloadavg()}
    print(f"load average (1, 5, 15 min) before {load_before}, after {report['load_average']['after']}")
    print(f"wrote {write_results(report, args.out)}")


if __name__ == "__main__":
    main()
