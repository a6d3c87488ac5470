"""Where a pretrained file is, offline: ``weights_dir``, then torch hub's cache, then the Hugging Face cache.

- ``find_weight(key)`` / ``locate(key)``: the file in ``weights_dir``, else (unless ``search_caches=False``)
  in torch hub's checkpoint folder (``torch.hub.get_dir()``), else in the Hugging Face hub cache
  (``huggingface_hub.try_to_load_from_cache``: the snapshot ``refs/main`` names). Never the network.
- The config resolver ``${ulrzoo_weight:KEY}`` (registered by ulrzoo.config.compose) turns a key into the found
  path, or None when the file is missing (the model then starts random, quietly: the run's validation is
  what reports it, or refuses the run). A null key means "no published file fits this architecture".
- ``needed_weights(cfg, parts)``: every file the named config parts ask for, found or not.
"""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ulrzoo.weights.registry import WeightSpec, spec_for


def torch_hub_dir() -> Path:
    """torch hub's folder (``$TORCH_HOME/hub`` by default), as torch itself computes it."""
    import torch.hub  # torch is heavy: only when a lookup asks

    return Path(torch.hub.get_dir())


def hf_hub_cache() -> Path:
    """The Hugging Face hub cache: ``$HF_HUB_CACHE``, else ``$HF_HOME/hub``, else ~/.cache/huggingface/hub.

    Read from the environment at call time (huggingface_hub's own constant is fixed when it is imported)."""
    for name in ("HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE"):
        if os.environ.get(name):
            return Path(os.path.expanduser(os.environ[name]))
    home = os.environ.get("HF_HOME") or os.path.join(os.environ.get("XDG_CACHE_HOME") or "~/.cache", "huggingface")
    return Path(os.path.expanduser(home)) / "hub"


def _hf_cached(repo_id: str, filename: str) -> Path | None:
    from huggingface_hub import try_to_load_from_cache

    found = try_to_load_from_cache(repo_id, filename, cache_dir=str(hf_hub_cache()))
    return Path(found) if isinstance(found, str) else None  # None or the "known absent" sentinel


@dataclass(frozen=True)
class Located:
    """A found file: its path and where it was found ("weights_dir", "torch hub cache", "Hugging Face cache")."""

    path: Path
    where: str


def _usable(spec: WeightSpec, path: Path) -> bool:
    if spec.folder:
        return path.is_dir() and (spec.marker is None or (path / spec.marker).is_file())
    return path.is_file()


def _candidates(spec: WeightSpec, weights_dir: Path, search_caches: bool) -> Iterable[Located]:
    """Every place ``spec`` may be, in search order (nothing is touched but the file system)."""
    for name in spec.files:
        yield Located(weights_dir / name, "weights_dir")
    if not search_caches:
        return
    hub = torch_hub_dir()
    if spec.hub_repo_dir:
        yield Located(hub / spec.hub_repo_dir, "torch hub cache")
    if not spec.folder:
        for name in spec.files:
            yield Located(hub / "checkpoints" / name, "torch hub cache")
    if spec.hf_repo:
        for name in spec.hf_files or spec.files:
            found = _hf_cached(spec.hf_repo, name)
            if found is not None:
                yield Located(found, "Hugging Face cache")


def default_weights_dir() -> Path:
    return Path(os.path.expanduser(os.environ.get("ULRZOO_WEIGHTS", "weights")))


def locate(key: str | WeightSpec, weights_dir: str | os.PathLike | None = None, *,
           search_caches: bool = True) -> Located | None:
    """Where the file of ``key`` is (first match in search order), or None; never downloads."""
    spec = key if isinstance(key, WeightSpec) else spec_for(key)
    folder = Path(os.path.expanduser(os.fspath(weights_dir))) if weights_dir is not None else default_weights_dir()
    for found in _candidates(spec, folder, search_caches):
        if _usable(spec, found.path):
            return found
    return None


def find_weight(key: str, weights_dir: str | os.PathLike | None = None, *, search_caches: bool = True) -> Path | None:
    """The local path of pretrained file ``key``: ``weights_dir`` first, then torch hub / HF caches; None if absent.

    ``weights_dir`` defaults to ``$ULRZOO_WEIGHTS`` or ``./weights`` (the config's ``paths.weights_dir``).
    """
    found = locate(key, weights_dir, search_caches=search_caches)
    return found.path if found else None


