"""How the simulator's compiled kernels are built and kept: their numba options, the cache they
are kept in, and the notice that one is being compiled.

Every kernel is compiled once and kept in numba's on-disk cache (`cache=True`), in one folder per
version of the simulator's sources: `<cache>/thymio_swarm_env/kernels-<digest>`, where the digest
is that of every source file of `thymio_swarm_env/sim` and `<cache>` is `NUMBA_CACHE_DIR` when it
is set, else the user's cache folder (`XDG_CACHE_HOME` or `~/.cache`). So the cache does not
depend on where the package is installed: a new virtual environment, a reinstall, another
checkout of the same sources, a read-only site-packages, pool and Ray workers and every later
command load the kernels in a fraction of a second, and a change to any file of `sim/` (a
constant of `robot.py` frozen into a kernel, say) compiles them anew. Where that folder cannot be
written, numba's own places are used (beside the sources, or its per-user folder).

A kernel is compiled when it is first called, so a process compiles only what its worlds step
with: a world without walls never compiles the arena's kernels, a small one not the neighbour
search for many robots, one where no robots touch not the separation pass. The first step of a
world compiles in some seconds (benchmarks/first_step.py measures it), so the first kernel that
has to be compiled in a process says so on stderr, once. `warm_up` compiles them all.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from numba.core import caching, config, event

__all__ = ["CACHE_DIGEST", "KERNEL", "cache_dir", "compiling_notice", "warm_up"]

#: Options of every kernel: compiled once and cached (see above); no fast-math, so every operation
#: rounds as numpy's would.
KERNEL = {"cache": True, "nogil": True, "error_model": "numpy"}

_PACKAGE = __name__.split(".")[0]
_SIM = __name__.rsplit(".", 1)[0]
_SOURCES = Path(__file__).parent


def _sources_digest() -> str:
    """sha256 of the simulator's source files, names and contents."""
    digest = hashlib.sha256()
    for path in sorted(_SOURCES.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


#: The version of the simulator's sources that the cached kernels were compiled from.
CACHE_DIGEST = _sources_digest()


def cache_dir() -> Path:
    """The folder of this version's cached kernels (see above), whether or not it exists yet."""
    root = config.CACHE_DIR or os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / _PACKAGE / f"kernels-{CACHE_DIGEST[:20]}"


class _SimulatorCacheLocator(caching.UserProvidedCacheLocator):
    """numba's cache locator for the simulator's kernels: `cache_dir()`, stamped with the sources'
    digest rather than the kernel's own file. Other functions, and a folder that cannot be
    written, are left to numba's locators."""

    def __init__(self, py_func, py_file) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(cache_dir())

    def get_source_stamp(self) -> str:
        return CACHE_DIGEST

    @classmethod
    def from_function(cls, py_func, py_file):
        if not py_func.__module__.startswith(_SIM + ".") or config.CACHE_LOCATOR_CLASSES:
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


# Before numba's own: the kernels' modules import this one before they define a kernel.
if _SimulatorCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, _SimulatorCacheLocator)


class _CompilingNotice(event.Listener):
    """Says once per process, on stderr, that the package's kernels are being compiled (numba
    sends "numba:compile" on a cache miss only, not when it loads a cached kernel), and counts
    the kernels compiled in this process (`compiled`: 0 where all came from the cache)."""

    def __init__(self) -> None:
        self.said = False
        self.compiled = 0

    def on_start(self, ev: event.Event) -> None:
        dispatcher = ev.data["dispatcher"]
        if not dispatcher.py_func.__module__.startswith(_PACKAGE + "."):
            return
        self.compiled += 1
        if self.said:
            return
        self.said = True
        where = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)
        print(
            f"{_PACKAGE}: compiling the simulator's kernels for this machine, once "
            f"(some seconds; later processes load them from numba's cache{f' in {where}' if where else ''})",
            file=sys.stderr,
            flush=True,
        )

    def on_end(self, ev: event.Event) -> None:
        pass


#: The listener, registered when the simulator is imported.
compiling_notice = _CompilingNotice()
event.register("numba:compile", compiling_notice)


def warm_up() -> None:
    """Compile, or load from the cache, every kernel a world steps with, now: in rows and in
    arenas, few and many robots, touching or not.

    For a parent about to start worker processes: forked workers then find the kernels compiled,
    spawned ones find them cached, instead of each compiling them at the same time on a first run.
    About 0.6 s of CPU where the kernels are cached (loading them)."""
    from .arena import Circle
    from .geometry import DENSE_NEIGHBOUR_LIMIT
    from .world import World

    many = DENSE_NEIGHBOUR_LIMIT + 1  # beyond the search that tests every pair
    worlds = (
        (World(seed=0), [[0.0, 0.0], [9.0, 0.5], [1.0, 9.0]]),
        (World(seed=0), [[12.0 * i, 0.0] for i in range(many)]),
        (World(60.0, 40.0, seed=0, obstacles=[Circle(50.0, 20.0, 3.0)]), [[5.0, 5.0], [14.0, 5.5], [44.0, 20.0]]),
        (World(30.0, seed=0), [[-24.0, 0.0], [-15.0, 0.5], [0.0, 9.0]]),
    )
    for world, positions in worlds:
        # Close enough to touch: the separation passes run too.
        world.add_robots(positions, [0.0, 3.0, 1.0] * (len(positions) // 3) + [0.0] * (len(positions) % 3))
        world.comm_enabled[:] = True
        world.motor_targets[:] = 10.0
        for _ in range(2):
            world.step(0.1)
        world.received_messages()
