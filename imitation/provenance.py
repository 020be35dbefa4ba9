"""Where an artefact was made: the processor and the numerical libraries, recorded beside the
package version.

On one machine a seed gives the same models bit for bit. Across processors it need not: PyTorch's
CPU kernels (and the MKL routines under its matrix products) pick their code path by processor,
and another path rounds differently in the last bits, which long trainings carry into different
networks (docs/reproduction.md#the-same-seeds-on-another-machine). The record tells such runs apart.
"""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path

import torch

#: The libraries whose arithmetic a result depends on, by distribution name.
LIBRARIES = ("torch", "numpy", "numba", "pymunk")


def processor() -> str:
    """The processor's model name (from /proc/cpuinfo on Linux), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def platform_record() -> dict:
    """The processor, PyTorch's CPU capability (the vector instructions its kernels use), Python
    and the versions of `LIBRARIES` (None where one is not installed)."""
    return {
        "processor": processor(),
        "machine": platform.machine(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "python": platform.python_version(),
        **{name: _version(name) for name in LIBRARIES},
    }
