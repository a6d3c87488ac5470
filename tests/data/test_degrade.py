"""The degradation against independent references: PIL's resize and numpy block means."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.data.degrade import RESIZE_METHODS, Degradation, quantize8, resize

PIL_FILTERS = {"bicubic": Image.BICUBIC, "bilinear": Image.BILINEAR}


def _random_image(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _structured_image(h: int, w: int) -> np.ndarray:
    """Hard edges, a checkerboard and a ramp: where bicubic overshoot and clipping matter."""
    yy, xx = np.mgrid[0:h, 0:w]
    ramp = xx * 255 // max(w - 1, 1)
    checker = ((xx // 3 + yy // 2) % 2) * 255
    disk = np.where((xx - w / 2) ** 2 + (yy - h / 2) ** 2 < (min(h, w) / 3) ** 2, 240, 10)
    return np.stack([ramp, checker, disk], -1).astype(np.uint8)


def _to_tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(a).permute(2, 0, 1).float() / 255.0


def _to_uint8(x: torch.Tensor) -> np.ndarray:
    return torch.round(x * 255).to(torch.uint8).permute(1, 2, 0).numpy()


CASES = [((384, 384), 16), ((64, 64), 16), ((100, 130), 16), ((16, 16), 96), ((16, 20), (40, 24))]


@pytest.mark.parametrize("method", ["bicubic", "bilinear"])
@pytest.mark.parametrize("make", [_random_image, _structured_image])
@pytest.mark.parametrize("shape,size", CASES)
def test_matches_pil_within_one_step(method, make, shape, size):
    img = make(*shape)
    out_hw = (size, size) if isinstance(size, int) else size
    ref = np.asarray(Image.fromarray(img).resize((out_hw[1], out_hw[0]), PIL_FILTERS[method])).astype(int)
    ours = _to_uint8(resize(_to_tensor(img), size, method)).astype(int)
    assert ours.shape == ref.shape
    assert np.abs(ours - ref).max() <= 1


def test_area_integer_ratio_is_block_mean():
    img = _random_image(64, 48, seed=3).astype(np.float64) / 255
    ref = img.reshape(16, 4, 12, 4, 3).mean(axis=(1, 3))
    ours = resize(torch.from_numpy(img).permute(2, 0, 1), (16, 12), "area").permute(1, 2, 0).numpy()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_area_non_integer_ratio_integrates_fractional_pixels():
    # 100x130 -> 16: replicating each pixel 4x (rows) / 8x (cols) makes every output footprint whole
    # pixels (400/16 = 25, 1040/16 = 65), so the exact area average is a plain block mean there.
    img = _random_image(100, 130, seed=4).astype(np.float64) / 255
    big = np.repeat(np.repeat(img, 4, axis=0), 8, axis=1)
    ref = big.reshape(16, 25, 16, 65, 3).mean(axis=(1, 3))
    ours = resize(torch.from_numpy(img).permute(2, 0, 1), 16, "area").permute(1, 2, 0).numpy()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_area_upsampling_integer_ratio_replicates():
    img = _random_image(4, 5, seed=5)
    ours = _to_uint8(resize(_to_tensor(img), (12, 10), "area"))
    np.testing.assert_array_equal(ours, np.repeat(np.repeat(img, 3, axis=0), 2, axis=1))


def test_quantize8_grid_and_clamp():
    x = torch.tensor([-0.3, 0.0, 0.1234, 0.5, 0.99999, 1.7], dtype=torch.float32)
    q = quantize8(x)
    np.testing.assert_allclose(q.numpy(), np.round(np.clip(x.numpy(), 0, 1) * 255) / 255, atol=1e-7)
    scaled = q.numpy() * 255
    np.testing.assert_allclose(scaled, np.round(scaled), atol=1e-4)
    assert q.min() >= 0 and q.max() <= 1


def test_degradation_output_is_on_the_8bit_grid():
    hr = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    deg = Degradation(lr_size=16, method="bicubic")
    lr = deg(hr)
    assert lr.shape == (2, 3, 16, 16) and lr.dtype == torch.float32
    v = lr.numpy() * 255
    np.testing.assert_allclose(v, np.round(v), atol=1e-4)
    # quantize=False is the float path; quantize=True the 8-bit PIL-exact one: one level apart at most
    unq = Degradation(16, "bicubic", quantize=False)(hr)
    torch.testing.assert_close(unq, resize(hr, 16, "bicubic"), rtol=0, atol=0)
    assert (quantize8(unq) - lr).abs().max() <= 1 / 255 + 1e-6
    # area has no PIL counterpart: still the float average, rounded
    torch.testing.assert_close(Degradation(16, "area")(hr), quantize8(resize(hr, 16, "area")), rtol=0, atol=0)


@pytest.mark.parametrize("method", RESIZE_METHODS)
def test_batch_and_single_paths_agree(method):
    hr = torch.rand(3, 3, 50, 70, generator=torch.Generator().manual_seed(1))
    batch = resize(hr, 16, method)
    for i in range(3):
        torch.testing.assert_close(resize(hr[i], 16, method), batch[i], rtol=0, atol=1e-6)
    deg = Degradation(16, method)
    torch.testing.assert_close(deg(hr)[1], deg(hr[1]), rtol=0, atol=0)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="bicubic, bilinear, area"):
        resize(torch.rand(3, 8, 8), 4, "lanczos")
    with pytest.raises(ValueError, match="valid methods"):
        Degradation(16, method="nearest")
    with pytest.raises(TypeError, match="float"):
        resize(torch.zeros(3, 8, 8, dtype=torch.uint8), 4)
    with pytest.raises(ValueError, match="shape"):
        resize(torch.rand(8, 8), 4)
    with pytest.raises(ValueError, match="3 RGB channels"):
        Degradation(4)(torch.rand(1, 8, 8))
    with pytest.raises(ValueError, match="positive"):
        resize(torch.rand(3, 8, 8), 0)


def test_repr_and_attributes():
    deg = Degradation(lr_size=8, method="area")
    assert deg.lr_size == 8 and deg.method == "area"
    assert repr(deg) == "Degradation(lr_size=8, method='area', quantize=True)"
