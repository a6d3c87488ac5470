"""DFormer (v1) RGB-D encoder and a DFormer segmentation network (encoder + Ham or MLP head).

A re-implementation of "DFormer: Rethinking RGBD Representation Learning for Semantic
Segmentation" following the official code (VCIP-RGBD/DFormer, ``models/encoders/DFormer.py``,
``models/builder.py``): module structure and parameter names are the official ones, so the
released ImageNet checkpoints ``DFormer_{Tiny,Small,Base,Large}.pth.tar`` load strictly into
``DFormerEncoder`` and a full official segmentation checkpoint (``backbone.*`` +
``decode_head.*``) into ``DFormerSeg``.

Structure (official names in brackets):
- two stems, RGB 3 -> C0/2 -> C0 and depth 1 -> C0/4 -> C0/2, two stride-2 3x3 convs each
  [downsample_layers[0], downsample_layers_e[0]]; then per stage a BN + stride-2 3x3 conv for
  both branches [downsample_layers[i], downsample_layers_e[i]]: output strides 4/8/16/32.
- blocks [`stages[i][j]`] in channels-last layout; the depth branch is half the RGB width and
  is rewritten by every block (the last block of stage 4 drops the depth update).
- attention [attn]: RGB conv-modulation q * Linear(DWConv7x7(GELU(Linear x))); local
  enhancement of RGB by the depth branch through a DWConv7x7 gate; global awareness attention
  (stages with window 7, i.e. 2-4): (RGB, depth) pooled to 7x7 queries attending to all
  RGB keys/values, upsampled back; all concatenated and projected to RGB (C) and depth (C/2).
- ConvFFN [mlp, mlp_e2]: LayerNorm, Linear up, 3x3 depthwise positional conv (residual), GELU,
  Linear down. Layer scale 1e-6 [layer_scale_1/2(_e)] and drop path (linearly rising rate).
- per-stage output norms ``norm0..norm3``: the first official release created channels-first
  LayerNorms that its forward never applied (their weights are in checkpoints of that time); the
  current official code no longer creates them (commented out in ``DFormer.__init__``) and loads
  checkpoints with ``strict=False``, so their entries are ignored. Here: not created by default
  (``stage_norms=False``); a state dict that has them still loads strictly (the entries are
  shape-checked and dropped); ``stage_norms=True`` recreates them (still never applied) for an
  exact key round trip with old checkpoints. The output is the same either way.
Drop path and the channels-first LayerNorm are timm's (``timm.layers``); parameter names are kept.
Only the RGB features go to the decoder.
"""
from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from timm.layers import DropPath, LayerNorm2d
from torch import nn

from ulrzoo.models.ham_head import LightHamHead, MLPDecodeHead
from ulrzoo.models.norm import IMAGENET_MEAN, IMAGENET_STD
from ulrzoo.models.pretrained import resolve_weights_file

__all__ = [
    "DFormerSpec",
    "DFORMER_VARIANTS",
    "DFormerEncoder",
    "DFormerSeg",
    "build_dformer_encoder",
    "read_dformer_checkpoint",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "DEPTH_MEAN",
    "DEPTH_STD",
]

DEPTH_MEAN = 0.48  # official ValPre/TrainPre depth normalisation
DEPTH_STD = 0.28

_HOW_TO_GET = (
    "Download DFormer_{name}.pth.tar (ImageNet-pretrained DFormer encoder) from the DFormer release "
    "(github.com/VCIP-RGBD/DFormer, README 'pretrained' links) and put it into paths.weights_dir."
)


@dataclass(frozen=True)
class DFormerSpec:
    """Hyper-parameters of one DFormer variant (official DFormer_Tiny/Small/Base/Large)."""

    dims: tuple[int, int, int, int]
    depths: tuple[int, int, int, int]
    num_heads: tuple[int, int, int, int] = (1, 2, 4, 8)
    mlp_ratios: tuple[int, int, int, int] = (8, 8, 4, 4)
    windows: tuple[int, int, int, int] = (0, 7, 7, 7)  # 0 = no global awareness attention


