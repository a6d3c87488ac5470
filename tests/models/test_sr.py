"""Tests for ulrzoo.models.sr: the authors' ESRGAN generator layout and numbers, and the bicubic "SR"."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from ulrzoo.models.sr import BicubicUpsampler, RRDBNet

from helpers.ulr2ss import FIXTURE, layout, needs_fixture, stand_in_weights


@needs_fixture
def test_state_dict_matches_authors_layout():
    expected = layout("gen")
    got = {k: tuple(v.shape) for k, v in RRDBNet(23, 64, 32).state_dict().items()}
    assert sorted(got) == sorted(expected)
    assert got == expected


@needs_fixture
def test_matches_authors_outputs_number_for_number():
    gen_sd, _ = stand_in_weights(seed=0)
    expected = np.load(FIXTURE / "expected_seed0.npz")
    model = RRDBNet().eval()
    model.load_state_dict(gen_sd, strict=True)
    with torch.no_grad():
        sr = model(torch.from_numpy(expected["gen_input"]).float())
    assert sr.shape == (1, 3, 384, 384)
    np.testing.assert_allclose(sr.numpy(), expected["sr"], rtol=0, atol=1e-4)


def _reference_forward(sd: dict[str, torch.Tensor], x: torch.Tensor, num_block: int, scale: int) -> torch.Tensor:
    """The generator written out as plain functional convs from the description in reference.md section 2."""
    def conv(t, name):
        return F.conv2d(t, sd[f"{name}.weight"], sd[f"{name}.bias"], padding=1)

    lrelu = lambda t: F.leaky_relu(t, 0.2)  # noqa: E731
    head = conv(x, "pre_block")
    feat = head
    for i in range(num_block):
        rrdb_in = feat
        for j in range(3):
            dense_in = feat
            inputs = [dense_in]
            for k in range(5):
                out = conv(torch.cat(inputs, 1), f"res_blocks.{i}.rrdb.{j}.blocks.{k}.conv")
                if k < 4:
                    out = lrelu(out)
                inputs.append(out)
            feat = 0.2 * out + dense_in
        feat = 0.2 * feat + rrdb_in
    feat = conv(feat, "conv") + head
    for s in range(int(np.log2(scale))):
        feat = lrelu(conv(F.interpolate(feat, scale_factor=2, mode="nearest"), f"upsample.{3 * s + 1}"))
    return conv(lrelu(conv(feat, "final.0")), "final.2")


@pytest.mark.parametrize("scale", [1, 2, 4, 8])
def test_small_config_matches_functional_reference(scale):
    torch.manual_seed(0)
    model = RRDBNet(num_block=2, num_feat=16, growth=8, scale=scale).eval()
    x = torch.rand(2, 3, 7, 9)
    with torch.no_grad():
        out = model(x)
        ref = _reference_forward(model.state_dict(), x, num_block=2, scale=scale)
    assert out.shape == (2, 3, 7 * scale, 9 * scale)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    upsample_convs = sorted(k for k in model.state_dict() if k.startswith("upsample.") and k.endswith(".weight"))
    assert upsample_convs == sorted(f"upsample.{3 * s + 1}.weight" for s in range(int(np.log2(scale))))


def test_backward_reaches_every_parameter():
    model = RRDBNet(num_block=2, num_feat=16, growth=8, scale=2)
    x = torch.rand(1, 3, 8, 8, requires_grad=True)
    model(x).square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_bicubic_skip_starts_as_bicubic_and_adds_the_learned_residual():
    torch.manual_seed(0)
    model = RRDBNet(num_block=2, num_feat=16, growth=8, scale=4, bicubic_skip=True).eval()
    x = torch.rand(2, 3, 8, 8)
    bicubic = F.interpolate(x, scale_factor=4, mode="bicubic", align_corners=False)
    with torch.no_grad():
        torch.testing.assert_close(model(x), bicubic, rtol=0, atol=0)   # zero last conv: exactly bicubic
        for p in model.final[-1].parameters():
            p.normal_(std=0.1)
        residual = _reference_forward(model.state_dict(), x, num_block=2, scale=4)
        torch.testing.assert_close(model(x), residual + bicubic, rtol=1e-5, atol=1e-5)
    # Same keys as without the skip: the authors' checkpoint layout is unchanged.
    assert model.state_dict().keys() == RRDBNet(num_block=2, num_feat=16, growth=8, scale=4).state_dict().keys()
    with pytest.raises(ValueError, match="bicubic_skip needs in_channels == out_channels"):
        RRDBNet(num_block=1, num_feat=8, growth=4, out_channels=1, bicubic_skip=True)


def test_bicubic_skip_trains_from_its_zero_last_conv():
    model = RRDBNet(num_block=1, num_feat=8, growth=4, scale=2, bicubic_skip=True)
    model(torch.rand(1, 3, 8, 8)).sub(0.5).square().mean().backward()
    assert model.final[-1].weight.grad.abs().sum() > 0   # the residual branch gets a gradient at once


@pytest.mark.parametrize("scale", [0, 3, 6, -2, 2.0, True])
def test_bad_scale_raises(scale):
    with pytest.raises(ValueError, match="power of two"):
        RRDBNet(num_block=1, num_feat=8, growth=4, scale=scale)


def test_wrong_input_channels_raise():
    model = RRDBNet(num_block=1, num_feat=8, growth=4, scale=2)
    with pytest.raises(ValueError, match=r"\(B, 3, h, w\)"):
        model(torch.rand(1, 4, 8, 8))
    with pytest.raises(ValueError):
        model(torch.rand(3, 8, 8))


@pytest.mark.parametrize("out_size", [96, 384, 8])
def test_bicubic_upsampler_matches_pil(out_size):
    rng = np.random.default_rng(1)
    img = rng.random((2, 3, 16, 16)).astype(np.float32)
    out = BicubicUpsampler(out_size)(torch.from_numpy(img))
    assert out.shape == (2, 3, out_size, out_size)
    # PIL's float-mode bicubic (antialiased, a=-0.5) per channel, then the same [0, 1] clamp
    expected = np.stack([
        np.stack([np.asarray(Image.fromarray(img[b, c], mode="F").resize((out_size, out_size), Image.BICUBIC))
                  for c in range(3)])
        for b in range(2)
    ]).clip(0.0, 1.0)
    np.testing.assert_allclose(out.numpy(), expected, atol=1e-5)
    assert out.min() >= 0.0 and out.max() <= 1.0


def test_bicubic_upsampler_clamps_and_has_no_parameters():
    # a hard 0/1 edge makes bicubic overshoot; the output must stay in [0, 1]
    x = torch.zeros(1, 3, 16, 16)
    x[..., 8:] = 1.0
    up = BicubicUpsampler(64)
    out = up(x)
    raw = F.interpolate(x, size=(64, 64), mode="bicubic", antialias=True, align_corners=False)
    assert raw.max() > 1.0 and raw.min() < 0.0  # the overshoot is real
    assert out.max() == 1.0 and out.min() == 0.0
    assert list(up.parameters()) == []
    constant = torch.full((1, 3, 16, 16), 0.3)
    torch.testing.assert_close(up(constant), torch.full((1, 3, 64, 64), 0.3))


def test_bicubic_upsampler_bad_input():
    with pytest.raises(ValueError):
        BicubicUpsampler(0)
    with pytest.raises(ValueError):
        BicubicUpsampler(64)(torch.rand(3, 16, 16))
    with pytest.raises(TypeError):
        BicubicUpsampler(64)(torch.zeros(1, 3, 16, 16, dtype=torch.uint8))
