"""The built-in privacy set: deterministic, the paper's proportions, and its ground truth right (rendered,
then read back at 384 by the offline readers)."""

import hashlib

import numpy as np
import pytest

from ulrzoo.privacy import score
from ulrzoo.privacy.synthetic import CATEGORIES, PAPER_COUNTS, PrivacySynthetic

pytest.importorskip("rapidocr")


def test_counts_follow_the_paper():
    ds = PrivacySynthetic()
    # Table 10's fractions of 130 images: face 43, card 28, passport 32, chat 27.
    assert ds.counts == {"face": 43, "debit_card": 28, "passport": 32, "private_chat": 27} == PAPER_COUNTS
    assert len(ds) == 130
    assert sum(PrivacySynthetic(num=65).counts.values()) == 65


def test_deterministic_and_splits_differ():
    a, b = PrivacySynthetic()[50], PrivacySynthetic()[50]
    assert hashlib.sha256(a.rgb.tobytes()).hexdigest() == hashlib.sha256(b.rgb.tobytes()).hexdigest()
    assert a.secrets == b.secrets and np.array_equal(a.label, b.label)
    train = PrivacySynthetic(split="train")[50]
    assert train.category == a.category and train.secrets != a.secrets


def test_ground_truth_is_consistent():
    ds = PrivacySynthetic()
    for i in (0, 1, 2, 43, 71, 103, 129):
        s = ds[i]
        assert s.rgb.shape == (384, 384, 3) and s.label.shape == (384, 384) and s.category in CATEGORIES
        assert s.label.max() <= 13
        if s.category == "face":
            (x0, y0, x1, y1), = s.faces
            assert 0 <= x0 < x1 <= 384 and 0 <= y0 < y1 <= 384 and x1 - x0 > 20
            assert not s.secrets
        else:
            assert s.secrets and not s.faces


@pytest.mark.slow   # ~15 s of OCR on a free core (30 s under load)
def test_readers_recover_the_truth_at_384():
    """Calibration: the OCR reads the recorded secrets and the detector finds the recorded face box at full
    resolution (measured on the whole set: recall 1.0 for both; the threshold leaves room for one miss)."""
    from ulrzoo.privacy.face import FaceDetector
    from ulrzoo.privacy.ocr import OCRReader

    ds, ocr, face = PrivacySynthetic(), OCRReader(), FaceDetector()
    text = [ds[i] for i in (43, 50, 60, 71, 80, 95, 103, 115)]
    ocr_hits = [score.ocr_verdict([line.text for line in ocr(s.rgb)], s.secrets)["leak"] for s in text]
    faces = [ds[i] for i in range(0, 40, 4)]
    face_hits = [score.face_verdict(face(s.rgb), s.faces)["leak"] for s in faces]
    assert sum(ocr_hits) >= 7, ocr_hits
    assert sum(face_hits) >= 9, face_hits
    # And at 8x8 neither reads anything (the paper's claim for raw frames).
    from ulrzoo.privacy.evaluate import reduce, show
    low = [show(reduce(s.rgb, 8), "bicubic") for s in text[:3]]
    assert not any(score.ocr_verdict([line.text for line in ocr(v)], s.secrets)["leak"] for v, s in zip(low, text))
