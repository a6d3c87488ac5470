"""Region-agreement metrics between label maps: adjusted Rand index and segmentation covering.

Both are computed per image on the labelled (non-void) pixels and then averaged over the images
that have at least one labelled pixel (an all-void image is skipped, so it cannot turn the mean
into NaN). States are a float64 sum of per-image values plus an image count, both summed across
processes (torchmetrics' ``MeanMetric``), so DDP gives the same mean as a single process.

- ARI: ``sklearn.metrics.adjusted_rand_score(gt[valid], pred[valid])`` per image, computed here
  from a contingency table (same pair-counting formula and the same "full agreement -> 1.0"
  special case). Hand-written because no run-time library fits: scikit-learn is only a test
  dependency; torchmetrics' ``AdjustedRandScore`` pools the pixels of all images into one score (not
  per image), and its functional ``adjusted_rand_score`` overflows at 384x384 (torchmetrics 1.9.0: -0.85
  where sklearn gives 0.49 on a random 14-class 384x384 pair); products here are python ints.
- Segmentation covering (Arbelaez et al. 2011, Sec. 3.1):
  ``C(S' -> S) = 1/N * sum_{R in S} |R| * max_{R' in S'} IoU(R, R')`` with S the GT regions,
  S' the predicted regions and N the labelled area. Regions are the connected components of each
  class (8-connectivity by default, ``connectivity=4`` available), found after removing the void
  pixels from BOTH maps: a region interrupted by void pixels counts as separate pieces in GT and
  prediction alike, and prediction outside the labelled area is never looked at.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from skimage.measure import label as connected_components
from torch import Tensor
from torchmetrics.aggregation import MeanMetric

from ulrzoo.metrics.semantic import class_ids

__all__ = ["ARI", "SegmentationCovering", "as_label_maps", "adjusted_rand_index", "segmentation_covering"]


def as_label_maps(preds: Tensor, target: Tensor, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a batch and return (B, H, W) int64 numpy arrays (pred ids, target ids).

    ``preds`` may be (B, H, W) integer class ids or (B, C, H, W) scores (argmax over C).
    """
    ids = class_ids(preds, target, where)
    return ids.detach().cpu().long().numpy(), target.detach().cpu().long().numpy()


