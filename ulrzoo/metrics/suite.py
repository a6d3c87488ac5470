"""Everything a test pass scores: semantic (one global confusion matrix), region, boundary, image, colour.

Validation only needs mIoU (model selection), so it uses SegMetrics alone; the test pass uses this suite.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from ulrzoo.metrics.boundary import BoundaryF
from ulrzoo.metrics.color import MPICD
from ulrzoo.metrics.image import ImageQuality
from ulrzoo.metrics.region import ARI, SegmentationCovering
from ulrzoo.metrics.semantic import SegMetrics


class TestMetrics(nn.Module):
    """Accumulates every test metric; `compute()` gives the flat dict that results.json's `test` holds.

    Args:
        score_images: score the SR output against the HR image (False when the input *is* the HR image).
        lpips_weights / fid_weights: local backbone files; without them LPIPS / FID are None with a reason.
    """

    __test__ = False  # not a pytest class

    def __init__(self, num_classes: int = 14, ignore_index: int = 255, count_background: bool = True,
                 score_images: bool = True, bf_tolerance: float = 0.0075,
                 lpips_weights: str | None = None, fid_weights: str | None = None) -> None:
        super().__init__()
        self.semantic = SegMetrics(num_classes, ignore_index, count_background)
        self.ari = ARI(ignore_index)
        self.covering = SegmentationCovering(ignore_index)
        self.boundary = BoundaryF(ignore_index, tolerance_frac=bf_tolerance)
        self.mpicd = MPICD(ignore_index)
        self.image = ImageQuality(lpips_weights=lpips_weights, fid_weights=fid_weights) if score_images else None

    @torch.no_grad()
    def update(self, sr: torch.Tensor, hr: torch.Tensor, pred: torch.Tensor | None, label: torch.Tensor) -> None:
        if pred is not None:
            for metric in (self.semantic, self.ari, self.covering, self.boundary):
                metric.update(pred, label)
        if self.image is not None:
            sr = sr.clamp(0, 1)
            self.image.update(sr, hr)
            if tuple(label.shape[-2:]) != tuple(sr.shape[-2:]):   # an SR image smaller than HR (sr=rrdb_native)
                label = F.interpolate(label[:, None].float(), size=sr.shape[-2:], mode="nearest-exact")[:, 0].long()
            self.mpicd.update(sr, label)

    def compute(self, with_segmentation: bool = True) -> dict:
        out: dict = {}
        if with_segmentation:
            out.update(self.semantic.compute())
            out.update(ARI=float(self.ari.compute()), covering=float(self.covering.compute()),
                       BF=float(self.boundary.compute()))
        if self.image is not None:
            image = self.image.compute()
            out.update(psnr=image["psnr"], ssim=image["ssim"], lpips=image["lpips"], fid=image["fid"],
                       image_metric_notes=image["reasons"], MPICD=float(self.mpicd.compute()))
        return out

    def reset(self) -> None:
        for metric in (self.semantic, self.ari, self.covering, self.boundary, self.mpicd, self.image):
            if metric is not None:
                metric.reset()
