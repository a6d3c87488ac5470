"""DeepLabV3+ with a dilated torchvision ResNet encoder.

Architecture and parameter names follow the authors' (ULR2SS) segmentation network
exactly (the authors' ULR2SS inference code, github hxy-0818/ULR2SS), so their released `seg_state_dict` loads
with `load_state_dict` as is:

- `backbone.*`: torchvision ResNet names (conv1, bn1, layer1..layer4; no fc). Output
  stride 16: layer strides 1,2,2,1, layer4 dilated with multi-grid (2,4,8). Output
  stride 8 is also offered: layer3 dilation 2 (stride 1), layer4 4*(1,2,4).
- `aspp.*`: 1x1 and three 3x3 atrous branches, an image-pooling branch, a 1x1 fusion.
- `decoder.*`: low-level (layer1) 1x1 to 48 channels, fused with the upsampled ASPP
  output by two 3x3 convs and a 1x1 classifier.

Every BatchNorm is `SingleValueSafeBatchNorm2d` (same keys as nn.BatchNorm2d) so that a
training step at batch size 1 works although the image-pooling branch sees a 1x1 map.
"""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from torchvision.models.resnet import BasicBlock, Bottleneck

from ulrzoo.models.norm import IMAGENET_MEAN, IMAGENET_STD, SingleValueSafeBatchNorm2d
from ulrzoo.models.segmenter import refuse_depth

__all__ = ["DeepLabV3Plus", "ResNetEncoder", "IMAGENET_MEAN", "IMAGENET_STD"]


# encoder depth -> (torchvision builder name, torchvision model-zoo file name)
_RESNETS: dict[int, tuple[str, str]] = {
    18: ("resnet18", "resnet18-f37072fd.pth"),
    34: ("resnet34", "resnet34-b627a593.pth"),
    50: ("resnet50", "resnet50-0676ba61.pth"),
    101: ("resnet101", "resnet101-63fe2227.pth"),
    152: ("resnet152", "resnet152-394f9c45.pth"),
}
# output stride -> (layer3 dilation, layer4 base dilation, ASPP dilations)
_OUTPUT_STRIDES: dict[int, tuple[int, int, tuple[int, int, int]]] = {
    16: (1, 2, (6, 12, 18)),
    8: (2, 4, (12, 24, 36)),
}


def _dilate_layer(layer: nn.Sequential, dilations: Sequence[int]) -> None:
    """Make a ResNet stage stride 1 and give block i's 3x3 convs dilation (and padding) dilations[i]."""
    if len(dilations) != len(layer):
        raise ValueError(f"got {len(dilations)} dilations for a ResNet stage of {len(layer)} blocks")
    for block, dilation in zip(layer, dilations):
        if isinstance(block, Bottleneck):
            convs3x3 = [block.conv2]
        elif isinstance(block, BasicBlock):
            convs3x3 = [block.conv1, block.conv2]
        else:  # pragma: no cover - torchvision only has these two block types
            raise TypeError(f"unsupported ResNet block {type(block).__name__}")
        for conv in convs3x3:
            conv.stride = (1, 1)
            conv.dilation = (dilation, dilation)
            conv.padding = (dilation, dilation)
        block.stride = 1
        if block.downsample is not None:
            block.downsample[0].stride = (1, 1)


class ResNetEncoder(nn.Module):
    """A torchvision ResNet without avgpool/fc returning (high-level, low-level=layer1) features."""

    def __init__(self, depth: int, output_stride: int, multi_grid: Sequence[int]) -> None:
        super().__init__()
        builder = getattr(torchvision.models, _RESNETS[depth][0])
        resnet = builder(weights=None, norm_layer=SingleValueSafeBatchNorm2d)
        layer3_dilation, layer4_dilation, _ = _OUTPUT_STRIDES[output_stride]
        if layer3_dilation > 1:
            _dilate_layer(resnet.layer3, [layer3_dilation] * len(resnet.layer3))
        # one multiplier per layer4 block; resnet18 has only two blocks there and uses the first two
        num_blocks = len(resnet.layer4)
        if len(multi_grid) < num_blocks:
            raise ValueError(
                f"DeepLabV3Plus: multi_grid needs at least {num_blocks} entries (one per layer4 block of "
                f"resnet{depth}), got {tuple(multi_grid)}"
            )
        _dilate_layer(resnet.layer4, [layer4_dilation * g for g in multi_grid[:num_blocks]])
        self.conv1, self.bn1, self.relu, self.maxpool = resnet.conv1, resnet.bn1, resnet.relu, resnet.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = resnet.layer1, resnet.layer2, resnet.layer3, resnet.layer4
        self.low_level_channels = 256 if isinstance(resnet.layer1[0], Bottleneck) else 64
        self.high_level_channels = 2048 if isinstance(resnet.layer4[0], Bottleneck) else 512

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        low_level = self.layer1(x)
        high_level = self.layer4(self.layer3(self.layer2(low_level)))
        return high_level, low_level


