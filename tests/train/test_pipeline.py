"""Every pipeline x backbone: one training step and a test pass, at batch 1 and 2, with the recipe's rules checked.

Stage sources are replaced by fresh parts here (pipeline.sr_from/seg_from=init): stages have their own tests.
"""

from __future__ import annotations

import copy

import lightning as L
import pytest
import torch
from hydra.utils import instantiate

from ulrzoo.config.compose import choices
from ulrzoo.config.plan import PIPELINES
from ulrzoo.train.losses import NonFiniteLossError, check_finite, combine
from ulrzoo.train.run import build_module

from helpers.stages import FRESH_AFE, fresh_teacher

SEGS = tuple(choices("seg"))  # every backbone in conf/seg/

EXPECTED_TERMS = {
    "pp": {"ce"}, "sr_pp": {"ce"}, "mmt_sr": {"ce"}, "mmt_seg": {"ce"},
    "fjl": {"ce", "l2", "fea", "adv"}, "ours": {"ce", "l2", "fea", "adv"}, "ours_distilled": {"ce", "l2", "fea", "adv", "kd"},
    "hr_seg": {"ce"}, "sr_pretrain": {"l1", "percep", "adv"},
}


STAGE_FED = {"pp": ("seg",), "sr_pp": ("sr", "seg"), "mmt_sr": ("sr", "seg"), "mmt_seg": ("sr", "seg"),
             "fjl": ("sr", "seg"), "ours": ("sr", "seg"), "ours_distilled": ("sr", "seg"), "hr_seg": (), "sr_pretrain": ()}


def _no_stage(pipeline: str) -> list[str]:
    """Build the parts a pipeline would take from its stages fresh instead (ours' AFE too: afe=timm; the
    distilled run's teacher: ``fresh_teacher``)."""
    return [f"pipeline.{part}_from=init" for part in STAGE_FED[pipeline]] + ([FRESH_AFE] if pipeline.startswith("ours") else [])


def _snapshot(module: torch.nn.Module | None) -> dict:
    return {} if module is None else {k: v.detach().clone() for k, v in module.state_dict().items()}


def _changed(before: dict, module: torch.nn.Module | None) -> bool:
    if module is None:
        return False
    after = module.state_dict()
    return any(not torch.equal(before[k], after[k]) for k in before if before[k].is_floating_point())


@pytest.mark.parametrize("batch_size", [1, 2])
@pytest.mark.parametrize("seg", SEGS)
@pytest.mark.parametrize("pipeline", PIPELINES + ("hr_seg", "sr_pretrain"))
def test_one_step_and_test_pass(pipeline, seg, batch_size, tmp_path, tiny_cfg):
    cfg, overrides = tiny_cfg(pipeline, seg, tmp_path, *_no_stage(pipeline), batch_size=batch_size)
    L.seed_everything(0)
    module = build_module(cfg, stages=fresh_teacher(cfg, overrides, tmp_path))
    datamodule = instantiate(cfg.data)
    batch = next(iter((datamodule.setup("fit"), datamodule.train_dataloader())[1]))

    _, _, terms = module.generator_terms(batch)
    assert set(terms) == EXPECTED_TERMS[pipeline]
    assert all(torch.isfinite(t) for t in terms.values())
    if module.disc is not None:  # SAD sees image + C class maps, the RGB discriminator the image only
        assert module.disc.num_classes == (cfg.num_classes if pipeline.startswith("ours") else 0)

    before = {n: _snapshot(getattr(module, n)) for n in ("sr", "seg", "disc")}
    trainer = L.Trainer(fast_dev_run=1, accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_checkpointing=False, enable_model_summary=False)
    if module.recipe.train:
        trainer.fit(module, datamodule=datamodule)
        for name in ("sr", "seg"):
            assert _changed(before[name], getattr(module, name)) == (name in module.recipe.train), name
        if module.disc is not None:
            assert _changed(before["disc"], module.disc)
    trainer.test(module, datamodule=datamodule, verbose=False)
    res = module.test_results
    if module.seg is not None:
        assert 0.0 <= res["mIoU"] <= 1.0 and len(res["per_class_iou"]) == cfg.num_classes
        assert res["images"] == batch_size  # fast_dev_run: one test batch
    else:
        assert res["psnr"] > 0


@pytest.mark.parametrize("pipeline", ["mmt_sr", "mmt_seg"])
def test_frozen_part_keeps_batchnorm_statistics(pipeline, tmp_path, tiny_cfg):
    """A frozen segmenter/SR stays in eval mode while the other part trains."""
    cfg, _ = tiny_cfg(pipeline, "deeplab", tmp_path, *_no_stage(pipeline))
    module = build_module(cfg, stages={})
    module.train()
    frozen = module.seg if pipeline == "mmt_sr" else module.sr
    assert not any(m.training for m in frozen.modules())
    assert not any(p.requires_grad for p in frozen.parameters())
    stats = {k: v.clone() for k, v in module.seg.state_dict().items() if "running_mean" in k}
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    module.generator_terms(next(iter(datamodule.train_dataloader())))
    changed = any(not torch.equal(v, module.seg.state_dict()[k]) for k, v in stats.items())
    assert changed == (pipeline == "mmt_seg")


