"""Tests of ulrzoo.models.sam_adapter: SAM ViT + Medical-SAM-Adapter adapters + semantic head."""

from __future__ import annotations

import warnings
from functools import partial

import pytest
import torch
import torch.nn.functional as F
from segment_anything import build_sam_vit_b
from segment_anything.modeling.image_encoder import ImageEncoderViT
from torch import nn

from ulrzoo.models.sam_adapter import SamAdapterSeg

TINY = dict(embed_dim=32, depth=2, num_heads=2, global_attn_indexes=(1,), window_size=3, head_channels=8)


def tiny_model(img_size: int = 64, **kwargs) -> SamAdapterSeg:
    torch.manual_seed(0)
    return SamAdapterSeg(num_classes=14, img_size=img_size, **{**TINY, **kwargs})


def plain_tiny_encoder(img_size: int) -> ImageEncoderViT:
    """The un-adapted SAM encoder with the tiny settings (as segment_anything's builder would make it)."""
    return ImageEncoderViT(
        img_size=img_size, patch_size=16, embed_dim=32, depth=2, num_heads=2, mlp_ratio=4.0, out_chans=256,
        qkv_bias=True, norm_layer=partial(nn.LayerNorm, eps=1e-6), use_rel_pos=True, window_size=3,
        global_attn_indexes=(1,),
    )


def is_adapter(name: str) -> bool:
    return "space_adapter" in name or "mlp_adapter" in name


@pytest.mark.parametrize("batch", [1, 2])
def test_forward_shape(batch: int) -> None:
    model = tiny_model()
    out = model(torch.rand(batch, 3, 64, 64))
    assert out.shape == (batch, 14, 64, 64)
    assert torch.isfinite(out).all()


def test_other_input_size_is_resized_and_logits_come_back_at_input_size() -> None:
    model = tiny_model().eval()
    x = torch.rand(1, 3, 48, 80)
    out = model(x)
    assert out.shape == (1, 14, 48, 80)
    # Encoder + head on the input resized bilinearly to img_size, stride-4 logits resized to the input size.
    resized = F.interpolate(x, size=(64, 64), mode="bilinear", align_corners=False)
    stride4 = model.head(model.encode(model.normalize(resized)))
    assert stride4.shape == (1, 14, 16, 16)
    expected = F.interpolate(stride4, size=(48, 80), mode="bilinear", align_corners=False)
    torch.testing.assert_close(out, expected)


def test_only_adapters_and_head_train_and_receive_gradients() -> None:
    model = tiny_model()
    # Give the adapters a non-zero last layer so that gradients reach their first layer too.
    for name, param in model.named_parameters():
        if is_adapter(name) and ".up." in name:
            nn.init.normal_(param, std=0.02)
    model(torch.rand(2, 3, 64, 64)).square().mean().backward()
    encoder_names = {"encoder." + n for n, _ in model.encoder.named_parameters()}
    for name, param in model.named_parameters():
        if name in encoder_names and not is_adapter(name):
            assert not param.requires_grad, name
            assert param.grad is None, name
        else:  # adapters and head
            assert param.requires_grad, name
            assert param.grad is not None and param.grad.abs().sum() > 0, name
    trainable = set(model.trainable_parameter_names())
    assert trainable == {n for n, p in model.named_parameters() if p.requires_grad}
    assert any(n.startswith("head.") for n in trainable)
    assert sum(is_adapter(n) for n in trainable) == 2 * 2 * 4  # 2 blocks x 2 adapters x (2 weights + 2 biases)


def test_train_encoder_makes_every_encoder_weight_train() -> None:
    model = tiny_model(train_encoder=True)
    model(torch.rand(2, 3, 64, 64)).square().mean().backward()
    assert set(model.trainable_parameter_names()) == {n for n, _ in model.named_parameters()}
    # The zero-initialised adapters pass no gradient to their first layer; every original weight gets one.
    encoder = {"encoder." + n: p for n, p in model.encoder.named_parameters() if not is_adapter(n)}
    for name, param in encoder.items():
        assert param.grad is not None and param.grad.abs().sum() > 0, name


