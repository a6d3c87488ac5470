"""Tests for ulrzoo.models.deeplab (and the BatchNorm of ulrzoo.models.norm)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
import torchvision
from torch import nn

from ulrzoo.models.deeplab import IMAGENET_MEAN, IMAGENET_STD, DeepLabV3Plus
from ulrzoo.models.norm import SingleValueSafeBatchNorm2d
from ulrzoo.models.sr import RRDBNet

from helpers.ulr2ss import FIXTURE, layout, needs_fixture, stand_in_weights

# The fixture stores logits as float16: for |logit| < 4 one float16 step is at most 2**-9,
# so a right implementation lands within half a step (2**-10) plus float32 noise.
LOGIT_ATOL = 2e-3
# pixels whose top two stored logits are this close may flip argmax through float error
TIE_MARGIN = 2e-3


@pytest.fixture(scope="module")
def fixture_state_dicts():
    return stand_in_weights(seed=0)


@pytest.fixture(scope="module")
def authors_deeplab(fixture_state_dicts):
    model = DeepLabV3Plus(14, 101, input_norm="none").eval()
    model.load_state_dict(fixture_state_dicts[1], strict=True)
    return model


def _check_against_expected(logits: torch.Tensor, expected) -> None:
    stored = expected["logits"].astype(np.float32)
    assert logits.shape == stored.shape == (1, 14, 384, 384)
    np.testing.assert_allclose(logits.numpy(), stored, rtol=0, atol=LOGIT_ATOL)
    top2 = np.sort(stored, axis=1)[:, -2:]
    clear = (top2[:, 1] - top2[:, 0]) > TIE_MARGIN
    pred = logits.argmax(1).numpy()
    assert (pred[clear] == expected["pred"][clear]).all()
    assert (pred != expected["pred"]).sum() <= 10


@needs_fixture
def test_state_dict_matches_authors_layout():
    expected = layout("seg")
    got = {k: tuple(v.shape) for k, v in DeepLabV3Plus(14, 101, input_norm="none").state_dict().items()}
    assert sorted(got) == sorted(expected)
    assert got == expected


@needs_fixture
def test_deeplab_matches_authors_logits_on_their_sr(authors_deeplab):
    """DeepLab alone, fed the fixture's stored generator output."""
    expected = np.load(FIXTURE / "expected_seed0.npz")
    with torch.no_grad():
        logits = authors_deeplab(torch.from_numpy(expected["sr"]))
    _check_against_expected(logits, expected)


@needs_fixture
def test_full_chain_matches_authors_outputs(fixture_state_dicts, authors_deeplab):
    """gen_input -> RRDBNet -> DeepLab, as the authors' inference (about 4 s on 2 CPU cores)."""
    expected = np.load(FIXTURE / "expected_seed0.npz")
    generator = RRDBNet().eval()
    generator.load_state_dict(fixture_state_dicts[0], strict=True)
    with torch.no_grad():
        sr = generator(torch.from_numpy(expected["gen_input"]))
        logits = authors_deeplab(sr)
    np.testing.assert_allclose(sr.numpy(), expected["sr"], rtol=0, atol=1e-4)
    _check_against_expected(logits, expected)


def test_resnet101_layer4_multi_grid_and_strides():
    model = DeepLabV3Plus(14, 101, input_norm="none")
    layer4 = model.backbone.layer4
    assert [block.conv2.dilation for block in layer4] == [(2, 2), (4, 4), (8, 8)]
    assert [block.conv2.padding for block in layer4] == [(2, 2), (4, 4), (8, 8)]
    assert all(m.stride == (1, 1) for m in layer4.modules() if isinstance(m, nn.Conv2d))
    assert model.backbone.layer3[0].conv2.stride == (2, 2) and model.backbone.layer3[0].conv2.dilation == (1, 1)
    assert [model.aspp.aspp2.atrous_conv.dilation, model.aspp.aspp3.atrous_conv.dilation,
            model.aspp.aspp4.atrous_conv.dilation] == [(6, 6), (12, 12), (18, 18)]


