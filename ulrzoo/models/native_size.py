"""The size rule of the native-16x16 generator (``sr=rrdb_native``), torch-free so config checks can use it.

The generator upsamples the ULR frame (``degrade.lr_size``) by a power of two to ``scale.native_sr_out``; the
segmenter runs at that size and its logits are upsampled to ``scale.hr``, so the SR image may not exceed HR.
"""

from __future__ import annotations

from ulrzoo.core.errors import ConfigError

__all__ = ["NATIVE_SR", "check_native_config", "check_native_sr_out", "is_native_sr", "prime_steps"]

NATIVE_SR = "rrdb_native"   # conf/sr/rrdb_native.yaml's `name`


def is_native_sr(cfg) -> bool:
    """Whether a run config (DictConfig or a plain dict, e.g. a weights.pt's) uses the native generator."""
    sr = cfg.get("sr") if hasattr(cfg, "get") else None
    return hasattr(sr, "get") and sr.get("name") == NATIVE_SR


def check_native_config(cfg) -> None:
    """``check_native_sr_out`` on a run config that uses ``sr=rrdb_native`` (any other passes)."""
    if is_native_sr(cfg):
        check_native_sr_out(cfg["degrade"]["lr_size"], cfg["scale"].get("native_sr_out"), cfg["scale"]["hr"])


def check_native_sr_out(lr_size: int, native_sr_out: int | None, hr: int) -> None:
    """ConfigError naming the keys when ``scale.native_sr_out`` is not ``degrade.lr_size * 2^k`` (k >= 0) or
    exceeds ``scale.hr``; None (a scale without the key, e.g. an old run's config) passes."""
    if native_sr_out is None:
        return
    lr_size, out, hr = int(lr_size), int(native_sr_out), int(hr)
    factor, rest = divmod(out, lr_size) if lr_size > 0 else (0, 1)
    allowed = [lr_size << k for k in range(8) if lr_size << k <= hr]
    if rest or factor < 1 or factor & (factor - 1) or out > hr:
        raise ConfigError(
            f"scale.native_sr_out={out} with degrade.lr_size={lr_size} and scale.hr={hr}: the native generator "
            f"(sr=rrdb_native) upsamples the {lr_size}x{lr_size} frame by a power of two, to at most scale.hr; "
            f"set scale.native_sr_out to one of {', '.join(map(str, allowed)) or 'none (lr_size >= hr)'}")


def prime_steps(scale: int) -> list[int]:
    """``scale`` as upsampling steps of 3 (first: the cheap low-resolution end) then 2, the stages of the
    pixel-shuffle generator (``sr=shuffle``); ValueError otherwise. Here, torch-free, for the config checks too."""
    if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1:
        raise ValueError(f"ShuffleSR: scale must be an integer >= 1, got {scale!r}")
    steps, rest = [], scale
    for factor in (3, 2):
        while rest % factor == 0:
            steps.append(factor)
            rest //= factor
    if rest != 1:
        raise ValueError(f"ShuffleSR: scale must be a product of 2s and 3s (e.g. 12, 24, 48), got {scale}")
    return steps