@pytest.mark.parametrize("patch", [4, 8])
def test_smaller_patch_gives_a_finer_token_grid(patch: int) -> None:
    model = tiny_model(patch_size=patch).eval()
    x = torch.rand(1, 3, 64, 64)
    assert model.encode(model.normalize(x)).shape == (1, 256, 64 // patch, 64 // patch)
    # The head's stride-4 logits of a patch-p grid: 4 * 64 / p per side, then resized to the input.
    assert model.head(model.encode(model.normalize(x))).shape[-1] == 4 * 64 // patch
    assert model(x).shape == (1, 14, 64, 64)


def test_vit_b_encoder_matches_official_sam_names_and_count() -> None:
    model = SamAdapterSeg(img_size=1024, variant="vit_b")
    official = build_sam_vit_b(checkpoint=None).image_encoder
    ours = {n: p.shape for n, p in model.encoder.named_parameters() if not is_adapter(n)}
    theirs = {n: p.shape for n, p in official.named_parameters()}
    assert ours == theirs  # same names and shapes: an official checkpoint loads key by key
    assert sum(p.numel() for p in official.parameters()) == sum(torch.Size(s).numel() for s in ours.values())
    adapter_count = sum(p.numel() for n, p in model.encoder.named_parameters() if is_adapter(n))
    dim, hidden = 768, 192  # bottleneck D -> D/4 -> D, two adapters per block, 12 blocks
    assert adapter_count == 12 * 2 * (dim * hidden + hidden + hidden * dim + dim)


def test_normalization_is_sams_pixel_mean_std() -> None:
    model = tiny_model()
    x = torch.rand(1, 3, 4, 4)
    mean = torch.tensor([123.675, 116.28, 103.53]).view(1, 3, 1, 1)
    std = torch.tensor([58.395, 57.12, 57.375]).view(1, 3, 1, 1)
    torch.testing.assert_close(model.normalize(x), (x * 255 - mean) / std)


def test_adapters_start_as_identity() -> None:
    model = tiny_model().eval()
    plain = plain_tiny_encoder(64).eval()
    weights = {k: v for k, v in model.encoder.state_dict().items() if not is_adapter(k)}
    with torch.no_grad():
        weights["pos_embed"] = torch.randn_like(weights["pos_embed"])
        for key in [k for k in weights if "rel_pos" in k]:
            weights[key] = torch.randn_like(weights[key])
    plain.load_state_dict(weights)
    model.encoder.load_state_dict(weights, strict=False)
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model.encode(x), plain(x))


def test_adapted_block_follows_the_adapter_formula() -> None:
    """With non-zero adapters, a global block computes x + a + A(a), then + mlp(n) + 0.5 * B(n)."""
    model = tiny_model()
    block = model.encoder.blocks[1]  # global attention (window_size 0)
    assert block.window_size == 0
    with torch.no_grad():
        for param in list(block.space_adapter.parameters()) + list(block.mlp_adapter.parameters()):
            param.normal_(std=0.1)
    x = torch.randn(1, 4, 4, 32)

    def bottleneck(adapter: nn.Module, t: torch.Tensor) -> torch.Tensor:
        hidden = F.gelu(F.linear(t, adapter.down.weight, adapter.down.bias))
        return F.linear(hidden, adapter.up.weight, adapter.up.bias)

    with torch.no_grad():
        a = block.attn(block.norm1(x))
        y = x + a + bottleneck(block.space_adapter, a)
        n = block.norm2(y)
        expected = y + block.mlp(n) + 0.5 * bottleneck(block.mlp_adapter, n)
        torch.testing.assert_close(block(x), expected)


def write_tiny_sam_checkpoint(path, img_size: int = 128) -> dict[str, torch.Tensor]:
    torch.manual_seed(1)
    encoder = plain_tiny_encoder(img_size)
    state = {k: torch.randn_like(v) for k, v in encoder.state_dict().items()}
    full = {f"image_encoder.{k}": v for k, v in state.items()}
    full["mask_decoder.x"] = torch.zeros(3)
    full["prompt_encoder.y"] = torch.zeros(2)
    torch.save(full, path)
    return state