def test_output_stride_8_dilations():
    model = DeepLabV3Plus(5, 50, output_stride=8)
    assert {b.conv2.dilation for b in model.backbone.layer3} == {(2, 2)}
    assert [b.conv2.dilation for b in model.backbone.layer4] == [(4, 4), (8, 8), (16, 16)]
    assert model.aspp.aspp4.atrous_conv.dilation == (36, 36)
    with torch.no_grad():
        high, low = model.eval().backbone(torch.rand(1, 3, 64, 64))
    assert high.shape == (1, 2048, 8, 8) and low.shape == (1, 256, 16, 16)


@pytest.mark.parametrize("size", [(64, 64), (50, 37), (16, 16)])
def test_resnet18_shapes(size):
    model = DeepLabV3Plus(num_classes=6, encoder_depth=18).eval()
    with torch.no_grad():
        out = model(torch.rand(2, 3, *size))
        high, low = model.backbone(torch.rand(1, 3, 64, 64))
    assert out.shape == (2, 6, *size)
    assert high.shape == (1, 512, 4, 4) and low.shape == (1, 64, 16, 16)  # output stride 16, low level 4


def test_resnet18_layer4_dilations():
    layer4 = DeepLabV3Plus(encoder_depth=18).backbone.layer4
    # two BasicBlocks: multi-grid (1, 2, 4) uses its first two entries, both 3x3 convs of a block share it
    assert [(b.conv1.dilation, b.conv2.dilation) for b in layer4] == [((2, 2), (2, 2)), ((4, 4), (4, 4))]
    assert layer4[0].conv1.stride == (1, 1) and layer4[0].downsample[0].stride == (1, 1)


def test_backward_and_batch1_training_with_1x1_aspp_map():
    model = DeepLabV3Plus(num_classes=4, encoder_depth=18).train()
    x = torch.rand(1, 3, 16, 16, requires_grad=True)
    high, _ = model.backbone(x)
    assert high.shape[-2:] == (1, 1)  # the ASPP sees a single value per channel
    out = model(x)
    assert out.shape == (1, 4, 16, 16)
    nn.functional.cross_entropy(out, torch.randint(0, 4, (1, 16, 16))).backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    assert model.decoder.last_conv[8].weight.grad.abs().sum() > 0
    assert model.backbone.conv1.weight.grad.abs().sum() > 0
    # batch 2 at 64 px trains the ordinary way
    model(torch.rand(2, 3, 64, 64)).mean().backward()


def test_imagenet_input_norm_equals_normalizing_by_hand():
    torch.manual_seed(0)
    normed = DeepLabV3Plus(num_classes=3, encoder_depth=18, input_norm="imagenet").eval()
    raw = DeepLabV3Plus(num_classes=3, encoder_depth=18, input_norm="none").eval()
    raw.load_state_dict(normed.state_dict())
    x = torch.rand(1, 3, 32, 48)
    by_hand = (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        torch.testing.assert_close(normed(x), raw(by_hand))
        assert not torch.allclose(normed(x), raw(x))


def test_encoder_weights_load_from_torchvision_state_dict(tmp_path):
    torch.manual_seed(123)
    reference = torchvision.models.resnet18(weights=None).eval()
    path = tmp_path / "resnet18-f37072fd.pth"
    torch.save(reference.state_dict(), path)
    model = DeepLabV3Plus(num_classes=3, encoder_depth=18, encoder_weights=str(path)).eval()
    backbone_sd = model.backbone.state_dict()
    for key, value in reference.state_dict().items():
        if not key.startswith("fc."):
            torch.testing.assert_close(backbone_sd[key], value, rtol=0, atol=0)
    # layers 1-3 are not dilated at output stride 16: their outputs equal torchvision's
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        t = reference.maxpool(reference.relu(reference.bn1(reference.conv1(x))))
        t1 = reference.layer1(t)
        t3 = reference.layer3(reference.layer2(t1))
        high, low = model.backbone(x)
        ours3 = model.backbone.layer3(model.backbone.layer2(low))
    torch.testing.assert_close(low, t1)
    torch.testing.assert_close(ours3, t3)
    assert high.shape == (1, 512, 4, 4)


def test_encoder_weights_key_mismatch_is_listed(tmp_path):
    sd = torchvision.models.resnet18(weights=None).state_dict()
    sd["layer9.weight"] = torch.zeros(1)
    del sd["layer1.0.conv1.weight"]
    path = tmp_path / "bad.pth"
    torch.save(sd, path)
    with pytest.raises(ValueError, match="layer9.weight") as err:
        DeepLabV3Plus(encoder_depth=18, encoder_weights=str(path))
    assert "layer1.0.conv1.weight" in str(err.value)
    # a ResNet of another depth does not fit either
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), path)
    with pytest.raises(ValueError, match="resnet18"):
        DeepLabV3Plus(encoder_depth=18, encoder_weights=str(path))