def test_ours_total_loss_matches_the_paper_formula(tmp_path, tiny_cfg):
    """L = (1-a)(l1 L2 + l2 L_fea + l3 L_adv) + a CE with the paper's weights, recomputed by hand."""
    cfg, _ = tiny_cfg("ours", "deeplab", tmp_path, *_no_stage("ours"))
    module = build_module(cfg, stages={})
    assert module.recipe.alpha == 0.3 and module.recipe.weights == {"l2": 0.5, "fea": 0.01, "adv": 0.01}
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    _, _, terms = module.generator_terms(next(iter(datamodule.train_dataloader())))
    expected = 0.7 * (0.5 * terms["l2"] + 0.01 * terms["fea"] + 0.01 * terms["adv"]) + 0.3 * terms["ce"]
    assert torch.allclose(combine(terms, module.recipe.sr_weights, module.recipe.alpha), expected)


def test_nan_loss_stops_training_naming_step_and_term(tmp_path, tiny_cfg):
    cfg, _ = tiny_cfg("fjl", "deeplab", tmp_path, *_no_stage("fjl"))
    module = build_module(cfg, stages={})
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = copy.deepcopy(next(iter(datamodule.train_dataloader())))
    batch["hr"][0, 0, 0, 0] = float("nan")  # the L2 target is corrupt
    _, _, terms = module.generator_terms(batch)
    with pytest.raises(NonFiniteLossError) as err:
        check_finite(terms, step=7)
    assert "step 7" in str(err.value) and "l2" in str(err.value)


def test_nan_during_fit_raises(tmp_path, tiny_cfg):
    cfg, _ = tiny_cfg("mmt_seg", "deeplab", tmp_path, *_no_stage("mmt_seg"), "optim.lr=1e20")
    module = build_module(cfg, stages={})
    trainer = L.Trainer(max_steps=20, accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_checkpointing=False, limit_val_batches=0, enable_model_summary=False)
    with pytest.raises(NonFiniteLossError, match=r"step \d+.*ce"):
        trainer.fit(module, datamodule=instantiate(cfg.data))


def test_depth_reaches_the_rgbd_segmenter(tmp_path, tiny_cfg):
    """ours x dformer with data.depth=true: one step trains, and the ULR depth frame changes the logits."""
    cfg, _ = tiny_cfg("ours", "dformer", tmp_path, *_no_stage("ours"), "data.depth=true")
    module = build_module(cfg, stages={})
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    assert batch["depth_lr"].shape[-2:] == (16, 16) and batch["depth_hr"].shape[-2:] == (32, 32)
    module.eval()
    with torch.no_grad():
        _, logits = module(batch["lr"], batch["depth_lr"])
        _, flat = module(batch["lr"], torch.zeros_like(batch["depth_lr"]))
    assert logits.shape == (2, 14, 32, 32) and not torch.allclose(logits, flat)
    trainer = L.Trainer(fast_dev_run=1, accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_checkpointing=False, enable_model_summary=False)
    trainer.fit(module, datamodule=datamodule)
    trainer.test(module, datamodule=datamodule, verbose=False)
    assert 0.0 <= module.test_results["mIoU"] <= 1.0


def _forward(module: torch.nn.Module, batch: dict, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(SR image, logits) of an eval-mode copy of `module` on `device`, returned on the CPU."""
    model = copy.deepcopy(module).to(device).eval()
    with torch.no_grad():
        sr, logits = model(batch["lr"].to(device))
    return sr.cpu(), logits.cpu()


@pytest.mark.gpu
@pytest.mark.parametrize("seg", SEGS)
def test_cuda_forward_matches_cpu(seg, tmp_path, tiny_cfg, monkeypatch):
    """The same tiny `ours` model (SR + segmenter) gives the same SR image and logits on cuda as on the CPU."""
    # TF32 keeps 10 mantissa bits (~1e-3 relative): force full float32 so 1e-4 is a fair bound
    monkeypatch.setattr(torch.backends.cuda.matmul, "allow_tf32", False)
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", False)
    cfg, _ = tiny_cfg("ours", seg, tmp_path, *_no_stage("ours"))
    L.seed_everything(0)
    module = build_module(cfg, stages={})
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    sr_cpu, logits_cpu = _forward(module, batch, "cpu")
    sr_gpu, logits_gpu = _forward(module, batch, "cuda")
    assert logits_cpu.shape == (2, cfg.num_classes, 32, 32) and torch.isfinite(logits_cpu).all()
    torch.testing.assert_close(sr_gpu, sr_cpu, rtol=0, atol=1e-4)
    torch.testing.assert_close(logits_gpu, logits_cpu, rtol=0, atol=1e-4)
