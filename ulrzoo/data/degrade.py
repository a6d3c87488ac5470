"""The HR -> ULR degradation: what a 16x16 camera would deliver.

Antialiased bicubic resizing like PIL's ``Image.resize(..., Image.BICUBIC)`` (the paper's
simulation), antialiased bilinear, or exact area averaging (pixel binning), followed by
8-bit quantization. Images are float tensors in [0, 1] (``resize8`` also takes uint8).

Two resize paths, chosen by what the data are, never by looking at the values:

* ``resize8`` (and ``upsample_input``, ``Degradation(quantize=True)`` for bicubic/bilinear): the
  image is an 8-bit image and the result is PIL's ``Image.resize`` bit for bit -- Pillow's
  fixed-point algorithm (src/libImaging/Resample.c) re-implemented here: the authors' chain
  (PIL bicubic 384->16, then 16->96, 8-bit images throughout) is reproduced exactly.
* ``resize``: a float resize for data that are not 8-bit images (network outputs, 16-bit
  depth, ``Degradation(quantize=False)``); within one 8-bit level of PIL on 8-bit data.

``area`` has no PIL counterpart and always takes the float path (then 8-bit rounding).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

RESIZE_METHODS: tuple[str, ...] = ("bicubic", "bilinear", "area")

# Pillow's 8-bit fixed point: coefficients carry 22 fractional bits (32 - 8 - 2: 8 for the pixel,
# 2 headroom for the negative lobes / sums above 1 of bicubic), int32 accumulators.
PRECISION_BITS = 22


def _check_image(x: Tensor, where: str) -> None:
    if not isinstance(x, Tensor):
        raise TypeError(f"{where}: expected a torch.Tensor, got {type(x).__name__}")
    if x.dim() not in (3, 4):
        raise ValueError(
            f"{where}: expected an image (C,H,W) or a batch (B,C,H,W), got shape {tuple(x.shape)}"
        )
    if not torch.is_floating_point(x):
        raise TypeError(
            f"{where}: expected a float tensor in [0,1], got dtype {x.dtype}; "
            "convert uint8 images with x.float() / 255"
        )


def _check_size(size: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(size, int):
        size = (size, size)
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ValueError(f"resize: size must be an int or (height, width), got {size!r}") from None
    if h <= 0 or w <= 0:
        raise ValueError(f"resize: size must be positive, got {(h, w)}")
    return h, w


def _area_weights(n_in: int, n_out: int, device: torch.device, dtype: torch.dtype) -> Tensor:
    """(n_out, n_in) matrix: the share of each input pixel inside each output pixel's footprint.

    Output pixel i covers input interval [i*n_in/n_out, (i+1)*n_in/n_out); the weights are the
    exact overlap lengths normalized to sum 1, so non-integer ratios integrate fractional
    pixels the way a larger sensor pixel would (and upsampling replicates, i.e. a box filter).
    """
    scale = n_in / n_out
    lo = torch.arange(n_out, dtype=torch.float64) * scale
    hi = lo + scale
    left = torch.arange(n_in, dtype=torch.float64)
    overlap = (torch.minimum(hi[:, None], left[None, :] + 1) - torch.maximum(lo[:, None], left[None, :])).clamp_min(0)
    overlap = overlap / overlap.sum(dim=1, keepdim=True)
    return overlap.to(device=device, dtype=dtype)


def _resize_area(x: Tensor, h: int, w: int) -> Tensor:
    wh = _area_weights(x.shape[-2], h, x.device, x.dtype)
    ww = _area_weights(x.shape[-1], w, x.device, x.dtype)
    return torch.einsum("ip,bcpq,jq->bcij", wh, x, ww)


def _resize_pil_like(x: Tensor, h: int, w: int, mode: str) -> Tensor:
    """Separable antialiased resize in PIL's order: horizontal pass, clip, vertical pass.

    torch's antialiased kernels are PIL's (bicubic a=-0.5, support scaled by the ratio when
    downsampling). PIL stores the intermediate image as uint8, which clips bicubic overshoot
    between the passes; clipping to [0,1] there reproduces PIL within one 8-bit step also when
    upsampling, where the overshoot is largest.
    """
    if x.shape[-1] != w:
        x = F.interpolate(x, size=(x.shape[-2], w), mode=mode, antialias=True, align_corners=False)
        x = x.clamp(0.0, 1.0)
    if x.shape[-2] != h:
        x = F.interpolate(x, size=(h, w), mode=mode, antialias=True, align_corners=False)
    return x


# ---- PIL-exact 8-bit resize ------------------------------------------------------------------------
# Why not a library: torch's antialiased float kernels use PIL's filters but not its fixed-point
# arithmetic nor its uint8 intermediate (~4% of values off by one at 384->16, ~23% off by up to two
# through 384->16->96), and torch's CPU uint8 kernel is close but not bit-exact either (0.3% of
# values off by one at 384->16 on astronaut). So Pillow's algorithm is re-implemented from its
# description: per output pixel a window of input pixels, float64 weights normalised to sum 1,
# rounded to PRECISION_BITS fixed point; per pass sum(pixel * coeff) + 1/2, shifted and clipped to
# uint8; the horizontal pass first, its result stored as uint8, then the vertical pass.


def _pil_bicubic(x: np.ndarray) -> np.ndarray:
    # Keys' cubic with a = -0.5, evaluated in Pillow's operation order (bit-identical doubles).
    x = np.abs(x)
    near = ((1.5 * x - 2.5) * x) * x + 1.0              # ((a + 2) x - (a + 3)) x x + 1
    far = ((((x - 5.0) * x + 8.0) * x) - 4.0) * -0.5    # (((x - 5) x + 8) x - 4) a
    return np.where(x < 1.0, near, np.where(x < 2.0, far, 0.0))


def _pil_bilinear(x: np.ndarray) -> np.ndarray:
    x = np.abs(x)
    return np.where(x < 1.0, 1.0 - x, 0.0)


_PIL_FILTERS = {"bicubic": (_pil_bicubic, 2.0), "bilinear": (_pil_bilinear, 1.0)}


@functools.lru_cache(maxsize=32)
def _pil_coeffs(n_in: int, n_out: int, method: str) -> Tensor:
    """(n_out, n_in) float64 matrix of PIL's integer fixed-point coefficients for one axis.

    Float64 holds them (and every sum of uint8 * coefficient, < 2**40) exactly, so a float64
    matmul is exact integer arithmetic. Built once per (n_in, n_out, method).
    """
    kernel, base_support = _PIL_FILTERS[method]
    scale = n_in / n_out
    filterscale = max(scale, 1.0)          # downsampling widens the filter (antialiasing)
    support = base_support * filterscale
    ksize = int(math.ceil(support)) * 2 + 1
    center = (np.arange(n_out) + 0.5) * scale
    # Pillow rounds the window bounds with a C cast (truncation) of x + 0.5, then clamps.
    xmin = np.maximum(np.trunc(center - support + 0.5), 0).astype(np.int64)
    count = np.minimum(np.trunc(center + support + 0.5), n_in).astype(np.int64) - xmin
    offs = np.arange(ksize)
    idx = xmin[:, None] + offs[None, :]
    valid = offs[None, :] < count[:, None]
    w = np.where(valid, kernel((idx - center[:, None] + 0.5) * (1.0 / filterscale)), 0.0)
    # Sequential sum (np.add.accumulate) as Pillow's loop; numpy's pairwise sum could differ in the
    # last bit and flip a rounded coefficient.
    ww = np.add.accumulate(w, axis=1)[:, -1:]
    w = np.divide(w, ww, out=w.copy(), where=ww != 0.0)
    fixed = w * float(1 << PRECISION_BITS)
    fixed = np.where(fixed < 0, np.trunc(fixed - 0.5), np.trunc(fixed + 0.5))  # round half away from 0
    dense = np.zeros((n_out, n_in), dtype=np.float64)
    rows = np.broadcast_to(np.arange(n_out)[:, None], idx.shape)
    dense[rows[valid], idx[valid]] = fixed[valid]
    return torch.from_numpy(dense)


def _clip8(acc: Tensor) -> Tensor:
    """Pillow's rounding: (acc + 2**21) >> 22, clipped to 0..255 (float64 holds it exactly)."""
    half = float(1 << (PRECISION_BITS - 1))
    return torch.floor((acc + half) * (1.0 / (1 << PRECISION_BITS))).clamp_(0.0, 255.0)