def test_checkpoint_load_resizes_pos_embed_and_global_rel_pos(tmp_path) -> None:
    path = tmp_path / "sam_tiny.pth"
    saved = write_tiny_sam_checkpoint(path, img_size=128)
    model = tiny_model(img_size=64, checkpoint=str(path))
    loaded = model.encoder.state_dict()

    assert saved["pos_embed"].shape == (1, 8, 8, 32) and loaded["pos_embed"].shape == (1, 4, 4, 32)
    expected_pos = F.interpolate(saved["pos_embed"].permute(0, 3, 1, 2), size=(4, 4), mode="bicubic",
                                 align_corners=False).permute(0, 2, 3, 1)
    torch.testing.assert_close(loaded["pos_embed"], expected_pos)

    for axis in ("h", "w"):
        key = f"blocks.1.attn.rel_pos_{axis}"  # global block: 2*8-1 = 15 -> 2*4-1 = 7
        assert saved[key].shape == (15, 16) and loaded[key].shape == (7, 16)
        expected_rel = F.interpolate(saved[key].t()[None], size=7, mode="linear", align_corners=False)[0].t()
        torch.testing.assert_close(loaded[key], expected_rel)
        windowed = f"blocks.0.attn.rel_pos_{axis}"  # window 3: 2*3-1 = 5, unchanged
        torch.testing.assert_close(loaded[windowed], saved[windowed])

    for key in ("patch_embed.proj.weight", "blocks.0.attn.qkv.weight", "blocks.1.mlp.lin2.bias", "neck.3.weight"):
        torch.testing.assert_close(loaded[key], saved[key])
    # Loading keeps the freezing and leaves the adapters at their identity start.
    assert not model.encoder.pos_embed.requires_grad
    assert torch.count_nonzero(model.encoder.blocks[0].space_adapter.up.weight) == 0


def test_checkpoint_with_wrong_keys_is_rejected(tmp_path) -> None:
    path = tmp_path / "broken.pth"
    saved = write_tiny_sam_checkpoint(path)
    state = {f"image_encoder.{k}": v for k, v in saved.items() if k != "blocks.0.norm1.weight"}
    torch.save(state, path)
    with pytest.raises(KeyError, match="blocks.0.norm1.weight"):
        tiny_model(checkpoint=str(path))
    torch.save({"mask_decoder.x": torch.zeros(1)}, path)
    with pytest.raises(KeyError, match="image_encoder"):
        tiny_model(checkpoint=str(path))


def test_checkpoint_of_other_width_is_rejected(tmp_path) -> None:
    path = tmp_path / "sam_tiny.pth"
    write_tiny_sam_checkpoint(path, img_size=64)
    with pytest.raises(ValueError, match="shape"):
        tiny_model(checkpoint=str(path), embed_dim=64, num_heads=2)  # same keys, other width


def test_checkpoint_of_other_patch_size_is_rejected_by_name(tmp_path) -> None:
    path = tmp_path / "sam_tiny.pth"
    write_tiny_sam_checkpoint(path, img_size=64)   # 16x16 patches
    with pytest.raises(ValueError, match=r"16x16 patches, this encoder 4x4 .*patch_size=16"):
        tiny_model(checkpoint=str(path), patch_size=4)


def test_missing_checkpoint_raises_or_warns_once(tmp_path) -> None:
    missing = tmp_path / "sam_vit_b_01ec64.pth"
    with pytest.raises(FileNotFoundError) as error:
        tiny_model(checkpoint=str(missing), allow_random=False)
    assert str(missing) in str(error.value) and "segment-anything" in str(error.value)
    assert "weights_dir" in str(error.value)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tiny_model(checkpoint=str(missing), allow_random=True)
        tiny_model(checkpoint=str(missing), allow_random=True)
    mentions = [w for w in caught if str(missing) in str(w.message)]
    assert len(mentions) == 1 and "RANDOM" in str(mentions[0].message)


def test_no_checkpoint_means_silent_random_init() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tiny_model(checkpoint=None)


@pytest.mark.parametrize(
    "bad",
    [torch.rand(3, 64, 64), torch.rand(1, 1, 64, 64), torch.rand(1, 4, 64, 64), torch.zeros(1, 3, 64, 64, dtype=torch.uint8)],
)
def test_bad_input_raises(bad: torch.Tensor) -> None:
    with pytest.raises(ValueError, match="SamAdapterSeg"):
        tiny_model()(bad)


def test_bad_config_raises() -> None:
    with pytest.raises(ValueError, match="multiple of patch_size"):
        tiny_model(img_size=70)
    with pytest.raises(ValueError, match="variant"):
        SamAdapterSeg(variant="vit_x")
    with pytest.raises(ValueError, match="global_attn_indexes"):
        tiny_model(global_attn_indexes=(5,))
