"""The private regions, the split-disjoint faces and names, region PSNR/SSIM and the paired row tests."""

import numpy as np
import pytest
import torch
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from ulrzoo.metrics.stats import mcnemar_exact
from ulrzoo.privacy import evaluate, items
from ulrzoo.privacy.attacker import FACE, TEXT, draw_images, loss_weights, region_weights
from ulrzoo.privacy.synthetic import PrivacySample, PrivacySynthetic


@pytest.fixture(scope="module")
def splits():
    return list(PrivacySynthetic(split="test", num=16)), list(PrivacySynthetic(split="train", num=16))


def test_train_and_test_share_no_face_and_no_name(splits):
    test, train = splits
    faces = [{s.identity for s in split if s.category == "face"} for split in (test, train)]
    assert faces[0] and faces[1] and not faces[0] & faces[1]
    names = [{t for s in split for sec in s.secrets if sec["kind"] == "name" for t in sec["text"].split()}
             for split in (test, train)]
    assert names[0] and names[1] and not names[0] & names[1]


def test_every_sample_has_its_private_region_and_a_face_its_source(splits):
    for s in splits[0]:
        assert s.regions and all(0 <= x0 < x1 <= 384 and 0 <= y0 < y1 <= 384 for x0, y0, x1, y1 in s.regions)
        if s.category == "face":
            assert s.regions == s.faces and s.identity.startswith("photo")
            photo, box = items.face_source(s.identity)
            assert photo.ndim == 3 and len(box) == 4
        else:   # the text item's box covers its relabelled pixels
            x0, y0, x1, y1 = (int(v) for v in s.regions[0])
            assert s.identity is None and (s.label[y0:y1, x0:x1] != 0).any()
    with pytest.raises(ValueError, match="expected photo<index>"):
        items.face_source("alice")


def test_region_weights_cover_exactly_the_boxes_at_any_size():
    m = region_weights([[10, 20, 30, 40]], 384, (384, 384))
    assert m.sum() == 20 * 20 and m[20:40, 10:30].all()
    half = region_weights([[10, 20, 30, 40]], 384, (192, 192))
    assert half.sum() == 10 * 10 and half[10:20, 5:15].all()


def test_loss_weights_weigh_a_face_box_against_a_text_box_and_nothing_outside():
    masks = torch.from_numpy(np.stack([region_weights([[0, 0, 2, 2]], 4, (4, 4), TEXT),
                                       region_weights([[2, 2, 4, 4]], 4, (4, 4), FACE)]))[:, None]
    w = loss_weights(masks, face_weight=3.0)
    expected = torch.zeros(2, 1, 4, 4)
    expected[0, 0, :2, :2], expected[1, 0, 2:, 2:] = 1.0, 3.0
    assert torch.equal(w, expected)


def test_a_face_share_of_each_batch_comes_from_the_face_images():
    is_face = torch.tensor([False, True, False, False, True, False])
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        idx = draw_images(is_face, 8, 0.5, gen)
        assert idx.shape == (8,) and is_face[idx[:4]].all()   # the first half: faces only
    seen = torch.cat([draw_images(is_face, 8, 0.0, gen) for _ in range(50)])
    assert set(seen.tolist()) == set(range(6))                # no share: a uniform draw over every image
    assert is_face[draw_images(is_face, 4, 1.0, gen)].all()
    assert draw_images(torch.zeros(3, dtype=torch.bool), 4, 1.0, gen).max() < 3   # no face image: uniform


def _sample(rgb, regions, category="debit_card"):
    return PrivacySample("s", category, rgb, regions=regions)


def test_region_fidelity_against_scikit_image_inside_the_boxes_only():
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 256, (384, 384, 3), dtype=np.uint8)
    view = truth.copy()
    view[:100] = 0   # damage above the box: must not count
    view[150:170, 200:260] = np.clip(view[150:170, 200:260].astype(int) + 20, 0, 255).astype(np.uint8)
    box = [180, 120, 300, 200]
    got = evaluate.region_fidelity([view], [_sample(truth, [box])])
    a, b = truth[120:200, 180:300], view[120:200, 180:300]
    assert got["n"] == 1 and got["by_category"]["debit_card"]["n"] == 1
    assert got["psnr"] == pytest.approx(peak_signal_noise_ratio(a, b, data_range=255))
    assert got["ssim"] == pytest.approx(structural_similarity(a, b, channel_axis=2, data_range=255))
    # a perfect view: SSIM 1, its infinite PSNR left out of the mean (None when nothing else is finite)
    same = evaluate.region_fidelity([truth], [_sample(truth, [box])])
    assert same["ssim"] == pytest.approx(1.0) and same["psnr"] is None
    assert evaluate.region_fidelity([truth], [_sample(truth, None)]) is None


def test_paired_rows_are_mcnemars_test_on_the_images_both_scored():
    leaks_a = [True, True, True, False, None, True, False]
    leaks_b = [False, False, True, False, True, False, None]
    a = {"key": "raw16", "source": "raw", "resolution": 16, "p_non": {"face": {}}}
    b = {"key": "attack16[x]", "source": "attack", "resolution": 16, "p_non": {"face": {}, "ocr": {}}}
    va, vb = [{"face": {"leak": v}} for v in leaks_a], [{"face": {"leak": v}} for v in leaks_b]
    (got,) = evaluate.compare_rows(a, b, va, vb)
    kept = [(x, y) for x, y in zip(leaks_a, leaks_b) if x is not None and y is not None]
    expected = mcnemar_exact([x for x, _ in kept], [y for _, y in kept])
    assert (got["n"], got["a_only"], got["b_only"]) == (5, 3, 0)
    assert got["p"] == pytest.approx(expected.p_value) == pytest.approx(0.25)   # 3 of 3 discordant: 2 * 1/8
    assert got["verdict"] == "no difference detected"
    many_a, many_b = [True] * 8 + [False] * 2, [False] * 10
    (strong,) = evaluate.compare_rows(a, b, [{"face": {"leak": v}} for v in many_a],
                                      [{"face": {"leak": v}} for v in many_b])
    assert strong["p"] == pytest.approx(2 / 2 ** 8) and strong["verdict"] == "raw16 leaks more"


def test_comparisons_pair_raw_sr_and_attack_rows_at_one_resolution():
    def entry(key, source, res):
        return {"key": key, "source": source, "resolution": res, "p_non": {"face": {}}}
    entries = [entry("raw16", "raw", 16), entry("raw8", "raw", 8), entry("sr16[m]", "sr", 16),
               entry("attack16[a]", "attack", 16), entry("attack8[a8]", "attack", 8)]
    verdicts = [[{"face": {"leak": True}}]] * len(entries)
    pairs = [(c["a"], c["b"]) for c in evaluate.comparisons(entries, verdicts)]
    assert pairs == [("raw16", "sr16[m]"), ("sr16[m]", "attack16[a]"), ("raw16", "attack16[a]"),
                     ("raw8", "attack8[a8]")]
