"""SegMetrics against a direct numpy computation, scikit-learn (mAcc, absent classes) and torchmetrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchmetrics.classification import MulticlassJaccardIndex

from ulrzoo.metrics.semantic import SegMetrics

IGNORE = 255


def _numpy_reference(pred: np.ndarray, gt: np.ndarray, c: int, count_background: bool = True) -> dict:
    """Straight from the definitions: per class TP, FP, FN over all counted pixels."""
    keep = gt != IGNORE
    if not count_background:
        keep &= gt != 0
    p, g = pred[keep], gt[keep]
    iou, acc = [], []
    for k in range(c):
        tp = np.sum((p == k) & (g == k))
        fp = np.sum((p == k) & (g != k))
        fn = np.sum((p != k) & (g == k))
        excluded = (k == 0 and not count_background)
        iou.append(np.nan if excluded or tp + fp + fn == 0 else tp / (tp + fp + fn))
        acc.append(np.nan if excluded or tp + fn == 0 else tp / (tp + fn))
    iou, acc = np.array(iou), np.array(acc)
    freq = np.array([np.sum(g == k) for k in range(c)]) / g.size
    cm = np.zeros((c, c), dtype=np.int64)
    np.add.at(cm, (g, p), 1)
    return {"mIoU": np.nanmean(iou), "mAcc": np.nanmean(acc), "iou": iou, "acc": acc,
            "pixel_acc": np.mean(p == g), "fwIoU": np.nansum(freq * iou), "cm": cm}


def _random_batch(rng: np.random.Generator, b: int, c: int, h: int = 6, w: int = 7):
    gt = rng.integers(0, c, size=(b, h, w))
    gt[rng.random(gt.shape) < 0.15] = IGNORE
    logits = rng.normal(size=(b, c, h, w)).astype(np.float32)
    return logits, gt


def _assert_matches(out: dict, ref: dict) -> None:
    assert out["mIoU"] == pytest.approx(ref["mIoU"], rel=1e-12)
    assert out["mAcc"] == pytest.approx(ref["mAcc"], rel=1e-12)
    np.testing.assert_allclose(out["per_class_iou"], ref["iou"], rtol=1e-12)
    np.testing.assert_allclose(out["per_class_acc"], ref["acc"], rtol=1e-12)
    assert out["pixel_acc"] == pytest.approx(ref["pixel_acc"], rel=1e-12)
    assert out["fwIoU"] == pytest.approx(ref["fwIoU"], rel=1e-12)
    assert out["confusion_matrix"] == ref["cm"].tolist()


def test_matches_numpy_and_accumulates_over_updates():
    rng = np.random.default_rng(0)
    c = 5
    batches = [_random_batch(rng, b, c) for b in (2, 1, 3)]
    metric = SegMetrics(num_classes=c, ignore_index=IGNORE)
    for logits, gt in batches:
        metric.update(torch.from_numpy(logits), torch.from_numpy(gt))
    out = metric.compute()

    all_logits = np.concatenate([lg for lg, _ in batches])
    all_gt = np.concatenate([g for _, g in batches])
    ref = _numpy_reference(all_logits.argmax(1), all_gt, c)
    _assert_matches(out, ref)

    single = SegMetrics(num_classes=c, ignore_index=IGNORE)
    single.update(torch.from_numpy(all_logits), torch.from_numpy(all_gt))
    assert single.compute()["confusion_matrix"] == out["confusion_matrix"]
    assert isinstance(out["mIoU"], float) and isinstance(out["per_class_iou"][0], float)


def test_class_id_predictions_equal_logits():
    rng = np.random.default_rng(1)
    logits, gt = _random_batch(rng, 2, 4)
    a, b = SegMetrics(4), SegMetrics(4)
    a.update(torch.from_numpy(logits), torch.from_numpy(gt))
    b.update(torch.from_numpy(logits.argmax(1)), torch.from_numpy(gt))
    assert a.compute()["confusion_matrix"] == b.compute()["confusion_matrix"]


def test_miou_matches_torchmetrics_jaccard_when_every_class_appears():
    rng = np.random.default_rng(2)
    c = 6
    logits, gt = _random_batch(rng, 4, c, 8, 8)
    gt_t, logits_t = torch.from_numpy(gt), torch.from_numpy(logits)
    for k in range(c):  # make sure every class is in GT and in the prediction
        gt_t[0, 0, k] = k
    mine = SegMetrics(num_classes=c, ignore_index=IGNORE)
    mine.update(logits_t, gt_t)
    ref = MulticlassJaccardIndex(num_classes=c, average="macro", ignore_index=IGNORE)
    ref.update(logits_t, gt_t)
    out = mine.compute()
    assert all(not math.isnan(v) for v in out["per_class_iou"])
    assert out["mIoU"] == pytest.approx(ref.compute().item(), abs=1e-6)


def test_nanmean_skips_absent_class_and_scores_false_positive_class_zero():
    # 4 classes: class 3 never appears anywhere; class 2 is only predicted (never in GT).
    gt = torch.tensor([[[0, 0, 1, 1]]])
    pred = torch.tensor([[[0, 0, 1, 2]]])
    metric = SegMetrics(num_classes=4)
    metric.update(pred, gt)
    out = metric.compute()
    iou, acc = out["per_class_iou"], out["per_class_acc"]
    assert iou[0] == 1.0 and iou[1] == pytest.approx(1 / 2) and iou[2] == 0.0 and math.isnan(iou[3])
    assert out["mIoU"] == pytest.approx((1.0 + 0.5 + 0.0) / 3)
    # Acc skips every class absent from GT (2 and 3)
    assert acc[0] == 1.0 and acc[1] == 0.5 and math.isnan(acc[2]) and math.isnan(acc[3])
    assert out["mAcc"] == pytest.approx(0.75)
    assert out["pixel_acc"] == pytest.approx(3 / 4)
    assert out["fwIoU"] == pytest.approx(0.5 * 1.0 + 0.5 * 0.5)


def test_count_background_false_matches_numpy():
    rng = np.random.default_rng(3)
    c = 5
    logits, gt = _random_batch(rng, 3, c)
    metric = SegMetrics(num_classes=c, ignore_index=IGNORE, count_background=False)
    metric.update(torch.from_numpy(logits), torch.from_numpy(gt))
    out = metric.compute()
    ref = _numpy_reference(logits.argmax(1), gt, c, count_background=False)
    _assert_matches(out, ref)
    assert math.isnan(out["per_class_iou"][0]) and math.isnan(out["per_class_acc"][0])
    assert sum(out["confusion_matrix"][0]) == 0  # no GT-background pixel counted


def test_ignored_pixels_do_not_count():
    gt = torch.tensor([[[IGNORE, IGNORE, 1]]])
    pred = torch.tensor([[[0, 1, 1]]])
    metric = SegMetrics(num_classes=2)
    metric.update(pred, gt)
    out = metric.compute()
    assert out["confusion_matrix"] == [[0, 0], [0, 1]]
    assert out["mIoU"] == 1.0 and math.isnan(out["per_class_iou"][0])


def test_reset_clears_state():
    metric = SegMetrics(num_classes=3)
    metric.update(torch.tensor([[[0, 1]]]), torch.tensor([[[0, 1]]]))
    metric.reset()
    metric.update(torch.tensor([[[2]]]), torch.tensor([[[2]]]))
    assert metric.compute()["confusion_matrix"] == [[0, 0, 0], [0, 0, 0], [0, 0, 1]]


def test_bad_labels_and_shapes_raise():
    metric = SegMetrics(num_classes=3)
    with pytest.raises(ValueError, match=r"\[3, 7\]"):
        metric.update(torch.zeros(1, 1, 3, dtype=torch.long), torch.tensor([[[3, 7, 255]]]))
    with pytest.raises(ValueError, match="outside"):
        metric.update(torch.tensor([[[5]]]), torch.tensor([[[0]]]))
    with pytest.raises(ValueError, match="C=4"):
        metric.update(torch.zeros(1, 4, 2, 2), torch.zeros(1, 2, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="differ"):
        metric.update(torch.zeros(1, 3, 2, 2), torch.zeros(1, 2, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="integer"):
        metric.update(torch.zeros(1, 2, 2, dtype=torch.long), torch.zeros(1, 2, 2))
    with pytest.raises(ValueError, match="ignore_index"):
        SegMetrics(num_classes=3, ignore_index=1)


def _sklearn_reference(pred: np.ndarray, gt: np.ndarray, c: int, count_background: bool = True) -> dict:
    """Per-class recall / IoU from scikit-learn on the counted pixels, then nanmean (reference.md Sec. 4).

    A class absent from the GT has no recall (NaN, zero_division=nan); a class absent from GT and
    prediction has no IoU; a class only predicted has IoU 0.
    """
    from sklearn.metrics import confusion_matrix, recall_score

    keep = gt != IGNORE
    if not count_background:
        keep &= gt != 0
    labels = list(range(c)) if count_background else list(range(1, c))
    y_true, y_pred = gt[keep].ravel(), pred[keep].ravel()
    recall = recall_score(y_true, y_pred, labels=labels, average=None, zero_division=np.nan)
    cm = confusion_matrix(y_true, y_pred, labels=list(range(c)))
    # sklearn's jaccard_score has no zero_division=nan: IoU from its confusion matrix instead.
    tp = np.diag(cm)[labels].astype(float)
    union = cm.sum(axis=1)[labels] + cm.sum(axis=0)[labels] - tp
    iou = np.divide(tp, union, out=np.full_like(tp, np.nan), where=union > 0)
    return {"mAcc": float(np.nanmean(recall)), "mIoU": float(np.nanmean(iou)), "acc": recall, "iou": iou,
            "cm": cm, "labels": labels}


@pytest.mark.parametrize("count_background", [True, False])
def test_macc_miou_match_sklearn_with_absent_classes(count_background):
    # 7 classes over two batches: class 5 appears only in predictions, class 6 nowhere, class 4 only
    # in the GT (never predicted); void pixels scattered.
    rng = np.random.default_rng(7)
    c = 7
    gt = rng.integers(0, 5, size=(4, 9, 11))
    pred = np.where(rng.random(gt.shape) < 0.6, gt, rng.integers(0, 4, size=gt.shape))
    pred[pred == 4] = 3
    pred[rng.random(gt.shape) < 0.1] = 5
    gt[rng.random(gt.shape) < 0.1] = IGNORE
    metric = SegMetrics(num_classes=c, ignore_index=IGNORE, count_background=count_background)
    metric.update(torch.from_numpy(pred[:1]), torch.from_numpy(gt[:1]))
    metric.update(torch.from_numpy(pred[1:]), torch.from_numpy(gt[1:]))
    out = metric.compute()
    ref = _sklearn_reference(pred, gt, c, count_background)
    assert out["mAcc"] == pytest.approx(ref["mAcc"], abs=1e-12)
    assert out["mIoU"] == pytest.approx(ref["mIoU"], abs=1e-12)
    np.testing.assert_allclose(np.array(out["per_class_acc"])[ref["labels"]], ref["acc"], atol=1e-12)
    np.testing.assert_allclose(np.array(out["per_class_iou"])[ref["labels"]], ref["iou"], atol=1e-12)
    assert out["confusion_matrix"] == ref["cm"].tolist()
    acc, iou = out["per_class_acc"], out["per_class_iou"]
    assert math.isnan(acc[5]) and iou[5] == 0.0       # predicted only: no accuracy, IoU 0
    assert math.isnan(acc[6]) and math.isnan(iou[6])  # absent everywhere: skipped by both means
    assert acc[4] == 0.0 and iou[4] == 0.0            # in GT, never predicted
    if not count_background:
        assert math.isnan(acc[0]) and math.isnan(iou[0])


def test_macc_differs_from_torchmetrics_macro_accuracy_on_predicted_only_class():
    # Why mAcc is hand-written: torchmetrics' macro accuracy scores a class that is predicted but
    # absent from the GT as 0 and averages it in; the paper's nanmean skips it.
    from torchmetrics.classification import MulticlassAccuracy

    gt = torch.tensor([[[0, 0, 1, 1]]])
    pred = torch.tensor([[[0, 0, 1, 2]]])
    ours = SegMetrics(num_classes=3)
    ours.update(pred, gt)
    tm = MulticlassAccuracy(num_classes=3, average="macro")
    tm.update(pred, gt)
    assert ours.compute()["mAcc"] == pytest.approx((1.0 + 0.5) / 2)
    assert tm.compute().item() == pytest.approx((1.0 + 0.5 + 0.0) / 3)
