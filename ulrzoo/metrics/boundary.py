"""Boundary F-measure (BF score, Csurka et al. 2013) per class and image, following DAVIS ``f_measure``.

The per-class score follows the DAVIS 2017 evaluation, repository
``davisvideochallenge/davis2017-evaluation``, ``davis2017/metrics.py``: ``f_measure`` (called by
``db_eval_boundary``) with its boundary map ``_seg2bmap`` (D. Martin's BSDS ``seg2bmap``), read at
commit ac7c43f (2023-02-26). Our own code, same definition; the tests hold numbers its code printed.

Definition, for one (H, W) image with GT ``gt``, prediction ``pred`` and void = ``gt == ignore_index``:

1. Classes scored: every class with at least one labelled (non-void) pixel in ``gt`` or in ``pred``.
2. Per class c, binary masks ``G = (gt == c) & ~void`` and ``P = (pred == c) & ~void``: void pixels
   are set to 0 in BOTH masks (DAVIS ``mask * ~void``), so a class touching void has a boundary
   there in either map, and what the prediction says under void is never looked at.
3. Boundary map of a mask M (``seg2bmap``): pixel (y, x) is a boundary pixel iff M(y, x) differs
   from one of its east (y, x+1), south (y+1, x) or south-east (y+1, x+1) neighbours that lie in the
   image. Both sides of a transition can be marked (the map is offset half a pixel towards the
   origin); the image border itself is never a boundary.
4. Tolerance r in pixels: ``tolerance_px`` if given, otherwise ``ceil(tolerance_frac * sqrt(H^2 + W^2))``
   (DAVIS rounds up; its ``bound_th`` is our ``tolerance_frac``). At 384x384 both the paper's 0.75 %
   (MATLAB bfscore's default, our default) and DAVIS's 0.8 % give r = 5 px.
5. A boundary pixel is matched when a boundary pixel of the other map lies within Euclidean distance
   <= r, i.e. inside the other boundary map dilated by the disk {dy^2 + dx^2 <= r^2} (DAVIS: cv2.dilate
   with ``skimage.morphology.disk(r)``, the same footprint for the integer r it uses).
   Precision = matched share of P's boundary pixels, recall = matched share of G's.
6. Empty boundaries (DAVIS): P's empty and G's not -> P=1, R=0; G's empty and P's not -> P=0, R=1;
   both empty -> P=R=1. BF_c = 2PR / (P + R), 0 when P + R = 0.
   One deviation: a class whose mask is empty in one map while the other map's mask of it has no
   boundary either (it fills an image without void) scores 0, not DAVIS's 1: the two masks are
   disjoint, and a one-class prediction of a one-class image must not count as perfect.
7. Image score: mean of BF_c over the classes of step 1. Metric: mean over the images with at least
   one labelled pixel (float64 sums, DDP-summed).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from ulrzoo.metrics.region import _PerImageMean

__all__ = ["BoundaryF", "boundary_map", "boundary_f_class", "boundary_f_image"]


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """seg2bmap boundary of a binary (H, W) mask: pixels differing from their E, S or SE neighbour."""
    m = np.asarray(mask, dtype=bool)
    edge = np.zeros_like(m)
    edge[:, :-1] |= m[:, :-1] != m[:, 1:]        # east
    edge[:-1, :] |= m[:-1, :] != m[1:, :]        # south
    edge[:-1, :-1] |= m[:-1, :-1] != m[1:, 1:]   # south-east
    return edge


def _disk(radius: float) -> np.ndarray:
    """uint8 footprint of the integer offsets (dy, dx) with dy^2 + dx^2 <= radius^2."""
    k = int(math.floor(radius))
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    return (dy * dy + dx * dx <= radius * radius).astype(np.uint8)


def _matched(source: np.ndarray, target: np.ndarray, tolerance: float) -> int:
    """Number of ``source`` pixels within Euclidean ``tolerance`` of a ``target`` pixel."""
    # Dilation by the disk = "a target pixel within the distance"; cv2's is ~6x faster than a
    # distance transform at 384x384, and its default border adds nothing outside the image.
    near_target = cv2.dilate(target.astype(np.uint8), _disk(tolerance))
    return int(near_target[source].sum())


def boundary_f_class(pred_mask: np.ndarray, gt_mask: np.ndarray, tolerance: float) -> float:
    """DAVIS ``f_measure`` of two binary (H, W) masks (void already zeroed in both), tolerance in px."""
    pred_edge, gt_edge = boundary_map(pred_mask), boundary_map(gt_mask)
    n_pred, n_gt = int(pred_edge.sum()), int(gt_edge.sum())
    if n_pred == 0 and n_gt == 0:
        return 1.0
    if n_pred == 0 or n_gt == 0:
        return 0.0  # DAVIS: (P, R) = (1, 0) or (0, 1) -> F = 0
    precision = _matched(pred_edge, gt_edge, tolerance) / n_pred
    recall = _matched(gt_edge, pred_edge, tolerance) / n_gt
    total = precision + recall
    return 2.0 * precision * recall / total if total > 0 else 0.0


def boundary_f_image(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, tolerance: float) -> float:
    """Mean per-class BF over the classes labelled in GT or prediction of one image; NaN if all void."""
    if not valid.any():
        return math.nan
    classes = np.union1d(np.unique(gt[valid]), np.unique(pred[valid]))
    scores = []
    for c in classes:
        gt_mask = valid & (gt == c)
        pred_mask = valid & (pred == c)
        if not gt_mask.any() or not pred_mask.any():
            # Present in one map only. DAVIS' rule gives 0 unless neither has a boundary (the mask
            # fills a void-free image), where it would give 1; disjoint masks score 0 here.
            scores.append(0.0)
            continue
        scores.append(boundary_f_class(pred_mask, gt_mask, tolerance))
    return float(np.mean(scores))


class BoundaryF(_PerImageMean):
    """Boundary F-measure, DAVIS ``f_measure`` per class, mean over classes, then over images.

    See the module docstring for the exact definition.

    Args:
        ignore_index: GT value of void pixels (zeroed in both class masks, as DAVIS' void_pixels).
        tolerance_frac: match distance as a fraction of the image diagonal, rounded up to whole pixels
            (0.0075 = the paper's / MATLAB's default; DAVIS uses 0.008; both give 5 px at 384x384).
        tolerance_px: match distance in pixels (Euclidean radius); overrides ``tolerance_frac``.

    ``update(preds, target)``: preds (B, H, W) class ids or (B, C, H, W) scores; target (B, H, W).
    ``compute()`` -> float in [0, 1] (NaN when no image had a labelled pixel).
    """

    def __init__(self, ignore_index: int = 255, tolerance_frac: float = 0.0075,
                 tolerance_px: float | None = None, **kwargs: Any) -> None:
        super().__init__(ignore_index=ignore_index, **kwargs)
        if tolerance_px is None and not tolerance_frac >= 0:
            raise ValueError(f"BoundaryF: tolerance_frac must be >= 0, got {tolerance_frac}")
        if tolerance_px is not None and not tolerance_px >= 0:
            raise ValueError(f"BoundaryF: tolerance_px must be >= 0, got {tolerance_px}")
        self.tolerance_frac = float(tolerance_frac)
        self.tolerance_px = None if tolerance_px is None else float(tolerance_px)

    def tolerance(self, height: int, width: int) -> float:
        """Match distance in pixels for an image of this size (DAVIS: ceil of the diagonal fraction)."""
        if self.tolerance_px is not None:
            return self.tolerance_px
        # Same float operations as DAVIS (np.ceil of bound_th * np.linalg.norm(shape)).
        return float(np.ceil(self.tolerance_frac * np.linalg.norm((height, width))))

    def _score(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
        return boundary_f_image(pred, gt, valid, self.tolerance(*gt.shape))