def _conv_bn_relu(in_ch: int, out_ch: int, kernel: int, dilation: int = 1) -> list[nn.Module]:
    padding = 0 if kernel == 1 else dilation
    return [
        nn.Conv2d(in_ch, out_ch, kernel, padding=padding, dilation=dilation, bias=False),
        SingleValueSafeBatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    ]


class _ASPPBranch(nn.Module):
    """One atrous branch: conv (no bias) + BN + ReLU, with keys `atrous_conv` and `bn`."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, dilation: int) -> None:
        super().__init__()
        self.atrous_conv, self.bn, self.relu = _conv_bn_relu(in_ch, out_ch, kernel, dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.bn(self.atrous_conv(x)))


class _ASPP(nn.Module):
    """Atrous spatial pyramid pooling: 1x1, three 3x3 atrous branches, image pooling; 1x1 fusion."""

    def __init__(self, in_ch: int, dilations: Sequence[int], dropout: bool, out_ch: int = 256) -> None:
        super().__init__()
        self.aspp1 = _ASPPBranch(in_ch, out_ch, 1, 1)
        self.aspp2 = _ASPPBranch(in_ch, out_ch, 3, dilations[0])
        self.aspp3 = _ASPPBranch(in_ch, out_ch, 3, dilations[1])
        self.aspp4 = _ASPPBranch(in_ch, out_ch, 3, dilations[2])
        self.global_avg_pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), *_conv_bn_relu(in_ch, out_ch, 1))
        self.conv1 = nn.Conv2d(5 * out_ch, out_ch, 1, bias=False)
        self.bn1 = SingleValueSafeBatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.dropout = nn.Dropout(0.5) if dropout else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.global_avg_pool(x)
        pooled = F.interpolate(pooled, size=x.shape[2:], mode="bilinear", align_corners=True)
        branches = [self.aspp1(x), self.aspp2(x), self.aspp3(x), self.aspp4(x), pooled]
        return self.dropout(self.relu(self.bn1(self.conv1(torch.cat(branches, dim=1)))))


class _Decoder(nn.Module):
    """DeepLabV3+ decoder: reduce low-level features to 48 channels, fuse, classify."""

    def __init__(self, low_level_ch: int, num_classes: int, dropout: bool, aspp_ch: int = 256) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(low_level_ch, 48, 1, bias=False)
        self.bn1 = SingleValueSafeBatchNorm2d(48)
        self.relu = nn.ReLU(inplace=True)
        self.last_conv = nn.Sequential(
            *_conv_bn_relu(aspp_ch + 48, 256, 3),
            nn.Dropout(0.5) if dropout else nn.Identity(),
            *_conv_bn_relu(256, 256, 3),
            nn.Dropout(0.1) if dropout else nn.Identity(),
            nn.Conv2d(256, num_classes, 1),
        )

    def forward(self, x: torch.Tensor, low_level: torch.Tensor) -> torch.Tensor:
        low_level = self.relu(self.bn1(self.conv1(low_level)))
        x = F.interpolate(x, size=low_level.shape[2:], mode="bilinear", align_corners=True)
        return self.last_conv(torch.cat([x, low_level], dim=1))


class DeepLabV3Plus(nn.Module):
    """DeepLabV3+ semantic segmenter (authors' layout) on a dilated torchvision ResNet.

    Input: (B, 3, H, W) RGB in [0, 1], H, W >= 16. Output: logits (B, num_classes, H, W).

    Args:
        num_classes: output classes (14 in the paper).
        encoder_depth: ResNet depth, one of 18, 34, 50, 101, 152.
        output_stride: 16 (the authors') or 8.
        multi_grid: layer4 per-block dilation multipliers (times 2 at OS16, 4 at OS8): (1,2,4)
            gives dilations 2,4,8. resnet18's layer4 has two blocks and uses the first two (2,4).
        input_norm: "imagenet" normalizes with ImageNet mean/std inside; "none" feeds the
            [0, 1] input raw (what the authors' checkpoint expects).
        encoder_weights: local path to a torchvision ResNet state dict (.pth) for `backbone`
            (fc.* keys ignored), or None for a deliberately random encoder.
        allow_random: when `encoder_weights` is given but the file is missing, warn and keep
            the random init (True) or raise FileNotFoundError (False).
        dropout: keep the ASPP/decoder dropouts (0.5, 0.5, 0.1); False replaces them by identity
            (same state-dict keys).
    """

    rgb_only = True   # the Segmenter contract (ulrzoo.models.segmenter); conf/seg agrees

    def __init__(
        self,
        num_classes: int = 14,
        encoder_depth: int = 101,
        output_stride: int = 16,
        multi_grid: tuple = (1, 2, 4),
        input_norm: str = "imagenet",
        encoder_weights: str | None = None,
        allow_random: bool = True,
        dropout: bool = True,
    ) -> None:
        super().__init__()
        if encoder_depth not in _RESNETS:
            raise ValueError(f"DeepLabV3Plus: encoder_depth must be one of {sorted(_RESNETS)}, got {encoder_depth!r}")
        if output_stride not in _OUTPUT_STRIDES:
            raise ValueError(f"DeepLabV3Plus: output_stride must be 16 or 8, got {output_stride!r}")
        if input_norm not in ("imagenet", "none"):
            raise ValueError(f"DeepLabV3Plus: input_norm must be 'imagenet' or 'none', got {input_norm!r}")
        if num_classes < 1:
            raise ValueError(f"DeepLabV3Plus: num_classes must be >= 1, got {num_classes}")
        self.num_classes = num_classes
        self.encoder_depth = encoder_depth
        self.input_norm = input_norm

        self.backbone = ResNetEncoder(encoder_depth, output_stride, tuple(multi_grid))
        self.aspp = _ASPP(self.backbone.high_level_channels, _OUTPUT_STRIDES[output_stride][2], dropout)
        self.decoder = _Decoder(self.backbone.low_level_channels, num_classes, dropout)
        # non-persistent: the state dict stays exactly the checkpoint's key list
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

        if encoder_weights is not None:
            self._load_encoder_weights(Path(encoder_weights), allow_random)

    def _load_encoder_weights(self, path: Path, allow_random: bool) -> None:
        zoo_name = _RESNETS[self.encoder_depth][1]
        if not path.is_file():
            message = (
                f"DeepLabV3Plus: encoder weights file not found: {path}. Download {zoo_name} from the "
                f"torchvision model zoo (https://download.pytorch.org/models/{zoo_name}) into paths.weights_dir "
                f"and point encoder_weights at it"
            )
            if not allow_random:
                raise FileNotFoundError(message)
            warnings.warn(message + "; using a randomly initialized encoder instead", stacklevel=3)
            return
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ValueError(
                f"DeepLabV3Plus: {path} is not a plain torchvision ResNet state dict (a mapping of names to tensors)"
            )
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        try:
            result = self.backbone.load_state_dict(state, strict=False)
        except RuntimeError as err:  # shape mismatch, e.g. a ResNet of another depth
            raise ValueError(
                f"DeepLabV3Plus: {path} does not fit a resnet{self.encoder_depth} encoder: {err}"
            ) from err
        if result.missing_keys or result.unexpected_keys:
            raise ValueError(
                f"DeepLabV3Plus: {path} does not match a torchvision resnet{self.encoder_depth} "
                f"(expected e.g. {zoo_name}): missing keys {list(result.missing_keys)}, "
                f"unexpected keys {list(result.unexpected_keys)}"
            )

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """RGB [0, 1] -> the encoder's deepest features (B, C, H/os, W/os) (``afe=hr_seg``)."""
        if self.input_norm == "imagenet":
            x = (x - self.pixel_mean) / self.pixel_std
        return self.backbone(x)[0]

    def forward(self, x: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        refuse_depth("DeepLabV3Plus", depth)
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"DeepLabV3Plus.forward: expected (B, 3, H, W) RGB in [0, 1], got shape {tuple(x.shape)}")
        if min(x.shape[2:]) < 16:
            raise ValueError(f"DeepLabV3Plus.forward: input sides must be >= 16 px, got {tuple(x.shape[2:])}")
        size = x.shape[2:]
        if self.input_norm == "imagenet":
            x = (x - self.pixel_mean) / self.pixel_std
        high_level, low_level = self.backbone(x)
        logits = self.decoder(self.aspp(high_level), low_level)
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=True)
