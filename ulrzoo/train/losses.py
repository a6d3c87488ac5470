"""The losses of the paper and of ESRGAN, as pure functions of tensors.

The paper (Privacy-Preserving Semantic Segmentation from Ultra-Low-Resolution RGB Inputs, Sec. 3):
L_tot = (1 - a) (l1 L_2 + l2 L_fea + l3 L_adv) + a L_ce, with
L_fea = L1 + (1 - cos) between L2-normalised AFE features, L_D = BCE(D(real), 1) + BCE(D(fake), 0)
and L_adv = BCE(D(fake), 1). ESRGAN pretraining uses pixel L1, VGG perceptual L1 and vanilla GAN.

Nothing here holds state or weights: networks produce the features/logits, these functions score them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

BOUNDARY_TOLERANCE = 0.0075   # BoundaryF's tolerance_frac (the paper's / MATLAB's default)

__all__ = [
    "NonFiniteLossError",
    "pixel_l1",
    "pixel_l2",
    "feature_loss",
    "perceptual_l1",
    "bce_logits",
    "discriminator_loss",
    "generator_adv_loss",
    "distillation_kl",
    "cross_entropy",
    "combine",
    "check_finite",
]


class NonFiniteLossError(FloatingPointError):
    """A loss term became NaN or Inf; carries the training step, the term's name and its value."""

    def __init__(self, message: str, step: int, term: str, value: float) -> None:
        super().__init__(message)
        self.step = step
        self.term = term
        self.value = value


def _check_same_shape(a: Tensor, b: Tensor, fn: str, names: tuple[str, str]) -> None:
    if not isinstance(a, Tensor) or not isinstance(b, Tensor):
        raise TypeError(f"{fn}: {names[0]} and {names[1]} must be torch.Tensor, got "
                        f"{type(a).__name__} and {type(b).__name__}")
    if a.shape != b.shape:
        raise ValueError(f"{fn}: {names[0]} has shape {tuple(a.shape)} but {names[1]} has shape "
                         f"{tuple(b.shape)}; they must match (resize one to the other first)")
    if not (a.is_floating_point() and b.is_floating_point()):
        raise TypeError(f"{fn}: expected floating tensors, got {a.dtype} and {b.dtype} "
                        f"(convert with .float())")


def pixel_l1(sr: Tensor, hr: Tensor) -> Tensor:
    """ESRGAN pixel loss: mean absolute error over every element (batch, channels, pixels)."""
    _check_same_shape(sr, hr, "pixel_l1", ("sr", "hr"))
    return (sr - hr).abs().mean()


def region_l1(sr: Tensor, hr: Tensor, weight: Tensor) -> Tensor:
    """L1 weighted by ``weight`` (B, 1, H, W) >= 0, normalised by its total: zero weight is no loss at all
    (the privacy attacker's term on the ground-truth boxes of text and faces). No weight anywhere: 0."""
    _check_same_shape(sr, hr, "region_l1", ("sr", "hr"))
    w = weight.to(sr.dtype).expand_as(sr)
    return (w * (sr - hr).abs()).sum() / w.sum().clamp_min(1e-8)


def image_gradients(x: Tensor) -> tuple[Tensor, Tensor]:
    """Forward differences along x and y, zero-padded at the far edge (same shape as ``x``)."""
    dx = F.pad(x[..., :, 1:] - x[..., :, :-1], (0, 1, 0, 0))
    dy = F.pad(x[..., 1:, :] - x[..., :-1, :], (0, 0, 0, 1))
    return dx, dy


def region_edge(sr: Tensor, hr: Tensor, weight: Tensor) -> Tensor:
    """L1 between the images' gradients (strokes and contours: what text and face identity are made of),
    weighted as :func:`region_l1`."""
    _check_same_shape(sr, hr, "region_edge", ("sr", "hr"))
    (sx, sy), (hx, hy) = image_gradients(sr), image_gradients(hr)
    w = weight.to(sr.dtype).expand_as(sr)
    return (w * ((sx - hx).abs() + (sy - hy).abs())).sum() / w.sum().clamp_min(1e-8)


def pixel_l2(sr: Tensor, hr: Tensor) -> Tensor:
    """The paper's L_2 (Eq. L2): mean squared error, averaged over H, W, C and the batch."""
    _check_same_shape(sr, hr, "pixel_l2", ("sr", "hr"))
    return (sr - hr).pow(2).mean()


