"""The baseline zoo as data: `baselines/zoo.yaml` read into entries, and runs matched back to them.

An entry is a method of the paper (or one of ulrzoo's extensions): the Hydra overrides that make
the run and the numbers the paper reports for it, per table. The reports match a finished run to
its entry through the run's identity: its overrides minus the keys that do not change what is
trained (scale, seed, trainer, logger, paths...; the same keys the run-folder name leaves out).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ulrzoo.config.compose import choices, project_file
from ulrzoo.config.identity import in_identity, override_key
from ulrzoo.config.plan import PIPELINES, STAGES

ZOO_FILE = Path(os.environ.get("ULRZOO_ZOO", project_file("baselines/zoo.yaml")))
# The paper's table numbers (the order of the paper's table environments): 3 main, 4 image/region metrics, 5 MPICD,
# 6 zero-shot, 8 privacy/resolution trade-off, 11 alpha ablation; `ours`: entries the paper does not have.
TABLES = ("table3", "table4", "table5", "table6", "table8", "table11", "ours")
# The keys before they followed the paper's numbering -> the same table's key now (named in error messages).
OLD_TABLE_KEYS = {"table5": "table4", "table6": "table5", "zeroshot": "table6", "resolution": "table8",
                  "alpha": "table11"}
_OLD_KEYS_HINT = "old keys: " + ", ".join(f"{old} is now {new}" for old, new in OLD_TABLE_KEYS.items())


class ZooError(ValueError):
    """The zoo file is malformed, or a name is not in it."""


@dataclass(frozen=True)
class ZooEntry:
    """One method: its name, the paper's label, the overrides that produce it and the paper's numbers."""

    name: str
    label: str
    overrides: tuple[str, ...]
    tables: tuple[str, ...]
    paper: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def in_paper(self) -> bool:
        return "ours" not in self.tables

    @property
    def pipeline(self) -> str:
        return _value(self.overrides, "pipeline")

    @property
    def seg(self) -> str:
        return _value(self.overrides, "seg")

    @property
    def identity(self) -> frozenset[str]:
        return run_identity(self.overrides)


def _value(overrides: Iterable[str], key: str) -> str:
    for item in overrides:
        k, _, v = item.partition("=")
        if k.lstrip("+") == key:
            return v
    raise ZooError(f"overrides {list(overrides)} do not set {key}")


def run_identity(overrides: Iterable[object]) -> frozenset[str]:
    """The overrides that define what a run trains, normalized (no leading '+'; ``ulrzoo.config.identity`` says which)."""
    return frozenset(f"{override_key(o)}={str(o).split('=', 1)[1]}" for o in map(str, overrides) if in_identity(o))


def _entry(raw: dict, where: str) -> ZooEntry:
    missing = {"name", "label", "overrides", "tables"} - set(raw)
    if missing:
        raise ZooError(f"{where}: entry {raw.get('name', '?')!r} lacks {sorted(missing)}")
    tables = tuple(raw["tables"])
    bad_tables = set(tables) - set(TABLES) or set(raw.get("paper") or {}) - set(tables)
    if bad_tables:
        raise ZooError(f"{where}: entry {raw['name']!r} names tables {sorted(bad_tables)}; "
                       f"tables are {', '.join(TABLES)} and every `paper` table must be in `tables` "
                       f"({_OLD_KEYS_HINT})")
    entry = ZooEntry(name=str(raw["name"]), label=str(raw["label"]), overrides=tuple(map(str, raw["overrides"])),
                     tables=tables, paper={t: dict(v) for t, v in (raw.get("paper") or {}).items()})
    pipeline, seg = entry.pipeline, entry.seg
    if pipeline not in PIPELINES + STAGES:
        raise ZooError(f"{where}: entry {entry.name!r}: unknown pipeline {pipeline!r}")
    if seg not in choices("seg"):
        raise ZooError(f"{where}: entry {entry.name!r}: unknown seg {seg!r} (known: {choices('seg')})")
    return entry


def load_zoo(path: str | os.PathLike | None = None) -> dict[str, ZooEntry]:
    """All entries of the zoo file, by name, in file order; validated (names unique, tables and parts known)."""
    file = Path(path) if path is not None else ZOO_FILE
    if not file.is_file():
        raise ZooError(f"zoo file not found: {file} (set ULRZOO_ZOO or pass the path)")
    data = yaml.safe_load(file.read_text()) or {}
    entries: dict[str, ZooEntry] = {}
    identities: dict[frozenset, str] = {}
    for i, raw in enumerate(data.get("entries") or []):
        entry = _entry(raw, f"{file} entry {i}")
        if entry.name in entries:
            raise ZooError(f"{file}: entry name {entry.name!r} appears twice")
        if entry.identity in identities:
            raise ZooError(f"{file}: entries {identities[entry.identity]!r} and {entry.name!r} have the same overrides")
        entries[entry.name] = entry
        identities[entry.identity] = entry.name
    return entries


def paper_references(path: str | os.PathLike | None = None) -> dict[str, dict[str, dict[str, float]]]:
    """Paper numbers that belong to no method, per table (e.g. table5's MPICD of the GT images)."""
    data = yaml.safe_load(Path(path or ZOO_FILE).read_text()) or {}
    return data.get("references") or {}


def get_entry(name: str, zoo: dict[str, ZooEntry] | None = None) -> ZooEntry:
    """The entry called ``name``; a clear error with the closest names otherwise."""
    zoo = load_zoo() if zoo is None else zoo
    if name not in zoo:
        close = difflib.get_close_matches(name, list(zoo), n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ZooError(f"no zoo entry {name!r}.{hint} `ulrzoo zoo list` shows them all.")
    return zoo[name]


def match_run(overrides: Iterable[object], zoo: dict[str, ZooEntry] | None = None) -> ZooEntry | None:
    """The entry whose identity equals this run's (its recorded overrides), or None."""
    zoo = load_zoo() if zoo is None else zoo
    identity = run_identity(overrides)
    for entry in zoo.values():
        if entry.identity == identity:
            return entry
    return None


def entries_in(table: str, zoo: dict[str, ZooEntry] | None = None) -> list[ZooEntry]:
    """The entries that are rows of ``table``, in zoo order."""
    if table not in TABLES:
        raise ZooError(f"unknown table {table!r}; tables are {', '.join(TABLES)} ({_OLD_KEYS_HINT})")
    zoo = load_zoo() if zoo is None else zoo
    return [e for e in zoo.values() if table in e.tables]
