"""The 8-bit path (resize8, upsample_input, Degradation(quantize=True)) is PIL's Image.resize, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image
from skimage import data

from ulrzoo.data.degrade import Degradation, quantize8, quantize16, resize, resize8, upsample_input

PIL_FILTERS = {"bicubic": Image.BICUBIC, "bilinear": Image.BILINEAR}
PHOTOS = ["astronaut", "coffee", "chelsea"]


def _authors_crop(a: np.ndarray, side: int = 384) -> np.ndarray:
    """Centre side x side crop by PIL's crop box, as the authors' chain does; PIL fills outside the
    image with black (chelsea is 300 rows high: black bands, hard edges)."""
    img = Image.fromarray(a)
    left, top = (img.width - side) // 2, (img.height - side) // 2
    return np.asarray(img.crop((left, top, left + side, top + side)))


def _pil(a: np.ndarray, hw: tuple[int, int], method: str) -> np.ndarray:
    return np.asarray(Image.fromarray(a).resize((hw[1], hw[0]), PIL_FILTERS[method]))


def _to_float(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(a.copy()).permute(2, 0, 1).float() / 255.0


def _levels(x: torch.Tensor) -> np.ndarray:
    return torch.round(x * 255).to(torch.uint8).permute(1, 2, 0).numpy()


@pytest.fixture(scope="module", params=PHOTOS)
def photo(request) -> np.ndarray:
    return _authors_crop(getattr(data, request.param)())


@pytest.mark.parametrize("method", ["bicubic", "bilinear"])
def test_photograph_chain_is_pil_exact(photo, method):
    """The authors' chain 384 -> 16 -> 96, 8-bit throughout: every value equal."""
    ref16 = _pil(photo, (16, 16), method)
    ref96 = _pil(ref16, (96, 96), method)
    lr = Degradation(lr_size=16, method=method, quantize=True)(_to_float(photo))
    np.testing.assert_array_equal(_levels(lr), ref16)
    up = upsample_input(lr, 96, method)
    assert up.shape == (3, 96, 96) and up.dtype == torch.float32
    np.testing.assert_array_equal(_levels(up), ref96)
    torch.testing.assert_close(up, quantize8(up), rtol=0, atol=0)  # on the 8-bit grid