def feature_loss(f_real: Tensor, f_fake: Tensor, dim: int = 1) -> Tensor:
    """The paper's L_fea = L1 + L_cos between L2-normalised features.

    Each feature vector (the values along ``dim``, the channel axis: ``dim=1`` for NCHW,
    ``dim=-1`` for token features (B, N, C)) is divided by its L2 norm (eps 1e-12), giving
    F_hat_real and F_hat_fake. Then, exactly:

    - L1    = mean over batch and positions of ||F_hat_real - F_hat_fake||_1, the L1 NORM of the
      difference along ``dim`` (summed over channels), as the paper writes it;
    - L_cos = mean over batch and positions of (1 - <F_hat_real, F_hat_fake>), the inner product
      taken along ``dim`` (the cosine similarity of the original vectors).

    Both terms are O(1) whatever the channel count (the L1 norm of the difference of two unit vectors is at
    most 2 sqrt(C), and at most 2 when they are sparse); a mean over channels would shrink L1 by 1/C (1/1536 for
    RADIOv2.5-g) against the cosine term. Scaling either input by a
    positive factor per position leaves the loss unchanged. Gradients flow into both inputs;
    detach ``f_real`` at the call site if the real branch is a frozen target.
    """
    _check_same_shape(f_real, f_fake, "feature_loss", ("f_real", "f_fake"))
    if f_real.dim() < 2:
        raise ValueError(f"feature_loss: features need a batch and a channel axis, got shape "
                         f"{tuple(f_real.shape)} (use (B, C, H, W) with dim=1 or (B, N, C) with dim=-1)")
    if not -f_real.dim() <= dim < f_real.dim():
        raise ValueError(f"feature_loss: dim={dim} is out of range for features of shape {tuple(f_real.shape)}")
    real_hat = F.normalize(f_real, p=2.0, dim=dim, eps=1e-12)
    fake_hat = F.normalize(f_fake, p=2.0, dim=dim, eps=1e-12)
    l1 = (real_hat - fake_hat).abs().sum(dim=dim).mean()
    cos = (real_hat * fake_hat).sum(dim=dim)
    return l1 + (1.0 - cos).mean()


def perceptual_l1(f_real: Tensor, f_fake: Tensor) -> Tensor:
    """ESRGAN perceptual loss: mean absolute difference of raw (un-normalised) VGG features."""
    _check_same_shape(f_real, f_fake, "perceptual_l1", ("f_real", "f_fake"))
    return (f_real - f_fake).abs().mean()


def bce_logits(logits: Tensor, target_is_real: bool) -> Tensor:
    """Mean binary cross-entropy of logits against all ones (real) or all zeros (fake)."""
    if not isinstance(logits, Tensor) or not logits.is_floating_point():
        raise TypeError(f"bce_logits: logits must be a floating torch.Tensor, got "
                        f"{getattr(logits, 'dtype', type(logits).__name__)}")
    if logits.numel() == 0:
        raise ValueError("bce_logits: logits are empty (shape "
                         f"{tuple(logits.shape)}); the discriminator produced no output")
    target = torch.ones_like(logits) if target_is_real else torch.zeros_like(logits)
    return F.binary_cross_entropy_with_logits(logits, target)


def discriminator_loss(real_logits: Tensor, fake_logits: Tensor) -> Tensor:
    """The paper's L_D = BCE(D(z_real), 1) + BCE(D(z_fake), 0) (a sum of two means, as written)."""
    return bce_logits(real_logits, True) + bce_logits(fake_logits, False)


def generator_adv_loss(fake_logits: Tensor) -> Tensor:
    """The paper's L_adv = BCE(D(z_fake), 1) (non-saturating generator loss)."""
    return bce_logits(fake_logits, True)


