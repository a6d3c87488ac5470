"""mIoU / mAcc as the paper's evaluator computes them: one global confusion matrix, nanmean over classes.

IoU_c = TP / (TP + FP + FN) and Acc_c = TP / (TP + FN) come from a confusion matrix summed over
the whole evaluation set (not per image). A class absent from both GT and prediction has no IoU
(NaN, skipped by the mean); a class predicted but absent from GT gets IoU 0; Acc skips every class
absent from GT. This matches torchmetrics' MulticlassJaccardIndex(average="macro") for mIoU, but
not MulticlassAccuracy(average="macro") for mAcc: that one scores a class predicted but absent from
the GT as 0 and averages it in, where the authors' evaluator skips it (nanmean), hence the hand-written
confusion matrix.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

__all__ = ["SegMetrics"]


def class_ids(preds: Tensor, target: Tensor, where: str, num_classes: int | None = None) -> Tensor:
    """Validate a (preds, target) batch; return (B, H, W) predicted class ids.

    ``preds``: (B, C, H, W) scores (argmax over C) or (B, H, W) integer ids; ``target``: (B, H, W) integers.
    With ``num_classes``, C and the ids are checked against it.
    """
    if not isinstance(preds, Tensor) or not isinstance(target, Tensor):
        raise TypeError(f"{where}: preds and target must be torch.Tensor, got "
                        f"{type(preds).__name__} and {type(target).__name__}")
    if target.dim() != 3 or target.is_floating_point() or target.is_complex() or target.dtype == torch.bool:
        raise ValueError(f"{where}: target must be an integer (B, H, W) label tensor, got "
                         f"dtype {target.dtype} shape {tuple(target.shape)}")
    if preds.dim() == 4:
        if num_classes is not None and preds.shape[1] != num_classes:
            raise ValueError(f"{where}: preds are (B, C, H, W) scores with C={preds.shape[1]}, "
                             f"but num_classes={num_classes}")
        ids = preds.argmax(dim=1)
    elif preds.dim() == 3:
        if preds.is_floating_point() or preds.is_complex() or preds.dtype == torch.bool:
            raise ValueError(f"{where}: (B, H, W) preds must be integer class ids, got "
                             f"{preds.dtype} (pass logits as (B, C, H, W) or call .argmax(1))")
        ids = preds.long()
        if num_classes is not None:
            bad = (ids < 0) | (ids >= num_classes)
            if bool(bad.any()):
                raise ValueError(f"{where}: predicted class ids {torch.unique(ids[bad]).tolist()[:10]} "
                                 f"are outside [0, {num_classes})")
    else:
        raise ValueError(f"{where}: preds must be (B, C, H, W) scores or (B, H, W) integer class ids, "
                         f"got shape {tuple(preds.shape)}")
    if ids.shape != target.shape:
        raise ValueError(f"{where}: prediction map {tuple(ids.shape)} and target "
                         f"{tuple(target.shape)} differ in (B, H, W); resize the prediction to the label size first")
    return ids


class SegMetrics(Metric):
    """Global-confusion-matrix segmentation metrics (mIoU, mAcc, per-class, pixel acc, fwIoU).

    Args:
        num_classes: number of classes C (the paper: 14, background included).
        ignore_index: target value of unlabelled pixels, which are skipped.
        count_background: if False, pixels whose GT is class 0 are skipped and class 0 is left out
            of every mean (its per-class entries are NaN). Predictions of class 0 on other pixels
            still count as errors for the true class.

    ``update(preds, target)``: preds (B, C, H, W) logits/scores (argmax over C) or (B, H, W) class
    ids; target (B, H, W) integer labels. ``compute()`` returns a dict of python floats/lists.
    The confusion matrix has GT classes as rows and predicted classes as columns.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    confmat: Tensor

    def __init__(self, num_classes: int = 14, ignore_index: int = 255, count_background: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if int(num_classes) < 1:
            raise ValueError(f"SegMetrics: num_classes must be >= 1, got {num_classes}")
        if 0 <= int(ignore_index) < int(num_classes):
            raise ValueError(f"SegMetrics: ignore_index={ignore_index} is a valid class id in "
                             f"[0, {num_classes}); choose a value outside (e.g. 255)")
        self.num_classes = int(num_classes)
        self.ignore_index = int(ignore_index)
        self.count_background = bool(count_background)
        self.add_state("confmat", default=torch.zeros(self.num_classes, self.num_classes, dtype=torch.long),
                       dist_reduce_fx="sum")

    def _class_ids(self, preds: Tensor, target: Tensor) -> Tensor:
        """Validated (B, H, W) predicted class ids."""
        return class_ids(preds, target, "SegMetrics.update", self.num_classes)

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Add a batch to the confusion matrix (ignored and, optionally, background GT pixels skipped)."""
        ids = self._class_ids(preds, target)
        target = target.long()
        bad = (target != self.ignore_index) & ((target < 0) | (target >= self.num_classes))
        if bool(bad.any()):
            raise ValueError(f"SegMetrics.update: target holds labels {torch.unique(target[bad]).tolist()[:10]} "
                             f"outside [0, {self.num_classes}) that are not ignore_index={self.ignore_index}")
        keep = target != self.ignore_index
        if not self.count_background:
            keep &= target != 0
        c = self.num_classes
        flat = target[keep] * c + ids[keep].to(target.device)
        counts = torch.bincount(flat, minlength=c * c).reshape(c, c)
        self.confmat += counts.to(self.confmat.device)

    def compute(self) -> dict[str, Any]:
        """mIoU, mAcc, per_class_iou, per_class_acc, pixel_acc, fwIoU and confusion_matrix."""
        cm = self.confmat.detach().cpu().numpy().astype(np.float64)
        tp = np.diag(cm)
        gt = cm.sum(axis=1)     # TP + FN
        pred = cm.sum(axis=0)   # TP + FP
        union = gt + pred - tp  # TP + FP + FN
        with np.errstate(divide="ignore", invalid="ignore"):
            iou = np.where(union > 0, tp / union, np.nan)
            acc = np.where(gt > 0, tp / gt, np.nan)
        if not self.count_background:
            iou[0] = np.nan
            acc[0] = np.nan
        total = gt.sum()
        counted = ~np.isnan(iou)
        freq = gt / total if total > 0 else np.zeros_like(gt)

        def nanmean(values: np.ndarray) -> float:
            valid = values[~np.isnan(values)]
            return float(valid.mean()) if valid.size else math.nan

        return {
            "mIoU": nanmean(iou),
            "mAcc": nanmean(acc),
            "per_class_iou": [float(v) for v in iou],
            "per_class_acc": [float(v) for v in acc],
            "pixel_acc": float(tp.sum() / total) if total > 0 else math.nan,
            "fwIoU": float((freq[counted] * iou[counted]).sum()) if total > 0 else math.nan,
            "confusion_matrix": self.confmat.detach().cpu().tolist(),
        }
