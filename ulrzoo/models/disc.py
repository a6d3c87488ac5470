"""PatchGAN discriminators: the plain RGB one and the paper's segmentation-aware one (SAD).

SAD (the paper, Sec. 3): the input is concat(image, segmentation), real =
(I_gt, one-hot S_gt), fake = (I_sr, softmax S_pred); spectral norm on every layer.
The same class with num_classes=0 is the RGB discriminator of ESRGAN/FJL-style recipes.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

__all__ = ["Discriminator"]

_LEAKY_SLOPE = 0.2
_MIN_SIDE = 8


class Discriminator(nn.Module):
    """Spectrally normalized PatchGAN returning a raw logit map (B, 1, h', w').

    Layout: a stride-1 3x3 conv (3 + num_classes -> base_channels), then `num_layers`
    stride-2 3x3 convs with padding 1 (channels doubling, capped at 8*base_channels),
    then a stride-1 3x3 conv to one logit per patch; LeakyReLU(0.2) between convs and
    no other normalization. A padded stride-2 3x3 conv maps a side n to ceil(n/2) >= 1,
    so any input side (>= 8 px, square or not, power of two or not) gives a non-empty map.
    Every conv carries a spectral-norm parametrization (one power iteration per
    training-mode forward). BCE-with-logits is applied by the caller.

    Args:
        num_classes: 0 for the RGB discriminator; C for the SAD, whose input adds C
            segmentation channels (one-hot GT or softmax prediction).
        base_channels: width of the first conv.
        num_layers: number of stride-2 downsampling convs.
    """

    def __init__(self, num_classes: int = 0, base_channels: int = 64, num_layers: int = 4) -> None:
        super().__init__()
        if num_classes < 0:
            raise ValueError(f"Discriminator: num_classes must be >= 0, got {num_classes}")
        if base_channels < 1 or num_layers < 0:
            raise ValueError(
                f"Discriminator: need base_channels >= 1 and num_layers >= 0, got {base_channels}, {num_layers}"
            )
        self.num_classes = num_classes
        in_channels = 3 + num_classes
        layers: list[nn.Module] = [spectral_norm(nn.Conv2d(in_channels, base_channels, 3, 1, 1)),
                                   nn.LeakyReLU(_LEAKY_SLOPE, inplace=True)]
        channels = base_channels
        for _ in range(num_layers):
            next_channels = min(channels * 2, base_channels * 8)
            layers += [spectral_norm(nn.Conv2d(channels, next_channels, 3, 2, 1)),
                       nn.LeakyReLU(_LEAKY_SLOPE, inplace=True)]
            channels = next_channels
        layers.append(spectral_norm(nn.Conv2d(channels, 1, 3, 1, 1)))
        self.net = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor, seg: torch.Tensor | None = None) -> torch.Tensor:
        """Logit map for `image` (B, 3, H, W), conditioned on `seg` (B, num_classes, H, W) for the SAD."""
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"Discriminator.forward: image must be (B, 3, H, W), got shape {tuple(image.shape)}")
        if min(image.shape[2:]) < _MIN_SIDE:
            raise ValueError(
                f"Discriminator.forward: image sides must be >= {_MIN_SIDE} px, got {tuple(image.shape[2:])}"
            )
        if self.num_classes == 0:
            if seg is not None:
                raise ValueError(
                    "Discriminator.forward: this is an RGB discriminator (num_classes=0) but a segmentation "
                    "was given; build Discriminator(num_classes=C) for a segmentation-aware one"
                )
            return self.net(image)
        if seg is None:
            raise ValueError(
                f"Discriminator.forward: segmentation-aware discriminator (num_classes={self.num_classes}) "
                "needs seg: one-hot GT (Discriminator.one_hot) for real, softmax prediction for fake"
            )
        if seg.ndim != 4 or seg.shape[1] != self.num_classes:
            raise ValueError(
                f"Discriminator.forward: seg must be (B, {self.num_classes}, H, W), got shape {tuple(seg.shape)}"
            )
        if seg.shape[0] != image.shape[0] or seg.shape[2:] != image.shape[2:]:
            raise ValueError(
                f"Discriminator.forward: seg {tuple(seg.shape)} must match image {tuple(image.shape)} "
                "in batch size and height x width (resize the segmentation to the image first)"
            )
        if not seg.is_floating_point():
            raise TypeError(
                f"Discriminator.forward: seg must be float probabilities, got dtype {seg.dtype} "
                "(turn labels into a one-hot map with Discriminator.one_hot)"
            )
        return self.net(torch.cat([image, seg.to(image.dtype)], dim=1))

    @staticmethod
    def one_hot(label: torch.Tensor, num_classes: int, ignore_index: int = 255) -> torch.Tensor:
        """(B, H, W) integer labels -> float (B, num_classes, H, W) one-hot; `ignore_index` pixels are all-zero."""
        if label.ndim != 3:
            raise ValueError(f"Discriminator.one_hot: label must be (B, H, W), got shape {tuple(label.shape)}")
        if label.is_floating_point() or label.dtype == torch.bool:
            raise TypeError(f"Discriminator.one_hot: label must be an integer tensor, got dtype {label.dtype}")
        label = label.long()
        ignored = label == ignore_index
        valid = label[~ignored]
        if valid.numel() and (valid.min() < 0 or valid.max() >= num_classes):
            raise ValueError(
                f"Discriminator.one_hot: labels must be in [0, {num_classes}) or {ignore_index} (ignored), "
                f"found values in [{int(valid.min())}, {int(valid.max())}]"
            )
        encoded = F.one_hot(label.masked_fill(ignored, 0), num_classes).permute(0, 3, 1, 2).float()
        return encoded.masked_fill(ignored.unsqueeze(1), 0.0)
