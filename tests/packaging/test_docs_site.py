"""The docs site's sources stay complete (``mkdocs build --strict`` itself runs in .ci/run): every docs/ page is in
the nav, and each public room's API page renders every public module of that room."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
PUBLIC_ROOMS = ("models", "data", "metrics", "inference", "privacy", "nav", "deploy")


def nav_files(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [f for value in node.values() for f in nav_files(value)]
    return [f for item in node for f in nav_files(item)]


def config() -> dict:
    # mkdocs.yml holds no !!python tags: a plain YAML read is enough
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text())


def test_every_docs_page_is_in_the_nav_and_no_nav_entry_is_missing():
    listed = set(nav_files(config()["nav"]))
    pages = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md")}
    assert listed == pages


@pytest.mark.parametrize("room", PUBLIC_ROOMS)
def test_api_page_renders_every_public_module(room):
    page = (ROOT / "docs" / "api" / f"{room}.md").read_text()
    rendered = set(re.findall(r"^::: (\S+)", page, re.M))
    folder = ROOT / "ulrzoo" / room
    modules = {f"ulrzoo.{room}.{p.stem}" for p in folder.glob("*.py") if not p.name.startswith("_")}
    modules |= {f"ulrzoo.{room}.{p.parent.name}" for p in folder.glob("*/__init__.py")}
    assert modules | {f"ulrzoo.{room}"} == rendered
