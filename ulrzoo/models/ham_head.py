"""Decode heads for the DFormer encoder: the light Hamburger (NMF) head and a SegFormer-style MLP head.

Both follow the official DFormer (VCIP-RGBD/DFormer, ``models/decoders/ham_head.py`` and
``models/decoders/MLPDecoder.py``) in structure and parameter names, so a full official
segmentation checkpoint's ``decode_head.*`` entries load as they are:

- ``LightHamHead``: features of stages 2-4 (``in_index`` 1,2,3) resized to the stride-8 map,
  concatenated, ``squeeze`` (1x1 conv+BN+ReLU to ``ham_channels``), ``hamburger``
  (``ham_in`` 1x1 conv with bias, ReLU, NMF, ``ham_out`` 1x1 conv+BN, residual, ReLU),
  ``align`` (1x1 conv+BN+ReLU to ``channels``), Dropout2d(0.1), ``conv_seg``.
  Official values: ham_channels 512, channels 512 (``decoder_embed_dim``), NMF with
  S=1, R=64 bases, 6 steps in training and 7 in evaluation, inv_t 1, random bases each call.
- ``MLPDecodeHead``: per-stage linear projection to ``embed_dim``, upsample to stride 4,
  ``linear_fuse`` (1x1 conv+BN+ReLU), Dropout2d, ``linear_pred``.

BatchNorm eps: every BatchNorm of both heads uses ``bn_eps``, default 1e-3, the official training
value: the configs set ``C.bn_eps = 1e-3`` (local_configs/*/DFormer_*.py) and
``EncoderDecoder.init_weights`` (models/builder.py) passes it to ``utils/init_func.init_weight``,
which sets ``m.eps`` on every norm layer of the decode head (PyTorch's default would be 1e-5).
The eps is no state-dict entry, so a checkpoint cannot carry it.

Nothing here calls ``.cuda()``: tensors are created on the input's device.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["ConvBNReLU", "NMF2D", "Hamburger", "LightHamHead", "MLPDecodeHead", "nmf_multiplicative_step"]

_EPS = 1e-6  # the official denominator guard of the multiplicative updates


def _check_eps(bn_eps: float, owner: str) -> float:
    if isinstance(bn_eps, bool) or not isinstance(bn_eps, (int, float)) or not bn_eps > 0:
        raise ValueError(f"{owner}: bn_eps must be a positive number (official DFormer: 1e-3), got {bn_eps!r}")
    return float(bn_eps)


class ConvBNReLU(nn.Module):
    """1x1 convolution, optional BatchNorm, optional ReLU, named like mmcv's ``ConvModule``
    (``conv``, ``bn``) so official keys match. The conv has a bias only when there is no norm
    (mmcv's ``bias='auto'``)."""

    def __init__(
        self, in_channels: int, out_channels: int, *, norm: bool = True, act: bool = True, bn_eps: float = 1e-3
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size=1, bias=not norm)
        self.bn = nn.BatchNorm2d(out_channels, eps=_check_eps(bn_eps, "ConvBNReLU")) if norm else None
        self.act = nn.ReLU(inplace=True) if act else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        if self.bn is not None:
            x = self.bn(x)
        if self.act is not None:
            x = self.act(x)
        return x


def nmf_multiplicative_step(
    x: torch.Tensor, bases: torch.Tensor, coef: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One Lee-Seung multiplicative update of ``x ~ bases @ coef^T`` (Frobenius loss).

    Shapes: x (B, D, N) nonnegative, bases (B, D, R), coef (B, N, R). The coefficients are
    updated first, then the bases with the new coefficients (the official order).
    """
    numerator = torch.bmm(x.transpose(1, 2), bases)
    denominator = coef.bmm(bases.transpose(1, 2).bmm(bases))
    coef = coef * numerator / (denominator + _EPS)
    numerator = torch.bmm(x, coef)
    denominator = bases.bmm(coef.transpose(1, 2).bmm(coef))
    bases = bases * numerator / (denominator + _EPS)
    return bases, coef


class NMF2D(nn.Module):
    """Non-negative matrix factorisation of a (B, C, H, W) map as the Hamburger "ham".

    The map is viewed as S groups of (D=C/S, N=H*W) matrices, factorised into R bases with
    ``train_steps`` / ``eval_steps`` multiplicative updates from random (uniform, L2-normalised
    over D) bases, followed by one more coefficient update; the output is the low-rank
    reconstruction. Gradients flow through all steps (the official code has the no-grad
    decorator commented out).

    Deviation kept small on purpose: with ``deterministic_eval`` (default) the random bases
    in eval mode come from a generator seeded with ``eval_seed``, so evaluation is
    reproducible; the distribution is the official one. Training uses the global RNG.
    The computation runs in float32 even under autocast (the ratios are ill-conditioned in half).
    """

    def __init__(
        self,
        num_groups: int = 1,
        rank: int = 64,
        train_steps: int = 6,
        eval_steps: int = 7,
        inv_t: float = 1.0,
        deterministic_eval: bool = True,
        eval_seed: int = 0,
    ) -> None:
        super().__init__()
        if num_groups < 1 or rank < 1 or train_steps < 0 or eval_steps < 0:
            raise ValueError(
                f"NMF2D: num_groups ({num_groups}) and rank ({rank}) must be >= 1, steps "
                f"({train_steps}, {eval_steps}) >= 0"
            )
        self.num_groups = num_groups
        self.rank = rank
        self.train_steps = train_steps
        self.eval_steps = eval_steps
        self.inv_t = inv_t
        self.deterministic_eval = deterministic_eval
        self.eval_seed = eval_seed

    def _random_bases(self, batch: int, dim: int, device: torch.device) -> torch.Tensor:
        shape = (batch * self.num_groups, dim, self.rank)
        if not self.training and self.deterministic_eval:
            generator = torch.Generator(device=device)
            generator.manual_seed(self.eval_seed)
            bases = torch.rand(shape, generator=generator, device=device)
        else:
            bases = torch.rand(shape, device=device)
        return F.normalize(bases, dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4:
            raise ValueError(f"NMF2D expects a (B, C, H, W) map, got shape {tuple(x.shape)}")
        batch, channels, height, width = x.shape
        if channels % self.num_groups:
            raise ValueError(f"NMF2D: {channels} channels do not split into {self.num_groups} groups")
        dim = channels // self.num_groups
        with torch.autocast(device_type=x.device.type, enabled=False):
            mat = x.float().reshape(batch * self.num_groups, dim, height * width)
            bases = self._random_bases(batch, dim, x.device)
            coef = F.softmax(self.inv_t * torch.bmm(mat.transpose(1, 2), bases), dim=-1)
            for _ in range(self.train_steps if self.training else self.eval_steps):
                bases, coef = nmf_multiplicative_step(mat, bases, coef)
            # final coefficient update with the last bases (official compute_coef)
            numerator = torch.bmm(mat.transpose(1, 2), bases)
            coef = coef * numerator / (coef.bmm(bases.transpose(1, 2).bmm(bases)) + _EPS)
            out = torch.bmm(bases, coef.transpose(1, 2))
        return out.reshape(batch, channels, height, width).to(x.dtype)


class Hamburger(nn.Module):
    """``ham_in`` (1x1 conv, bias) -> ReLU -> NMF -> ``ham_out`` (1x1 conv + BN) -> ReLU(x + .)."""

    def __init__(self, ham_channels: int = 512, bn_eps: float = 1e-3, **nmf_kwargs) -> None:
        super().__init__()
        self.ham_in = ConvBNReLU(ham_channels, ham_channels, norm=False, act=False)
        self.ham = NMF2D(**nmf_kwargs)
        self.ham_out = ConvBNReLU(ham_channels, ham_channels, norm=True, act=False, bn_eps=bn_eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        enjoy = F.relu(self.ham_in(x))
        enjoy = self.ham_out(self.ham(enjoy))
        return F.relu(x + enjoy)


def _check_features(owner: str, features: Sequence[torch.Tensor], in_channels: Sequence[int], in_index) -> list:
    if len(features) <= max(in_index):
        raise ValueError(f"{owner}: needs {max(in_index) + 1} feature maps, got {len(features)}")
    picked = [features[i] for i in in_index]
    for i, feature, expected in zip(in_index, picked, in_channels):
        if feature.ndim != 4 or feature.shape[1] != expected:
            raise ValueError(
                f"{owner}: feature {i} should be (B, {expected}, h, w), got {tuple(feature.shape)}"
            )
    return picked


class LightHamHead(nn.Module):
    """The official DFormer light Hamburger head (HamNet, "Is Attention Better Than Matrix Decomposition?").

    Args:
        in_channels: channels of the selected encoder features (official: stages 2-4).
        num_classes: classifier outputs (``conv_seg``).
        channels: channels before the classifier (official ``decoder_embed_dim`` = 512).
        ham_channels: channels inside the Hamburger (official 512).
        in_index: which encoder features to use (official 1, 2, 3 -> strides 8, 16, 32).
        dropout_ratio: Dropout2d before ``conv_seg`` (official 0.1).
        bn_eps: eps of its three BatchNorms (official training: 1e-3, see the module docstring).
        nmf_kwargs: passed to ``NMF2D`` (rank, train_steps, eval_steps, ...).
    Returns logits at the resolution of the first selected feature (stride 8).
    """

    def __init__(
        self,
        in_channels: Sequence[int],
        num_classes: int,
        channels: int = 512,
        ham_channels: int = 512,
        in_index: Sequence[int] = (1, 2, 3),
        dropout_ratio: float = 0.1,
        bn_eps: float = 1e-3,
        **nmf_kwargs,
    ) -> None:
        super().__init__()
        if len(in_channels) != len(in_index):
            raise ValueError(f"LightHamHead: {len(in_channels)} in_channels for {len(in_index)} in_index entries")
        if num_classes < 1:
            raise ValueError(f"LightHamHead: num_classes must be >= 1, got {num_classes}")
        self.in_channels = list(in_channels)
        self.in_index = list(in_index)
        bn_eps = _check_eps(bn_eps, "LightHamHead")
        self.squeeze = ConvBNReLU(sum(in_channels), ham_channels, bn_eps=bn_eps)
        self.hamburger = Hamburger(ham_channels, bn_eps=bn_eps, **nmf_kwargs)
        self.align = ConvBNReLU(ham_channels, channels, bn_eps=bn_eps)
        self.dropout = nn.Dropout2d(dropout_ratio) if dropout_ratio > 0 else None
        self.conv_seg = nn.Conv2d(channels, num_classes, kernel_size=1)
        self._init_weights()

    def _init_weights(self) -> None:
        # as the official EncoderDecoder.init_weights: kaiming-normal convs (fan_in, relu), BN 1/0
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_in", nonlinearity="relu")
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        picked = _check_features("LightHamHead", features, self.in_channels, self.in_index)
        size = picked[0].shape[2:]
        picked = [F.interpolate(f, size=size, mode="bilinear", align_corners=False) for f in picked]
        x = self.align(self.hamburger(self.squeeze(torch.cat(picked, dim=1))))
        if self.dropout is not None:
            x = self.dropout(x)
        return self.conv_seg(x)


class _LinearEmbed(nn.Module):
    """Per-pixel linear projection (official MLPDecoder's ``MLP``: attribute ``proj``)."""

    def __init__(self, in_dim: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(in_dim, embed_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class MLPDecodeHead(nn.Module):
    """The official DFormer ``MLPDecoder`` (SegFormer-style all-MLP head) on all four stages.

    Returns logits at stride 4 (the first feature's resolution). ``bn_eps``: eps of ``linear_fuse``'s
    BatchNorm (official training: 1e-3, see the module docstring).
    """

    def __init__(
        self, in_channels: Sequence[int], num_classes: int, embed_dim: int = 512, dropout_ratio: float = 0.1,
        bn_eps: float = 1e-3,
    ) -> None:
        super().__init__()
        if len(in_channels) != 4:
            raise ValueError(f"MLPDecodeHead needs 4 stage channel counts, got {list(in_channels)}")
        self.in_channels = list(in_channels)
        self.linear_c4 = _LinearEmbed(in_channels[3], embed_dim)
        self.linear_c3 = _LinearEmbed(in_channels[2], embed_dim)
        self.linear_c2 = _LinearEmbed(in_channels[1], embed_dim)
        self.linear_c1 = _LinearEmbed(in_channels[0], embed_dim)
        self.linear_fuse = nn.Sequential(
            nn.Conv2d(4 * embed_dim, embed_dim, kernel_size=1),
            nn.BatchNorm2d(embed_dim, eps=_check_eps(bn_eps, "MLPDecodeHead")), nn.ReLU(inplace=True),
        )
        self.dropout = nn.Dropout2d(dropout_ratio) if dropout_ratio > 0 else None
        self.linear_pred = nn.Conv2d(embed_dim, num_classes, kernel_size=1)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        c1, c2, c3, c4 = _check_features("MLPDecodeHead", features, self.in_channels, (0, 1, 2, 3))
        size = c1.shape[2:]

        def up(t: torch.Tensor) -> torch.Tensor:
            return F.interpolate(t, size=size, mode="bilinear", align_corners=False)

        fused = torch.cat([up(self.linear_c4(c4)), up(self.linear_c3(c3)), up(self.linear_c2(c2)),
                           self.linear_c1(c1)], dim=1)
        x = self.linear_fuse(fused)
        if self.dropout is not None:
            x = self.dropout(x)
        return self.linear_pred(x)
