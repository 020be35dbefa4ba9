"""The floors of the package: sim -> tasks -> envs, with no import running back up (a task is
defined without any view, and the simulator without any task)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "thymio_swarm_env"
FLOORS = ["sim", "tasks", "envs"]


def _imports(path: Path) -> set[str]:
    """The thymio_swarm_env subpackages a module imports (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(parts[: len(parts) - node.level])
                target = [*base, *(node.module or "").split(".")] if node.module else base
                names = [[*target, alias.name] for alias in node.names] if not node.module else [target]
            else:
                names = [(node.module or "").split(".")]
        elif isinstance(node, ast.Import):
            names = [alias.name.split(".") for alias in node.names]
        else:
            continue
        for name in names:
            if name and name[0] == "thymio_swarm_env" and len(name) > 1:
                found.add(name[1])
    return found


@pytest.mark.parametrize("floor", FLOORS)
def test_no_module_imports_a_floor_above_its_own(floor: str) -> None:
    # The views use rendering and rollout's Policy type; the per-version modules sit on top.
    views = {"rendering", "rollout"} if floor != "envs" else set()
    above = set(FLOORS[FLOORS.index(floor) + 1 :]) | views | {p.stem for p in PACKAGE.glob("*_v[0-9].py")}
    for path in sorted((PACKAGE / floor).glob("*.py")):
        bad = _imports(path) & above
        assert not bad, f"{path.relative_to(PACKAGE)} imports {sorted(bad)}"


def test_the_checker_sees_relative_imports() -> None:
    assert {"tasks", "sim"} <= _imports(PACKAGE / "envs" / "pettingzoo.py")
    assert "sim" in _imports(PACKAGE / "tasks" / "core.py")
