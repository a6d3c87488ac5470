"""BoundaryF against the DAVIS 2017 evaluation's own numbers, hand counts and edge cases.

Expected values marked DAVIS were printed by the DAVIS 2017 evaluation code
(github.com/davisvideochallenge/davis2017-evaluation, davis2017/metrics.py at commit ac7c43f,
2023-02-26: ``f_measure(foreground_mask, gt_mask, void_pixels, bound_th)``), run on the masks built
below by the helpers of this file, with numpy 2 / scikit-image 0.26 / opencv 4.14. Per-image values
are the plain mean of its per-class ``f_measure`` over the classes listed in the test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ulrzoo.metrics.boundary import BoundaryF, boundary_f_class, boundary_f_image, boundary_map

IGNORE = 255


def _rectangle_maps(shift: int) -> tuple[np.ndarray, np.ndarray]:
    gt = np.zeros((1, 40, 40), dtype=np.int64)
    gt[0, 10:30, 10:30] = 1
    pred = np.zeros_like(gt)
    pred[0, 10:30, 10 + shift:30 + shift] = 1
    return pred, gt


def _disc(h: int, w: int, cy: float, cx: float, ry: float, rx: float) -> np.ndarray:
    y, x = np.mgrid[:h, :w]
    return ((y - cy) / ry) ** 2 + ((x - cx) / rx) ** 2 <= 1.0


def binary_cases() -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None, float]]:
    """(name, pred mask, gt mask, void or None, DAVIS bound_th) built by formulas only."""
    cases = []
    pred, gt = _rectangle_maps(3)
    for th in (1, 2, 3):
        cases.append((f"rect_shift3_th{th}", pred[0] == 1, gt[0] == 1, None, th))
    gt_d = _disc(50, 60, 24, 30, 15, 20)
    pred_d = _disc(50, 60, 26, 33, 13, 22)
    void = np.zeros((50, 60), dtype=bool)
    void[:, 40:46] = True          # a void band crossing both shapes
    cases.append(("ellipses_void_th0.0075", pred_d, gt_d, void, 0.0075))   # ceil(0.586) = 1 px
    cases.append(("ellipses_void_th0.05", pred_d, gt_d, void, 0.05))       # ceil(3.905) = 4 px
    border_gt = np.zeros((30, 30), dtype=bool)
    border_gt[:12, :] = True        # touches three image borders
    border_pred = np.zeros((30, 30), dtype=bool)
    border_pred[:14, 3:] = True
    cases.append(("border_th0.05", border_pred, border_gt, None, 0.05))      # ceil(2.12) = 3 px
    return cases


def scene(h: int = 384, w: int = 384) -> tuple[np.ndarray, np.ndarray]:
    """A room-like GT (wall/floor/table/object, two void areas) and a shifted, imperfect prediction."""
    y, x = np.mgrid[:h, :w]
    gt = np.full((h, w), 12, dtype=np.int64)                          # wall
    gt[y > 0.62 * h + 0.08 * x] = 5                                   # sloped floor line
    gt[(y > 0.45 * h) & (y < 0.7 * h) & (x > 0.2 * w) & (x < 0.55 * w)] = 10   # table
    gt[_disc(h, w, 0.25 * h, 0.7 * w, 0.1 * h, 0.12 * w)] = 8          # painting
    gt[_disc(h, w, 0.5 * h, 0.4 * w, 0.05 * h, 0.05 * w)] = 7          # object on the table
    gt[:, : w // 20] = IGNORE                                         # void band on the left
    gt[_disc(h, w, 0.85 * h, 0.85 * w, 0.07 * h, 0.1 * w)] = IGNORE     # void blob on the floor
    pred = np.full((h, w), 12, dtype=np.int64)
    pred[y > 0.60 * h + 0.09 * x + 3] = 5
    pred[(y > 0.47 * h) & (y < 0.72 * h) & (x > 0.22 * w) & (x < 0.52 * w)] = 10
    pred[_disc(h, w, 0.26 * h, 0.68 * w, 0.09 * h, 0.13 * w)] = 8      # painting, slightly off
    pred[_disc(h, w, 0.15 * h, 0.2 * w, 0.04 * h, 0.06 * w)] = 3        # ceiling, only predicted
    # the object (7) is missed entirely
    return pred, gt


# DAVIS f_measure on binary_cases(), in order (see module docstring).
DAVIS_BINARY = {
    "rect_shift3_th1": 0.5,
    "rect_shift3_th2": 0.55,
    "rect_shift3_th3": 1.0,
    "ellipses_void_th0.0075": 0.5957012419894516,
    "ellipses_void_th0.05": 0.9293809938971229,
    "border_th0.05": 0.8918918918918919,
}
# DAVIS f_measure per class of scene() at 384x384, void = gt == 255, bound_th = 0.0075 (5 px).
DAVIS_SCENE_384 = {3: 0.0, 5: 0.8138675369612812, 7: 0.0, 8: 0.5322813938198553, 10: 0.11100968965033,
                   12: 0.5777666794628582}
# ... and of scene(96, 128) with bound_th = 0.02 (ceil(3.2) = 4 px).
DAVIS_SCENE_96x128 = {3: 0.0, 5: 1.0, 7: 0.0, 8: 0.9949748743718593, 10: 0.9400630914826498,
                      12: 0.9267202782003912}


def _score(pred: np.ndarray, gt: np.ndarray, **kwargs) -> float:
    metric = BoundaryF(**kwargs)
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    return metric.compute()


@pytest.mark.parametrize("case", binary_cases(), ids=lambda c: c[0])
def test_binary_masks_match_davis_f_measure(case):
    name, pred, gt, void, th = case
    keep = np.ones_like(gt) if void is None else ~void
    radius = th if th >= 1 else math.ceil(th * math.hypot(*gt.shape))
    assert boundary_f_class(pred & keep, gt & keep, radius) == pytest.approx(DAVIS_BINARY[name], abs=1e-12)


@pytest.mark.parametrize("shape, frac, davis", [((384, 384), 0.0075, DAVIS_SCENE_384),
                                                ((96, 128), 0.02, DAVIS_SCENE_96x128)])
def test_scene_matches_davis_per_class_mean(shape, frac, davis):
    pred, gt = scene(*shape)
    valid = gt != IGNORE
    classes = set(np.union1d(gt[valid], pred[valid]).tolist())
    assert classes == set(davis)
    expected = float(np.mean(list(davis.values())))
    metric = BoundaryF(tolerance_frac=frac)
    assert boundary_f_image(pred, gt, valid, metric.tolerance(*shape)) == pytest.approx(expected, abs=1e-12)
    metric.update(torch.from_numpy(pred[None]), torch.from_numpy(gt[None]))
    assert metric.compute() == pytest.approx(expected, abs=1e-12)


def test_boundary_map_is_seg2bmap():
    # Hand-drawn: a 2x2 square at rows 1-2, cols 1-2 of a 5x5 image. seg2bmap marks a pixel that
    # differs from its E, S or SE neighbour: the square's left/top outside ring and its right/bottom
    # inner pixels (offset towards the origin). DAVIS' _seg2bmap printed this same map.
    m = np.zeros((5, 5), dtype=bool)
    m[1:3, 1:3] = True
    expected = np.array([[1, 1, 1, 0, 0],
                         [1, 0, 1, 0, 0],
                         [1, 1, 1, 0, 0],
                         [0, 0, 0, 0, 0],
                         [0, 0, 0, 0, 0]], dtype=bool)
    np.testing.assert_array_equal(boundary_map(m), expected)
    assert not boundary_map(np.ones((4, 4), dtype=bool)).any()  # the image border is no boundary


def test_shifted_rectangles_inside_tolerance_score_one():
    pred, gt = _rectangle_maps(shift=3)
    assert _score(pred, gt, tolerance_px=3.0) == pytest.approx(1.0)  # distance == tolerance matches


def test_identical_maps_score_one():
    gt = np.kron(np.arange(48).reshape(3, 4, 4) % 4, np.ones((1, 4, 4), dtype=np.int64))
    gt[0] = 2  # a single class filling the image: no boundary in either map, a perfect match
    gt[1, :3] = IGNORE
    assert _score(gt.copy(), gt) == pytest.approx(1.0)


def test_prediction_under_void_is_ignored():
    pred, gt = _rectangle_maps(shift=0)
    gt[0, :, 32:] = IGNORE
    pred[0, :, 32:] = 1 - pred[0, :, 32:]  # garbage where GT is void
    pred[0, 5, 35] = 7
    assert _score(pred, gt, tolerance_px=0.5) == pytest.approx(1.0)


def test_class_in_only_one_map_scores_zero():
    gt = np.zeros((1, 16, 16), dtype=np.int64)      # class 0 fills the image, no GT boundary
    pred = gt.copy()
    pred[0, 4:8, 4:8] = 2                           # class 2 only predicted
    # class 0: GT boundary empty, predicted not -> DAVIS (P, R) = (0, 1) -> 0; class 2: (0, 1) -> 0
    assert _score(pred, gt, tolerance_px=100.0) == 0.0


def test_one_class_prediction_of_other_one_class_image_is_zero_not_davis_one():
    # The documented deviation: DAVIS f_measure printed 1.0 for both classes here (its "both
    # boundaries empty -> 1" rule), so the image would score 1.0 under DAVIS.
    gt = np.zeros((1, 12, 12), dtype=np.int64)
    pred = np.full_like(gt, 3)
    assert _score(pred, gt) == 0.0


@pytest.mark.filterwarnings("ignore:The ``compute`` method")
def test_all_void_image_is_skipped_and_empty_is_nan():
    pred, gt = _rectangle_maps(shift=0)
    pred2 = np.concatenate([pred, pred])
    gt2 = np.concatenate([gt, np.full_like(gt, IGNORE)])
    metric = BoundaryF()
    metric.update(torch.from_numpy(pred2), torch.from_numpy(gt2))
    assert metric.compute() == pytest.approx(1.0)
    assert int(metric.count) == 1
    assert math.isnan(BoundaryF().compute())


def test_tolerance_is_rounded_up_fraction_of_diagonal():
    assert BoundaryF().tolerance(384, 384) == 5.0                       # ceil(0.0075 * 543.06)
    assert BoundaryF(tolerance_frac=0.008).tolerance(384, 384) == 5.0   # DAVIS default, ceil(4.34)
    assert BoundaryF(tolerance_frac=0.01).tolerance(30, 40) == 1.0      # ceil(0.5)
    assert BoundaryF(tolerance_px=2.5).tolerance(30, 40) == 2.5


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="tolerance_frac"):
        BoundaryF(tolerance_frac=-1)
    with pytest.raises(ValueError, match="tolerance_px"):
        BoundaryF(tolerance_px=-1)
    with pytest.raises(ValueError, match="differ"):
        BoundaryF().update(torch.zeros(1, 4, 4, dtype=torch.long), torch.zeros(2, 4, 4, dtype=torch.long))
