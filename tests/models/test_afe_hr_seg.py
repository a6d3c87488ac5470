"""afe=hr_seg: the hr_seg stage's encoder as the frozen feature extractor of L_fea (not in the paper)."""

from __future__ import annotations

import pytest
import torch

from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import ConfigError, compose
from ulrzoo.core.io import safe_torch_load
from ulrzoo.inference.parts import instantiate_part as build
from ulrzoo.models.afe import SegmenterFeatures
from ulrzoo.train.run import build_module, execute, resolve_stages


@pytest.mark.parametrize("seg", ["deeplab", "sam", "dformer"])
def test_every_backbone_gives_encoder_features(seg):
    cfg = compose(["+pipeline=ours", f"+seg={seg}", "afe=hr_seg"])
    plan = Plan.from_config(cfg)
    assert plan.parts["afe"].source == "stage" and plan.stage_parts["afe"] == "hr_seg"
    afe = SegmenterFeatures(build(cfg.seg))
    features = afe(torch.rand(2, 3, 64, 64))
    assert features.ndim == 4 and features.shape[0] == 2 and features.shape[-1] <= 16


def test_the_stage_encoder_is_loaded_frozen_in_eval_mode_and_left_out_of_weights_pt(tiny_cfg, tmp_path):
    cfg, over = tiny_cfg("ours", "deeplab", tmp_path, "afe=hr_seg")
    stages = resolve_stages(cfg, over)
    module = build_module(cfg, stages)
    stage_seg = safe_torch_load(stages["afe"].weights)["seg"]
    assert isinstance(module.afe, SegmenterFeatures)
    for key, value in module.afe.segmenter.state_dict().items():
        assert torch.equal(value, stage_seg[key]), key
    module.train()
    assert not module.afe.training and not module.afe.segmenter.training
    assert not any(p.requires_grad for p in module.afe.parameters())
    afe_ids = {id(p) for p in module.afe.parameters()}
    assert not any(id(p) in afe_ids for p in module.trainable_parameters())
    # the extractor is the stage's copy, not the segmenter being fine-tuned
    assert module.afe.segmenter is not module.seg
    results = execute(cfg, tmp_path / "run", over)
    saved = safe_torch_load(tmp_path / "run" / "weights.pt")
    assert not any(key.startswith("afe") for key in saved) and {"sr", "seg"} <= set(saved)
    assert not any(key.startswith(("afe.", "segmenter.")) for part in ("sr", "seg") for key in saved[part])
    assert results["test"]["images"] == 4


def test_from_another_stage_is_refused():
    with pytest.raises(ConfigError, match="afe.from_stage=sr_pretrain"):
        Plan.from_config(compose(["+pipeline=ours", "+seg=deeplab", "afe=hr_seg", "afe.from_stage=sr_pretrain"]))
