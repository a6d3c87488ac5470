"""Tests that build a module with `stages={}` (no stage cache) build every stage-fed part fresh instead."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

# The AFE of `ours` at the quick scale is the hr_seg stage's segmenter (afe=hr_seg); without stages it is the
# random timm network (afe=timm) it was before.
FRESH_AFE = "afe=timm"


def no_stage(cfg: DictConfig) -> list[str]:
    """Overrides that build fresh every part `cfg` would load from a stage: sr/seg from init, the AFE from timm."""
    over = [f"pipeline.{part}_from=init" for part in ("sr", "seg") if cfg.pipeline[f"{part}_from"] == "stage"]
    return over + ([FRESH_AFE] if OmegaConf.select(cfg, "afe.from_stage", default=None) else [])
