"""The pipeline's total loss against the paper's formula, computed by hand (numpy) from the same tensors.

L_tot = (1 - a)(l1 L_2 + l2 L_fea + l3 L_adv) + a L_ce, a = 0.3, l1/l2/l3 = 0.5/0.01/0.01 (FJL and Ours), with
L_2 the mean squared error, L_fea = ||F^_gt - F^_sr||_1 + (1 - cos) on L2-normalised features (means over
positions), L_adv = BCE(D(fake), 1), L_ce the pixel cross-entropy over labelled pixels.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ulrzoo.train import losses
from ulrzoo.train.run import build_module

from helpers.stages import no_stage


def _log_softmax(x: np.ndarray, axis: int) -> np.ndarray:
    m = x.max(axis=axis, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(axis=axis, keepdims=True))


@pytest.mark.parametrize("pipeline", ["fjl", "ours"])
def test_total_loss_is_the_papers_formula(pipeline, tiny_cfg, tmp_path):
    cfg, _ = tiny_cfg(pipeline, "deeplab", tmp_path)
    cfg, _ = tiny_cfg(pipeline, "deeplab", tmp_path, *no_stage(cfg))
    torch.manual_seed(0)
    module = build_module(cfg, stages={}).eval()
    g = torch.Generator().manual_seed(1)
    hr = torch.rand(2, 3, 32, 32, generator=g)
    label = torch.randint(0, 14, (2, 32, 32), generator=g)
    label[0, :4] = 255  # unlabelled pixels: left out of CE
    batch = {"hr": hr, "lr": torch.rand(2, 3, 16, 16, generator=g), "label": label}
    with torch.no_grad():
        sr_img, logits, terms = module.generator_terms(batch)
        total = losses.combine(terms, module.recipe.sr_weights, module.recipe.alpha)
        f_real, f_fake = module.afe(hr).double().numpy(), module.afe(sr_img).double().numpy()
        cond = torch.softmax(logits, 1) if module.disc.num_classes else None
        d_fake = module.disc(sr_img, cond).double().numpy()

    sr, gt = sr_img.double().numpy(), hr.double().numpy()
    l2 = np.mean((sr - gt) ** 2)
    nr = f_real / np.maximum(np.linalg.norm(f_real, axis=1, keepdims=True), 1e-12)
    nf = f_fake / np.maximum(np.linalg.norm(f_fake, axis=1, keepdims=True), 1e-12)
    fea = np.abs(nr - nf).sum(axis=1).mean() + (1 - (nr * nf).sum(axis=1)).mean()
    adv = np.mean(np.log1p(np.exp(-d_fake)))  # BCE(sigmoid(d), 1)
    logp = _log_softmax(logits.double().numpy(), axis=1)
    lab = label.numpy()
    keep = lab != 255
    b, y, x = np.nonzero(keep)
    ce = -logp[b, lab[keep], y, x].mean()
    expected = 0.7 * (0.5 * l2 + 0.01 * fea + 0.01 * adv) + 0.3 * ce

    for name, value in (("l2", l2), ("fea", fea), ("adv", adv), ("ce", ce)):
        assert terms[name].item() == pytest.approx(value, rel=1e-4, abs=1e-6), name
    assert set(terms) == {"l2", "fea", "adv", "ce"}
    assert total.item() == pytest.approx(expected, rel=1e-4)