def cross_entropy(logits: Tensor, target: Tensor, ignore_index: int = 255) -> Tensor:
    """Pixel-wise cross-entropy (paper Eq. L_ce), mean over the pixels whose target != ignore_index.

    logits: (B, C, H, W) float; target: (B, H, W) integer class ids in [0, C) or ignore_index.
    If every pixel is ignored the result is 0 (still attached to the graph) rather than NaN,
    so a batch of fully unlabelled crops does not poison training.
    """
    if not isinstance(logits, Tensor) or not logits.is_floating_point() or logits.dim() != 4:
        raise ValueError(f"cross_entropy: logits must be a float (B, C, H, W) tensor, got "
                         f"{getattr(logits, 'dtype', type(logits).__name__)} "
                         f"shape {tuple(getattr(logits, 'shape', ()))}")
    if not isinstance(target, Tensor) or target.is_floating_point() or target.is_complex() \
            or target.dtype == torch.bool:
        raise TypeError(f"cross_entropy: target must be an integer tensor of class ids, got "
                        f"{getattr(target, 'dtype', type(target).__name__)} (use .long())")
    b, c, h, w = logits.shape
    if tuple(target.shape) != (b, h, w):
        raise ValueError(f"cross_entropy: target shape {tuple(target.shape)} does not match logits "
                         f"{tuple(logits.shape)}; expected ({b}, {h}, {w}) (resize logits to the label size)")
    target = target.long()
    bad = (target != ignore_index) & ((target < 0) | (target >= c))
    if bool(bad.any()):
        values = torch.unique(target[bad]).tolist()[:10]
        raise ValueError(f"cross_entropy: target holds labels {values} outside [0, {c}) that are not "
                         f"ignore_index={ignore_index}; remap them or set them to {ignore_index}")
    if not bool((target != ignore_index).any()):
        return logits.sum() * 0.0
    return F.cross_entropy(logits, target, ignore_index=ignore_index, reduction="mean")


def boundary_band(target: Tensor, ignore_index: int = 255, radius: int = 1) -> Tensor:
    """(B, H, W) bool: labelled pixels within ``radius`` (Chebyshev) of a pixel of another labelled class."""
    valid = target != ignore_index
    labels = target.to(torch.float32).unsqueeze(1)
    big = float(torch.iinfo(torch.int32).max)
    window = dict(kernel_size=2 * radius + 1, stride=1, padding=radius)
    highest = F.max_pool2d(torch.where(valid.unsqueeze(1), labels, -big), **window)   # ignored pixels never count
    lowest = -F.max_pool2d(torch.where(valid.unsqueeze(1), -labels, -big), **window)
    return (highest != lowest).squeeze(1) & valid


def boundary_cross_entropy(logits: Tensor, target: Tensor, ignore_index: int = 255,
                           tolerance: float = BOUNDARY_TOLERANCE) -> Tensor:
    """Cross-entropy averaged over the band around the ground-truth boundaries (not in the paper).

    The band is as wide as the boundary F-measure's match tolerance (``tolerance`` x the image diagonal,
    rounded up: 5 px at 384, 1 px at 64; ulrzoo.metrics.boundary), so the term pays for the pixels BF scores. Added to CE it
    up-weights the pixels near boundaries, as U-Net's border weight map does (Ronneberger et al., 2015), with
    a band instead of an exponential decay. A batch without a boundary gives 0 (attached to the graph).
    """
    height, width = target.shape[-2:]
    radius = max(1, math.ceil(tolerance * math.hypot(height, width)))
    band = boundary_band(target, ignore_index, radius)
    per_pixel = F.cross_entropy(logits, target.long(), ignore_index=ignore_index, reduction="none")
    return (per_pixel * band).sum() / band.sum().clamp_min(1)


def distillation_kl(student_logits: Tensor, teacher_logits: Tensor, temperature: float = 1.0) -> Tensor:
    """Knowledge distillation (Hinton et al., 2015; not in the paper), per pixel: KL(teacher || student) between
    the two class distributions softened by ``temperature``, summed over classes, averaged over every pixel
    (the teacher has a distribution where the label is void too), times temperature^2 so that the gradient's
    scale does not shrink as the temperature grows. Logits (B, C, H, W) of the same shape."""
    if student_logits.shape != teacher_logits.shape:
        raise ValueError(f"distillation_kl: student logits {tuple(student_logits.shape)} and teacher logits "
                         f"{tuple(teacher_logits.shape)} differ; both must be at HR")
    t = float(temperature)
    log_student = F.log_softmax(student_logits / t, dim=1)
    log_teacher = F.log_softmax(teacher_logits.detach() / t, dim=1)
    kl = F.kl_div(log_student, log_teacher, reduction="none", log_target=True).sum(1)
    return kl.mean() * t * t


