"""Tests of ulrzoo.models.sam_decoder: SAM's mask decoder as a promptless semantic head (seg.head=sam_decoder).

The reference is segment_anything's own MaskDecoder / PromptEncoder: the fixture checkpoint has their key
names and shapes (random values), and the head must compute what `MaskDecoder.predict_masks` computes for
an empty prompt.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from segment_anything.modeling import MaskDecoder, PromptEncoder, TwoWayTransformer

from ulrzoo.config.validation import ConfigError, compose, validate
from ulrzoo.models.sam_adapter import SamAdapterSeg
from ulrzoo.models.sam_decoder import UNUSED_CHECKPOINT_PREFIXES

TINY = dict(embed_dim=32, depth=2, num_heads=2, global_attn_indexes=(1,), window_size=3)


def official_parts(seed: int = 0) -> tuple[MaskDecoder, PromptEncoder]:
    """segment_anything's decoder and prompt encoder as its _build_sam makes them, with random values."""
    torch.manual_seed(seed)
    decoder = MaskDecoder(num_multimask_outputs=3, transformer=TwoWayTransformer(
        depth=2, embedding_dim=256, mlp_dim=2048, num_heads=8), transformer_dim=256, iou_head_depth=3,
        iou_head_hidden_dim=256)
    prompt = PromptEncoder(embed_dim=256, image_embedding_size=(64, 64), input_image_size=(1024, 1024),
                           mask_in_chans=16)
    with torch.no_grad():  # zero-initialised official tensors would hide a wrong mapping
        for t in [*decoder.parameters(), *prompt.parameters()]:
            t.normal_(0, 0.05)
    return decoder.eval(), prompt.eval()


def write_official_checkpoint(path, num_classes: int = 14, img_size: int = 64, seed: int = 0):
    """An official-layout SAM state dict: a tiny image encoder (its own keys) + the real decoder's keys."""
    encoder = SamAdapterSeg(num_classes=num_classes, img_size=img_size, **TINY).encoder
    state = {f"image_encoder.{k}": torch.randn_like(v) for k, v in encoder.state_dict().items() if "adapter" not in k}
    decoder, prompt = official_parts(seed)
    state |= {f"mask_decoder.{k}": v for k, v in decoder.state_dict().items()}
    state |= {f"prompt_encoder.{k}": v for k, v in prompt.state_dict().items()}
    torch.save(state, path)
    return decoder, prompt, state


def decoder_model(num_classes: int = 14, checkpoint=None, img_size: int = 64, **kwargs) -> SamAdapterSeg:
    torch.manual_seed(1)
    return SamAdapterSeg(num_classes=num_classes, img_size=img_size, head="sam_decoder",
                         checkpoint=None if checkpoint is None else str(checkpoint), **TINY, **kwargs)


def test_loads_every_official_decoder_key_by_name_and_cycles_the_mask_tokens(tmp_path):
    path = tmp_path / "sam_official_layout.pth"
    decoder, prompt, state = write_official_checkpoint(path)
    head = decoder_model(checkpoint=path).head
    mine = head.state_dict()
    for key, value in decoder.transformer.state_dict().items():
        assert torch.equal(mine[f"transformer.{key}"], value), key
    for key, value in decoder.output_upscaling.state_dict().items():
        assert torch.equal(mine[f"output_upscaling.{key}"], value), key
    assert torch.equal(mine["iou_token.weight"], decoder.iou_token.weight)
    assert torch.equal(mine["no_mask_embed.weight"], prompt.no_mask_embed.weight)
    assert torch.equal(mine["pe_layer.positional_encoding_gaussian_matrix"],
                       prompt.pe_layer.positional_encoding_gaussian_matrix)
    for c in range(14):  # class c starts from SAM's mask token c mod 4 and its hypernetwork MLP
        assert torch.equal(head.mask_tokens.weight[c], decoder.mask_tokens.weight[c % 4])
        for key, value in decoder.output_hypernetworks_mlps[c % 4].state_dict().items():
            assert torch.equal(mine[f"output_hypernetworks_mlps.{c}.{key}"], value), (c, key)
    # every official decoder / prompt key is either loaded or deliberately unused: nothing else is skipped
    used = {k for k in state if k.startswith(("mask_decoder.", "prompt_encoder."))
            and not k.startswith(UNUSED_CHECKPOINT_PREFIXES)}
    assert len(used) == len(decoder.state_dict()) - len(decoder.iou_prediction_head.state_dict()) + 2


