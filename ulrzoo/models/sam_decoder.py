"""SAM's own two-way mask decoder as a promptless semantic head (``seg.head=sam_decoder``).

Medical SAM Adapter trains SAM's pretrained prompt encoder and mask decoder with as many mask tokens as
classes. This head keeps the decoder's layers and parameter names (``segment_anything``'s
``TwoWayTransformer``, ``MLP`` and upscaling), with one mask token and one hypernetwork MLP per class:

* no user prompt: there are no sparse (point / box) embeddings, and the dense prompt is SAM's
  ``no_mask_embed`` (the embedding SAM adds when no mask is given), loaded from the checkpoint and trained
  like the rest of the head, i.e. an *empty* prompt whose dense embedding is learned;
* tokens = [iou_token, class_0 ... class_{K-1}]; the IoU token still takes part in the attention (as in
  SAM), but SAM's IoU prediction MLP is not built: a semantic head has no use for mask-quality scores;
* neck features (B, 256, h, w) at stride 16 -> upscaled embedding (B, 32, 4h, 4w) -> logits
  (B, K, 4h, 4w) = per-class hypernetwork vector . embedding, the same product as SAM's ``predict_masks``.

Unlike ``MaskDecoder.predict_masks``, which expands one image embedding to many prompts
(``repeat_interleave`` over the prompt batch), here each image of a batch has its own token set.

From an official checkpoint (``sam_vit_{b,l,h}_*.pth``: the decoder is the same for every variant) the
class tokens and hypernetwork MLPs start from SAM's four mask tokens in turn (class c <- token c mod 4); all
other decoder and prompt-encoder tensors load by name and shape, and the keys deliberately left out are
listed in ``UNUSED_CHECKPOINT_PREFIXES``.
"""

from __future__ import annotations

import torch
from segment_anything.modeling.common import LayerNorm2d
from segment_anything.modeling.mask_decoder import MLP
from segment_anything.modeling.prompt_encoder import PositionEmbeddingRandom
from segment_anything.modeling.transformer import TwoWayTransformer
from torch import nn

__all__ = ["SAM_MASK_TOKENS", "UNUSED_CHECKPOINT_PREFIXES", "SamDecoderHead", "decoder_state_from_sam"]

SAM_MASK_TOKENS = 4          # the official decoder: 1 single-mask token + 3 multimask tokens
TRANSFORMER_DIM = 256        # SAM's prompt / decoder width (the image encoder's neck output)
UPSCALED_DIM = TRANSFORMER_DIM // 8

# Official keys this head does not use: SAM's point / box / mask prompt embeddings and its IoU scorer.
UNUSED_CHECKPOINT_PREFIXES = (
    "mask_decoder.iou_prediction_head.",
    "prompt_encoder.point_embeddings.",
    "prompt_encoder.not_a_point_embed.",
    "prompt_encoder.mask_downscaling.",
)
# Official key prefix -> this head's prefix, for the tensors that load by name and shape.
_RENAMED = (
    ("mask_decoder.transformer.", "transformer."),
    ("mask_decoder.iou_token.", "iou_token."),
    ("mask_decoder.output_upscaling.", "output_upscaling."),
    ("prompt_encoder.pe_layer.", "pe_layer."),
    ("prompt_encoder.no_mask_embed.", "no_mask_embed."),
)


