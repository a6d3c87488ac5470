"""The one LightningModule of ulrzoo: the losses and the optimisation around the deployable ``ULRModel``.

A pipeline (pp, fjl, ours, ...) is not a subclass but a ``Recipe`` (ulrzoo.config.plan): which parts train, which
loss terms are weighted how, and whether a discriminator plays. Loss terms with weight 0 are never computed.
GAN recipes (a discriminator is present) use manual optimization: generator step, then discriminator step.
The forward is ``ulrzoo.inference.model.ULRModel``'s, the one every inference path runs; the qualitative grid and
the test samples are captured by ``ulrzoo.train.callbacks.SampleGrid`` from what the val/test steps return.
"""

from __future__ import annotations

from collections.abc import Callable

import lightning as L
import torch
from torch import nn
from torchmetrics.image import PeakSignalNoiseRatio

from ulrzoo.config.plan import LOSS_TERMS, Recipe
from ulrzoo.data.degrade import resize
from ulrzoo.inference.model import ULRModel
from ulrzoo.metrics.semantic import SegMetrics
from ulrzoo.metrics.suite import TestMetrics
from ulrzoo.models.disc import Discriminator
from ulrzoo.train import losses

__all__ = ["Recipe", "ULRPipeline", "hr_at_sr_size"]


def hr_at_sr_size(hr: torch.Tensor, sr_img: torch.Tensor, method: str = "bicubic") -> torch.Tensor:
    """The HR batch at the SR image's size: what every SR-side loss, the discriminator's real side and the image
    metrics compare the SR image with. ``hr`` itself when the sizes agree (every paper-shaped model); else
    ulrzoo's antialiased resize (PIL's filters, clamped to [0, 1]): a native-16x16 generator (``sr=rrdb_native``)
    outputs ``scale.native_sr_out`` px, less than HR. ``method="area"`` for label maps as one-hot (the SAD's
    real condition)."""
    size = tuple(sr_img.shape[-2:])
    return hr if tuple(hr.shape[-2:]) == size else resize(hr, size, method)


def default_optimizer(params) -> torch.optim.Optimizer:
    """The paper's optimiser (Adam 1e-4, betas 0.9/0.999); the config passes its own (`optim`, a _partial_)."""
    return torch.optim.Adam(params, lr=1e-4, betas=(0.9, 0.999))