def test_missing_encoder_weights(tmp_path):
    missing = tmp_path / "nowhere" / "resnet101.pth"
    with pytest.raises(FileNotFoundError) as err:
        DeepLabV3Plus(encoder_depth=18, encoder_weights=str(missing), allow_random=False)
    message = str(err.value)
    assert str(missing) in message and "resnet18-f37072fd.pth" in message and "paths.weights_dir" in message
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = DeepLabV3Plus(encoder_depth=18, encoder_weights=str(missing), allow_random=True)
    assert len(caught) == 1 and "random" in str(caught[0].message) and str(missing) in str(caught[0].message)
    assert model(torch.rand(1, 3, 32, 32)).shape == (1, 14, 32, 32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # None means deliberately random: no warning
        DeepLabV3Plus(encoder_depth=18, encoder_weights=None)


def test_bad_arguments_and_inputs():
    with pytest.raises(ValueError, match="encoder_depth"):
        DeepLabV3Plus(encoder_depth=42)
    with pytest.raises(ValueError, match="output_stride"):
        DeepLabV3Plus(encoder_depth=18, output_stride=32)
    with pytest.raises(ValueError, match="input_norm"):
        DeepLabV3Plus(encoder_depth=18, input_norm="sam")
    with pytest.raises(ValueError, match="multi_grid"):
        DeepLabV3Plus(encoder_depth=50, multi_grid=(1, 2))
    model = DeepLabV3Plus(encoder_depth=18)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        model(torch.rand(1, 1, 32, 32))
    with pytest.raises(ValueError, match=">= 16"):
        model(torch.rand(1, 3, 15, 32))


def test_single_value_batchnorm_uses_running_stats():
    bn = SingleValueSafeBatchNorm2d(3).train()
    with torch.no_grad():
        bn.running_mean.copy_(torch.tensor([0.5, -1.0, 2.0]))
        bn.running_var.copy_(torch.tensor([4.0, 0.25, 1.0]))
        bn.weight.copy_(torch.tensor([1.0, 2.0, -1.0]))
        bn.bias.copy_(torch.tensor([0.0, 1.0, 0.5]))
    x = torch.tensor([1.5, 0.0, 3.0]).view(1, 3, 1, 1)
    out = bn(x)
    by_hand = torch.tensor([(1.5 - 0.5) / np.sqrt(4.0 + 1e-5) * 1.0 + 0.0,
                            (0.0 + 1.0) / np.sqrt(0.25 + 1e-5) * 2.0 + 1.0,
                            (3.0 - 2.0) / np.sqrt(1.0 + 1e-5) * -1.0 + 0.5]).view(1, 3, 1, 1).float()
    torch.testing.assert_close(out, by_hand)
    torch.testing.assert_close(bn.running_mean, torch.tensor([0.5, -1.0, 2.0]))  # statistics untouched
    torch.testing.assert_close(bn.running_var, torch.tensor([4.0, 0.25, 1.0]))
    # more than one value per channel: exactly nn.BatchNorm2d, running-statistics update included
    plain = nn.BatchNorm2d(3).train()
    plain.load_state_dict(bn.state_dict())
    y = torch.randn(2, 3, 1, 1)
    torch.testing.assert_close(bn(y), plain(y))
    torch.testing.assert_close(bn.running_mean, plain.running_mean)
    assert list(bn.state_dict()) == list(nn.BatchNorm2d(3).state_dict())
    with pytest.raises(ValueError):
        bn(torch.rand(3, 4))
