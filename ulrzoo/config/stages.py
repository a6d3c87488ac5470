"""Prerequisite stages (hr_seg, sr_pretrain): memoized runs, keyed by the hash of their resolved config.

A stage is an ordinary run of this framework composed with `+pipeline=<stage>` and the run's own data,
degradation, model, scale and seed overrides (``ulrzoo.config.plan.stage_overrides``; the key: ``plan.stage_key``).
Its folder `<cache_dir>/<stage>-<key>/` is complete once `stage.json` exists; a file lock makes concurrent
runs (sweep jobs) train each stage once. The stage's config is validated before its folder is made, and a
training that fails before its first checkpoint leaves no folder behind (one with checkpoints stays: it resumes).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from filelock import FileLock
from omegaconf import DictConfig, OmegaConf

from ulrzoo.config.compose import compose
from ulrzoo.config.plan import STAGE_FOR_PART, stage_key, stage_overrides  # noqa: F401  (STAGE_FOR_PART re-exported)
from ulrzoo.config.validation import validate
from ulrzoo.core.io import atomic_write_json

log = logging.getLogger(__name__)


@dataclass
class StageRecord:
    name: str
    key: str
    dir: str
    weights: str
    status: str          # "trained" (now) or "reused" (from the cache)
    seconds: float       # training time when it was trained

    def to_dict(self) -> dict:
        return asdict(self)


def has_checkpoint(stage_dir: Path) -> bool:
    """Whether an interrupted stage training left a checkpoint to resume from."""
    return any((stage_dir / "checkpoints").glob("*.ckpt"))


def ensure_stage(
    stage: str,
    run_overrides: list[str],
    cache_dir: str | Path,
    train: Callable[[DictConfig, Path, list[str]], dict],
    retrain: bool = False,
    needed_by: str = "",
    own_roots: frozenset[str] = frozenset(),
) -> StageRecord:
    """Return the cached stage, training it first (under a lock) when it is missing or `retrain` is set.

    ``own_roots``: for a stage run by name, the roots of its key parts whose overrides it takes as its own
    (``plan.stage_overrides``)."""
    overrides = stage_overrides(run_overrides, stage, own_roots)
    cfg = compose(overrides)
    validate(cfg, overrides)  # a config the stage cannot run fails here, before its folder exists
    key = stage_key(cfg)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    stage_dir = cache_dir / f"{stage}-{key}"
    marker = stage_dir / "stage.json"
    lock = FileLock(str(cache_dir / f"{stage}-{key}.lock"))
    why = f" (needed by {needed_by})" if needed_by else ""
    with lock:
        if marker.exists() and not retrain:
            record = StageRecord(**{**json.loads(marker.read_text())["record"], "status": "reused"})
            log.info(f"stage {stage} [{key}]{why}: reusing {stage_dir}")
            return record
        if retrain and stage_dir.exists():
            aside = stage_dir.with_name(f"{stage_dir.name}.replaced-{time.strftime('%Y%m%d-%H%M%S')}")
            shutil.move(str(stage_dir), str(aside))
            log.info(f"stage {stage} [{key}]: stage.retrain=true, previous result moved to {aside}")
        reason = "resuming an interrupted training" if (stage_dir / "checkpoints" / "last.ckpt").exists() else "not in the cache"
        log.info(f"stage {stage} [{key}]{why}: {reason}, training it now -> {stage_dir}")
        t0 = time.perf_counter()
        try:
            train(cfg, stage_dir, overrides)   # its overrides: a stage with stages of its own (ours_teacher) needs them
        except BaseException:  # Ctrl-C too: a folder without a checkpoint holds nothing to resume from
            if not has_checkpoint(stage_dir):
                shutil.rmtree(stage_dir, ignore_errors=True)
            raise
        record = StageRecord(stage, key, str(stage_dir), str(stage_dir / "weights.pt"), "trained",
                             round(time.perf_counter() - t0, 2))
        atomic_write_json(marker, {"record": record.to_dict(), "config": OmegaConf.to_container(cfg, resolve=True)})
        return record