DFORMER_VARIANTS: dict[str, DFormerSpec] = {
    "tiny": DFormerSpec(dims=(32, 64, 128, 256), depths=(3, 3, 5, 2)),
    "small": DFormerSpec(dims=(64, 128, 256, 512), depths=(2, 2, 4, 2)),
    "base": DFormerSpec(dims=(64, 128, 256, 512), depths=(3, 3, 12, 2)),
    "large": DFormerSpec(dims=(96, 192, 288, 576), depths=(3, 3, 12, 2)),
}


class ConvFFN(nn.Module):
    """Official ``MLP``: LayerNorm, fc1 (x ratio), depthwise 3x3 ``pos`` conv with residual, GELU, fc2."""

    def __init__(self, dim: int, mlp_ratio: int) -> None:
        super().__init__()
        hidden = dim * mlp_ratio
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.fc1 = nn.Linear(dim, hidden)
        self.pos = nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden)
        self.fc2 = nn.Linear(hidden, dim)
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (B, H, W, C)
        x = self.fc1(self.norm(x)).permute(0, 3, 1, 2)
        x = (self.pos(x) + x).permute(0, 2, 3, 1)
        return self.fc2(self.act(x))


class GeometryAttention(nn.Module):
    """Official ``attention``: RGB-D interaction of one block (channels-last inputs).

    Args:
        dim: RGB width C (the depth branch has C/2).
        num_heads: heads of the global awareness attention.
        window: pooled query grid side (7), or 0 for no global attention (stage 1).
        drop_depth: no depth output projection (the very last block).
    """

    def __init__(self, dim: int, num_heads: int, window: int = 7, drop_depth: bool = False) -> None:
        super().__init__()
        half = dim // 2
        if window and half % num_heads:
            raise ValueError(f"GeometryAttention: dim/2 = {half} is not divisible by {num_heads} heads")
        self.num_heads = num_heads
        self.window = window
        self.drop_depth = drop_depth
        self.q = nn.Linear(dim, dim)
        self.q_cut = nn.Linear(dim, half)
        self.a = nn.Linear(dim, dim)
        self.l = nn.Linear(dim, dim)  # noqa: E741 - official name
        self.conv = nn.Conv2d(dim, dim, 7, padding=3, groups=dim)
        self.e_conv = nn.Conv2d(half, half, 7, padding=3, groups=half)
        self.e_fore = nn.Linear(half, half)
        self.e_back = nn.Linear(half, half)
        # concatenated width: modulation C + depth-gated C/2 (+ global attention C/2)
        cat_dim = 2 * dim if window else dim + half
        self.proj = nn.Linear(cat_dim, dim)
        if not drop_depth:
            self.proj_e = nn.Linear(cat_dim, half)
        if window:
            self.short_cut_linear = nn.Linear(dim + half, half)
            self.kv = nn.Linear(dim, dim)
            self.pool = nn.AdaptiveAvgPool2d(output_size=(window, window))
        self.act = nn.GELU()
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.norm_e = nn.LayerNorm(half, eps=1e-6)

    def _global_attention(self, x_act: torch.Tensor, pooled_source: torch.Tensor) -> torch.Tensor:
        """7x7 pooled (RGB, depth) queries against all RGB keys/values; result upsampled to (H, W)."""
        batch, height, width, channels = x_act.shape
        head_dim = channels // 2 // self.num_heads
        kv = self.kv(x_act).reshape(batch, height * width, 2, self.num_heads, head_dim).permute(2, 0, 3, 1, 4)
        k, v = kv.unbind(0)  # (B, heads, HW, d)
        query = self.pool(pooled_source.permute(0, 3, 1, 2)).permute(0, 2, 3, 1)
        query = self.short_cut_linear(query).reshape(batch, -1, self.num_heads, head_dim).permute(0, 2, 1, 3)
        attn = ((query * head_dim ** -0.5) @ k.transpose(-2, -1)).softmax(dim=-1)
        out = (attn @ v).reshape(batch, self.num_heads, self.window, self.window, head_dim)
        out = out.permute(0, 1, 4, 2, 3).reshape(batch, channels // 2, self.window, self.window)
        out = F.interpolate(out, size=(height, width), mode="bilinear", align_corners=False)
        return out.permute(0, 2, 3, 1)

    def forward(self, x: torch.Tensor, x_e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.norm(x)
        x_e = self.norm_e(x_e)
        q = self.q(x)
        cut = self.q_cut(x)
        x_act = self.act(self.l(x))  # (B, H, W, C)
        modulator = self.a(self.conv(x_act.permute(0, 3, 1, 2)).permute(0, 2, 3, 1))
        parts = [q * modulator]
        if self.window:
            parts.append(self._global_attention(x_act, torch.cat([x, x_e], dim=3)))
        gate = self.e_back(self.e_conv(self.e_fore(x_e).permute(0, 3, 1, 2)).permute(0, 2, 3, 1))
        parts.append(cut * gate)
        fused = torch.cat(parts, dim=3)
        x_e_out = gate if self.drop_depth else self.proj_e(fused)
        return self.proj(fused), x_e_out


class DFormerBlock(nn.Module):
    """Official ``Block``: attention + ConvFFN for RGB, and (unless ``drop_depth``) for depth, with
    layer scale (init 1e-6) and drop path on every residual branch."""

    def __init__(
        self, dim: int, num_heads: int, mlp_ratio: int, window: int, drop_path: float, drop_depth: bool
    ) -> None:
        super().__init__()
        init = 1e-6
        self.layer_scale_1 = nn.Parameter(init * torch.ones(dim))
        self.layer_scale_2 = nn.Parameter(init * torch.ones(dim))
        if not drop_depth:
            self.layer_scale_1_e = nn.Parameter(init * torch.ones(dim // 2))
            self.layer_scale_2_e = nn.Parameter(init * torch.ones(dim // 2))
        self.attn = GeometryAttention(dim, num_heads, window=window, drop_depth=drop_depth)
        self.mlp = ConvFFN(dim, mlp_ratio)
        # official: build_dropout(dict(type="DropPath", drop_prob=rate)) for every block, rate 0 included
        self.dropout_layer = DropPath(drop_path)
        if not drop_depth:
            self.mlp_e2 = ConvFFN(dim // 2, mlp_ratio)
        self.drop_depth = drop_depth

    def forward(self, x: torch.Tensor, x_e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        attn_x, attn_e = self.attn(x, x_e)
        x = x + self.dropout_layer(self.layer_scale_1 * attn_x)
        x = x + self.dropout_layer(self.layer_scale_2 * self.mlp(x))
        if self.drop_depth:
            return x, attn_e  # the depth branch ends here (official behaviour)
        x_e = x_e + self.dropout_layer(self.layer_scale_1_e * attn_e)
        x_e = x_e + self.dropout_layer(self.layer_scale_2_e * self.mlp_e2(x_e))
        return x, x_e


def _stem(in_channels: int, out_channels: int) -> nn.Sequential:
    mid = out_channels // 2
    return nn.Sequential(
        nn.Conv2d(in_channels, mid, kernel_size=3, stride=2, padding=1),
        nn.BatchNorm2d(mid),
        nn.GELU(),
        nn.Conv2d(mid, out_channels, kernel_size=3, stride=2, padding=1),
        nn.BatchNorm2d(out_channels),
    )


def _downsample(in_channels: int, out_channels: int) -> nn.Sequential:
    # official: SyncBN (same state-dict keys as BatchNorm2d) then a stride-2 3x3 conv
    return nn.Sequential(
        nn.BatchNorm2d(in_channels), nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=2, padding=1)
    )


def read_dformer_checkpoint(path: str | os.PathLike, *, allow_pickle: bool = False) -> dict[str, torch.Tensor]:
    """Read an official DFormer checkpoint into encoder keys.

    Takes ``state_dict_ema`` when present, else ``state_dict`` (else the file itself as a state
    dict); strips ``backbone.`` from each key and a ``module.`` prefix (DDP), as the official
    ``init_weights`` does (it also accepts ``module.backbone.``).

    ``allow_pickle``: timm-style training checkpoints may pickle an ``argparse.Namespace`` or other
    objects; ``argparse.Namespace`` is allowed by default, anything else needs ``allow_pickle=True``
    (only for files you trust: unpickling can run code).
    """
    import argparse

    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"DFormer checkpoint '{file}' not found. {_HOW_TO_GET.format(name='<Variant>')}")
    try:
        with torch.serialization.safe_globals([argparse.Namespace]):
            raw = torch.load(file, map_location="cpu", weights_only=not allow_pickle)
    except Exception as error:
        raise RuntimeError(
            f"DFormer: could not read '{file}' ({type(error).__name__}: {error}). If this is a trusted "
            "official checkpoint holding pickled objects, call with allow_pickle=True."
        ) from error
    if isinstance(raw, Mapping) and isinstance(raw.get("state_dict_ema"), Mapping):
        state = raw["state_dict_ema"]
    elif isinstance(raw, Mapping) and isinstance(raw.get("state_dict"), Mapping):
        state = raw["state_dict"]
    else:
        state = raw
    if not isinstance(state, Mapping) or not all(isinstance(k, str) for k in state):
        raise RuntimeError(f"DFormer: '{file}' holds no state dict (a mapping of names to tensors).")

    def strip(key: str) -> str:
        if key.startswith("module."):
            key = key[len("module."):]
        if key.startswith("backbone."):
            key = key[len("backbone."):]
        return key

    out: OrderedDict[str, torch.Tensor] = OrderedDict()
    for key, value in state.items():
        new_key = strip(key)
        if new_key in out:
            raise RuntimeError(f"DFormer: '{file}' has two entries for '{new_key}' after stripping prefixes")
        out[new_key] = value
    return out


class DFormerEncoder(nn.Module):
    """The DFormer RGB-D encoder (official class ``DFormer``).

    Args:
        dims, depths, num_heads, mlp_ratios, windows: per-stage settings (see ``DFORMER_VARIANTS``).
        drop_path_rate: stochastic depth rate, rising linearly over all blocks from 0.
        stage_norms: create the first official release's per-stage LayerNorms ``norm0..norm3``
            (never applied in the forward, as in the official code). False (default) is the
            current official structure; state dicts with or without these entries load either
            way into a False encoder (the entries are shape-checked, then dropped).
    Forward: ``(rgb, depth)`` already normalised, rgb (B, 3, H, W), depth (B, 1 or 3, H, W) or None
    (None: the RGB tensor is used, as in the official code); of a multi-channel depth only
    channel 0 is used (official). Returns the four RGB feature maps at strides 4, 8, 16, 32.
    """

    def __init__(
        self,
        dims: Sequence[int] = (32, 64, 128, 256),
        depths: Sequence[int] = (3, 3, 5, 2),
        num_heads: Sequence[int] = (1, 2, 4, 8),
        mlp_ratios: Sequence[int] = (8, 8, 4, 4),
        windows: Sequence[int] = (0, 7, 7, 7),
        drop_path_rate: float = 0.1,
        stage_norms: bool = False,
    ) -> None:
        super().__init__()
        settings = {"dims": dims, "depths": depths, "num_heads": num_heads, "mlp_ratios": mlp_ratios,
                    "windows": windows}
        for name, values in settings.items():
            if len(values) != 4:
                raise ValueError(f"DFormerEncoder: {name} needs 4 per-stage values, got {list(values)}")
        if any(d < 1 for d in depths):
            raise ValueError(f"DFormerEncoder: every stage needs at least one block, got depths {list(depths)}")
        self.dims = tuple(dims)
        self.depths = tuple(depths)
        self.downsample_layers = nn.ModuleList([_stem(3, dims[0])])
        self.downsample_layers_e = nn.ModuleList([_stem(1, dims[0] // 2)])
        for i in range(3):
            self.downsample_layers.append(_downsample(dims[i], dims[i + 1]))
            self.downsample_layers_e.append(_downsample(dims[i] // 2, dims[i + 1] // 2))
        rates = torch.linspace(0, drop_path_rate, sum(depths)).tolist()
        self.stages = nn.ModuleList()
        block_id = 0
        for i in range(4):
            blocks = []
            for j in range(depths[i]):
                blocks.append(DFormerBlock(
                    dims[i], num_heads[i], mlp_ratios[i], windows[i], rates[block_id],
                    drop_depth=(i == 3 and j == depths[i] - 1),
                ))
                block_id += 1
            self.stages.append(nn.Sequential(*blocks))
        self.stage_norms = bool(stage_norms)
        if self.stage_norms:  # first official release only: created, never applied in its forward
            for i in range(4):
                self.add_module(f"norm{i}", LayerNorm2d(dims[i], eps=1e-6))
        self.register_load_state_dict_pre_hook(_stage_norms_pre_hook)

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor], strict: bool = True, assign: bool = False):
        return _load_with_stage_norm_hint(self, self, "", state_dict, strict, assign)

    def stage_norm_keys(self, prefix: str = "") -> list[str]:
        """The state-dict keys of ``norm0..norm3`` (whether or not this encoder has them)."""
        return [f"{prefix}norm{i}.{p}" for i in range(4) for p in ("weight", "bias")]

    def _check_stage_norm_entries(self, state: Mapping[str, torch.Tensor], prefix: str = "") -> list[str]:
        """Shape problems of the ``norm0..norm3`` entries of ``state`` (each must be (dims[i],))."""
        problems = []
        for i, dim in enumerate(self.dims):
            for p in ("weight", "bias"):
                key = f"{prefix}norm{i}.{p}"
                if key in state and tuple(state[key].shape) != (dim,):
                    problems.append(f"{key}: checkpoint {tuple(state[key].shape)} vs model ({dim},)")
        return problems

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> list[torch.Tensor]:
        if rgb.ndim != 4 or rgb.shape[1] != 3:
            raise ValueError(f"DFormerEncoder: rgb must be (B, 3, H, W), got {tuple(rgb.shape)}")
        if depth is None:
            depth = rgb
        if depth.ndim != 4 or depth.shape[0] != rgb.shape[0] or depth.shape[2:] != rgb.shape[2:]:
            raise ValueError(
                f"DFormerEncoder: depth must be (B, 1 or 3, H, W) matching rgb {tuple(rgb.shape)}, "
                f"got {tuple(depth.shape)}"
            )
        x, x_e = rgb, depth[:, :1]
        outs = []
        for i in range(4):
            x = self.downsample_layers[i](x).permute(0, 2, 3, 1)
            x_e = self.downsample_layers_e[i](x_e).permute(0, 2, 3, 1)
            for block in self.stages[i]:
                x, x_e = block(x, x_e)
            x = x.permute(0, 3, 1, 2).contiguous()
            x_e = x_e.permute(0, 3, 1, 2).contiguous()
            outs.append(x)
        return outs

    def load_pretrained(self, path: str | os.PathLike, *, allow_pickle: bool = False) -> None:
        """Load an official DFormer checkpoint STRICTLY (see ``read_dformer_checkpoint``).

        Raises FileNotFoundError for a missing file and RuntimeError listing every missing,
        unexpected or wrongly shaped key.
        """
        state = read_dformer_checkpoint(path, allow_pickle=allow_pickle)
        own = self.state_dict()
        norm_keys = set(self.stage_norm_keys())
        mismatched = [] if self.stage_norms else self._check_stage_norm_entries(state)
        if not self.stage_norms:  # unused norm0..3 of older checkpoints: checked above, then dropped
            state = OrderedDict((k, v) for k, v in state.items() if k not in norm_keys)
        missing = [k for k in own if k not in state]
        unexpected = [k for k in state if k not in own]
        mismatched += [f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(v.shape)}"
                       for k, v in own.items() if k in state and tuple(state[k].shape) != tuple(v.shape)]
        if missing or unexpected or mismatched:
            lines = [f"DFormerEncoder: checkpoint '{path}' does not match this encoder (dims {self.dims}, "
                     f"depths {self.depths}); is it the right variant?"]
            if missing:
                lines.append(f"missing keys ({len(missing)}): {', '.join(missing)}")
                if norm_keys <= set(missing):
                    lines.append(_STAGE_NORMS_HINT)
            if unexpected:
                lines.append(f"unexpected keys ({len(unexpected)}): {', '.join(unexpected)}")
            if mismatched:
                lines.append(f"shape mismatches ({len(mismatched)}): {'; '.join(mismatched)}")
            raise RuntimeError("\n".join(lines))
        self.load_state_dict(state, strict=True)


def _stage_norms_pre_hook(module: DFormerEncoder, state_dict, prefix, local_metadata, strict, missing_keys,
                          unexpected_keys, error_msgs) -> None:
    """``load_state_dict`` pre-hook (also when the encoder is nested, e.g. in ``DFormerSeg``): without
    stage norms, ``norm0..norm3`` entries (never used by any official forward) are shape-checked and
    dropped, so state dicts with and without them both load strictly."""
    if module.stage_norms:
        return  # they are real entries then: a missing one is reported by load_state_dict
    error_msgs.extend(f"size mismatch for {p}" for p in module._check_stage_norm_entries(state_dict, prefix))
    for key in module.stage_norm_keys(prefix):
        state_dict.pop(key, None)


_STAGE_NORMS_HINT = ("norm0..norm3 are missing: the state dict comes from the current official code (or "
                     "ulrzoo's default structure), which has no per-stage norms; build with stage_norms=False")


def _load_with_stage_norm_hint(module: nn.Module, encoder: DFormerEncoder, prefix: str, state_dict, strict, assign):
    """``nn.Module.load_state_dict`` with the fix named when a stage-norm encoder gets no norm0..3."""
    try:
        return nn.Module.load_state_dict(module, state_dict, strict=strict, assign=assign)
    except RuntimeError as error:
        if encoder.stage_norms and not any(k in state_dict for k in encoder.stage_norm_keys(prefix)):
            raise RuntimeError(f"{error}\n{_STAGE_NORMS_HINT}") from error
        raise


def build_dformer_encoder(
    variant: str = "large", depths: Sequence[int] | None = None, drop_path_rate: float = 0.1,
    stage_norms: bool = False,
) -> DFormerEncoder:
    """Build a DFormer encoder variant ("tiny", "small", "base", "large"); ``depths`` overrides its depths."""
    key = variant.lower()
    if key not in DFORMER_VARIANTS:
        raise ValueError(f"unknown DFormer variant '{variant}'; choose one of {sorted(DFORMER_VARIANTS)}")
    spec = DFORMER_VARIANTS[key]
    return DFormerEncoder(
        dims=spec.dims, depths=tuple(depths) if depths is not None else spec.depths, num_heads=spec.num_heads,
        mlp_ratios=spec.mlp_ratios, windows=spec.windows, drop_path_rate=drop_path_rate, stage_norms=stage_norms,
    )


class DFormerSeg(nn.Module):
    """DFormer semantic segmentation: RGB in [0,1] (+ optional depth in [0,1]) -> logits at input size.

    Submodules are named as in the official ``EncoderDecoder`` (``backbone``, ``decode_head``).

    Args:
        num_classes: output classes.
        variant: "tiny" | "small" | "base" | "large".
        depths: override the variant's per-stage block counts (e.g. (1,1,1,1) for a quick model);
            then an official checkpoint no longer fits.
        head: "ham" (official LightHamHead on stages 2-4, 512 channels) | "mlp" (official MLPDecoder).
        depth_source: what feeds the depth branch. "rgb": the normalised RGB tensor (official
            behaviour when no depth is given; the encoder uses its channel 0, i.e. normalised R);
            "zeros": a zero depth map, normalised like depth; "depth": the ``depth`` argument
            (required).
        checkpoint: path to the official ImageNet-pretrained ``DFormer_<Variant>.pth.tar`` (encoder).
        allow_random: when ``checkpoint`` is missing, warn once and keep random weights instead of
            raising FileNotFoundError.
        drop_path_rate: encoder stochastic depth (official configs: 0.1; SUN RGB-D Large: 0.2).
        stage_norms: see ``DFormerEncoder`` (False: the current official structure, no norm0..3).
        bn_eps: eps of every BatchNorm of the decode head. Official training sets 1e-3 (configs'
            ``C.bn_eps = 1e-3``, applied by ``EncoderDecoder.init_weights`` -> ``init_weight`` to the
            decode head's norm layers; the encoder's BatchNorms keep PyTorch's 1e-5).
    """

    rgb_only = False   # the Segmenter contract (ulrzoo.models.segmenter); conf/seg agrees

    def __init__(
        self,
        num_classes: int = 14,
        variant: str = "large",
        depths: Sequence[int] | None = None,
        head: str = "ham",
        depth_source: str = "rgb",
        checkpoint: str | os.PathLike | None = None,
        allow_random: bool = True,
        drop_path_rate: float = 0.1,
        stage_norms: bool = False,
        bn_eps: float = 1e-3,
    ) -> None:
        super().__init__()
        if depth_source not in ("rgb", "zeros", "depth"):
            raise ValueError(f"DFormerSeg: depth_source must be 'rgb', 'zeros' or 'depth', got '{depth_source}'")
        if num_classes < 1:
            raise ValueError(f"DFormerSeg: num_classes must be >= 1, got {num_classes}")
        self.num_classes = num_classes
        self.variant = variant.lower()
        self.depth_source = depth_source
        self.backbone = build_dformer_encoder(variant, depths, drop_path_rate, stage_norms=stage_norms)
        dims = self.backbone.dims
        if head == "ham":
            self.decode_head: nn.Module = LightHamHead(dims[1:], num_classes, channels=512, ham_channels=512,
                                                       bn_eps=bn_eps)
        elif head == "mlp":
            self.decode_head = MLPDecodeHead(dims, num_classes, embed_dim=512, bn_eps=bn_eps)
        else:
            raise ValueError(f"DFormerSeg: head must be 'ham' or 'mlp', got '{head}'")
        self.head = head
        self.register_buffer("rgb_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("rgb_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        name = self.variant.capitalize()
        file = resolve_weights_file(
            checkpoint, owner=type(self).__name__, what=f"DFormer-{name} encoder checkpoint (DFormer_{name}.pth.tar)",
            how_to_get=_HOW_TO_GET.format(name=name), allow_random=allow_random,
        )
        if file is not None:
            self.load_pretrained(file)

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor], strict: bool = True, assign: bool = False):
        return _load_with_stage_norm_hint(self, self.backbone, "backbone.", state_dict, strict, assign)

    def load_pretrained(self, path: str | os.PathLike, *, allow_pickle: bool = False) -> None:
        """Strictly load an official DFormer encoder checkpoint into ``backbone``."""
        self.backbone.load_pretrained(path, allow_pickle=allow_pickle)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """RGB [0, 1] -> the last encoder stage's features (``afe=hr_seg``). A feature loss compares images, so
        the depth branch gets what depth_source gives without a depth frame: zeros, or else the RGB image."""
        rgb = (x - self.rgb_mean) / self.rgb_std
        depth_in = torch.full_like(rgb[:, :1], -DEPTH_MEAN / DEPTH_STD) if self.depth_source == "zeros" else rgb
        return self.backbone(rgb, depth_in)[-1]

    def forward(self, x: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"DFormerSeg: x must be an RGB batch (B, 3, H, W) in [0,1], got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise TypeError(f"DFormerSeg: x must be a float tensor in [0,1], got {x.dtype}")
        rgb = (x - self.rgb_mean) / self.rgb_std
        if self.depth_source == "depth":
            if depth is None:
                raise ValueError("DFormerSeg: depth_source='depth' needs the depth argument (B, 1, H, W) in [0,1]; "
                                 "pass it or use depth_source='rgb' / 'zeros'")
            if depth.ndim != 4 or depth.shape[1] not in (1, 3) or depth.shape[0] != x.shape[0] \
                    or depth.shape[2:] != x.shape[2:]:
                raise ValueError(f"DFormerSeg: depth must be (B, 1, H, W) matching x {tuple(x.shape)}, "
                                 f"got {tuple(depth.shape)}")
            depth_in = (depth[:, :1].to(rgb.dtype) - DEPTH_MEAN) / DEPTH_STD
        elif self.depth_source == "zeros":
            depth_in = torch.full_like(rgb[:, :1], -DEPTH_MEAN / DEPTH_STD)
        else:
            depth_in = rgb  # official: the normalised RGB stands in for depth (channel 0 is used)
        features = self.backbone(rgb, depth_in)
        logits = self.decode_head(features)
        return F.interpolate(logits, size=x.shape[2:], mode="bilinear", align_corners=False)
