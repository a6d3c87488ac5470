"""ImageQuality against scikit-image / numpy / scipy, LPIPS + FID on local random-weight backbones, MPICD by numpy."""

from __future__ import annotations

import inspect
import math
import os

import numpy as np
import pytest
import torch
from scipy import linalg
from skimage.metrics import peak_signal_noise_ratio, structural_similarity
from torch import nn

from ulrzoo.metrics.color import MPICD
from ulrzoo.metrics.image import ImageQuality, load_lpips_alex

IGNORE = 255


def _pair(rng: np.random.Generator, b: int = 3, h: int = 32, w: int = 28) -> tuple[torch.Tensor, torch.Tensor]:
    hr = rng.random((b, 3, h, w)).astype(np.float32)
    sr = np.clip(hr + rng.normal(0, 0.08, hr.shape), 0, 1).astype(np.float32)
    return torch.from_numpy(sr), torch.from_numpy(hr)


def test_psnr_ssim_match_scikit_image():
    rng = np.random.default_rng(0)
    sr, hr = _pair(rng)
    metric = ImageQuality()
    metric.update(sr[:1], hr[:1])
    metric.update(sr[1:], hr[1:])
    out = metric.compute()
    s, h = sr.double().numpy(), hr.double().numpy()
    psnr = [peak_signal_noise_ratio(h[i], s[i], data_range=1) for i in range(3)]
    ssim = [structural_similarity(s[i].transpose(1, 2, 0), h[i].transpose(1, 2, 0), gaussian_weights=True,
                                  sigma=1.5, use_sample_covariance=False, data_range=1, channel_axis=2)
            for i in range(3)]
    assert out["psnr"] == pytest.approx(np.mean(psnr), abs=1e-4)
    assert out["ssim"] == pytest.approx(np.mean(ssim), abs=1e-5)


def test_sr_is_clamped_to_unit_range():
    rng = np.random.default_rng(1)
    sr, hr = _pair(rng, b=1)
    metric = ImageQuality()
    metric.update(sr * 1.5 - 0.2, hr)
    expected = peak_signal_noise_ratio(hr[0].numpy(), np.clip(sr[0].numpy() * 1.5 - 0.2, 0, 1), data_range=1)
    assert metric.compute()["psnr"] == pytest.approx(expected, abs=1e-4)


def test_without_weights_lpips_fid_are_none_with_reasons(tmp_path):
    rng = np.random.default_rng(2)
    sr, hr = _pair(rng, b=2)
    metric = ImageQuality()
    metric.update(sr, hr)
    out = metric.compute()
    assert out["lpips"] is None and out["fid"] is None
    assert "lpips_weights" in out["reasons"]["lpips"] and "fid_weights" in out["reasons"]["fid"]
    missing_l, missing_f = tmp_path / "alex.pth", tmp_path / "inception.pth"
    with pytest.warns(UserWarning, match="disabled"):
        metric = ImageQuality(lpips_weights=missing_l, fid_weights=missing_f)
    metric.update(sr, hr)
    out = metric.compute()
    assert out["lpips"] is None and out["fid"] is None
    assert str(missing_l) in out["reasons"]["lpips"] and str(missing_f) in out["reasons"]["fid"]


def _random_inception_weights(path, monkeypatch) -> None:
    """torch-fidelity's own InceptionV3 with random weights, saved where the FID path loads it from.

    Its constructor always loads weights (downloading them when no path is given); while it runs,
    the download returns nothing and loading is a no-op, so the module keeps its random init. The
    convolutions are then redrawn with Kaiming-normal (ReLU gain): with PyTorch's default init the
    activations fade through its dozens of layers and the 2048-d features collapse (an FID of 1e-12
    between clearly different sets), which could not tell a broken FID from a working one.
    """
    from torch_fidelity import feature_extractor_inceptionv3 as tfi

    torch.manual_seed(0)
    with monkeypatch.context() as patch:
        patch.setattr(tfi, "load_state_dict_from_url", lambda *args, **kwargs: {})
        patch.setattr(tfi.FeatureExtractorInceptionV3, "load_state_dict", lambda self, *args, **kwargs: None)
        net = tfi.FeatureExtractorInceptionV3("inception-v3-compat", ["2048"])
    for module in net.modules():
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
    torch.save(net.state_dict(), path)


# ~10 s on one CPU thread (InceptionV3 at 299 px and two 2048x2048 FID solves), hence slow.
@pytest.mark.slow
def test_fid_real_path_with_local_random_inception_weights(tmp_path, monkeypatch):
    path = tmp_path / "pt_inception-random.pth"
    _random_inception_weights(path, monkeypatch)
    rng = np.random.default_rng(6)
    _, hr = _pair(rng, b=3, h=16, w=16)
    metric = ImageQuality(fid_weights=path)
    assert "fid" not in metric.reasons
    metric.update(hr, hr)                                 # identical real and fake sets
    same = metric.compute()["fid"]
    metric.reset()
    metric.update(torch.flip(hr, dims=(2,)) * 0.3, hr)   # darker, flipped fakes
    different = metric.compute()["fid"]
    assert same is not None and different is not None
    assert math.isfinite(same) and math.isfinite(different)
    assert different > 1.0                               # 28.7 with these weights and images
    assert abs(same) <= 1e-4 * different


class _MeanAbsDiff(nn.Module):
    """A stand-in perceptual distance: per-image mean |sr - hr|."""

    def forward(self, sr: torch.Tensor, hr: torch.Tensor) -> torch.Tensor:
        return (sr - hr).abs().mean(dim=(1, 2, 3))


class _TinyFeatures(nn.Module):
    """A fixed 4-D feature: per-channel means plus the mean of squares."""

    num_features = 4

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x.mean(dim=(2, 3)), (x ** 2).mean(dim=(1, 2, 3))[:, None]], dim=1)


