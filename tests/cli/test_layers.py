"""The rooms' import rules (docs/ARCHITECTURE.md), read from every module's imports, including those inside
functions: no library room imports a command, and the lower rooms never import the rooms built on them."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "ulrzoo"
COMMAND_FILES = {"__main__.py", "_moved.py"}          # entry points and the old-path table may name commands
LOWER = ("core", "config", "data", "models", "metrics", "weights")
UPPER = ("train", "inference", "deploy", "privacy", "nav", "report", "zoo", "cli")


def imports(path: Path) -> set[str]:
    """The ulrzoo modules ``path`` imports at run time (``if TYPE_CHECKING:`` blocks are types only)."""
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If) and ast.unparse(block.test).endswith(
        "TYPE_CHECKING") for stmt in block.body for n in ast.walk(stmt)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {name for name in found if name.startswith("ulrzoo")}


LIBRARY = sorted(p for p in PACKAGE.rglob("*.py") if "cli" not in p.relative_to(PACKAGE).parts[:1]
                 and p.name not in COMMAND_FILES)


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_library_module_imports_a_command(path):
    assert not {m for m in imports(path) if m == "ulrzoo.cli" or m.startswith("ulrzoo.cli.")}


@pytest.mark.parametrize("path", [p for p in LIBRARY if p.relative_to(PACKAGE).parts[0] in LOWER],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_lower_rooms_do_not_import_upper_rooms(path):
    upper = {m for m in imports(path) if m.split(".")[1:2] and m.split(".")[1] in UPPER}
    assert not upper, f"{path.relative_to(PACKAGE)} imports {sorted(upper)}"


def test_the_package_root_holds_only_rooms():
    modules = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert modules == ["__init__.py", "__main__.py", "_moved.py"]