# ------------------------------------------------------------------------------------------ config
def weight_settings(cfg: DictConfig) -> tuple[Path, bool, bool]:
    """(weights dir, search caches, allow random) from the ``weights:`` block, with safe defaults."""
    def pick(key: str, default: Any) -> Any:
        value = OmegaConf.select(cfg, key, default=default, throw_on_missing=False)
        return default if value is None else value

    folder = pick("weights.dir", None) or pick("paths.weights_dir", None)
    folder_path = Path(os.path.expanduser(str(folder))) if folder else default_weights_dir()
    return folder_path, bool(pick("weights.search_caches", True)), bool(pick("weights.allow_random", True))


def _no_key(key: object) -> bool:
    return key is None or str(key).strip().lower() in ("", "none", "null")


def resolve_weight_path(key: str | None, root: DictConfig) -> str | None:
    """The ``${ulrzoo_weight:KEY}`` resolver: the found path, else None (validation reports or refuses)."""
    if _no_key(key):
        return None
    weights_dir, search_caches, _ = weight_settings(root)
    found = locate(spec_for(str(key)), weights_dir, search_caches=search_caches)
    return str(found.path) if found is not None else None


@dataclass
class WeightNeed:
    """One pretrained file a config asks for. ``key`` None: no published file fits (random init by design)."""

    config_key: str
    key: str | None
    spec: WeightSpec | None = None
    found: Located | None = None
    context: str = ""   # "" for the run itself, else e.g. "stage sr_pretrain"

    @property
    def missing(self) -> bool:
        return self.key is not None and self.found is None


_CALL = re.compile(r"^\$\{ulrzoo_weight:(.*)\}$", re.S)


def _weight_refs(node: DictConfig, out: dict[str, str]) -> None:
    """Collect ``full key -> raw value`` of every value that is exactly ``${ulrzoo_weight:...}`` under ``node``.

    Node links (``afe: ${scale.agglomerative}``) are followed; the full key is where the value really lives.
    """
    raw = OmegaConf.to_container(node, resolve=False)
    assert isinstance(raw, dict)   # node is a DictConfig
    for key, value in raw.items():
        key = str(key)
        if isinstance(value, str) and _CALL.match(value.strip()):
            out[node._get_full_key(key)] = value.strip()
        elif isinstance(value, dict) or (isinstance(value, str) and OmegaConf.is_interpolation(node, key)):
            child = node[key]  # a linked node (e.g. afe: ${scale.agglomerative}) resolves to its target
            if isinstance(child, DictConfig):
                _weight_refs(child, out)


def needed_weights(cfg: DictConfig, parts: Iterable[str], context: str = "") -> list[WeightNeed]:
    """Every pretrained file that the config ``parts`` (e.g. the plan's ``config_parts``) build from, found
    or not (nothing raised for missing files)."""
    refs: dict[str, str] = {}
    for part in parts:
        _weight_refs(cfg[part], refs)
    # Evaluate each key expression in place, on a copy whose resolver returns the key itself.
    probe = copy.deepcopy(cfg)
    OmegaConf.set_readonly(probe, False)
    weights_dir, search_caches, _ = weight_settings(cfg)
    needs = []
    for full_key, raw in refs.items():
        OmegaConf.update(probe, full_key, raw.replace("${ulrzoo_weight:", "${ulrzoo_weight_key:", 1), merge=False)
        key = OmegaConf.select(probe, full_key)
        if _no_key(key):
            needs.append(WeightNeed(full_key, None, context=context))
            continue
        spec = spec_for(str(key))
        needs.append(WeightNeed(full_key, spec.key, spec, locate(spec, weights_dir, search_caches=search_caches),
                                context))
    return needs


def put_at(spec: WeightSpec, weights_dir: Path) -> str:
    """Where the user should put the file of ``spec``."""
    target = weights_dir / spec.files[0]
    return f"{target}/ (a folder holding {spec.marker})" if spec.folder else str(target)


def missing_lines(missing: list[WeightNeed], weights_dir: Path) -> list[str]:
    """One line per missing file: what it is, where to put it, where to get it."""
    lines = []
    for need in missing:
        spec = need.spec
        assert spec is not None   # a missing need has a key, hence a spec
        where = f" for {need.context}" if need.context else ""
        lines.append(f"  - {spec.key} ({need.config_key}{where}): {spec.what}. Put it at {put_at(spec, weights_dir)}"
                     f"; get it from {spec.source}")
    return lines