def _numpy_fid(real: np.ndarray, fake: np.ndarray) -> float:
    mu1, mu2 = real.mean(0), fake.mean(0)
    s1, s2 = np.cov(real, rowvar=False), np.cov(fake, rowvar=False)
    covmean = linalg.sqrtm(s1 @ s2).real
    return float(((mu1 - mu2) ** 2).sum() + np.trace(s1 + s2 - 2 * covmean))


def test_custom_lpips_and_fid_modules():
    rng = np.random.default_rng(3)
    sr, hr = _pair(rng, b=12, h=16, w=16)
    hr[6:] = hr[6:] * 0.5  # make the two distributions clearly differ
    metric = ImageQuality(lpips_module=_MeanAbsDiff(), fid_feature_module=_TinyFeatures())
    metric.update(sr[:5], hr[:5])
    metric.update(sr[5:], hr[5:])
    out = metric.compute()
    assert out["reasons"] == {}
    assert out["lpips"] == pytest.approx(float(np.mean(np.abs(sr.numpy() - hr.numpy()).mean(axis=(1, 2, 3)))),
                                         abs=1e-6)
    feats = _TinyFeatures()
    expected = _numpy_fid(feats(hr).double().numpy(), feats(sr).double().numpy())
    assert out["fid"] == pytest.approx(expected, rel=1e-3, abs=1e-6)
    metric.reset()
    metric.update(sr[:1], hr[:1])
    out = metric.compute()  # one image per side: FID is not defined
    assert out["fid"] is None and "FID" in out["reasons"]["fid"]


def test_lpips_alex_loads_local_backbone_and_bundled_v01_heads(tmp_path):
    torchvision = pytest.importorskip("torchvision")
    torch.manual_seed(0)
    features = torchvision.models.alexnet(weights=None).features
    path = tmp_path / "alexnet_features.pth"
    torch.save({f"features.{k}": v for k, v in features.state_dict().items()}, path)
    net = load_lpips_alex(path)
    assert torch.equal(net.net.slice1[0].weight, features[0].weight)
    assert torch.equal(getattr(net.net.slice5, "10").weight, features[10].weight)
    from torchmetrics.functional.image import lpips as tm_lpips
    bundled = torch.load(os.path.join(os.path.dirname(inspect.getfile(tm_lpips)), "lpips_models", "alex.pth"),
                         map_location="cpu", weights_only=True)
    assert torch.equal(net.lin0.model[1].weight, bundled["lin0.model.1.weight"])
    metric = ImageQuality(lpips_weights=path)
    rng = np.random.default_rng(4)
    sr, hr = _pair(rng, b=2, h=64, w=64)
    metric.update(hr, hr)
    assert metric.compute()["lpips"] == pytest.approx(0.0, abs=1e-6)
    metric.reset()
    metric.update(sr, hr)
    assert metric.compute()["lpips"] > 0.0
    with pytest.raises(FileNotFoundError, match="AlexNet"):
        load_lpips_alex(tmp_path / "nope.pth")
    torch.save({"foo": torch.zeros(1)}, tmp_path / "bad.pth")
    with pytest.raises(ValueError, match="neither"):
        load_lpips_alex(tmp_path / "bad.pth")


def test_image_quality_bad_inputs():
    metric = ImageQuality()
    with pytest.raises(ValueError, match="3, H, W"):
        metric.update(torch.rand(1, 1, 16, 16), torch.rand(1, 1, 16, 16))
    with pytest.raises(ValueError, match="differ"):
        metric.update(torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 18))
    with pytest.raises(ValueError, match="too small"):
        metric.update(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8))


def _numpy_mpicd(image: np.ndarray, labels: np.ndarray) -> float:
    classes = [c for c in np.unique(labels) if c != IGNORE]
    if len(classes) < 2:
        return math.nan
    means = [image[:, labels == c].mean(axis=1) for c in classes]
    dists = [np.linalg.norm(means[i] - means[j]) for i in range(len(means)) for j in range(i + 1, len(means))]
    return float(np.mean(dists))


def test_mpicd_matches_numpy_and_skips_images_with_one_class():
    rng = np.random.default_rng(5)
    sr = rng.random((4, 3, 10, 12)).astype(np.float32)
    labels = rng.integers(0, 5, size=(4, 10, 12))
    labels[rng.random(labels.shape) < 0.2] = IGNORE
    labels[2] = np.where(labels[2] == IGNORE, IGNORE, 3)  # a single class: skipped
    labels[3] = IGNORE                                    # all void: skipped
    metric = MPICD()
    metric.update(torch.from_numpy(sr[:2]), torch.from_numpy(labels[:2]))
    metric.update(torch.from_numpy(sr[2:]), torch.from_numpy(labels[2:]))
    expected = [_numpy_mpicd(sr[i], labels[i]) for i in range(2)]
    assert metric.compute() == pytest.approx(np.mean(expected), abs=1e-6)
    assert int(metric.count) == 2


@pytest.mark.filterwarnings("ignore:The ``compute`` method")
def test_mpicd_two_flat_colours_and_errors():
    sr = torch.zeros(1, 3, 4, 4)
    sr[0, :, :, 2:] = 1.0  # black left half, white right half
    labels = torch.zeros(1, 4, 4, dtype=torch.long)
    labels[0, :, 2:] = 1
    metric = MPICD()
    metric.update(sr, labels)
    assert metric.compute() == pytest.approx(math.sqrt(3))
    assert math.isnan(MPICD().compute())
    with pytest.raises(ValueError, match="differ"):
        metric.update(sr, labels[:, :2])
    with pytest.raises(ValueError, match="3, H, W"):
        metric.update(sr[:, :1], labels)
