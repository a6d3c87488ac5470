"""pipeline=ours_distilled: the paper-shaped Ours (the ours_teacher stage) distilled into another generator."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import ConfigError, compose
from ulrzoo.core.io import safe_torch_load
from ulrzoo.train.losses import combine, distillation_kl
from ulrzoo.train.run import build_module, execute, resolve_stages

NATIVE = ["+pipeline=ours_distilled", "+seg=deeplab", "sr=rrdb_native", "scale=medium"]


def test_distillation_kl_against_a_hand_computation():
    rng = np.random.default_rng(0)
    s, t = rng.normal(size=(2, 5, 3, 4)), rng.normal(size=(2, 5, 3, 4))
    temperature = 2.0

    def softmax(x):
        e = np.exp(x - x.max(1, keepdims=True))
        return e / e.sum(1, keepdims=True)
    p_t, p_s = softmax(t / temperature), softmax(s / temperature)
    expected = (p_t * (np.log(p_t) - np.log(p_s))).sum(1).mean() * temperature ** 2
    student = torch.tensor(s, requires_grad=True)
    teacher = torch.tensor(t, requires_grad=True)
    loss = distillation_kl(student, teacher, temperature)
    assert loss.item() == pytest.approx(expected, rel=1e-9)
    loss.backward()
    assert student.grad is not None and teacher.grad is None        # only the student learns
    assert distillation_kl(teacher.detach(), teacher.detach(), 3.0).item() == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="at HR"):
        distillation_kl(student, teacher[:, :, :2])


def test_the_teacher_is_the_paper_shaped_ours_sharing_the_students_hr_seg_stage():
    plan = Plan.from_config(compose(NATIVE), NATIVE)
    assert plan.parts["teacher"].source == "stage" and not plan.parts["teacher"].trains
    stages = plan.stage_plans()
    teacher = compose(list(stages["teacher"].overrides))
    assert "sr=rrdb_native" not in stages["teacher"].overrides and "scale=medium" in stages["teacher"].overrides
    assert teacher.pipeline.name == "ours_teacher" and teacher.pipeline.is_stage
    assert teacher.sr.in_size == 32 and teacher.disc.num_classes == teacher.num_classes   # RRDB 32 -> 128, SAD
    assert teacher.pipeline.weights == compose(["+pipeline=ours", "+seg=deeplab"]).pipeline.weights   # ours' recipe
    assert "kd" not in Plan.from_config(teacher).recipe.weights
    teacher_stages = Plan.from_config(teacher, list(stages["teacher"].overrides)).stage_plans()
    assert teacher_stages["seg"].key == stages["seg"].key            # one hr_seg stage for teacher and student
    assert teacher_stages["sr"].key != stages["sr"].key              # each generator its own SR stage
    other_seed = Plan.from_config(compose([*NATIVE, "seed=1"]), [*NATIVE, "seed=1"]).stage_plans()
    assert other_seed["teacher"].key != stages["teacher"].key


def test_distillation_needs_a_teacher_stage():
    with pytest.raises(ConfigError, match="teacher_from=hr_sg"):
        Plan.from_config(compose([*NATIVE, "pipeline.teacher_from=hr_sg"]))
    plain = Plan.from_config(compose([*NATIVE, "pipeline.weights.kd=0"]))
    assert "teacher" not in plain.parts and "kd" not in plain.recipe.weights


def test_a_tiny_distilled_run_trains_its_teacher_once_and_scores_its_logits(tiny_cfg, tmp_path):
    cfg, over = tiny_cfg("ours_distilled", "deeplab", tmp_path, "sr=rrdb_native", "scale.native_sr_out=16",
                         "afe=timm")
    results = execute(cfg, tmp_path / "run", over)
    assert results["stages"]["teacher"]["status"] == "trained" and results["test"]["images"] == 4
    teacher_dir = results["stages"]["teacher"]["dir"]
    assert safe_torch_load(f"{teacher_dir}/weights.pt")["config"]["sr"]["in_size"] == 8      # paper-shaped
    saved = safe_torch_load(tmp_path / "run" / "weights.pt")
    assert {"sr", "seg"} <= set(saved) and not any(k.startswith("teacher") for k in saved)

    stages = resolve_stages(cfg, over)
    assert stages["teacher"].status == "reused"                    # trained once, reused by the next run
    module = build_module(cfg, stages)
    module.train()
    assert not module.teacher.training and not any(p.requires_grad for p in module.teacher.parameters())
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    torch.manual_seed(0)
    _, logits, terms = module.generator_terms(batch)
    with torch.no_grad():
        _, teacher_hr = module.teacher(batch["lr"])
    assert logits.shape[-1] == 16 and teacher_hr.shape[-1] == 32      # the student's logits at 16, upsampled
    student_hr = module.model.upsample_logits(logits)
    assert terms["kd"].item() == pytest.approx(distillation_kl(student_hr, teacher_hr, 2.0).item(), rel=1e-6)
    total = combine(terms, module.recipe.sr_weights, 0.3, module.recipe.seg_weights)
    by_hand = 0.7 * (0.5 * terms["l2"] + 0.01 * terms["fea"] + 0.01 * terms["adv"]) + 0.3 * (terms["ce"] + terms["kd"])
    assert total.item() == pytest.approx(by_hand.item(), rel=1e-6)
