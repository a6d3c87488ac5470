"""Tests for ulrzoo.models.disc: PatchGAN shapes, spectral norm everywhere, SAD input checks, one_hot."""
from __future__ import annotations

import math

import pytest
import torch
from torch import nn
from torch.nn.utils import parametrize

from ulrzoo.models.disc import Discriminator


def _expected_side(n: int, num_layers: int) -> int:
    # each stride-2, 3x3, padding-1 conv maps n -> floor((n + 2 - 3) / 2) + 1
    for _ in range(num_layers):
        n = (n - 1) // 2 + 1
    return n


@pytest.mark.parametrize("size", [(8, 8), (16, 16), (37, 50), (64, 64), (384, 384), (9, 23)])
@pytest.mark.parametrize("num_classes", [0, 5])
def test_output_shape_at_many_sizes(size, num_classes):
    disc = Discriminator(num_classes=num_classes, base_channels=8, num_layers=4)
    h, w = size
    image = torch.rand(2, 3, h, w)
    seg = torch.softmax(torch.randn(2, num_classes, h, w), 1) if num_classes else None
    out = disc(image, seg)
    assert out.shape == (2, 1, _expected_side(h, 4), _expected_side(w, 4))
    assert out.shape[-1] >= 1 and out.shape[-2] >= 1
    assert torch.isfinite(out).all()


def test_default_widths_and_input_channels():
    disc = Discriminator(num_classes=14)
    convs = [m for m in disc.modules() if isinstance(m, nn.Conv2d)]
    assert convs[0].in_channels == 17
    assert [c.out_channels for c in convs] == [64, 128, 256, 512, 512, 1]
    assert Discriminator().net[0].in_channels == 3


def test_every_layer_is_spectrally_normalized():
    disc = Discriminator(num_classes=3, base_channels=8, num_layers=3)
    layers = [m for m in disc.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    assert len(layers) == 5
    for layer in layers:
        assert parametrize.is_parametrized(layer, "weight")
        assert type(layer.parametrizations.weight[0]).__name__ == "_SpectralNorm"


def test_normalized_weights_have_unit_spectral_norm():
    torch.manual_seed(0)
    disc = Discriminator(num_classes=2, base_channels=8, num_layers=3).train()
    image, seg = torch.rand(2, 3, 16, 16), torch.rand(2, 2, 16, 16)
    for _ in range(40):  # each training-mode forward runs one power iteration per layer
        disc(image, seg)
    disc.eval()  # eval: read the normalized weights without another iteration
    with torch.no_grad():
        for layer in (m for m in disc.modules() if isinstance(m, nn.Conv2d)):
            raw = layer.parametrizations.weight.original
            normalized = layer.weight
            sigma_raw = torch.linalg.matrix_norm(raw.reshape(raw.shape[0], -1), ord=2)
            sigma = torch.linalg.matrix_norm(normalized.reshape(normalized.shape[0], -1), ord=2)
            assert sigma_raw > 0 and not math.isclose(float(sigma_raw), 1.0, rel_tol=0.05)  # normalization matters
            assert float(sigma) == pytest.approx(1.0, abs=0.03)


def test_backward_gives_gradients_to_image_and_seg():
    disc = Discriminator(num_classes=3, base_channels=8, num_layers=2)
    image = torch.rand(1, 3, 12, 20, requires_grad=True)
    seg = torch.rand(1, 3, 12, 20, requires_grad=True)
    disc(image, seg).mean().backward()
    assert image.grad.abs().sum() > 0 and seg.grad.abs().sum() > 0


def test_seg_conditioning_changes_the_output():
    torch.manual_seed(0)
    disc = Discriminator(num_classes=3, base_channels=8, num_layers=2).eval()
    image = torch.rand(1, 3, 16, 16)
    a = disc(image, torch.zeros(1, 3, 16, 16))
    b = disc(image, torch.ones(1, 3, 16, 16))
    assert not torch.allclose(a, b)


def test_bad_inputs_raise_clear_errors():
    sad = Discriminator(num_classes=4, base_channels=8, num_layers=2)
    rgb = Discriminator(num_classes=0, base_channels=8, num_layers=2)
    image = torch.rand(2, 3, 16, 16)
    with pytest.raises(ValueError, match="needs seg"):
        sad(image)
    with pytest.raises(ValueError, match=r"\(B, 4, H, W\)"):
        sad(image, torch.rand(2, 3, 16, 16))
    with pytest.raises(ValueError, match="height x width"):
        sad(image, torch.rand(2, 4, 8, 8))
    with pytest.raises(ValueError, match="batch size"):
        sad(image, torch.rand(1, 4, 16, 16))
    with pytest.raises(TypeError, match="one_hot"):
        sad(image, torch.zeros(2, 4, 16, 16, dtype=torch.long))
    with pytest.raises(ValueError, match="RGB discriminator"):
        rgb(image, torch.rand(2, 4, 16, 16))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        rgb(torch.rand(2, 4, 16, 16))
    with pytest.raises(ValueError, match=">= 8"):
        rgb(torch.rand(2, 3, 7, 16))


def test_one_hot_against_hand_made_example():
    label = torch.tensor([[[0, 2, 255],
                           [1, 255, 2]]])
    expected = torch.tensor([[
        [[1, 0, 0], [0, 0, 0]],  # class 0
        [[0, 0, 0], [1, 0, 0]],  # class 1
        [[0, 1, 0], [0, 0, 1]],  # class 2
    ]], dtype=torch.float32)
    out = Discriminator.one_hot(label, 3)
    assert out.dtype == torch.float32 and out.shape == (1, 3, 2, 3)
    torch.testing.assert_close(out, expected)
    # a custom ignore index, on an instance
    out_custom = Discriminator(num_classes=3).one_hot(torch.tensor([[[0, -1]]]), 3, ignore_index=-1)
    torch.testing.assert_close(out_custom, torch.tensor([[[[1.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]]]]))


def test_one_hot_bad_inputs():
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        Discriminator.one_hot(torch.tensor([[[0, 3]]]), 3)
    with pytest.raises(ValueError, match=r"\(B, H, W\)"):
        Discriminator.one_hot(torch.zeros(4, 4, dtype=torch.long), 3)
    with pytest.raises(TypeError):
        Discriminator.one_hot(torch.zeros(1, 4, 4), 3)
