"""ulrzoo.train.losses against hand computations (plain python math / numpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ulrzoo.train import losses as L


def _softplus(x: float) -> float:
    return math.log1p(math.exp(x))


def _bce(u: float, y: int) -> float:
    sig = 1.0 / (1.0 + math.exp(-u))
    return -(y * math.log(sig) + (1 - y) * math.log(1.0 - sig))


# --- pixel losses -----------------------------------------------------------------------------

def test_pixel_l1_and_l2_by_hand():
    sr = torch.tensor([[[[0.0, 0.5], [1.0, 0.25]]]])  # (1, 1, 2, 2)
    hr = torch.tensor([[[[1.0, 0.5], [0.0, 0.75]]]])
    # |diffs| = 1, 0, 1, 0.5 ; squares = 1, 0, 1, 0.25
    assert L.pixel_l1(sr, hr).item() == pytest.approx(2.5 / 4)
    assert L.pixel_l2(sr, hr).item() == pytest.approx(2.25 / 4)


def test_pixel_l2_matches_paper_equation_over_batch_hwc():
    rng = np.random.default_rng(0)
    gt = rng.random((2, 3, 4, 5))
    sr = rng.random((2, 3, 4, 5))
    b, c, h, w = gt.shape
    per_image = [sum((gt[n, k, i, j] - sr[n, k, i, j]) ** 2 for k in range(c) for i in range(h)
                     for j in range(w)) / (h * w * c) for n in range(b)]
    expected = sum(per_image) / b
    got = L.pixel_l2(torch.tensor(sr), torch.tensor(gt)).item()
    assert got == pytest.approx(expected, rel=1e-12)


def test_pixel_loss_shape_mismatch_raises():
    with pytest.raises(ValueError, match="shape"):
        L.pixel_l2(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))
    with pytest.raises(TypeError, match="floating"):
        L.pixel_l1(torch.zeros(1, 3, 2, 2, dtype=torch.long), torch.zeros(1, 3, 2, 2, dtype=torch.long))


# --- feature losses ---------------------------------------------------------------------------

def test_feature_loss_identical_is_zero_and_scale_invariant():
    torch.manual_seed(0)
    f = torch.randn(2, 8, 3, 3)
    assert L.feature_loss(f, f).item() == pytest.approx(0.0, abs=1e-6)
    # positive rescaling per position vanishes after L2 normalisation
    scale = torch.rand(2, 1, 3, 3) * 10 + 0.1
    assert L.feature_loss(f, f * scale).item() == pytest.approx(0.0, abs=1e-6)
    g = torch.randn(2, 8, 3, 3)
    assert L.feature_loss(f * 7.0, g * 0.01).item() == pytest.approx(L.feature_loss(f, g).item(), rel=1e-5)


def test_feature_loss_orthogonal_features_by_hand():
    # Two unit vectors along different axes: normalised diff = (1, -1, 0, 0), cos = 0.
    real = torch.tensor([[[[3.0]], [[0.0]], [[0.0]], [[0.0]]]])  # (1, 4, 1, 1)
    fake = torch.tensor([[[[0.0]], [[2.0]], [[0.0]], [[0.0]]]])
    l1 = 1 + 1 + 0 + 0  # the paper's L1 NORM of the difference (summed over channels, not averaged)
    assert L.feature_loss(real, fake).item() == pytest.approx(l1 + 1.0)


def test_feature_loss_is_the_papers_formula_by_hand():
    # Two positions, three channels. Position 1: real (3, 4, 0) -> (.6, .8, 0), fake (4, 3, 0) -> (.8, .6, 0):
    # ||diff||_1 = .4, cos = .96. Position 2: real (0, 0, 2) -> (0, 0, 1), fake (0, 5, 0) -> (0, 1, 0):
    # ||diff||_1 = 2, cos = 0. L_fea = mean(.4, 2) + mean(1 - .96, 1 - 0) = 1.2 + .52 = 1.72.
    real = torch.tensor([[[3.0, 0.0], [4.0, 0.0], [0.0, 2.0]]])[..., None]   # (1, 3, 2, 1)
    fake = torch.tensor([[[4.0, 0.0], [3.0, 5.0], [0.0, 0.0]]])[..., None]
    assert L.feature_loss(real, fake).item() == pytest.approx(1.72, abs=1e-6)
    # at RADIO's width the L1 part keeps its weight against the cosine part (a channel mean would divide it by C)
    wide_real, wide_fake = torch.zeros(1, 1536, 1, 1), torch.zeros(1, 1536, 1, 1)
    wide_real[0, 0], wide_fake[0, 1] = 1.0, 1.0
    assert L.feature_loss(wide_real, wide_fake).item() == pytest.approx(2.0 + 1.0)


def test_feature_loss_tokens_against_numpy():
    rng = np.random.default_rng(1)
    real = rng.normal(size=(2, 5, 6))  # (B, N, C)
    fake = rng.normal(size=(2, 5, 6))
    rn = real / np.linalg.norm(real, axis=-1, keepdims=True)
    fn = fake / np.linalg.norm(fake, axis=-1, keepdims=True)
    cos = (real * fake).sum(-1) / (np.linalg.norm(real, axis=-1) * np.linalg.norm(fake, axis=-1))
    expected = np.abs(rn - fn).sum(-1).mean() + (1 - cos).mean()
    got = L.feature_loss(torch.tensor(real), torch.tensor(fake), dim=-1).item()
    assert got == pytest.approx(expected, rel=1e-10)
    # NCHW path: same numbers laid out as (B, C, N, 1)
    got_nchw = L.feature_loss(torch.tensor(real).permute(0, 2, 1)[..., None],
                              torch.tensor(fake).permute(0, 2, 1)[..., None], dim=1).item()
    assert got_nchw == pytest.approx(expected, rel=1e-10)


def test_feature_loss_opposite_and_errors():
    real = torch.tensor([[1.0, 0.0]])
    fake = torch.tensor([[-5.0, 0.0]])
    # normalised diff (2, 0) -> L1 norm 2; cos = -1 -> 1 - cos = 2
    assert L.feature_loss(real, fake, dim=1).item() == pytest.approx(4.0)
    with pytest.raises(ValueError, match="shape"):
        L.feature_loss(torch.zeros(1, 4, 2, 2), torch.zeros(1, 4, 2, 3))
    with pytest.raises(ValueError, match="dim"):
        L.feature_loss(torch.zeros(1, 4, 2, 2), torch.zeros(1, 4, 2, 2), dim=4)


def test_feature_loss_has_gradients():
    real = torch.randn(1, 4, 2, 2)
    fake = torch.randn(1, 4, 2, 2, requires_grad=True)
    L.feature_loss(real, fake).backward()
    assert fake.grad is not None and torch.isfinite(fake.grad).all() and fake.grad.abs().sum() > 0


def test_perceptual_l1_uses_raw_features():
    real = torch.tensor([[2.0, 0.0, -1.0]])
    fake = torch.tensor([[0.0, 0.0, 1.0]])
    assert L.perceptual_l1(real, fake).item() == pytest.approx((2 + 0 + 2) / 3)
    # unlike feature_loss, scaling changes it
    assert L.perceptual_l1(real * 2, fake * 2).item() == pytest.approx(2 * 4 / 3)


# --- GAN losses -------------------------------------------------------------------------------

def test_bce_logits_by_hand():
    u = [-2.0, 0.0, 0.5, 3.0]
    logits = torch.tensor(u, dtype=torch.float64)
    assert L.bce_logits(logits, True).item() == pytest.approx(sum(_bce(x, 1) for x in u) / 4)
    assert L.bce_logits(logits, False).item() == pytest.approx(sum(_bce(x, 0) for x in u) / 4)
    # -log(sigmoid(u)) == softplus(-u)
    assert L.bce_logits(logits, True).item() == pytest.approx(sum(_softplus(-x) for x in u) / 4)


def test_discriminator_and_generator_losses_by_hand():
    real = torch.tensor([[1.0], [2.0]], dtype=torch.float64)
    fake = torch.tensor([[-1.0], [0.5]], dtype=torch.float64)
    expected_d = (_bce(1.0, 1) + _bce(2.0, 1)) / 2 + (_bce(-1.0, 0) + _bce(0.5, 0)) / 2
    assert L.discriminator_loss(real, fake).item() == pytest.approx(expected_d)
    expected_g = (_bce(-1.0, 1) + _bce(0.5, 1)) / 2
    assert L.generator_adv_loss(fake).item() == pytest.approx(expected_g)


def test_bce_rejects_bad_input():
    with pytest.raises(TypeError):
        L.bce_logits(torch.ones(3, dtype=torch.long), True)
    with pytest.raises(ValueError, match="empty"):
        L.bce_logits(torch.ones(0), True)


# --- cross-entropy ----------------------------------------------------------------------------

def test_cross_entropy_vs_manual_log_softmax_with_ignore():
    rng = np.random.default_rng(2)
    logits = rng.normal(size=(2, 3, 2, 2))
    target = np.array([[[0, 2], [255, 1]], [[1, 255], [255, 0]]])
    losses = []
    for b in range(2):
        for i in range(2):
            for j in range(2):
                y = target[b, i, j]
                if y == 255:
                    continue
                x = logits[b, :, i, j]
                losses.append(-x[y] + math.log(sum(math.exp(v) for v in x)))
    expected = sum(losses) / len(losses)
    got = L.cross_entropy(torch.tensor(logits), torch.tensor(target)).item()
    assert got == pytest.approx(expected, rel=1e-10)


def test_cross_entropy_all_ignored_is_zero_with_grad():
    logits = torch.randn(1, 3, 2, 2, requires_grad=True)
    target = torch.full((1, 2, 2), 255)
    loss = L.cross_entropy(logits, target)
    assert loss.item() == 0.0 and not torch.isnan(loss)
    loss.backward()
    assert logits.grad is not None and torch.equal(logits.grad, torch.zeros_like(logits))


def test_cross_entropy_bad_input():
    logits = torch.randn(1, 3, 2, 2)
    with pytest.raises(ValueError, match=r"\[7\]"):
        L.cross_entropy(logits, torch.tensor([[[0, 7], [1, 255]]]))
    with pytest.raises(ValueError, match="shape"):
        L.cross_entropy(logits, torch.zeros(1, 3, 3, dtype=torch.long))
    with pytest.raises(TypeError, match="integer"):
        L.cross_entropy(logits, torch.zeros(1, 2, 2))


# --- combine / check_finite -------------------------------------------------------------------

def test_combine_arithmetic():
    terms = {"l2": torch.tensor(2.0), "fea": torch.tensor(3.0), "adv": torch.tensor(5.0),
             "ce": torch.tensor(7.0), "d": torch.tensor(100.0)}
    weights = {"l2": 0.5, "fea": 0.01, "adv": 0.01}
    expected = (1 - 0.3) * (0.5 * 2 + 0.01 * 3 + 0.01 * 5) + 0.3 * 7  # "d" has no weight: not added
    assert L.combine(terms, weights, alpha=0.3).item() == pytest.approx(expected)
    # alpha = 0: SR terms only, and no "ce" needed
    sr_only = {"l1": torch.tensor(1.5), "percep": torch.tensor(4.0)}
    assert L.combine(sr_only, {"l1": 1.0, "percep": 0.25}, 0.0).item() == pytest.approx(1.5 + 1.0)
    # alpha = 1: CE only
    assert L.combine(terms, weights, alpha=1.0).item() == pytest.approx(7.0)


def test_combine_zero_weight_skips_missing_and_nan_terms():
    terms = {"l2": torch.tensor(2.0), "adv": torch.tensor(float("nan")), "ce": torch.tensor(1.0)}
    out = L.combine(terms, {"l2": 1.0, "adv": 0.0, "fea": 0.0}, alpha=0.5)
    assert out.item() == pytest.approx(0.5 * 2.0 + 0.5 * 1.0)


def test_combine_missing_terms_and_bad_settings():
    with pytest.raises(KeyError, match="fea"):
        L.combine({"l2": torch.tensor(1.0), "ce": torch.tensor(1.0)}, {"l2": 1.0, "fea": 0.01}, 0.3)
    with pytest.raises(KeyError, match="ce"):
        L.combine({"l2": torch.tensor(1.0)}, {"l2": 1.0}, 0.3)
    with pytest.raises(ValueError, match="alpha"):
        L.combine({"ce": torch.tensor(1.0)}, {}, 1.5)
    with pytest.raises(ValueError, match="ce"):
        L.combine({"ce": torch.tensor(1.0)}, {"ce": 1.0}, 0.3)
    with pytest.raises(ValueError, match="scalar"):
        L.combine({"l2": torch.ones(2)}, {"l2": 1.0}, 0.0)


def test_combine_keeps_gradients():
    x = torch.tensor(2.0, requires_grad=True)
    total = L.combine({"l2": x * x, "ce": 3 * x}, {"l2": 0.5}, alpha=0.25)
    total.backward()
    # d/dx [0.75 * 0.5 x^2 + 0.25 * 3x] = 0.75 x + 0.75
    assert x.grad.item() == pytest.approx(0.75 * 2 + 0.75)


def test_check_finite_passes_and_names_step_term_value():
    L.check_finite({"l2": torch.tensor(1.0), "ce": 0.5}, step=3)  # no error
    with pytest.raises(L.NonFiniteLossError) as info:
        L.check_finite({"l2": torch.tensor(1.0), "adv": torch.tensor(float("inf"))}, step=42)
    err = info.value
    assert isinstance(err, FloatingPointError)
    assert "42" in str(err) and "'adv'" in str(err) and "inf" in str(err)
    assert err.step == 42 and err.term == "adv" and math.isinf(err.value)
    with pytest.raises(L.NonFiniteLossError, match=r"step 7.*'fea' = nan"):
        L.check_finite({"fea": torch.tensor([1.0, float("nan")]), "ce": float("nan")}, step=7)


def test_region_losses_put_zero_weight_outside_the_boxes():
    from ulrzoo.train.losses import image_gradients, region_edge, region_l1

    torch.manual_seed(0)
    sr, hr = torch.rand(2, 3, 12, 12), torch.rand(2, 3, 12, 12)
    w = torch.zeros(2, 1, 12, 12)
    w[0, :, 2:6, 3:8] = 1   # a box in image 0 only
    changed = sr.clone()
    changed[:, :, 8:, :] = 5.0   # far outside the box (and its gradient's reach)
    changed[1] = -3.0             # image 1 has no box at all
    assert torch.equal(region_l1(sr, hr, w), region_l1(changed, hr, w))
    assert torch.equal(region_edge(sr, hr, w), region_edge(changed, hr, w))
    # hand computation: the mean absolute error over the box's pixels and channels
    expected = (sr[0, :, 2:6, 3:8] - hr[0, :, 2:6, 3:8]).abs().mean()
    assert torch.allclose(region_l1(sr, hr, w), expected)
    (sx, sy), (hx, hy) = image_gradients(sr), image_gradients(hr)
    edge = ((sx - hx).abs() + (sy - hy).abs())[0, :, 2:6, 3:8].mean()
    assert torch.allclose(region_edge(sr, hr, w), edge)
    leaf = sr.clone().requires_grad_(True)
    region_l1(leaf, hr, w).backward()
    assert torch.count_nonzero(leaf.grad[0, :, 2:6, 3:8]) == 3 * 4 * 5 and torch.count_nonzero(leaf.grad) == 60
    assert float(region_l1(sr, hr, torch.zeros_like(w))) == 0.0   # no box: no loss


def test_image_gradients_are_forward_differences():
    from ulrzoo.train.losses import image_gradients

    x = torch.tensor([[[[0.0, 1.0, 3.0], [2.0, 2.0, 2.0]]]])
    dx, dy = image_gradients(x)
    assert dx.tolist() == [[[[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]]]]
    assert dy.tolist() == [[[[2.0, 1.0, -1.0], [0.0, 0.0, 0.0]]]]
