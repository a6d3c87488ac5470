"""Building a model's parts: a config node (``sr``, ``seg``, ``disc``, ``afe``, ``data``...) through Hydra without
its framework-only keys (``instantiate_part``, ``build_sr_part``), and the authors' networks from the plain
constructor arguments an inference file stores (``build_sr``, ``build_seg``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

from ulrzoo.config.identity import PART_INIT_KEYS, PART_META_KEYS
from ulrzoo.models.native_size import check_native_config
from ulrzoo.models.sr import BicubicUpsampler


def instantiate_part(node: Mapping | DictConfig | None, *, drop_init: bool = False):
    """Build a config part (sr, seg, disc, afe, data...) without its framework-only keys.

    drop_init: null the pretrained-initialisation paths (trained weights are loaded afterwards).
    """
    if node is None:
        return None
    spec = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    for key in PART_META_KEYS:
        spec.pop(key, None)
    if drop_init:  # the pretrained files need not exist where a trained model is used
        spec.update({key: None for key in PART_INIT_KEYS if key in spec})
    return instantiate(spec)


def build_sr_part(cfg: Mapping | DictConfig, *, drop_init: bool = False) -> tuple[nn.Module, int | None]:
    """The pipeline's SR step and the size its input is upsampled to first (None: no SR network)."""
    source = cfg["pipeline"]["sr_from"]
    if source == "identity":
        return nn.Identity(), None
    if source == "bicubic":
        return BicubicUpsampler(out_size=int(cfg["scale"]["hr"])), None
    check_native_config(cfg)   # sr=rrdb_native: its sizes, named, before its scale resolves
    return instantiate_part(cfg["sr"], drop_init=drop_init), int(cfg["sr"]["in_size"])


def build_sr(args: Mapping[str, Any]) -> nn.Module:
    """The ESRGAN generator from constructor arguments stored in an inference checkpoint."""
    from ulrzoo.models.sr import RRDBNet

    return RRDBNet(**dict(args))


def build_seg(args: Mapping[str, Any]) -> nn.Module:
    """DeepLabV3+ from constructor arguments stored in an inference checkpoint (random init, no download)."""
    from ulrzoo.models.deeplab import DeepLabV3Plus

    kwargs = dict(args)
    if "multi_grid" in kwargs:
        kwargs["multi_grid"] = tuple(kwargs["multi_grid"])
    return DeepLabV3Plus(**kwargs, encoder_weights=None)
