"""Every code block of the docs runs as written.

Each fenced ``python`` block of docs/**/*.md and README.md runs in a namespace of its own (all of
them in one interpreter, so that torch is imported once); each ``bash`` block of the pages in
SHELL_PAGES runs in a shell of its own. A comment on the lines just above a block changes
how it runs, and is invisible on the site:

    <!-- docs-test: skip: why -->            the block is not run (it installs packages, or takes long
                                             and another test runs the same code)
    <!-- docs-test: replace: A => B -->      run with A replaced by B: the same code with smaller settings

Blocks run in a temporary folder of their own holding a link to examples/, with the repository on
PYTHONPATH.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: The pages whose shell blocks are run too (the other pages' are long jobs, not yet covered).
SHELL_PAGES = ("README.md", "docs/index.md", "docs/getting-started.md", "docs/getting-started-vec-env.md",
               "docs/getting-started-mappo.md", "docs/getting-started-imitation.md", "docs/guides/rl.md")  # fmt: skip
_FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)
_DIRECTIVE = re.compile(r"<!--\s*docs-test:\s*(skip|replace):\s*(.*?)\s*-->")


@dataclass
class Block:
    page: str
    line: int
    language: str
    code: str
    skip: str | None = None
    replace: list[tuple[str, str]] = field(default_factory=list)

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(text: str, page: str) -> list[Block]:
    """The fenced blocks of a page, with the directives written just above each."""
    found = []
    for match in _FENCE.finditer(text):
        block = Block(page, text.count("\n", 0, match.start()) + 1, match.group(1), match.group(2))
        above = text[: match.start()].rstrip("\n").split("\n")
        while above and _DIRECTIVE.fullmatch(above[-1].strip()):
            kind, arg = _DIRECTIVE.fullmatch(above.pop().strip()).groups()
            if kind == "skip":
                block.skip = arg
            else:
                old, new = arg.split(" => ")
                block.replace.append((old, new))
        found.append(block)
    return found


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def _runnable() -> list[Block]:
    seen, out = set(), []
    for path in _pages():
        page = str(path.relative_to(ROOT))
        for b in blocks(path.read_text(), page):
            runs = b.language == "python" or (b.language == "bash" and page in SHELL_PAGES)
            if runs and b.skip is None and (b.language, b.code) not in seen:  # the same example on two pages runs once
                seen.add((b.language, b.code))
                out.append(b)
    return out


def test_directives_are_read() -> None:
    text = "x\n<!-- docs-test: replace: 300 => 3 -->\n<!-- docs-test: skip: slow -->\n```bash\nrun 300\n```\n"
    (b,) = blocks(text, "p.md")
    assert (b.language, b.code, b.skip, b.replace, b.line) == ("bash", "run 300\n", "slow", [("300", "3")], 4)


def test_every_skipped_block_says_why() -> None:
    for path in _pages():
        for b in blocks(path.read_text(), str(path.relative_to(ROOT))):
            assert b.skip is None or len(b.skip) > 10, f"{b.id}: a skip needs its reason"


#: Runs each python block of a JSON list in a fresh namespace and its own folder; writes each
#: block's traceback, or None, to the output file.
_RUNNER = """
import json, os, sys, traceback
blocks, out = json.load(open(sys.argv[1])), {}
for b in blocks:
    os.chdir(b["cwd"])
    try:
        exec(compile(b["code"], b["id"], "exec"), {"__name__": "__main__"})
        out[b["id"]] = None
    except BaseException:
        out[b["id"]] = traceback.format_exc()
json.dump(out, open(sys.argv[2], "w"))
"""


def _code(block: Block) -> str:
    code = block.code
    for old, new in block.replace:
        assert old in code, f"{block.id}: the directive's {old!r} is not in the block"
        code = code.replace(old, new)
    return code


def _folder(root: Path, block: Block) -> Path:
    folder = root / re.sub(r"\W", "_", block.id)
    folder.mkdir()
    (folder / "examples").symlink_to(ROOT / "examples")
    return folder


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
            "MPLBACKEND": "Agg"}  # fmt: skip


@pytest.fixture(scope="module")
def python_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str | None]:
    """Every python block run once, in one interpreter: block id -> traceback or None."""
    root = tmp_path_factory.mktemp("snippets")
    todo = [{"id": b.id, "code": _code(b), "cwd": str(_folder(root, b))} for b in _runnable() if b.language == "python"]
    (root / "blocks.json").write_text(json.dumps(todo))
    run = subprocess.run([sys.executable, "-c", _RUNNER, str(root / "blocks.json"), str(root / "out.json")],
                         cwd=root, env=_env(), capture_output=True, text=True, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr[-4000:]
    return json.loads((root / "out.json").read_text())


@pytest.mark.parametrize("block", [b for b in _runnable() if b.language == "python"], ids=lambda b: b.id)
def test_python_block_runs(block: Block, python_results: dict[str, str | None]) -> None:
    assert python_results[block.id] is None, f"{block.id} failed:\n{python_results[block.id]}"


@pytest.mark.parametrize("block", [b for b in _runnable() if b.language == "bash"], ids=lambda b: b.id)
def test_shell_block_runs(block: Block, tmp_path: Path) -> None:
    run = subprocess.run(["bash", "-euo", "pipefail", "-c", _code(block)], cwd=_folder(tmp_path, block), env=_env(),
                         capture_output=True, text=True, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, f"{block.id} failed:\n{run.stderr[-4000:]}"


def test_benchmarl_recipe_installs_every_dependency_but_torch() -> None:
    """The BenchMARL venv gets this package with --no-deps, then its dependencies other than the
    torch stack: the recipe's list must be pyproject.toml's, or the venv misses a module."""
    (recipe,) = [b for b in blocks((DOCS / "guides" / "rl.md").read_text(), "rl.md") if "benchmarl" in b.code]
    line = next(line for line in recipe.code.splitlines() if '"numpy' in line)
    listed = set(re.findall(r'"([^"]+)"', line))
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    expected = {d for d in deps if not re.match(r"(torch|torchrl|tensordict)\b", d)}
    assert listed == expected