class SamDecoderHead(nn.Module):
    """Neck features (B, 256, h, w) -> class logits (B, num_classes, 4h, 4w), through SAM's mask decoder."""

    def __init__(self, num_classes: int, in_channels: int = TRANSFORMER_DIM) -> None:
        super().__init__()
        if in_channels != TRANSFORMER_DIM:
            raise ValueError(f"SamDecoderHead: SAM's decoder takes {TRANSFORMER_DIM}-channel neck features, "
                             f"got in_channels={in_channels}.")
        self.num_classes = num_classes
        # The sizes of segment_anything's _build_sam.
        self.transformer = TwoWayTransformer(depth=2, embedding_dim=TRANSFORMER_DIM, mlp_dim=2048, num_heads=8)
        self.iou_token = nn.Embedding(1, TRANSFORMER_DIM)
        self.mask_tokens = nn.Embedding(num_classes, TRANSFORMER_DIM)
        self.output_upscaling = nn.Sequential(
            nn.ConvTranspose2d(TRANSFORMER_DIM, TRANSFORMER_DIM // 4, kernel_size=2, stride=2),
            LayerNorm2d(TRANSFORMER_DIM // 4),
            nn.GELU(),
            nn.ConvTranspose2d(TRANSFORMER_DIM // 4, UPSCALED_DIM, kernel_size=2, stride=2),
            nn.GELU(),
        )
        self.output_hypernetworks_mlps = nn.ModuleList(
            MLP(TRANSFORMER_DIM, TRANSFORMER_DIM, UPSCALED_DIM, 3) for _ in range(num_classes)
        )
        self.pe_layer = PositionEmbeddingRandom(TRANSFORMER_DIM // 2)
        self.no_mask_embed = nn.Embedding(1, TRANSFORMER_DIM)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = features.shape
        tokens = torch.cat([self.iou_token.weight, self.mask_tokens.weight], dim=0)
        tokens = tokens.unsqueeze(0).expand(batch, -1, -1)
        src = features + self.no_mask_embed.weight.reshape(1, -1, 1, 1)   # the empty prompt's dense embedding
        pos = self.pe_layer((height, width)).unsqueeze(0).expand(batch, -1, -1, -1)
        hs, src = self.transformer(src, pos, tokens)
        class_tokens = hs[:, 1:1 + self.num_classes]
        upscaled = self.output_upscaling(src.transpose(1, 2).reshape(batch, channels, height, width))
        hyper = torch.stack([mlp(class_tokens[:, i]) for i, mlp in enumerate(self.output_hypernetworks_mlps)], dim=1)
        b, c, h, w = upscaled.shape
        return (hyper @ upscaled.reshape(b, c, h * w)).reshape(b, self.num_classes, h, w)


def decoder_state_from_sam(state: dict[str, torch.Tensor], num_classes: int, where: str) -> dict[str, torch.Tensor]:
    """The head's full state dict from an official SAM state dict (every ``mask_decoder.*`` and
    ``prompt_encoder.*`` key either used or in ``UNUSED_CHECKPOINT_PREFIXES``; any other is an error)."""
    decoder_keys = [k for k in state if k.startswith(("mask_decoder.", "prompt_encoder."))]
    if not decoder_keys:
        raise KeyError(f"{where}: no 'mask_decoder.*' / 'prompt_encoder.*' keys, so seg.head=sam_decoder has nothing "
                       f"to load; expected a full official SAM state dict (first keys found: {list(state)[:5]}).")
    out: dict[str, torch.Tensor] = {}
    per_token: dict[str, torch.Tensor] = {}
    unknown = []
    for key in decoder_keys:
        if key.startswith(UNUSED_CHECKPOINT_PREFIXES):
            continue
        renamed = next((new + key[len(old):] for old, new in _RENAMED if key.startswith(old)), None)
        if renamed is not None:
            out[renamed] = state[key]
        elif key.startswith(("mask_decoder.mask_tokens.", "mask_decoder.output_hypernetworks_mlps.")):
            per_token[key] = state[key]
        else:
            unknown.append(key)
    if unknown:
        raise KeyError(f"{where}: unexpected decoder keys {unknown[:5]} (is this an official SAM checkpoint?).")
    tokens = per_token.get("mask_decoder.mask_tokens.weight")
    if tokens is None or tokens.shape[0] != SAM_MASK_TOKENS:
        shape = None if tokens is None else tuple(tokens.shape)
        raise KeyError(f"{where}: 'mask_decoder.mask_tokens.weight' must hold SAM's {SAM_MASK_TOKENS} mask tokens, "
                       f"got shape {shape}.")
    source = [c % SAM_MASK_TOKENS for c in range(num_classes)]   # class c starts as SAM's mask token c mod 4
    out["mask_tokens.weight"] = tokens[source].clone()
    mlp_prefix = "mask_decoder.output_hypernetworks_mlps."
    for c, s in enumerate(source):
        for key, value in per_token.items():
            if key.startswith(f"{mlp_prefix}{s}."):
                out[f"output_hypernetworks_mlps.{c}.{key[len(f'{mlp_prefix}{s}.'):]}"] = value.clone()
    return out