def _resize_pil8(x: Tensor, h: int, w: int, method: str) -> Tensor:
    """(B,C,H,W) float64 of integers 0..255 -> PIL's resize, same kind. Passes PIL skips are skipped."""
    if x.shape[-1] != w:
        cw = _pil_coeffs(x.shape[-1], w, method).to(x.device)
        x = _clip8(torch.matmul(x, cw.T))      # horizontal first; the uint8 intermediate
    if x.shape[-2] != h:
        ch = _pil_coeffs(x.shape[-2], h, method).to(x.device)
        x = _clip8(torch.matmul(ch, x))
    return x


def resize8(x: Tensor, size: int | tuple[int, int], method: str = "bicubic") -> Tensor:
    """Resize an 8-bit image exactly as PIL's ``Image.resize((w, h), BICUBIC | BILINEAR)`` does.

    ``x``: (C,H,W) or (B,C,H,W), either uint8 (returns uint8) or float in [0,1] taken as an 8-bit
    image (rounded to the 8-bit grid first -- a no-op for images read from 8-bit files; returns
    floats on the 8-bit grid, same dtype). "bicubic"/"bilinear" are bit-identical to PIL on every
    pixel; "area" (no PIL counterpart) is ``resize``'s exact area average, rounded to 8 bits.
    Not differentiable (integer arithmetic): for images, not for network outputs.
    """
    if method not in RESIZE_METHODS:
        raise ValueError(f"resize8: unknown method {method!r}; valid methods: {', '.join(RESIZE_METHODS)}")
    if isinstance(x, Tensor) and x.dtype == torch.uint8:
        if x.dim() not in (3, 4):
            raise ValueError(f"resize8: expected an image (C,H,W) or a batch (B,C,H,W), got shape {tuple(x.shape)}")
        levels, out_dtype = x.to(torch.float64), torch.uint8
    else:
        _check_image(x, "resize8")
        # round in float32/64 (half types cannot tell k/255 apart well enough), in place: this is most
        # of the time at 384x384; then widen for the exact integer matmuls
        xf = x if x.dtype in (torch.float32, torch.float64) else x.float()
        levels, out_dtype = xf.mul(255.0).round_().clamp_(0.0, 255.0).to(torch.float64), x.dtype
    h, w = _check_size(size)
    single = levels.dim() == 3
    batch = levels.unsqueeze(0) if single else levels
    if method == "area":
        out = torch.round(_resize_area(batch, h, w).clamp(0.0, 255.0)) if batch.shape[-2:] != (h, w) else batch
    else:
        out = _resize_pil8(batch, h, w, method)
    out = out.squeeze(0) if single else out
    return out.to(torch.uint8) if out_dtype == torch.uint8 else (out / 255.0).to(out_dtype)


