"""What a privacy evaluator is, and the registry ``evaluator=NAME`` finds it in.

An evaluator is shown the views of one row (a list of RGB images at 384, one per sample) and judges each image:
``{verdict key: {"leak": True | False | None, ...}}``, its keys ``name`` (ocr, face) or ``name/...`` (one per VLM
prompt). ``None`` is "does not apply / no valid answer": left out of P-non. A verdict carrying ``parsed`` gets its
invalid answers counted apart in the table.

- ``applies(sample)``: what it reads. With ground truth, a sample whose truth holds nothing this evaluator can
  find is not shown to it (the speed rule: OCR reads only images with a text secret, the face detector only
  images with a face box); without ground truth every image is.
- ``score(views, samples)``: the verdicts, one dict per view (batching is the evaluator's: the VLM sends a row's
  requests concurrently).
- ``offline``: an offline reader; an image leaks to ``offline`` when it leaks to any offline reader.
- ``calibration(table)``: its row at 384 -> ``{"recall_384", "n"}`` (default: 1 - P-non, every image of a
  privacy set being private).
- ``settings()`` and ``rules`` go into the results block.

Registration: ``@register("name")`` on the class (or ``register("name", cls)``). A class is built with
``cls.build(settings, out)`` from its settings ``evaluator.<name>.*`` (``conf/privacy/evaluator/<name>.yaml``,
whose ``_target_`` names the class: composing that file is what imports the module that registers it).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy.synthetic import PrivacySample

Verdicts = dict[str, dict]


@runtime_checkable
class Evaluator(Protocol):
    """A privacy evaluator (see the module docstring)."""

    name: str
    offline: bool
    rules: Mapping[str, str]

    def applies(self, sample: PrivacySample) -> bool: ...

    def score(self, views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> list[Verdicts]: ...

    def calibration(self, table: dict) -> dict: ...

    def settings(self) -> dict: ...


def recall_384(table: dict) -> dict:
    """An evaluator's recall at full resolution from its P-non there (every image holds a private item)."""
    p = table["all"]["p_non"]
    return {"recall_384": None if p is None else 1 - p, "n": table["all"]["n"]}


class EvaluatorBase:
    """Defaults for an evaluator: shown every image, scored one image at a time by ``verdict``."""

    name: ClassVar[str] = ""
    offline: ClassVar[bool] = False
    rules: ClassVar[Mapping[str, str]] = {}

    @classmethod
    def build(cls, settings: Mapping[str, Any], out: Path):
        """The evaluator from its settings (``evaluator.<name>.*``, ``_target_`` left out) and the output folder."""
        return cls(**dict(settings))

    def applies(self, sample: PrivacySample) -> bool:
        return True

    def verdict(self, view: np.ndarray, sample: PrivacySample) -> Verdicts:
        raise NotImplementedError(f"{type(self).__name__}: define verdict(view, sample) or score(views, samples)")

    def score(self, views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> list[Verdicts]:
        return [self.verdict(v, s) for v, s in zip(views, samples)]

    def calibration(self, table: dict) -> dict:
        return recall_384(table)

    def settings(self) -> dict:
        return {}


REGISTRY: dict[str, type] = {}


def register(name: str, cls: type | None = None) -> Callable[[type], type] | type:
    """Register an evaluator class under ``name`` (``evaluator=name``); usable as a decorator."""
    def add(c: type) -> type:
        c.name = name
        REGISTRY[name] = c
        return c
    return add(cls) if cls is not None else add


def find(name: str, settings: Mapping[str, Any] | None = None) -> type | None:
    """The class registered as ``name``, importing the module of its settings' ``_target_`` when it is not yet."""
    if name not in REGISTRY and settings and settings.get("_target_"):
        module, _, attr = str(settings["_target_"]).rpartition(".")
        cls = getattr(importlib.import_module(module), attr, None)
        if name not in REGISTRY and cls is not None:
            register(name, cls)
    return REGISTRY.get(name)


def available(configured: Mapping[str, Any], first: Sequence[str] = ()) -> list[str]:
    """Every evaluator name (configured or registered): ``first`` (the defaults) first, then the rest sorted."""
    names = set(configured) | set(REGISTRY)
    return [n for n in first if n in names] + sorted(names - set(first))


def build(names: Sequence[str], configured: Mapping[str, Mapping[str, Any]], out: Path,
          first: Sequence[str] = ()) -> list:
    """The chosen evaluators, built from their settings; an unknown name is a ConfigError listing the choices."""
    classes = {n: find(n, configured.get(n)) for n in names}
    bad = [n for n, c in classes.items() if c is None]
    if bad or not names:
        raise ConfigError(f"evaluator={','.join(names)}: choose from {', '.join(available(configured, first))} "
                          "(comma-separated)")
    built = []
    for name in names:
        settings = {k: v for k, v in (configured.get(name) or {}).items() if not str(k).startswith("_")}
        try:
            ev = classes[name].build(settings, out)
        except ConfigError:
            raise
        except (TypeError, ValueError) as err:   # a value of the wrong type: one line naming the evaluator's keys
            given = " ".join(f"evaluator.{name}.{k}={v}" for k, v in settings.items())
            raise ConfigError(f"evaluator={name}: its settings do not fit ({err}); check {given}") from None
        ev.name = name
        built.append(ev)
    return built


class Panel:
    """Runs the chosen evaluators over rows: the per-image verdict records (offline readers first, then their
    ``offline`` verdict, then the others) and the seconds each spent."""

    def __init__(self, evaluators: Sequence) -> None:
        self.evaluators = list(evaluators)
        self.names = tuple(e.name for e in self.evaluators)
        self.seconds: dict[str, float] = {}

    @property
    def ordered(self) -> list:
        return [e for e in self.evaluators if e.offline] + [e for e in self.evaluators if not e.offline]

    def get(self, name: str):
        return next((e for e in self.evaluators if e.name == name), None)

    def row_verdicts(self, views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> list[Verdicts]:
        verdicts: list[Verdicts] = [{} for _ in samples]
        offline_done = False
        for ev in self.ordered:
            if not ev.offline and not offline_done:
                self._offline(verdicts)
                offline_done = True
            index = [i for i, s in enumerate(samples) if ev.applies(s)]
            if not index:
                continue
            started = time.perf_counter()
            got = ev.score([views[i] for i in index], [samples[i] for i in index])
            self.seconds[ev.name] = self.seconds.get(ev.name, 0.0) + time.perf_counter() - started
            for i, v in zip(index, got):
                verdicts[i].update(v)
        if not offline_done:
            self._offline(verdicts)
        return verdicts

    def _offline(self, verdicts: list[Verdicts]) -> None:
        readers = [e.name for e in self.evaluators if e.offline]
        if not readers:
            return
        for v in verdicts:
            applied = [verdict["leak"] for key, verdict in v.items()
                       if any(key == r or key.startswith(r + "/") for r in readers)]
            v["offline"] = {"leak": any(applied) if applied else None}

    def owner(self, key: str):
        return next((e for e in self.evaluators if key == e.name or key.startswith(e.name + "/")), None)

    def calibration(self, table384: dict) -> dict:
        """Each verdict key's calibration at 384, by the evaluator it belongs to (``offline``: recall)."""
        out = {}
        for key, table in table384.items():
            ev = self.owner(key)
            out[key] = ev.calibration(table) if ev is not None else recall_384(table)
        return out

    def settings(self) -> dict:
        return {e.name: e.settings() for e in self.ordered}

    def rules(self) -> dict:
        return {k: v for e in self.ordered for k, v in (e.rules or {}).items()}