def _random_image(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _structured_image(h: int, w: int) -> np.ndarray:
    """0/255 stripes and a checkerboard: maximal bicubic overshoot, so the clipping between passes matters."""
    yy, xx = np.mgrid[0:h, 0:w]
    stripes = (xx % 2) * 255
    checker = ((xx // 3 + yy // 2) % 2) * 255
    disk = np.where((xx - w / 2) ** 2 + (yy - h / 2) ** 2 < (min(h, w) / 3) ** 2, 250, 5)
    return np.stack([stripes, checker, disk], -1).astype(np.uint8)


# down/up, integer and non-integer ratios, non-square, one axis only, to/from one pixel
CASES = [((384, 384), (16, 16)), ((64, 64), (16, 16)), ((100, 130), (16, 16)), ((16, 16), (96, 96)),
         ((16, 20), (40, 24)), ((7, 5), (300, 211)), ((50, 50), (50, 17)), ((33, 40), (90, 40)),
         ((37, 29), (1, 1)), ((1, 1), (5, 3)), ((300, 451), (16, 23))]


@pytest.mark.parametrize("method", ["bicubic", "bilinear"])
@pytest.mark.parametrize("make", [_random_image, _structured_image])
@pytest.mark.parametrize("shape,size", CASES)
def test_uint8_and_float_paths_equal_pil(method, make, shape, size):
    img = make(*shape)
    ref = _pil(img, size, method)
    out8 = resize8(torch.from_numpy(img.copy()).permute(2, 0, 1), size, method)
    assert out8.dtype == torch.uint8
    np.testing.assert_array_equal(out8.permute(1, 2, 0).numpy(), ref)
    np.testing.assert_array_equal(_levels(resize8(_to_float(img), size, method)), ref)


def test_hand_computed_bilinear_halving():
    """1x4 -> 1x2 bilinear, worked by hand from Pillow's description: scale 2 widens the triangle to
    support 2; output 0 (centre 1.0) takes inputs 0..2 at offsets -0.5, 0.5, 1.5 -> weights 3/4, 3/4,
    1/4 -> normalised 3/7, 3/7, 1/7; output 1 mirrors it over inputs 1..3. Coefficients are rounded to
    22 fractional bits; result = (sum + 2**21) >> 22."""
    c3, c1 = round(3 / 7 * 2**22), round(1 / 7 * 2**22)
    row = [10, 200, 30, 255]
    want = [(row[0] * c3 + row[1] * c3 + row[2] * c1 + 2**21) >> 22,
            (row[1] * c1 + row[2] * c3 + row[3] * c3 + 2**21) >> 22]
    x = torch.tensor(row, dtype=torch.uint8).view(1, 1, 4)
    assert resize8(x, (1, 2), "bilinear").flatten().tolist() == want
    assert resize8(x.transpose(1, 2), (2, 1), "bilinear").flatten().tolist() == want  # vertical pass alone


def test_batch_single_and_dtypes():
    imgs = np.stack([_random_image(48, 40, seed=s) for s in range(3)])
    batch = torch.from_numpy(imgs).permute(0, 3, 1, 2).float() / 255
    out = resize8(batch, 16)
    assert out.shape == (3, 3, 16, 16)
    for i in range(3):
        torch.testing.assert_close(resize8(batch[i], 16), out[i], rtol=0, atol=0)
        np.testing.assert_array_equal(_levels(out[i]), _pil(imgs[i], (16, 16), "bicubic"))
    out64 = resize8(batch.double(), 16)
    assert out64.dtype == torch.float64
    torch.testing.assert_close(out64.float(), out, rtol=0, atol=0)
    deg = Degradation(16)
    torch.testing.assert_close(deg(batch)[2], deg(batch[2]), rtol=0, atol=0)


def test_off_grid_floats_are_taken_as_their_8bit_image():
    x = torch.rand(3, 40, 40, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(resize8(x, 16), resize8(quantize8(x), 16), rtol=0, atol=0)
    torch.testing.assert_close(upsample_input(x, 64), upsample_input(quantize8(x), 64), rtol=0, atol=0)


def test_area_and_float_paths_are_unchanged():
    img = _random_image(64, 48, seed=3)
    x = _to_float(img)
    ref = img.astype(np.float64).reshape(16, 4, 12, 4, 3).mean(axis=(1, 3))  # integer-ratio block mean
    np.testing.assert_array_equal(_levels(resize8(x, (16, 12), "area")), np.round(ref).astype(np.uint8))
    torch.testing.assert_close(Degradation(16, "bicubic", quantize=False)(x), resize(x, 16, "bicubic"), rtol=0, atol=0)


def test_depth_keeps_the_16bit_float_path():
    depth = torch.linspace(0, 1, 64 * 64).view(1, 64, 64) ** 2
    deg = Degradation(16)
    d = deg.depth(depth)
    torch.testing.assert_close(d, quantize16(resize(depth, 16, "bicubic")), rtol=0, atol=0)
    assert (d - quantize8(d)).abs().max() > 1e-4  # finer than the 8-bit grid


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="valid methods"):
        resize8(torch.rand(3, 8, 8), 4, "lanczos")
    with pytest.raises(ValueError, match="shape"):
        resize8(torch.zeros(8, 8, dtype=torch.uint8), 4)
    with pytest.raises(TypeError, match="float"):
        resize8(torch.zeros(3, 8, 8, dtype=torch.int16), 4)
    with pytest.raises(TypeError, match="upsample_input"):
        upsample_input(torch.zeros(3, 8, 8, dtype=torch.uint8), 16)
    with pytest.raises(ValueError, match="positive"):
        upsample_input(torch.rand(3, 8, 8), (0, 4))