def test_output_equals_official_predict_masks_with_an_empty_prompt(tmp_path):
    """With 4 classes the head is SAM's decoder exactly: compare with MaskDecoder.predict_masks per image."""
    path = tmp_path / "sam_official_layout.pth"
    decoder, prompt, _ = write_official_checkpoint(path, num_classes=4)
    model = decoder_model(num_classes=4, checkpoint=path).eval()
    features = torch.randn(2, 256, 5, 6, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        ours = model.head(features)
        expected = []
        for image in features.split(1):  # SAM decodes one image's embedding per call
            dense = prompt.no_mask_embed.weight.reshape(1, -1, 1, 1).expand(1, -1, 5, 6)
            masks, _ = decoder.predict_masks(image, prompt.pe_layer((5, 6)).unsqueeze(0),
                                             torch.empty(1, 0, 256), dense)
            expected.append(masks)
    assert ours.shape == (2, 4, 20, 24)
    torch.testing.assert_close(ours, torch.cat(expected), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("drop, message", [
    ("mask_decoder.transformer.layers.0.norm1.weight", "missing.*transformer.layers.0.norm1.weight"),
    ("mask_decoder.", "no 'mask_decoder"),
])
def test_incomplete_decoder_checkpoint_is_rejected(tmp_path, drop, message):
    path = tmp_path / "sam.pth"
    _, _, state = write_official_checkpoint(path)
    kept = {k: v for k, v in state.items() if not k.startswith(drop)}
    if drop == "mask_decoder.":
        kept = {k: v for k, v in kept.items() if not k.startswith("prompt_encoder.")}
    torch.save(kept, path)
    with pytest.raises(KeyError, match=message):
        decoder_model(checkpoint=path)


def test_unknown_decoder_key_and_wrong_token_count_are_rejected(tmp_path):
    path = tmp_path / "sam.pth"
    _, _, state = write_official_checkpoint(path)
    torch.save({**state, "mask_decoder.extra.weight": torch.zeros(2)}, path)
    with pytest.raises(KeyError, match="unexpected decoder keys.*mask_decoder.extra.weight"):
        decoder_model(checkpoint=path)
    torch.save({**state, "mask_decoder.mask_tokens.weight": torch.zeros(6, 256)}, path)
    with pytest.raises(KeyError, match="4 mask tokens.*6, 256"):
        decoder_model(checkpoint=path)


@pytest.mark.parametrize("batch", [1, 2])
def test_trains_at_quick_size(batch):
    model = decoder_model().train()
    x = torch.rand(batch, 3, 64, 64, generator=torch.Generator().manual_seed(batch))
    labels = torch.randint(0, 14, (batch, 64, 64), generator=torch.Generator().manual_seed(batch))
    logits = model(x)
    assert logits.shape == (batch, 14, 64, 64)
    F.cross_entropy(logits, labels).backward()
    head = dict(model.head.named_parameters())
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in head.values())
    assert head["mask_tokens.weight"].grad.abs().sum(dim=1).gt(0).all()  # every class token learns
    assert model.encoder.patch_embed.proj.weight.grad is None          # the encoder stays frozen


@pytest.mark.slow
@pytest.mark.parametrize("batch", [1, 2])
def test_trains_at_paper_scale(batch):
    cfg = compose(["+pipeline=fjl", "+seg=sam", "seg.head=sam_decoder", "scale=paper", "weights.allow_random=true"])
    from ulrzoo.inference.parts import instantiate_part as build

    torch.manual_seed(0)
    model = build(cfg.seg).train()
    x = torch.rand(batch, 3, 384, 384, generator=torch.Generator().manual_seed(0))
    logits = model(x)
    assert logits.shape == (batch, 14, 384, 384)
    F.cross_entropy(logits, torch.zeros(batch, 384, 384, dtype=torch.long)).backward()
    assert model.head.mask_tokens.weight.grad.abs().sum() > 0


def test_adapter_init_official_is_the_default_linear_init_and_zero_starts_as_sam():
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(5))
    torch.manual_seed(2)
    zero = SamAdapterSeg(img_size=64, **TINY)
    torch.manual_seed(2)
    official = SamAdapterSeg(img_size=64, adapter_init="official", **TINY)
    up = official.encoder.blocks[0].space_adapter.up
    bound = 1 / up.in_features ** 0.5   # nn.Linear's default: U(-1/sqrt(fan_in), 1/sqrt(fan_in))
    assert up.weight.abs().max() <= bound and up.weight.abs().max() > 0.5 * bound
    assert torch.count_nonzero(zero.encoder.blocks[0].space_adapter.up.weight) == 0
    # the same seed builds the same frozen encoder: only the adapters differ, so the features differ
    with torch.no_grad():
        assert not torch.allclose(zero.encode(zero.normalize(x)), official.encode(official.normalize(x)))


@pytest.mark.parametrize("override, message", [
    ("seg.head=linear", "seg.head=linear: must be conv or sam_decoder"),
    ("seg.img_size=8", "seg.img_size=8: must be an integer >= 16"),
    ("seg.adapter_init=xavier", "seg.adapter_init=xavier: must be zero or official"),
])
def test_bad_head_settings_are_config_errors(override, message, tmp_path):
    cfg = compose(["+pipeline=fjl", "+seg=sam", override, f"paths.output_dir={tmp_path}"])
    with pytest.raises(ConfigError, match=message):
        validate(cfg)
