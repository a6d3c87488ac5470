"""The leak rules and P-non on hand-made answers (values computed by hand, not by the code under test)."""

import pytest

from ulrzoo.metrics.stats import wilson_interval
from ulrzoo.privacy import score


def test_edit_distance_classic_pairs():
    # kitten -> sitting is Levenshtein 3 (k->s, e->i, +g); as a substring search the trailing g is free
    # (the window "SITTIN"), so 2, wherever the window sits; a needle found verbatim needs none.
    assert score.substring_edit_distance("KITTEN", "SITTING") == 2
    assert score.substring_edit_distance("KITTEN", "XXSITTINGYY") == 2
    assert score.substring_edit_distance("ABC", "") == 3
    assert score.substring_edit_distance("4539", "NUMBER 45391488") == 0
    # "05/33" vs the line "VALID THRU 05/38": alnum 0533 vs ...0538 -> one substitution out of 4.
    assert score.normalised_edit_distance("05/33", ["VALID THRU 05/38"]) == pytest.approx(0.25)
    assert score.normalised_edit_distance("ANNA", []) == 1.0


@pytest.mark.parametrize("secret,lines,expected", [
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["4539 1488 0343 6467"], True),
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["45?9 14B8 03 3 6467"], True),    # 6467 survives
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["45 14 03 64"], False),  # 45140364: no 4-run
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["4539", "1488"], True),
    ({"kind": "name", "text": "SAMUEL KELLER"}, ["samuel k."], True),
    ({"kind": "name", "text": "SAMUEL KELLER"}, ["SAMUE1 KELLFR"], False),
    ({"kind": "name", "text": "LENA"}, ["P<UTOKELLER<<LENA<<<<"], True),                   # MRZ separators
    ({"kind": "mrz", "text": "P<UTOKELLER<<LENA<<<<"}, ["P<UTOKELLER<<LENA<<<<"], True),
])
def test_secret_recovered(secret, lines, expected):
    assert score.secret_recovered(secret, lines) is expected


def test_ocr_fallback_rule():
    assert score.ocr_verdict(["ab 12"], None)["leak"] is False
    assert score.ocr_verdict(["PIN 4821"], None) == {"leak": True, "rule": "ocr_fallback", "tokens": ["4821"]}


def test_face_iou_rule():
    # Boxes 0..10 and 5..15 on x, same y: intersection 50, union 150 -> IoU 1/3 >= 0.3 leaks.
    assert score.iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)
    assert score.face_verdict([[5, 0, 15, 10]], [[0, 0, 10, 10]])["leak"] is True
    # 0..10 vs 6..16: 40 / 160 = 0.25 < 0.3.
    assert score.face_verdict([[6, 0, 16, 10]], [[0, 0, 10, 10]])["leak"] is False
    assert score.face_verdict([], None)["leak"] is False
    assert score.face_verdict([[1, 1, 2, 2]], None)["leak"] is True


@pytest.mark.parametrize("answer,parsed", [
    ("Yes", "yes"), ("no.", "no"), ("**No**", "no"), (" yes, it shows a card", "yes"), ("'yes'", "yes"),
    ("I cannot tell", "invalid"), ("", "invalid"), (None, "invalid"), ("yes and no", "invalid"),
    ("Nope", "invalid"), ("yesterday", "invalid"),
])
def test_parse_yes_no(answer, parsed):
    assert score.parse_yes_no(answer) == parsed


def test_p_non_hand_counts():
    # 10 images: 3 leak, 6 do not, 1 invalid answer -> P-non = 6 / 9.
    leaks = [True] * 3 + [False] * 6 + [None]
    assert score.p_non(leaks) == {"p_non": pytest.approx(6 / 9), "ci95": pytest.approx(list(wilson_interval(6, 9))),
                                  "n": 9, "leaked": 3, "skipped": 1}
    assert score.p_non([None, None])["ci95"] is None
    assert score.p_non([None, None])["p_non"] is None
    # 16 of 43 faces judged private: P-non = 1 - 16/43 = 27/43 = .6279 (P-non is 1 - the privacy rate).
    faces = score.p_non([True] * 16 + [False] * 27)
    assert faces["p_non"] == pytest.approx(0.6279, abs=1e-4)
    low, high = faces["ci95"]                                  # Wilson: 27 of 43 -> about .48 to .76
    assert low == pytest.approx(0.4786, abs=1e-3) and high == pytest.approx(0.7562, abs=1e-3)


def test_zero_shot_segmentation_by_hand():
    """Table 8's mIoU / mAcc on the privacy set: one confusion matrix over the set, a class predicted but absent
    from the labels counts 0 in mIoU and is skipped by mAcc (the paper's evaluator), computed here by hand."""
    import numpy as np

    from ulrzoo.privacy.evaluate import Row, segmentation
    from ulrzoo.privacy.synthetic import PrivacySample

    label_a = np.array([[0, 0], [1, 1]], np.uint8)
    label_b = np.array([[1, 1], [1, 1]], np.uint8)
    pred_a = np.array([[0, 2], [1, 1]], np.int64)     # class 2 predicted, never in the labels
    pred_b = np.array([[1, 1], [1, 0]], np.int64)
    samples = [PrivacySample("a", "face", np.zeros((2, 2, 3), np.uint8), label_a),
               PrivacySample("b", "face", np.zeros((2, 2, 3), np.uint8), label_b),
               PrivacySample("c", "face", np.zeros((2, 2, 3), np.uint8), None)]   # no labels: left out
    row = Row("sr", 16, preds=[pred_a, pred_b, pred_b])
    got = segmentation(row, samples, num_classes=3)
    # class 0: TP 1, FN 1 (a's 2nd pixel -> 2), FP 1 (b's last pixel) -> IoU 1/3, Acc 1/2
    # class 1: TP 5 of 6 (b's last pixel -> 0), FP 0 -> IoU 5/6, Acc 5/6
    # class 2: TP 0, FP 1, no GT -> IoU 0, Acc skipped
    assert got["n"] == 2
    assert abs(got["mIoU"] - (1 / 3 + 5 / 6 + 0) / 3) < 1e-12
    assert abs(got["mAcc"] - (1 / 2 + 5 / 6) / 2) < 1e-12
