"""The old import paths and `python -m` forms of release 0.1 keep working for one release, with a warning
(ulrzoo._moved): the same module object under both names, and the old command running the new subcommand."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from ulrzoo._moved import MOVED

from helpers.paths import REPO


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_import_path_gives_the_moved_module_with_a_warning(old):
    new, _ = MOVED[old]
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {new}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)
    assert module.__spec__.name == new     # the alias does not rename the module it stands for


def test_from_imports_of_old_paths_give_the_same_classes():
    from ulrzoo.train.module import ULRPipeline
    from ulrzoo.train.run import execute

    sys.modules.pop("ulrzoo.pipeline", None)
    sys.modules.pop("ulrzoo.run", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from ulrzoo.pipeline import ULRPipeline as OldULRPipeline
        from ulrzoo.run import execute as old_execute
    assert OldULRPipeline is ULRPipeline and old_execute is execute


def test_old_names_of_the_config_module_resolve_with_a_warning():
    from ulrzoo.config.validation import check_overrides, validate

    with pytest.warns(DeprecationWarning, match="ulrzoo.config.validation.check_overrides"):
        from ulrzoo.config import check_overrides as old
    assert old is check_overrides
    with pytest.warns(DeprecationWarning):
        from ulrzoo.config import validate as old_validate
    assert old_validate is validate
    with pytest.raises(ImportError):
        from ulrzoo.config import no_such_name  # noqa: F401


def test_inference_exports_its_public_api():
    import ulrzoo.inference as inference
    from ulrzoo.inference.checkpoint import load_checkpoint
    from ulrzoo.inference.model import ULRModel

    assert inference.ULRModel is ULRModel and inference.load_checkpoint is load_checkpoint


@pytest.mark.parametrize("old, command, says", [("ulrzoo.predict", "predict", ("ckpt", "input")),
                                                 ("ulrzoo.privacy.attack", "attack", ("lr_size", "face_share"))])
def test_an_old_python_m_form_runs_the_subcommand_with_a_warning(old, command, says):
    proc = subprocess.run([sys.executable, "-m", old, "--help"], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"python -m {old} is deprecated; use: ulrzoo {command}" in proc.stderr
    assert all(word in proc.stdout for word in says)


def test_a_library_module_that_moved_has_no_command():
    proc = subprocess.run([sys.executable, "-m", "ulrzoo.run"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "library module" in proc.stderr


def _uses_of_old_paths(text: str, commands: bool = True) -> list[str]:
    """`from ulrzoo.X import`, `import ulrzoo.X`, `from ulrzoo import X` and (with `commands`) `-m ulrzoo.X` of a moved X."""
    found = []
    for old in MOVED:
        parent, _, leaf = old.rpartition(".")
        patterns = [rf"\bfrom {re.escape(old)} import\b", rf"\bimport {re.escape(old)}\b",
                    rf"\bfrom {re.escape(parent)} import (\([^)]*|[^\n]*)\b{leaf}\b"]
        patterns += [rf"-m {re.escape(old)}\b"] if commands else []
        found += [f"{old}: {m.group(0)[:60]}" for p in patterns for m in re.finditer(p, text)]
    return found


def test_the_docs_and_the_code_use_only_the_new_paths():
    # the old paths are for a user's old scripts; our own docs teaching them would keep them alive past 0.2
    # (prose may name an old form to say it is deprecated: in the docs only the fenced commands and programs count)
    docs = {f: "\n".join(re.findall(r"^```[^\n]*\n(.*?)^```", f.read_text(), flags=re.M | re.S))
            for f in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]}
    code = {f: f.read_text() for f in [*sorted((REPO / "ulrzoo").rglob("*.py")), *sorted((REPO / "tests").rglob("*.py"))]
            if f not in (REPO / "ulrzoo" / "_moved.py", Path(__file__))}
    uses = {str(f.relative_to(REPO)): u for f, text in docs.items() if (u := _uses_of_old_paths(text))}
    uses |= {str(f.relative_to(REPO)): u for f, text in code.items() if (u := _uses_of_old_paths(text, False))}
    assert not uses, f"moved import paths still used (write the new ones, ulrzoo/_moved.py lists them): {uses}"


def test_the_old_path_finder_sees_what_it_must():
    assert _uses_of_old_paths("from ulrzoo import sweeper\n") and _uses_of_old_paths("python -m ulrzoo.eval x")
    assert _uses_of_old_paths("from ulrzoo import (\n    io,\n)")
    assert not _uses_of_old_paths("from ulrzoo.train import sweeper\nfrom ulrzoo.core.io import x\n")
