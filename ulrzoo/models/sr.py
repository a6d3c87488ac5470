"""Super-resolution parts: the ESRGAN RRDB generator, a fixed bicubic upsampler, and the attacker's generator.

`RRDBNet` reproduces the authors' (ULR2SS) generator topology and parameter names
exactly, so their released `gen_state_dict` loads with `load_state_dict` as is
(the authors' ULR2SS inference code, github hxy-0818/ULR2SS). `BicubicUpsampler` is the parameter-free "SR"
of the plain PP pipeline. `ShuffleSR` (not in the paper) is the quick privacy attacker's generator: most of its
work at the input resolution, then sub-pixel (pixel-shuffle) stages by factors of 2 and 3 up to any integer scale,
e.g. 16 -> 384 (x24).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ulrzoo.models.native_size import prime_steps

__all__ = ["RRDBNet", "BicubicUpsampler", "ShuffleSR", "prime_steps"]

_LEAKY_SLOPE = 0.2


class _DenseLayer(nn.Module):
    """One 3x3 conv of a dense block; a module (not a bare conv) so keys read `blocks.{k}.conv`."""

    def __init__(self, in_channels: int, out_channels: int, activate: bool) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, 1, 1)
        self.activate = activate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return F.leaky_relu(x, _LEAKY_SLOPE) if self.activate else x


class _DenseResidualBlock(nn.Module):
    """Five densely connected convs (inputs num_feat + growth*k); output = res_scale*out + in."""

    def __init__(self, num_feat: int, growth: int, res_scale: float) -> None:
        super().__init__()
        self.res_scale = res_scale
        self.blocks = nn.ModuleList(
            [_DenseLayer(num_feat + growth * k, growth, activate=True) for k in range(4)]
            + [_DenseLayer(num_feat + growth * 4, num_feat, activate=False)]
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = x
        out = x
        for block in self.blocks:
            out = block(features)
            features = torch.cat([features, out], dim=1)
        # the last layer's output (num_feat channels) is the block's residual
        return out * self.res_scale + x


class _RRDB(nn.Module):
    """Residual-in-residual dense block: three dense blocks, output = res_scale*body + in."""

    def __init__(self, num_feat: int, growth: int, res_scale: float) -> None:
        super().__init__()
        self.res_scale = res_scale
        self.rrdb = nn.Sequential(*[_DenseResidualBlock(num_feat, growth, res_scale) for _ in range(3)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.rrdb(x) * self.res_scale + x


class RRDBNet(nn.Module):
    """ESRGAN generator with the authors' layout (keys `pre_block`, `res_blocks.*`, `conv`,
    `upsample.*`, `final.*`).

    Input: (B, in_channels, h, w) raw RGB in [0, 1] (no normalization, as in the authors'
    inference). Output: (B, out_channels, scale*h, scale*w), unclamped, no output activation.

    Args:
        num_block: number of RRDBs (23 in ESRGAN / the paper).
        num_feat: trunk width (64).
        growth: dense-block growth channels (32).
        scale: upsampling factor, a power of two >= 1; each x2 step is nearest
            upsampling + 3x3 conv + LeakyReLU(0.2) (keys `upsample.{3s+1}`).
        in_channels, out_channels: image channels.
        res_scale: residual scaling of dense blocks and RRDBs (0.2).
        bicubic_skip: add the input's bicubic upsampling to the output, with the last conv zero-initialised,
            so an untrained generator is bicubic and training learns the residual (not in ESRGAN or the paper:
            the quick scale's few SR epochs cannot learn the identity from scratch; their SR was a dark blur).
    """

    def __init__(
        self,
        num_block: int = 23,
        num_feat: int = 64,
        growth: int = 32,
        scale: int = 4,
        in_channels: int = 3,
        out_channels: int = 3,
        res_scale: float = 0.2,
        bicubic_skip: bool = False,
    ) -> None:
        super().__init__()
        if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1 or scale & (scale - 1):
            raise ValueError(f"RRDBNet: scale must be a power of two >= 1 (1, 2, 4, 8, ...), got {scale!r}")
        for name, value in (("num_block", num_block), ("num_feat", num_feat), ("growth", growth),
                            ("in_channels", in_channels), ("out_channels", out_channels)):
            if value < 1:
                raise ValueError(f"RRDBNet: {name} must be >= 1, got {value}")
        self.scale = scale
        self.in_channels = in_channels
        if bicubic_skip and in_channels != out_channels:
            raise ValueError(f"RRDBNet: bicubic_skip needs in_channels == out_channels, got {in_channels} and {out_channels}")
        self.bicubic_skip = bool(bicubic_skip)

        self.pre_block = nn.Conv2d(in_channels, num_feat, 3, 1, 1)
        self.res_blocks = nn.Sequential(*[_RRDB(num_feat, growth, res_scale) for _ in range(num_block)])
        self.conv = nn.Conv2d(num_feat, num_feat, 3, 1, 1)
        steps: list[nn.Module] = []
        for _ in range(int(math.log2(scale))):
            steps += [
                nn.Upsample(scale_factor=2, mode="nearest"),
                nn.Conv2d(num_feat, num_feat, 3, 1, 1),
                nn.LeakyReLU(_LEAKY_SLOPE),
            ]
        self.upsample = nn.Sequential(*steps)
        self.final = nn.Sequential(
            nn.Conv2d(num_feat, num_feat, 3, 1, 1),
            nn.LeakyReLU(_LEAKY_SLOPE),
            nn.Conv2d(num_feat, out_channels, 3, 1, 1),
        )
        if self.bicubic_skip:
            nn.init.zeros_(self.final[-1].weight)
            nn.init.zeros_(self.final[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"RRDBNet.forward: expected a (B, {self.in_channels}, h, w) image batch, got shape {tuple(x.shape)}"
            )
        head = self.pre_block(x)
        body = self.conv(self.res_blocks(head))
        out = self.final(self.upsample(head + body))
        if self.bicubic_skip:
            out = out + F.interpolate(x, scale_factor=self.scale, mode="bicubic", align_corners=False)
        return out


class BicubicUpsampler(nn.Module):
    """Parameter-free "SR": antialiased bicubic resize to `out_size` x `out_size`, clamped to [0, 1]."""

    def __init__(self, out_size: int) -> None:
        super().__init__()
        if isinstance(out_size, bool) or not isinstance(out_size, int) or out_size < 1:
            raise ValueError(f"BicubicUpsampler: out_size must be a positive int, got {out_size!r}")
        self.out_size = out_size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4:
            raise ValueError(f"BicubicUpsampler.forward: expected (B, C, h, w), got shape {tuple(x.shape)}")
        if not x.is_floating_point():
            raise TypeError(f"BicubicUpsampler.forward: expected a float tensor in [0, 1], got dtype {x.dtype}")
        out = F.interpolate(x, size=(self.out_size, self.out_size), mode="bicubic",
                            align_corners=False, antialias=True)
        # bicubic overshoots near edges; images between modules live in [0, 1]
        return out.clamp(0.0, 1.0)

    def extra_repr(self) -> str:
        return f"out_size={self.out_size}"


class _ResBlock(nn.Module):
    def __init__(self, num_feat: int, res_scale: float) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(num_feat, num_feat, 3, 1, 1), nn.ReLU(inplace=True),
                                  nn.Conv2d(num_feat, num_feat, 3, 1, 1))
        self.res_scale = res_scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.res_scale * self.body(x)


class ShuffleSR(nn.Module):
    """A residual trunk at the input resolution, then one pixel-shuffle stage per factor of ``scale`` (3s first),
    the width halving after each x2 stage down to ``min_feat``; a bicubic skip (last conv zero-initialised) makes
    the untrained network bicubic, so training learns what bicubic misses.

    Input (B, 3, h, w) in [0, 1]; output (B, 3, scale*h, scale*w), unclamped. Not in the paper: the quick attacker
    must output 384 from 8/16/32 on two CPU cores, where an RRDB at 384 is too slow to train.
    """

    def __init__(self, scale: int = 24, num_feat: int = 64, num_block: int = 8, min_feat: int = 16,
                 in_channels: int = 3, res_scale: float = 0.1, bicubic_skip: bool = True) -> None:
        super().__init__()
        self.scale, self.in_channels, self.bicubic_skip = scale, in_channels, bool(bicubic_skip)
        self.head = nn.Conv2d(in_channels, num_feat, 3, 1, 1)
        self.body = nn.Sequential(*[_ResBlock(num_feat, res_scale) for _ in range(num_block)],
                                  nn.Conv2d(num_feat, num_feat, 3, 1, 1))
        stages: list[nn.Module] = []
        width = num_feat
        for factor in prime_steps(scale):
            out = width if factor == 3 else max(min_feat, width // 2)
            stages += [nn.Conv2d(width, out * factor * factor, 3, 1, 1), nn.PixelShuffle(factor),
                       nn.LeakyReLU(_LEAKY_SLOPE, inplace=True)]
            width = out
        self.upsample = nn.Sequential(*stages)
        self.final = nn.Conv2d(width, in_channels, 3, 1, 1)   # one conv at full size: it is most of the cost
        if self.bicubic_skip:
            nn.init.zeros_(self.final.weight)
            nn.init.zeros_(self.final.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"ShuffleSR.forward: expected a (B, {self.in_channels}, h, w) image batch, "
                             f"got shape {tuple(x.shape)}")
        head = self.head(x)
        out = self.final(self.upsample(head + self.body(head)))
        if self.bicubic_skip:
            out = out + F.interpolate(x, scale_factor=self.scale, mode="bicubic", align_corners=False)
        return out
