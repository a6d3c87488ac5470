"""The package's metadata tells the truth: one version, a licence, and every third-party module the code imports
is a declared dependency (not just something another package happens to pull in)."""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import re
import sys
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "ulrzoo"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
FIRST_PARTY = {"ulrzoo", "hydra_plugins"}   # hydra_plugins/ is this project's own (the zoo sweeper)


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement_name(requirement: str) -> str:
    return canonical(re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement).group(1))


def declared() -> set[str]:
    project = PYPROJECT["project"]
    names = {requirement_name(r) for r in project["dependencies"]}
    for extra in project.get("optional-dependencies", {}).values():
        names |= {requirement_name(r) for r in extra}
    return names


def third_party_imports(path: Path) -> set[str]:
    """The top-level names of the modules ``path`` imports that are neither the standard library nor this project
    (imports inside functions count: a lazy import is still a dependency)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m not in FIRST_PARTY}


MODULES = sorted(PACKAGE.rglob("*.py"))


@functools.cache
def distributions() -> dict[str, list[str]]:
    """module -> the distributions that install it (read once, ~2 s). packages_distributions() trusts a wheel's
    top_level.txt; dlib-bin's names only its extension, not the `dlib` package beside it, so the packages a
    distribution's RECORD installs are added too."""
    found = {k: list(v) for k, v in importlib.metadata.packages_distributions().items()}
    for dist in importlib.metadata.distributions():
        for f in dist.files or []:
            if len(f.parts) == 2 and f.parts[1] == "__init__.py" and dist.metadata["Name"] not in found.get(f.parts[0], []):
                found.setdefault(f.parts[0], []).append(dist.metadata["Name"])
    return found


def test_the_walk_sees_the_imports_it_must():
    # the check below is only as good as this walk: it finds a lazy import and a from-import
    names = set().union(*map(third_party_imports, MODULES))
    assert {"torch", "yaml", "tqdm", "safetensors", "huggingface_hub", "PIL"} <= names


# Imported only when another package brought them, never required: module -> why.
WHEN_PRESENT = {"triton": "torch's compiler, installed with torch on Linux: loaded before MuJoCo's renderer so the two "
                          "LLVMs do not clash (nav/mujoco_engine.py); absent, nothing needs it"}


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_every_import_is_a_declared_dependency(path):
    names = declared()
    undeclared = {}
    for module in sorted(third_party_imports(path) - WHEN_PRESENT.keys()):
        dists = {canonical(d) for d in distributions().get(module, [])}
        if not dists & names:
            undeclared[module] = sorted(dists) or ["(not installed)"]
    assert not undeclared, (f"{path.relative_to(ROOT)} imports modules no pyproject dependency provides: {undeclared}; "
                            "declare them in [project] dependencies (or an extra) with the lowest tested version")


# Runtime dependencies that no ulrzoo module imports by name, and why they are still needed.
USED_INDIRECTLY = {"tensorboard": "Lightning's TensorBoardLogger (the tensorboard dashboard) writes through it",
                   "face-recognition-models": "face_id's dlib weights, found with importlib.util.find_spec (importing "
                                              "the package needs pkg_resources, which setuptools no longer ships)",
                   "hydra-joblib-launcher": "found by Hydra's plugin scan: hydra/launcher=joblib (docs/SWEEPS.md)",
                   "hydra-submitit-launcher": "found by Hydra's plugin scan: hydra/launcher=ulrzoo_slurm"}


def test_every_runtime_dependency_is_used():
    # the converse of the test above: a dependency nothing needs is a false claim too (requests outlived the
    # VLM client's move to http.client)
    imported = set().union(*map(third_party_imports, MODULES + sorted((ROOT / "hydra_plugins").rglob("*.py"))))
    provides: dict[str, set[str]] = {}
    for module, dists in distributions().items():
        for dist in dists:
            provides.setdefault(canonical(dist), set()).add(module)
    unused = [name for name in map(requirement_name, PYPROJECT["project"]["dependencies"])
              if not provides.get(name, set()) & imported and name not in USED_INDIRECTLY]
    assert not unused, f"declared but never imported (drop them, or say why in USED_INDIRECTLY): {unused}"


def test_dependencies_are_ranges_not_pins():
    pinned = [r for r in PYPROJECT["project"]["dependencies"] if "==" in r]
    assert not pinned
    assert all(">=" in r for r in PYPROJECT["project"]["dependencies"]), "every dependency states its lowest version"


def test_one_version_source():
    import ulrzoo

    assert "version" not in PYPROJECT["project"] and "version" in PYPROJECT["project"]["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "ulrzoo.__version__"}
    assert ulrzoo.__version__ == importlib.metadata.version("ulrzoo") == "0.2.0"


def test_licence_is_declared_and_shipped():
    assert PYPROJECT["project"]["license"] == "Apache-2.0"
    assert "LICENSE" in PYPROJECT["project"]["license-files"]
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert importlib.metadata.metadata("ulrzoo")["License-Expression"] == "Apache-2.0"
    # PEP 639: a licence expression excludes the old licence classifiers
    assert not [c for c in PYPROJECT["project"]["classifiers"] if c.startswith("License ::")]


def test_py_typed_is_package_data():
    assert (PACKAGE / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["ulrzoo"]


def test_changelog_has_this_version():
    import ulrzoo

    text = (ROOT / "CHANGELOG.md").read_text()
    assert re.search(rf"^## \[?{re.escape(ulrzoo.__version__)}\]? ", text, re.M), "CHANGELOG.md lacks this version"