def _contingency(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense contingency table of two 1-D integer labelings (rows: a's labels, columns: b's)."""
    a_ids, a_inv = np.unique(a, return_inverse=True)
    b_ids, b_inv = np.unique(b, return_inverse=True)
    flat = a_inv.ravel().astype(np.int64) * b_ids.size + b_inv.ravel()
    return np.bincount(flat, minlength=a_ids.size * b_ids.size).reshape(a_ids.size, b_ids.size)


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index of two 1-D labelings (equal to sklearn's ``adjusted_rand_score``)."""
    n = int(labels_true.size)
    if n != labels_pred.size:
        raise ValueError(f"adjusted_rand_index: labelings differ in length ({n} vs {labels_pred.size})")
    table = _contingency(labels_true, labels_pred).astype(np.int64)
    # Pair confusion matrix from the table; python ints because tp*tn overflows int64 at 384x384.
    sum_squares = int((table ** 2).sum())
    rows_sq = int((table.sum(axis=1) ** 2).sum())
    cols_sq = int((table.sum(axis=0) ** 2).sum())
    tp = sum_squares - n
    fp = cols_sq - sum_squares   # ordered pairs together in the prediction only
    fn = rows_sq - sum_squares   # ordered pairs together in the GT only
    tn = n * n - fp - fn - sum_squares
    if fn == 0 and fp == 0:  # identical partitions (or empty): sklearn returns 1.0
        return 1.0
    return 2.0 * (tp * tn - fn * fp) / ((tp + fn) * (fn + tn) + (tp + fp) * (fp + tn))


def segmentation_covering(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, connectivity: int = 8) -> float:
    """Covering of the GT regions by the predicted regions of one (H, W) image; NaN if nothing is labelled."""
    area = int(valid.sum())
    if area == 0:
        return math.nan
    conn = {4: 1, 8: 2}[connectivity]
    # skimage labels runs of equal value; void is mapped to a dedicated background value.
    gt_regions = connected_components(np.where(valid, gt, -1), background=-1, connectivity=conn)
    pred_regions = connected_components(np.where(valid, pred, -1), background=-1, connectivity=conn)
    g = gt_regions[valid].astype(np.int64)
    p = pred_regions[valid].astype(np.int64)
    n_g, n_p = int(g.max()) + 1, int(p.max()) + 1
    gt_area = np.bincount(g, minlength=n_g)
    pred_area = np.bincount(p, minlength=n_p)
    pairs, inter = np.unique(g * n_p + p, return_counts=True)
    gi, pi = pairs // n_p, pairs % n_p
    iou = inter / (gt_area[gi] + pred_area[pi] - inter)
    best = np.zeros(n_g, dtype=np.float64)
    np.maximum.at(best, gi, iou)  # predicted regions that do not touch R have IoU 0
    return float((gt_area * best).sum() / area)


class MeanOfImageScores(MeanMetric):
    """Mean of per-image scores on torchmetrics' ``MeanMetric`` (float64 sum and count, DDP-summed).

    NaN scores (images that cannot be scored) are dropped (``nan_strategy="ignore"``).
    ``compute()`` returns a python float, NaN when no image was scored.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, ignore_index: int = 255, **kwargs: Any) -> None:
        kwargs.setdefault("nan_strategy", "ignore")
        super().__init__(**kwargs)
        self.ignore_index = int(ignore_index)
        # float64 states (the default dtype would be float32): a sum over thousands of images.
        self.set_dtype(torch.float64)

    @property
    def count(self) -> Tensor:
        """Number of scored images (the MeanMetric weight)."""
        return self.weight

    def _add(self, values) -> None:
        scores = torch.tensor([float(v) for v in values], dtype=torch.float64, device=self.device)
        MeanMetric.update(self, scores)

    def compute(self) -> float:  # type: ignore[override]
        """Mean over scored images as a python float (NaN when no image was scored)."""
        if float(self.weight) == 0:
            return math.nan
        return float(super().compute())


class _PerImageMean(MeanOfImageScores):
    """A label-map metric scored per image (void removed) and averaged."""

    def _score(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
        raise NotImplementedError

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Score each image of a (B, H, W) batch; images without labelled pixels are skipped."""
        pred, gt = as_label_maps(preds, target, type(self).__name__ + ".update")
        self._add(self._score(p, g, g != self.ignore_index) for p, g in zip(pred, gt)
                  if (g != self.ignore_index).any())


class ARI(_PerImageMean):
    """Adjusted Rand index between prediction and GT label maps, per image (void removed), averaged.

    Args:
        ignore_index: GT value of void pixels, removed from both maps before comparing.

    ``update(preds, target)``: preds (B, H, W) class ids or (B, C, H, W) scores; target (B, H, W).
    ``compute()`` -> float (NaN when no image had a labelled pixel).
    """

    def _score(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
        return adjusted_rand_index(gt[valid], pred[valid])


class SegmentationCovering(_PerImageMean):
    """Segmentation covering of GT regions by predicted regions (Arbelaez et al. 2011), averaged over images.

    Regions are connected components of each class label (``connectivity`` 8 by default, or 4),
    computed after removing void pixels from both maps; the normaliser is the labelled area.

    Args:
        ignore_index: GT value of void pixels.
        connectivity: 8 (pixels touching at corners join a region) or 4.

    ``update(preds, target)`` as for :class:`ARI`; ``compute()`` -> float in [0, 1].
    """

    def __init__(self, ignore_index: int = 255, connectivity: int = 8, **kwargs: Any) -> None:
        super().__init__(ignore_index=ignore_index, **kwargs)
        if connectivity not in (4, 8):
            raise ValueError(f"SegmentationCovering: connectivity must be 4 or 8, got {connectivity}")
        self.connectivity = int(connectivity)

    def _score(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
        return segmentation_covering(pred, gt, valid, self.connectivity)
