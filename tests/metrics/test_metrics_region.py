"""ARI against sklearn per image; segmentation covering against hand-computed cases and a brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import ndimage
from sklearn.metrics import adjusted_rand_score

from ulrzoo.metrics.region import ARI, SegmentationCovering, adjusted_rand_index

IGNORE = 255


def _random_maps(rng: np.random.Generator, b: int, h: int, w: int, c: int, void_share: float = 0.2):
    gt = rng.integers(0, c, size=(b, h, w))
    gt[rng.random((b, h, w)) < void_share] = IGNORE
    pred = rng.integers(0, c + 1, size=(b, h, w))  # includes a label GT never uses
    return pred, gt


def _sklearn_mean_ari(pred: np.ndarray, gt: np.ndarray) -> float:
    scores = [adjusted_rand_score(g[g != IGNORE], p[g != IGNORE]) for p, g in zip(pred, gt) if (g != IGNORE).any()]
    return float(np.mean(scores))


def test_ari_matches_sklearn_per_image_with_void():
    rng = np.random.default_rng(0)
    pred, gt = _random_maps(rng, 5, 12, 13, 4)
    # make one image structured so the ARI is far from 0
    gt[0] = np.repeat(np.arange(4), 39).reshape(12, 13)
    pred[0] = gt[0].copy()
    pred[0, :3] = 1
    gt[0, 5, :] = IGNORE
    metric = ARI()
    metric.update(torch.from_numpy(pred[:2]), torch.from_numpy(gt[:2]))
    metric.update(torch.from_numpy(pred[2:]), torch.from_numpy(gt[2:]))
    assert metric.compute() == pytest.approx(_sklearn_mean_ari(pred, gt), abs=1e-12)


def test_ari_function_edge_cases_match_sklearn():
    rng = np.random.default_rng(1)
    cases = [([0, 0, 0], [1, 1, 1]), ([0, 1, 2, 3], [0, 0, 0, 0]), ([0, 0, 1, 1], [0, 1, 0, 1]), ([5], [7]),
             (list(rng.integers(0, 3, 50)), list(rng.integers(0, 6, 50)))]
    for a, b in cases:
        assert adjusted_rand_index(np.array(a), np.array(b)) == pytest.approx(adjusted_rand_score(a, b), abs=1e-12)


def test_ari_large_image_no_overflow():
    rng = np.random.default_rng(2)
    gt = rng.integers(0, 14, size=(384, 384))
    pred = np.where(rng.random((384, 384)) < 0.7, gt, rng.integers(0, 14, size=(384, 384)))
    ours = adjusted_rand_index(gt.ravel(), pred.ravel())
    assert ours == pytest.approx(adjusted_rand_score(gt.ravel(), pred.ravel()), abs=1e-12)


def test_ari_identical_is_one_and_all_void_image_is_skipped():
    rng = np.random.default_rng(3)
    gt = rng.integers(0, 3, size=(2, 8, 8))
    gt[1] = IGNORE
    pred = gt.copy()
    pred[1] = 2
    metric = ARI()
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    assert metric.compute() == 1.0
    assert int(metric.count) == 1


@pytest.mark.filterwarnings("ignore:The ``compute`` method")
def test_nothing_counted_gives_nan():
    for metric in (ARI(), SegmentationCovering()):
        assert math.isnan(metric.compute())
        metric.update(torch.zeros(1, 4, 4, dtype=torch.long), torch.full((1, 4, 4), IGNORE))
        assert math.isnan(metric.compute())


def test_ari_accepts_logits_and_custom_ignore_index():
    rng = np.random.default_rng(4)
    logits = torch.from_numpy(rng.random((2, 3, 6, 7)))
    gt = rng.integers(0, 3, size=(2, 6, 7))
    gt[:, 0] = 9
    metric = ARI(ignore_index=9)
    metric.update(logits, torch.from_numpy(gt))
    pred = logits.argmax(1).numpy()
    expected = np.mean([adjusted_rand_score(g[g != 9], p[g != 9]) for p, g in zip(pred, gt)])
    assert metric.compute() == pytest.approx(expected, abs=1e-12)


def _covering_brute_force(pred: np.ndarray, gt: np.ndarray, connectivity: int) -> float:
    """Direct definition with scipy.ndimage.label per class and explicit region loops."""
    valid = gt != IGNORE
    structure = np.ones((3, 3)) if connectivity == 8 else ndimage.generate_binary_structure(2, 1)

    def regions(labels: np.ndarray) -> list[np.ndarray]:
        out = []
        for c in np.unique(labels[valid]):
            comp, n = ndimage.label(valid & (labels == c), structure=structure)
            out += [comp == k for k in range(1, n + 1)]
        return out

    gt_regions, pred_regions = regions(gt), regions(pred)
    total = 0.0
    for r in gt_regions:
        best = max((r & q).sum() / (r | q).sum() for q in pred_regions)
        total += r.sum() * best
    return total / valid.sum()


@pytest.mark.parametrize("connectivity", [4, 8])
def test_covering_matches_brute_force(connectivity):
    rng = np.random.default_rng(5)
    # blocky maps so that regions span several pixels
    gt = np.kron(rng.integers(0, 3, size=(3, 4, 5)), np.ones((1, 3, 3), dtype=np.int64))
    pred = np.where(rng.random(gt.shape) < 0.8, gt, rng.integers(0, 3, size=gt.shape))
    gt[rng.random(gt.shape) < 0.1] = IGNORE
    metric = SegmentationCovering(connectivity=connectivity)
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    expected = np.mean([_covering_brute_force(p, g, connectivity) for p, g in zip(pred, gt)])
    assert metric.compute() == pytest.approx(expected, abs=1e-12)


def test_covering_hand_computed_halves():
    gt = np.zeros((1, 8, 8), dtype=np.int64)
    gt[0, :, 4:] = 1
    pred = np.zeros_like(gt)  # one region covering both GT halves: IoU 0.5 each
    metric = SegmentationCovering()
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    assert metric.compute() == pytest.approx(0.5)
    metric.reset()
    metric.update(torch.from_numpy(gt), torch.from_numpy(gt))
    assert metric.compute() == pytest.approx(1.0)


def test_covering_connectivity_changes_regions():
    # class 1 on two 2x2 squares touching at a corner; class 0 on the other two squares
    gt = np.zeros((1, 4, 4), dtype=np.int64)
    gt[0, :2, :2] = 1
    gt[0, 2:, 2:] = 1
    pred = np.zeros_like(gt)
    pred[0, :2, :2] = 1  # only the top-left square
    eight = SegmentationCovering(connectivity=8)
    eight.update(torch.from_numpy(pred), torch.from_numpy(gt))
    # 8-conn: GT {A u B} (8 px) best IoU 4/8, GT class-0 region (8 px) vs pred rest (12 px): 8/12
    assert eight.compute() == pytest.approx((8 * 0.5 + 8 * (8 / 12)) / 16)
    four = SegmentationCovering(connectivity=4)
    four.update(torch.from_numpy(pred), torch.from_numpy(gt))
    # 4-conn: A matched exactly; B, C, D (4 px each) inside the 12 px pred rest: IoU 1/3
    assert four.compute() == pytest.approx((4 * 1 + 3 * 4 / 3) / 16)


def test_covering_void_is_outside_the_normaliser():
    gt = np.zeros((1, 6, 6), dtype=np.int64)
    gt[0, :, 3:] = IGNORE
    gt[0, :3, :3] = 1
    pred = np.zeros_like(gt)  # left column block all one region: IoU 9/18 for each GT piece
    pred[0, :, 3:] = 1        # prediction under void is never looked at
    metric = SegmentationCovering()
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    assert metric.compute() == pytest.approx((9 * 0.5 + 9 * 0.5) / 18)


def test_bad_inputs_raise():
    metric = ARI()
    with pytest.raises(ValueError, match="differ"):
        metric.update(torch.zeros(1, 4, 4, dtype=torch.long), torch.zeros(1, 4, 5, dtype=torch.long))
    with pytest.raises(ValueError, match="integer"):
        metric.update(torch.zeros(1, 4, 4), torch.zeros(1, 4, 4, dtype=torch.long))
    with pytest.raises(ValueError, match="target"):
        metric.update(torch.zeros(1, 4, 4, dtype=torch.long), torch.zeros(1, 4, 4))
    with pytest.raises(ValueError, match="connectivity"):
        SegmentationCovering(connectivity=6)


def test_states_sum_across_processes():
    """Two shards merged with the DDP reduction (sum) give the single-process mean."""
    rng = np.random.default_rng(6)
    pred, gt = _random_maps(rng, 4, 8, 9, 3)
    for cls in (ARI, SegmentationCovering):
        whole, left, right = cls(), cls(), cls()
        whole.update(torch.from_numpy(pred), torch.from_numpy(gt))
        left.update(torch.from_numpy(pred[:1]), torch.from_numpy(gt[:1]))
        right.update(torch.from_numpy(pred[1:]), torch.from_numpy(gt[1:]))
        left.merge_state(right)
        assert left.compute() == pytest.approx(whole.compute(), abs=1e-12)


def test_per_image_means_are_float64_meanmetric_states_and_survive_reset():
    from torchmetrics.aggregation import MeanMetric

    rng = np.random.default_rng(8)
    pred, gt = _random_maps(rng, 3, 6, 7, 3)
    metric = ARI()
    assert isinstance(metric, MeanMetric)
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    metric.reset()
    assert metric.mean_value.dtype == metric.weight.dtype == torch.float64  # set_dtype outlives reset
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt))
    assert metric.compute() == pytest.approx(_sklearn_mean_ari(pred, gt), abs=1e-15)
    assert int(metric.count) == 3