def upsample_input(lr: Tensor, size: int | tuple[int, int], method: str = "bicubic") -> Tensor:
    """The SR network's input as the authors build it: the 8-bit LR image resized (PIL, exactly) to
    ``size`` (e.g. 16 -> 96) and kept 8-bit. ``lr``: float (C,H,W)/(B,C,H,W) on the 8-bit grid
    (``Degradation(quantize=True)``'s output; other floats are rounded to it). Returns floats on
    the 8-bit grid. See ``resize8``.
    """
    _check_image(lr, "upsample_input")
    return resize8(lr, size, method)


def resize(x: Tensor, size: int | tuple[int, int], method: str = "bicubic") -> Tensor:
    """Resize an image (C,H,W) or batch (B,C,H,W) of floats in [0,1] to ``size`` (int or (h,w)).

    Methods: "bicubic" (antialiased, PIL BICUBIC), "bilinear" (antialiased, PIL BILINEAR),
    "area" (exact box average over each output pixel's footprint; non-integer ratios allowed).
    Works for down- and upsampling; the result is clipped to [0,1]. The float path, for data that
    are not 8-bit images (network outputs, depth); for 8-bit images PIL-exactly, use ``resize8``.
    """
    if method not in RESIZE_METHODS:
        raise ValueError(f"resize: unknown method {method!r}; valid methods: {', '.join(RESIZE_METHODS)}")
    _check_image(x, "resize")
    h, w = _check_size(size)
    single = x.dim() == 3
    batch = x.unsqueeze(0) if single else x
    if batch.shape[-2:] == (h, w):
        out = batch.clone()
    elif method == "area":
        out = _resize_area(batch, h, w)
    else:
        out = _resize_pil_like(batch, h, w, method)
    out = out.clamp(0.0, 1.0)
    return out.squeeze(0) if single else out


