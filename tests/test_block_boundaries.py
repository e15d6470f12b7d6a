"""The pure blocks import no fleet file, no transport, no radio and no file locking (docs/architecture.md).

Read from the source (every ``import`` and ``from ... import``, also inside functions and
``if TYPE_CHECKING:``), so a lazy import inside a function is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE = ROOT / "scaffold_agents"
BLOCKS = ("robot/planner", "human_pred", "robot/fastrack")
# What a block may import from this project: the blocks themselves and the error types.
ALLOWED_OWN = ("scaffold_agents.robot.planner", "scaffold_agents.human_pred", "scaffold_agents.robot.fastrack",
               "scaffold_agents.errors")
# Never in a block: the fleet file, the launcher, the transport, the radio, file locking and temporary files.
FORBIDDEN = ("scaffold_agents.runtime", "scaffold_agents.launch", "zenoh", "cflib", "fcntl", "tempfile")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> set[str]:
    """Every module ``source`` (the text of ``module``) imports, relative imports resolved."""
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            # ``from a import b`` imports a.b (a submodule or a name in a): a's prefix is what counts.
            found.update(f"{name}.{alias.name}" for alias in node.names)
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in
              ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant)):
            found.add(str(node.args[0].value))
    return found


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def boundary_violations(source: str, module: str, is_package: bool = False) -> list[str]:
    names = imported_modules(source, module, is_package)
    return sorted(n for n in names if _within(n, FORBIDDEN)
                  or (_within(n, ("scaffold_agents",)) and not _within(n, ALLOWED_OWN)))


def _block_files() -> list[Path]:
    return sorted(p for block in BLOCKS for p in (PACKAGE / block).rglob("*.py"))


def test_the_walk_sees_every_block():
    files = _block_files()
    assert {f.relative_to(PACKAGE).parts[0] for f in files} == {"robot", "human_pred"}
    assert {str(f.parent.relative_to(PACKAGE)) for f in files} >= set(BLOCKS)
    assert len(files) >= 30


@pytest.mark.parametrize("source", [
    "import zenoh",
    "from cflib.crazyflie import Crazyflie",
    "def f():\n    from scaffold_agents.runtime.config import Fleet\n",
    "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from scaffold_agents.runtime import config\n",
    "from ...launch import demo_cmd",
    "import fcntl",
    "from scaffold_agents.robot import teb_cache",
    "import importlib\nimportlib.import_module('zenoh')",
])
def test_the_check_catches_a_leak(source):
    assert boundary_violations(source, "scaffold_agents.robot.planner.problem")


def test_the_check_lets_a_block_use_its_own_kind():
    source = ("import numpy as np\nfrom scaffold_agents.robot.planner.trajectory import Trajectory\n"
              "from .grid import Box2\nfrom scaffold_agents.errors import UserError\n")
    assert boundary_violations(source, "scaffold_agents.human_pred.risk") == []
    assert boundary_violations("from . import hj_solver", "scaffold_agents.robot.fastrack", is_package=True) == []
    assert boundary_violations("from scaffold_agents import errors", "scaffold_agents.human_pred.grid") == []


@pytest.mark.parametrize("path", _block_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_block_imports_the_world(path):
    violations = boundary_violations(path.read_text(), _module_name(path), path.name == "__init__.py")
    assert not violations, f"{path.relative_to(ROOT)} imports {violations}: the fleet file and I/O belong in robot/"
