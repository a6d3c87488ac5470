"""Tests that build a module with `stages={}` (no stage cache) build every stage-fed part fresh instead."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

# The AFE of `ours` at the quick scale is the hr_seg stage's segmenter (afe=hr_seg); without stages it is the
# random timm network (afe=timm) it was before.
FRESH_AFE = "afe=timm"


def no_stage(cfg: DictConfig) -> list[str]:
    """Overrides that build fresh every part `cfg` would load from a stage: sr/seg from init, the AFE from timm."""
    over = [f"pipeline.{part}_from=init" for part in ("sr", "seg") if cfg.pipeline[f"{part}_from"] == "stage"]
    return over + ([FRESH_AFE] if OmegaConf.select(cfg, "afe.from_stage", default=None) else [])


def fresh_teacher(cfg: DictConfig, overrides: list[str], folder: Path) -> dict:
    """``{"teacher": StageRecord}`` for a run that distils (pipeline=ours_distilled), else ``{}``: the teacher
    stage's model with fresh (untrained) parts, written as the stage's weights.pt in ``folder`` -- what
    build_module loads, without training the stage."""
    from ulrzoo.config.plan import Plan
    from ulrzoo.config.stages import StageRecord
    from ulrzoo.config.validation import compose
    from ulrzoo.core.io import atomic_torch_save
    from ulrzoo.inference.model_file import run_weights_file
    from ulrzoo.train.run import build_module

    plan = Plan.from_config(cfg, overrides)
    if not plan.builds("teacher"):
        return {}
    stage = plan.stage_plans()["teacher"]
    teacher_cfg = compose(list(stage.overrides))
    fresh = [*stage.overrides, *no_stage(teacher_cfg)]
    fresh_cfg = compose(fresh)
    module = build_module(fresh_cfg, stages={})
    weights = folder / f"{stage.name}-fresh" / "weights.pt"
    weights.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save(weights, run_weights_file(module.export_weights(), fresh_cfg, fresh))
    return {"teacher": StageRecord(stage.name, stage.key, str(weights.parent), str(weights), "trained", 0.0)}
