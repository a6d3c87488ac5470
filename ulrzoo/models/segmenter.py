"""The contract every segmentation backbone meets (``conf/seg/<name>.yaml`` builds one; docs/ARCHITECTURE.md).

A segmenter is an ``nn.Module`` that
- maps RGB in [0, 1], ``(B, 3, H, W)``, to logits ``(B, num_classes, H, W)`` at the input size, normalizing its
  own input (ImageNet statistics, SAM's pixel mean/std, ...); ``depth`` ``(B, 1, H, W)`` in [0, 1] is optional and
  only an RGB-D backbone takes it (an RGB-only one refuses it);
- says which it is in ``rgb_only`` (the config's ``seg.rgb_only`` must agree: the generic backbone suite checks);
- gives its deepest encoder features for a frozen feature loss (``features``: RGB [0, 1] -> ``(B, C, h, w)``),
  which ``afe=hr_seg`` uses.

``tests/models/test_backbones.py`` runs every backbone of conf/seg/ through one suite against this protocol.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch


@runtime_checkable
class Segmenter(Protocol):
    rgb_only: bool

    def forward(self, x: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor: ...

    def features(self, x: torch.Tensor) -> torch.Tensor: ...


def refuse_depth(name: str, depth: torch.Tensor | None) -> None:
    """An RGB-only segmenter's answer to a depth frame: one clear error (ULRModel passes depth only to RGB-D ones)."""
    if depth is not None:
        raise ValueError(f"{name} is an RGB-only segmenter (rgb_only=true): it takes no depth input; "
                         "use an RGB-D backbone (+seg=dformer) for data.depth=true")