def quantize16(x: Tensor) -> Tensor:
    """Clamp to [0,1] and snap to the 16-bit grid: what a depth sensor's 16-bit frames hold."""
    if not isinstance(x, Tensor) or not torch.is_floating_point(x):
        raise TypeError(f"quantize16: expected a float tensor, got {getattr(x, 'dtype', type(x).__name__)}")
    return torch.round(x.clamp(0.0, 1.0) * 65535.0) / 65535.0


def quantize8(x: Tensor) -> Tensor:
    """Clamp to [0,1] and snap to the 8-bit grid (round(x*255)/255): what a camera delivers."""
    if not isinstance(x, Tensor) or not torch.is_floating_point(x):
        raise TypeError(f"quantize8: expected a float tensor, got {getattr(x, 'dtype', type(x).__name__)}")
    return torch.round(x.clamp(0.0, 1.0) * 255.0) / 255.0


class Degradation:
    """HR RGB (3,H,W) or (B,3,H,W) in [0,1] -> ULR RGB (lr_size x lr_size), 8-bit quantized.

    Args:
        lr_size: side of the square low-resolution output (the paper: 16).
        method: resize method, one of ``RESIZE_METHODS``.
        quantize: 8-bit images in and out, as the authors' PIL chain (and a real sensor): for
            bicubic/bilinear the HR image is taken as 8-bit (rounded to the 8-bit grid, a no-op for
            images from 8-bit files) and resized with ``resize8``, so the output equals PIL's
            ``Image.resize`` on every pixel; for area, the float area average rounded to 8 bits.
            ``False``: the float ``resize``, no rounding anywhere.
    """

    def __init__(self, lr_size: int = 16, method: str = "bicubic", quantize: bool = True) -> None:
        if method not in RESIZE_METHODS:
            raise ValueError(f"Degradation: unknown method {method!r}; valid methods: {', '.join(RESIZE_METHODS)}")
        if int(lr_size) != lr_size or lr_size <= 0:
            raise ValueError(f"Degradation: lr_size must be a positive int, got {lr_size!r}")
        self.lr_size = int(lr_size)
        self.method = method
        self.quantize = bool(quantize)

    def __call__(self, hr: Tensor) -> Tensor:
        _check_image(hr, "Degradation")
        if hr.shape[-3] != 3:
            raise ValueError(
                f"Degradation: expected 3 RGB channels at dim -3, got shape {tuple(hr.shape)}"
            )
        if self.quantize and self.method in _PIL_FILTERS:
            return resize8(hr, self.lr_size, self.method)
        lr = resize(hr, self.lr_size, self.method)
        return quantize8(lr) if self.quantize else lr

    def depth(self, depth_hr: Tensor) -> Tensor:
        """HR depth (1,H,W) or (B,1,H,W) in [0,1] -> the ULR depth frame: same method, 16-bit quantized.

        Always the float ``resize``: depth frames are 16-bit, and PIL's 8-bit fixed point (which
        would throw away 8 of the 16 bits) does not apply to them.
        """
        _check_image(depth_hr, "Degradation.depth")
        if depth_hr.shape[-3] != 1:
            raise ValueError(f"Degradation.depth: expected 1 depth channel at dim -3, got shape {tuple(depth_hr.shape)}")
        lr = resize(depth_hr, self.lr_size, self.method)
        return quantize16(lr) if self.quantize else lr

    def __repr__(self) -> str:
        return f"Degradation(lr_size={self.lr_size}, method={self.method!r}, quantize={self.quantize})"