class ULRPipeline(L.LightningModule):
    """SR + segmentation composed from parts; which of them train is the recipe's business.

    Args:
        sr: the SR network (input: the LR image bicubic-upsampled to `sr_in_size`), a fixed
            upsampler (PP) or nn.Identity (the HR segmenter stage).
        seg: the segmenter (logits at the SR output size), or None (SR pretraining).
        disc: discriminator, RGB (num_classes=0) or segmentation-aware; None for non-GAN recipes.
        afe: frozen feature extractor for the feature / perceptual terms; None when unused.
        teacher: a trained, frozen ``ULRModel`` (the ours_teacher stage) whose HR logits on the same input the
            distillation term (kd) scores the student's against, at ``kd_temperature``; None when unused.
        use_depth: pass the depth frame of each sample to the segmenter (RGB-D backbones, data.depth=true).
        test_metric_args: extra TestMetrics arguments (lpips_weights, fid_weights: local backbone files).
        out_size: the label maps' size (``scale.hr``): ``ULRModel`` upsamples the logits to it when the SR image
            is smaller (``sr=rrdb_native``). Then CE, the boundary term and every segmentation metric use the
            logits at HR against the HR label, while the SR-side terms, the discriminator and the image metrics
            (PSNR, SSIM, LPIPS, FID, MPICD, val/psnr) compare the SR image with the HR image resized to the SR
            size (``hr_at_sr_size``; results.json says so in ``test.image_metrics_at``).
    """

    def __init__(
        self,
        sr: nn.Module,
        seg: nn.Module | None,
        recipe: Recipe,
        disc: nn.Module | None = None,
        afe: nn.Module | None = None,
        sr_in_size: int | None = None,
        num_classes: int = 14,
        ignore_index: int = 255,
        count_background: bool = True,
        optimizer: Callable[..., torch.optim.Optimizer] = default_optimizer,
        use_depth: bool = False,
        test_metric_args: dict | None = None,
        out_size: int | None = None,
        teacher: nn.Module | None = None,
        kd_temperature: float = 1.0,
    ) -> None:
        super().__init__()
        self.model = ULRModel(sr, seg, sr_in_size, use_depth=use_depth, out_size=out_size)
        self.disc, self.afe = disc, afe
        self.teacher, self.kd_temperature = teacher, float(kd_temperature)
        self.recipe = recipe
        self.num_classes, self.ignore_index = num_classes, ignore_index
        self.optimizer = optimizer
        self.automatic_optimization = disc is None

        for name in ("sr", "seg"):
            part = getattr(self, name)
            if part is not None and name not in recipe.train:
                part.requires_grad_(False)
        for frozen in (afe, teacher):
            if frozen is not None:
                frozen.requires_grad_(False)
        if "seg" in recipe.train and seg is None:
            raise ValueError(f"recipe {recipe.name} trains 'seg' but no segmenter was given")
        if "kd" in recipe.seg_weights and teacher is None:
            raise ValueError(f"recipe {recipe.name} weights the distillation term (kd) but no teacher was given")

        metric_args = dict(num_classes=num_classes, ignore_index=ignore_index, count_background=count_background)
        self.scores_sr = not isinstance(sr, nn.Identity)
        self.val_seg = SegMetrics(**metric_args)
        self.val_psnr = PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3), reduction="elementwise_mean")
        self.test_metrics = TestMetrics(**metric_args, score_images=self.scores_sr, **(test_metric_args or {}))
        self.test_results: dict = {}
        self.train()  # puts the frozen parts in eval mode from the start

    # the deployable parts live in self.model (ULRModel); these names read them
    sr = property(lambda self: self.model.sr)
    seg = property(lambda self: self.model.seg)
    sr_in_size = property(lambda self: self.model.sr_in_size)
    use_depth = property(lambda self: self.model.use_depth)

    # ---- the deployable path: only the LR image goes in -------------------------------------------
    def super_resolve(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.super_resolve(x)

    def segment(self, image: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        return self.model.segment(image, depth)

    def forward(self, x: torch.Tensor, depth: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """x: the LR image (B,3,h,w) in [0,1] (the HR image for the HR stage), optionally its depth frame
        (B,1,h,w) -> (SR image, logits or None): ``ULRModel.forward``."""
        return self.model(x, depth)

    def _input(self, batch: dict) -> torch.Tensor:
        return batch["hr"] if self.recipe.input == "hr" else batch["lr"]

    def _depth(self, batch: dict) -> torch.Tensor | None:
        """The depth frame the sensor gives at the input's resolution (ULR for LR pipelines), if used."""
        if not self.use_depth:
            return None
        return batch["depth_hr"] if self.recipe.input == "hr" else batch["depth_lr"]

    # ---- frozen parts stay in eval mode (no BatchNorm statistics drift) ------------------------------
    def frozen_parts(self) -> list[nn.Module]:
        parts = [getattr(self, n) for n in ("sr", "seg") if getattr(self, n) is not None and n not in self.recipe.train]
        return parts + [m for m in (self.afe, self.teacher) if m is not None]

    def train(self, mode: bool = True):
        super().train(mode)
        for part in self.frozen_parts():
            part.eval()
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for name in self.recipe.train for p in getattr(self, name).parameters() if p.requires_grad]

    # ---- training ---------------------------------------------------------------------------------
    def _fake_condition(self, logits: torch.Tensor | None) -> torch.Tensor | None:
        """The SAD's fake condition: softmax of the segmenter's own logits (at the SR image's size)."""
        if self.disc is None or self.disc.num_classes == 0:
            return None
        return torch.softmax(logits, dim=1)

    def _real_condition(self, label: torch.Tensor, sr_img: torch.Tensor) -> torch.Tensor | None:
        """The SAD's real condition: the one-hot HR label, area-resized to the SR image's size when smaller."""
        if self.disc is None or self.disc.num_classes == 0:
            return None
        return hr_at_sr_size(Discriminator.one_hot(label, self.num_classes, self.ignore_index), sr_img, "area")

    def generator_terms(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None, dict[str, torch.Tensor]]:
        """Forward pass and every loss term the recipe weights (and no other).

        -> (SR image, the segmenter's own logits at the SR image's size (None without one), terms). CE and the
        boundary term score those logits upsampled to HR (``ULRModel.upsample_logits``) against the HR label;
        the SR-side terms compare the SR image with the HR image at its size (``hr_at_sr_size``)."""
        label = batch["label"]
        with torch.set_grad_enabled(torch.is_grad_enabled() and "sr" in self.recipe.train):
            sr_img = self.super_resolve(self._input(batch))
        hr = hr_at_sr_size(batch["hr"], sr_img)
        logits = self.model.segment_at_input(sr_img, self._depth(batch)) if self.seg is not None else None
        logits_hr = self.model.upsample_logits(logits) if logits is not None else None
        terms: dict[str, torch.Tensor] = {}
        if self.recipe.alpha > 0:
            terms["ce"] = losses.cross_entropy(logits_hr, label, self.ignore_index)
        w = self.recipe.sr_weights
        features = None
        if any(LOSS_TERMS[k].needs == "afe" for k in w):
            with torch.no_grad():
                f_real = self.afe(hr)
            features = (f_real, self.afe(sr_img))
        for name in w:  # every SR-side term of plan.LOSS_TERMS has its computation here
            if name == "l1":
                terms[name] = losses.pixel_l1(sr_img, hr)
            elif name == "l2":
                terms[name] = losses.pixel_l2(sr_img, hr)
            elif name == "fea":
                terms[name] = losses.feature_loss(*features)
            elif name == "percep":
                terms[name] = losses.perceptual_l1(*features)
            elif name == "adv":
                terms[name] = losses.generator_adv_loss(self.disc(sr_img, self._fake_condition(logits)))
        if "boundary" in self.recipe.seg_weights:
            terms["boundary"] = losses.boundary_cross_entropy(logits_hr, label, self.ignore_index)
        if "kd" in self.recipe.seg_weights:
            with torch.no_grad():
                _, teacher_hr = self.teacher(self._input(batch), self._depth(batch))
            terms["kd"] = losses.distillation_kl(logits_hr, teacher_hr, self.kd_temperature)
        return sr_img, logits, terms

    def training_step(self, batch: dict, batch_idx: int):
        if self.disc is not None:
            # Frozen before the generator's forward, not only before its backward: a discriminator that requires
            # grad while the adversarial term is built puts its (spectral-normed) weights into the generator's
            # graph, and the backward then computes their gradients for nothing (~8% of a quick FJL-SAM step).
            self.disc.requires_grad_(False)
        sr_img, logits, terms = self.generator_terms(batch)
        losses.check_finite(terms, self.global_step)
        loss = losses.combine(terms, self.recipe.sr_weights, self.recipe.alpha, self.recipe.seg_weights)
        bs = batch["hr"].shape[0]
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()}, batch_size=bs)
        self.log("train/loss", loss.detach(), prog_bar=True, batch_size=bs)
        if self.automatic_optimization:
            return loss

        opt_g, opt_d = self.optimizers()
        opt_g.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        opt_g.step()
        self.disc.requires_grad_(True)

        fake_cond = self._fake_condition(logits)
        d_real = self.disc(hr_at_sr_size(batch["hr"], sr_img), self._real_condition(batch["label"], sr_img))
        d_fake = self.disc(sr_img.detach(), None if fake_cond is None else fake_cond.detach())
        d_loss = losses.discriminator_loss(d_real, d_fake)
        losses.check_finite({"disc": d_loss}, self.global_step)
        opt_d.zero_grad(set_to_none=True)
        self.manual_backward(d_loss)
        opt_d.step()
        self.log("train/disc", d_loss.detach(), prog_bar=True, batch_size=bs)

    def configure_optimizers(self):
        params = self.trainable_parameters()
        if not params:
            raise ValueError(f"recipe {self.recipe.name}: nothing to train (parts {self.recipe.train} are all frozen)")
        opt_g = self.optimizer(params)
        if self.disc is None:
            return opt_g
        return [opt_g, self.optimizer(self.disc.parameters())]

    # ---- evaluation -------------------------------------------------------------------------------
    def _predict(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None]:
        sr_img, logits = self(self._input(batch), self._depth(batch))
        return sr_img, (logits.argmax(1) if logits is not None else None)

    def validation_step(self, batch: dict, batch_idx: int) -> dict:
        sr_img, pred = self._predict(batch)
        if pred is not None:
            self.val_seg.update(pred, batch["label"])
        if self.scores_sr:
            self.val_psnr.update(sr_img.clamp(0, 1), hr_at_sr_size(batch["hr"], sr_img))
        return {"sr": sr_img, "pred": pred}  # for the callbacks (the qualitative grid)

    def on_validation_epoch_end(self) -> None:
        if self.seg is not None:
            m = self.val_seg.compute()
            self.log("val/mIoU", float(m["mIoU"]), prog_bar=True, sync_dist=False)
            self.log("val/mAcc", float(m["mAcc"]), sync_dist=False)
            self.val_seg.reset()
        if self.scores_sr:
            self.log("val/psnr", self.val_psnr.compute(), prog_bar=self.seg is None)
            self.val_psnr.reset()

    def on_test_epoch_start(self) -> None:
        self.test_results, self._test_images, self._sr_size = {}, 0, None

    def test_step(self, batch: dict, batch_idx: int) -> dict:
        sr_img, pred = self._predict(batch)
        # image metrics against HR at the SR image's size; pred (from the logits at HR) against the HR label
        self.test_metrics.update(sr_img, hr_at_sr_size(batch["hr"], sr_img), pred, batch["label"])
        self._test_images += batch["hr"].shape[0]
        self._sr_size = (tuple(sr_img.shape[-2:]), tuple(batch["hr"].shape[-2:]))
        return {"sr": sr_img, "pred": pred}  # for the callbacks (the test samples)

    def on_test_epoch_end(self) -> None:
        images = self.trainer.strategy.reduce(torch.tensor(float(self._test_images), device=self.device),
                                              reduce_op="sum")  # all ranks' share under DDP
        results: dict = {"images": int(images), **self.test_metrics.compute(with_segmentation=self.seg is not None)}
        self.test_metrics.reset()
        if self.scores_sr and self._sr_size is not None and self._sr_size[0] != self._sr_size[1]:
            (h, w), (hh, hw) = self._sr_size
            results["image_metrics_at"] = (f"the SR image's size, {h}x{w}: PSNR/SSIM/LPIPS/FID compare it with the "
                                           f"{hh}x{hw} HR image resized to {h}x{w} (antialiased bicubic), MPICD uses "
                                           f"the labels at {h}x{w} (nearest); segmentation metrics are at {hh}x{hw}")
        for key in ("mIoU", "mAcc", "psnr", "ssim"):
            if isinstance(results.get(key), float):
                self.log(f"test/{key}", results[key])
        self.test_results = results

    # ---- checkpoints hold what trains, not the frozen extractor (RADIO-g alone is > 1 GB) or teacher --------
    FROZEN = ("afe", "teacher")   # loaded from their own files, never trained here

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        prefixes = tuple(f"{name}." for name in self.FROZEN)
        checkpoint["state_dict"] = {k: v for k, v in checkpoint["state_dict"].items() if not k.startswith(prefixes)}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["state_dict"] = self.with_frozen_parts(checkpoint["state_dict"])

    def with_frozen_parts(self, state_dict: dict) -> dict:
        """A checkpoint's state dict completed with this module's own frozen parts' weights (extractor, teacher)."""
        out = dict(state_dict)
        for name in self.FROZEN:
            if (part := getattr(self, name)) is not None:
                out.update({f"{name}.{k}": v for k, v in part.state_dict().items()})
        return out

    # ---- what later runs reuse --------------------------------------------------------------------
    def export_weights(self) -> dict:
        """The trained parts only (no discriminator, no frozen extractor): what a stage hands on."""
        out = {}
        for name in ("sr", "seg"):
            part = getattr(self, name)
            if part is not None and any(True for _ in part.state_dict()):
                out[name] = {k: v.detach().cpu() for k, v in part.state_dict().items()}
        return out

