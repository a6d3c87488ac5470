"""Tests of ulrzoo.models.afe: frozen VGG / timm / RADIO feature extractors for the losses."""

from __future__ import annotations

import textwrap
import warnings

import pytest
import timm
import torch
import torch.nn.functional as F
import torchvision
from safetensors.torch import save_file
from torch import nn

from ulrzoo.models.afe import RadioFeatures, TimmFeatures, VGGFeatures, tokens_to_nchw, vgg_layer_indices

IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def quiet(factory, *args, **kwargs):
    """Build without the expected random-init warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return factory(*args, **kwargs)


def count_warnings_mentioning(text: str, build) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build()
        build()
    return sum(text in str(w.message) for w in caught)


# ------------------------------------------------------------------------------------------ VGG
def test_vgg19_conv5_4_matches_torchvision_features_35(tmp_path) -> None:
    torch.manual_seed(0)
    reference = torchvision.models.vgg19(weights=None).eval()
    path = tmp_path / "vgg19-test.pth"
    state = {f"features.{k}": v for k, v in reference.features.state_dict().items()}
    state["classifier.6.bias"] = torch.zeros(1000)  # other keys of the torchvision file are ignored
    torch.save(state, path)

    afe = VGGFeatures("vgg19", "conv5_4", weights=str(path))
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        expected = reference.features[:35]((x - IMAGENET_MEAN) / IMAGENET_STD)
        torch.testing.assert_close(afe(x), expected)
    assert afe.out_channels == 512
    assert isinstance(reference.features[34], nn.Conv2d)
    assert len(afe.features) == 35  # ends on the conv itself, before its ReLU
    assert expected.min() < 0  # pre-activation features keep negative values


def test_vgg_layer_names_come_from_the_configuration() -> None:
    # vgg11 = [64, M, 128, M, 256, 256, M, 512, 512, M, 512, 512, M]: each conv is followed by a ReLU.
    names = vgg_layer_indices("vgg11")
    expected = {
        "conv1_1": 0, "relu1_1": 1, "pool1": 2, "conv2_1": 3, "relu2_1": 4, "pool2": 5,
        "conv3_1": 6, "relu3_1": 7, "conv3_2": 8, "relu3_2": 9, "pool3": 10,
        "conv4_1": 11, "relu4_1": 12, "conv4_2": 13, "relu4_2": 14, "pool4": 15,
        "conv5_1": 16, "relu5_1": 17, "conv5_2": 18, "relu5_2": 19, "pool5": 20,
    }
    assert names == expected
    assert vgg_layer_indices("vgg16")["relu4_3"] == 22  # the classic features[:23] perceptual layer
    assert vgg_layer_indices("vgg19")["conv5_4"] == 34
    afe = quiet(VGGFeatures, "vgg11", "conv3_2")
    out = afe(torch.rand(1, 3, 16, 24))
    assert out.shape == (1, 256, 4, 6) and afe.out_channels == 256


def test_vgg_unknown_layer_or_arch_raise() -> None:
    with pytest.raises(ValueError, match="conv5_4"):
        quiet(VGGFeatures, "vgg11", "conv5_4")  # vgg11 has 2 convs in block 5
    with pytest.raises(ValueError, match="vgg19"):
        quiet(VGGFeatures, "vgg20")


def test_frozen_eval_and_gradient_reaches_the_input() -> None:
    afe = quiet(VGGFeatures, "vgg11", "conv2_1")
    parent = nn.Sequential(nn.Identity(), afe)
    parent.train()
    assert parent.training and not afe.training
    assert not any(m.training for m in afe.modules())
    assert all(not p.requires_grad for p in afe.parameters())
    x = torch.rand(1, 3, 8, 8, requires_grad=True)
    parent(x).abs().sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is None for p in afe.parameters())


def test_vgg_missing_weights_raise_or_warn_once(tmp_path) -> None:
    missing = tmp_path / "vgg19-dcbb9e9d.pth"
    with pytest.raises(FileNotFoundError, match="vgg19-dcbb9e9d.pth"):
        VGGFeatures("vgg11", "conv1_1", weights=str(missing), allow_random=False)
    build = lambda: VGGFeatures("vgg11", "conv1_1", weights=str(missing), allow_random=True)  # noqa: E731
    assert count_warnings_mentioning(str(missing), build) == 1


def test_vgg_weights_without_feature_keys_are_rejected(tmp_path) -> None:
    path = tmp_path / "wrong.pth"
    torch.save({"classifier.0.weight": torch.zeros(2, 2)}, path)
    with pytest.raises(KeyError, match="0.weight"):
        VGGFeatures("vgg11", "conv1_1", weights=str(path))
    torch.save({"features.0.weight": torch.zeros(64, 3, 5, 5), "features.0.bias": torch.zeros(64)}, path)
    with pytest.raises(KeyError, match=r"wrong shapes 1 \['0.weight \(64, 3, 5, 5\) vs \(64, 3, 3, 3\)"):
        VGGFeatures("vgg11", "conv1_1", weights=str(path))


@pytest.mark.parametrize("bad", [torch.rand(3, 8, 8), torch.rand(1, 1, 8, 8), torch.zeros(1, 3, 8, 8, dtype=torch.uint8)])
def test_bad_input_raises(bad: torch.Tensor) -> None:
    with pytest.raises(ValueError, match="VGGFeatures"):
        quiet(VGGFeatures, "vgg11", "conv1_1")(bad)


# ------------------------------------------------------------------------------------------ timm
@pytest.mark.parametrize("suffix", [".pth", ".safetensors"])
def test_timm_cnn_weights_from_file_and_nchw_output(tmp_path, suffix: str) -> None:
    torch.manual_seed(0)
    reference = timm.create_model("resnet10t", pretrained=False).eval()
    path = tmp_path / f"resnet10t{suffix}"
    state = {k: v.contiguous() for k, v in reference.state_dict().items()}
    if suffix == ".safetensors":
        save_file(state, str(path))
    else:
        torch.save(state, path)

    afe = TimmFeatures("resnet10t", weights=str(path))
    x = torch.rand(2, 3, 64, 64)
    out = afe(x)
    assert out.shape == (2, 512, 2, 2) and afe.out_channels == 512
    with torch.no_grad():
        expected = reference.forward_features((x - IMAGENET_MEAN) / IMAGENET_STD)
    torch.testing.assert_close(out, expected)


def test_timm_missing_or_mismatched_weights(tmp_path) -> None:
    missing = tmp_path / "nowhere.safetensors"
    with pytest.raises(FileNotFoundError, match="nowhere.safetensors"):
        TimmFeatures("resnet10t", weights=str(missing), allow_random=False)
    wrong = tmp_path / "wrong.pth"
    torch.save({"conv1.0.weight": torch.zeros(1)}, wrong)
    with pytest.raises(KeyError, match="missing"):
        TimmFeatures("resnet10t", weights=str(wrong))


def test_timm_vit_tokens_become_nchw_without_prefix_tokens(tmp_path) -> None:
    torch.manual_seed(0)
    reference = timm.create_model("vit_tiny_patch16_224", pretrained=False, img_size=32).eval()
    path = tmp_path / "vit.pth"
    torch.save(reference.state_dict(), path)
    afe = TimmFeatures("vit_tiny_patch16_224", weights=str(path), img_size=32)
    x = torch.rand(2, 3, 48, 48)  # a fixed-size ViT: resized to its 32x32
    out = afe(x)
    assert out.shape == (2, 192, 2, 2)
    vit_mean_std = torch.full((1, 3, 1, 1), 0.5)  # vit_tiny's pretrained_cfg mean and std
    with torch.no_grad():
        resized = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False)
        tokens = reference.forward_features((resized - vit_mean_std) / vit_mean_std)
    assert tokens.shape == (2, 1 + 4, 192)
    expected = tokens[:, 1:].reshape(2, 2, 2, 192).permute(0, 3, 1, 2)
    torch.testing.assert_close(out, expected)


def test_timm_dynamic_vit_keeps_non_square_grid() -> None:
    afe = quiet(TimmFeatures, "vit_tiny_patch16_224", img_size=32, dynamic_img_size=True, input_size=(48, 32))
    out = afe(torch.rand(1, 3, 20, 20))
    assert out.shape == (1, 192, 3, 2)


def test_tokens_to_nchw_is_row_major() -> None:
    batch, prefix, h, w, c = 2, 2, 3, 4, 5
    tokens = torch.arange(batch * (prefix + h * w) * c, dtype=torch.float32).reshape(batch, prefix + h * w, c)
    out = tokens_to_nchw(tokens, (h, w), prefix)
    assert out.shape == (batch, c, h, w)
    for b, ch, i, j in [(0, 0, 0, 0), (1, 4, 2, 3), (0, 2, 1, 2)]:
        assert out[b, ch, i, j] == tokens[b, prefix + i * w + j, ch]
    with pytest.raises(ValueError, match="grid"):
        tokens_to_nchw(tokens, (5, 5), prefix)


# ------------------------------------------------------------------------------------------ RADIO
FAKE_HUBCONF = textwrap.dedent(
    '''
    dependencies = ["torch"]
    import torch
    from torch import nn


    class FakeRadio(nn.Module):
        def __init__(self, version, patch_size):
            super().__init__()
            self.received_version = version
            if patch_size:
                self.patch_size = patch_size
            self.embed = nn.Conv2d(3, 8, kernel_size=patch_size or 14, stride=patch_size or 14)

        def forward(self, x):
            grid = self.embed(x)  # (B, 8, h, w)
            spatial = grid.flatten(2).transpose(1, 2)  # (B, N, C) like RADIO's default
            return spatial.mean(1), spatial


    def radio_model(version="", progress=True, patch_size=PATCH, **kwargs):
        assert progress is False
        torch.manual_seed(0)
        return FakeRadio(version, patch_size)
    '''
)


def write_fake_radio_repo(folder, patch: int | None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "hubconf.py").write_text(FAKE_HUBCONF.replace("PATCH", repr(patch)))


def test_radio_through_a_local_hub_repo(tmp_path) -> None:
    repo = tmp_path / "RADIO"
    write_fake_radio_repo(repo, patch=14)
    checkpoint = tmp_path / "radio_v2.5-g.pth.tar"
    checkpoint.write_bytes(b"stand-in")
    afe = RadioFeatures(str(repo), checkpoint=str(checkpoint))
    assert afe.model.received_version == str(checkpoint)
    assert afe.patch_size == 14

    x = torch.rand(2, 3, 30, 40, requires_grad=True)
    out = afe(x)
    # sides rounded to multiples of 14: 30 -> 28, 40 -> 42; grid 2 x 3
    assert out.shape == (2, 8, 2, 3) and afe.out_channels == 8
    with torch.no_grad():
        expected = afe.model.embed(F.interpolate(x, size=(28, 42), mode="bilinear", align_corners=False))
    torch.testing.assert_close(out.detach(), expected)
    out.sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(not p.requires_grad for p in afe.parameters())
    afe.train()
    assert not afe.model.training


def test_radio_patch_size_from_version_when_model_does_not_say(tmp_path) -> None:
    repo = tmp_path / "RADIO"
    write_fake_radio_repo(repo, patch=None)  # the fake then uses 14 but exposes no patch_size
    afe = RadioFeatures(str(repo), checkpoint=None, version="radio_v2.5-g")
    assert afe.model.received_version == "radio_v2.5-g"
    assert afe.patch_size == 14
    assert afe(torch.rand(1, 3, 28, 14)).shape == (1, 8, 2, 1)


def test_radio_missing_repo_or_checkpoint(tmp_path) -> None:
    with pytest.raises(FileNotFoundError) as error:
        RadioFeatures(str(tmp_path / "no_repo"))
    assert "no_repo" in str(error.value) and "NVlabs/RADIO" in str(error.value)

    repo = tmp_path / "RADIO"
    write_fake_radio_repo(repo, patch=16)
    missing = tmp_path / "radio_v2.5-b.pth.tar"
    with pytest.raises(FileNotFoundError, match="radio_v2.5-b.pth.tar"):
        RadioFeatures(str(repo), checkpoint=str(missing))

    build = lambda: RadioFeatures(str(repo), checkpoint=str(missing), version="radio_v2.5-b", allow_random=True)  # noqa: E731
    assert count_warnings_mentioning(str(missing), build) == 1
    stand_in = quiet(build)
    assert stand_in.patch_size == 16
    out = stand_in(torch.rand(1, 3, 32, 48))
    assert out.shape == (1, stand_in.out_channels, 2, 3)