def combine(terms: Mapping[str, Tensor], weights: Mapping[str, float], alpha: float,
            seg_weights: Mapping[str, float] | None = None) -> Tensor:
    """The paper's total loss: (1 - alpha) * sum_k weights[k] * terms[k] + alpha * terms["ce"], plus
    alpha * sum_k seg_weights[k] * terms[k] for segmentation-side terms beside CE (``boundary``).

    The sum runs over the keys of ``weights`` (the SR-side terms: "l2", "fea", "adv", "l1",
    "percep", ...); a weight of 0 skips its term, even if that term is NaN or missing. Terms without
    a weight (e.g. a logged discriminator loss) are not added. ``"ce"`` is weighted by ``alpha``,
    never by ``weights``.

    Raises KeyError naming the term when a nonzero weight (or a nonzero alpha) has no term;
    ValueError for alpha outside [0, 1], a "ce" entry in weights, a non-scalar term or nothing to sum.
    """
    if not 0.0 <= float(alpha) <= 1.0:
        raise ValueError(f"combine: alpha must lie in [0, 1], got {alpha}")
    if "ce" in weights:
        raise ValueError("combine: 'ce' must not appear in weights; its weight is alpha "
                         f"(got weights={dict(weights)})")
    for name, value in terms.items():
        if not isinstance(value, Tensor) or value.dim() != 0:
            raise ValueError(f"combine: term {name!r} must be a scalar tensor, got "
                             f"{type(value).__name__} shape {tuple(getattr(value, 'shape', ()))}")
    sr_total: Tensor | None = None
    for name, weight in weights.items():
        if float(weight) == 0.0:
            continue
        if name not in terms:
            raise KeyError(f"combine: weight {name}={weight} is nonzero but no term {name!r} was "
                           f"computed (terms: {sorted(terms)})")
        part = float(weight) * terms[name]
        sr_total = part if sr_total is None else sr_total + part
    total: Tensor | None = None
    if sr_total is not None and float(alpha) != 1.0:
        total = (1.0 - float(alpha)) * sr_total
    if float(alpha) != 0.0:
        if "ce" not in terms:
            raise KeyError(f"combine: alpha={alpha} is nonzero but no term 'ce' was computed "
                           f"(terms: {sorted(terms)}); set alpha=0 for SR-only training")
        seg_total = terms["ce"]
        for name, weight in (seg_weights or {}).items():
            if float(weight) != 0.0:
                if name not in terms:
                    raise KeyError(f"combine: weight {name}={weight} is nonzero but no term {name!r} was computed")
                seg_total = seg_total + float(weight) * terms[name]
        ce_part = float(alpha) * seg_total
        total = ce_part if total is None else total + ce_part
    if total is None:
        if terms:  # every weight is zero: a zero loss that keeps the graph's device and dtype
            return next(iter(terms.values())) * 0.0
        raise ValueError("combine: nothing to sum (no terms given and every weight is zero)")
    return total


def _as_float(value: Tensor | float) -> float:
    """A loggable float for a term: its value if scalar, else its first non-finite entry, else its mean."""
    if not isinstance(value, Tensor):
        return float(value)
    flat = value.detach().reshape(-1).float()
    if flat.numel() == 1:
        return float(flat[0].item())
    non_finite = flat[~torch.isfinite(flat)]
    return float(non_finite[0].item()) if non_finite.numel() else float(flat.mean().item())


def check_finite(terms: Mapping[str, Tensor | float], step: int) -> None:
    """Raise NonFiniteLossError if any term holds NaN or Inf; the message names the step, the term
    and its value, and lists the other terms' values to show where the blow-up began."""
    bad: list[tuple[str, float]] = []
    for name, value in terms.items():
        if isinstance(value, Tensor):
            finite = bool(torch.isfinite(value.detach()).all())
        else:
            finite = math.isfinite(float(value))
        if not finite:
            bad.append((name, _as_float(value)))
    if not bad:
        return
    name, value = bad[0]
    others = ", ".join(f"{k}={_as_float(v):.6g}" for k, v in terms.items())
    extra = f" (also non-finite: {', '.join(k for k, _ in bad[1:])})" if len(bad) > 1 else ""
    raise NonFiniteLossError(
        f"non-finite loss at step {step}: term {name!r} = {value}{extra}; all terms: {others}. "
        "Lower the learning rate, check the inputs for NaN, or enable gradient clipping.",
        step=step, term=name, value=value,
    )
