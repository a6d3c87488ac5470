"""MPICD: mean pairwise inter-class colour distance of a super-resolved image.

ulrzoo's definition: the paper gives none (docs/FIDELITY.md).

Per image: the mean RGB colour (in [0, 1]) of the SR output over each GT class region (labelled
pixels only; classes without pixels are ignored), then the mean Euclidean distance over all pairs
of those class means. Images with fewer than two classes present are skipped. The metric is the
mean over the remaining images (higher: classes are more separable by colour).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ulrzoo.metrics.region import MeanOfImageScores

__all__ = ["MPICD", "mean_pairwise_class_color_distance"]


def mean_pairwise_class_color_distance(image: Tensor, labels: Tensor, ignore_index: int = 255) -> float:
    """MPICD of one (3, H, W) image against its (H, W) GT labels; NaN if fewer than two classes."""
    valid = labels != ignore_index
    ids = labels[valid].long()
    if ids.numel() == 0:
        return math.nan
    classes, inverse = torch.unique(ids, return_inverse=True)
    if classes.numel() < 2:
        return math.nan
    pixels = image.permute(1, 2, 0)[valid].double()                       # (N, 3)
    sums = torch.zeros(classes.numel(), 3, dtype=torch.float64, device=pixels.device)
    sums.index_add_(0, inverse, pixels)
    counts = torch.bincount(inverse, minlength=classes.numel()).double()
    means = sums / counts[:, None]
    distances = torch.pdist(means)                                        # the K(K-1)/2 pairs
    return float(distances.mean())


class MPICD(MeanOfImageScores):
    """Mean pairwise inter-class colour distance of SR outputs over GT class regions, averaged over images.

    Args:
        ignore_index: GT value of void pixels.

    ``update(sr, target)``: sr (B, 3, H, W) float RGB in [0, 1]; target (B, H, W) integer labels at
    the same H, W. ``compute()`` -> float (NaN when no image had two classes).
    """

    def update(self, sr: Tensor, target: Tensor) -> None:
        """Add the per-image MPICD of a batch (images with < 2 classes skipped)."""
        if not isinstance(sr, Tensor) or not isinstance(target, Tensor):
            raise TypeError(f"MPICD.update: sr and target must be torch.Tensor, got "
                            f"{type(sr).__name__} and {type(target).__name__}")
        if sr.dim() != 4 or sr.shape[1] != 3 or not sr.is_floating_point():
            raise ValueError(f"MPICD.update: sr must be a float (B, 3, H, W) RGB batch in [0, 1], got dtype "
                             f"{sr.dtype} shape {tuple(sr.shape)}")
        if target.dim() != 3 or target.is_floating_point() or target.dtype == torch.bool:
            raise ValueError(f"MPICD.update: target must be an integer (B, H, W) label tensor, got dtype "
                             f"{target.dtype} shape {tuple(target.shape)}")
        if sr.shape[0] != target.shape[0] or sr.shape[2:] != target.shape[1:]:
            raise ValueError(f"MPICD.update: sr {tuple(sr.shape)} and target {tuple(target.shape)} differ in "
                             f"batch or H, W; compare the SR output with labels at its resolution")
        sr = sr.detach()
        target = target.detach().to(sr.device)
        self._add(mean_pairwise_class_color_distance(image, labels, self.ignore_index)
                  for image, labels in zip(sr, target))
