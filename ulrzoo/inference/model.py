"""The one inference path: a model's own preprocessing, then the same forward ULRPipeline trains.

    ULR frame (16x16 uint8, or an HR image reduced by the model's own degradation)
      -> ``Preprocess``      the model's input contract (its degradation; the authors' PIL chain)
      -> ``ULRModel``        bicubic to the SR input size -> SR network -> segmenter (+ the ULR depth frame)
                             -> logits upsampled to the output size when the SR image is smaller (sr=rrdb_native)
      -> (SR image, logits)

``ULRPipeline`` (training) holds a ``ULRModel``; ``predict``, ``eval``, the bench, and the coming privacy,
navigation and export code run models through it, loaded with ``ulrzoo.inference.checkpoint.load_checkpoint``.

Privacy by construction: an HR image is read only to be reduced to the ULR frame (``Preprocess``); nothing
at higher resolution reaches the networks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from PIL import Image
from torch import Tensor, nn
from torch.nn import functional as F

from ulrzoo.data.degrade import Degradation, resize, upsample_input  # noqa: F401  (upsample_input re-exported)

# Depth frames on disk are 16-bit millimetres (SUN RGB-D, a ToF sensor); the networks see mm / 10 m in [0, 1]
# (the same convention as the prepared caches: ulrzoo.data.prepared.DEPTH_RANGE_MM).
DEPTH_RANGE_MM = 10000.0


class ULRModel(nn.Module):
    """The deployable network: the LR image (B,3,h,w) in [0,1] (+ its ULR depth frame) -> (SR image, logits).

    Args:
        sr: the SR network (its input: the LR image bicubic-upsampled to ``sr_in_size``), a fixed upsampler
            (PP), or nn.Identity (the HR segmenter stage, which segments the HR image itself).
        seg: the segmenter (logits at the SR output size), or None (SR pretraining).
        sr_in_size: the SR network's input size; None when there is no SR network.
        use_depth: the segmenter takes the depth frame (RGB-D backbones with data.depth=true).
        out_size: the output (label map) size, the run's ``scale.hr``. The segmenter's logits (at the SR
            image's size) are upsampled to it (bilinear) when they differ: a native-16x16 generator
            (``sr=rrdb_native``) outputs an SR image smaller than HR, which keeps its own size. None, or
            equal to the SR size (every paper-shaped model): no-op.
    """

    def __init__(self, sr: nn.Module, seg: nn.Module | None, sr_in_size: int | None = None,
                 use_depth: bool = False, out_size: int | None = None) -> None:
        super().__init__()
        self.sr, self.seg = sr, seg
        self.sr_in_size = sr_in_size
        self.use_depth = bool(use_depth) and seg is not None
        self.out_size = None if out_size is None else int(out_size)

    def super_resolve(self, x: Tensor) -> Tensor:
        # The ULR frame is 8-bit (what a camera delivers); its upsampling to the SR input is PIL's bicubic on
        # 8 bits, as in the authors' chain (ulrzoo.data.degrade.upsample_input).
        if self.sr_in_size is not None and tuple(x.shape[-2:]) != (self.sr_in_size, self.sr_in_size):
            x = upsample_input(x, self.sr_in_size)
        return self.sr(x)

    def segment(self, image: Tensor, depth: Tensor | None = None) -> Tensor:
        """Logits for an image at the output size (``out_size``; the image's own size when None)."""
        return self.upsample_logits(self.segment_at_input(image, depth))

    def upsample_logits(self, logits: Tensor) -> Tensor:
        """The segmenter's logits at the output size: bilinear (align_corners=False) when they differ."""
        if self.out_size is None or tuple(logits.shape[-2:]) == (self.out_size, self.out_size):
            return logits
        return F.interpolate(logits, size=(self.out_size, self.out_size), mode="bilinear", align_corners=False)

    def segment_at_input(self, image: Tensor, depth: Tensor | None = None) -> Tensor:
        """The segmenter's own logits, at the image's size; a depth frame is resized to it (RGB-D backbones).
        Training conditions the SAD on these (the SR image's size) before ``upsample_logits``."""
        if not self.use_depth or depth is None:
            if self.use_depth:
                raise ValueError("this model segments RGB-D input (trained with data.depth=true): pass the ULR "
                                 "depth frame too")
            return self.seg(image)
        if tuple(depth.shape[-2:]) != tuple(image.shape[-2:]):
            depth = resize(depth, tuple(image.shape[-2:]), "bicubic")
        return self.seg(image, depth=depth)

    def forward(self, x: Tensor, depth: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """x: the LR image (B,3,h,w) in [0,1] (the HR image for the HR stage), optionally its depth frame
        (B,1,h,w) -> (SR image, logits or None)."""
        sr_img = self.super_resolve(x)
        return sr_img, (self.segment(sr_img, depth) if self.seg is not None else None)


# ------------------------------------------------------------------------------------ preprocessing
def to_rgb_pil(image: Image.Image | np.ndarray) -> Image.Image:
    if isinstance(image, Image.Image):
        return image if image.mode == "RGB" else image.convert("RGB")
    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB array, got dtype {image.dtype} shape {image.shape}; "
                             "convert it (e.g. np.asarray(img.convert('RGB')))")
        return Image.fromarray(image, mode="RGB")
    raise TypeError(f"expected a PIL.Image or an (H, W, 3) uint8 numpy array, got {type(image).__name__}")


def _u8_to_tensor(array: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.uint8)).permute(2, 0, 1).float().div(255)


def prepare_pil(image: Image.Image | np.ndarray, lr_size: int = 16, sr_in: int = 96,
                hr: int = 384) -> tuple[np.ndarray, Tensor]:
    """The authors' PIL chain: (16x16x3 uint8 ULR image, (1, 3, sr_in, sr_in) float generator input in [0,1]).

    Open as RGB; if a side exceeds ``hr``, crop the hr x hr box at left = (W-hr)//2, top = (H-hr)//2 (PIL's
    crop, which pads with black where the box leaves a smaller side); PIL bicubic to 16x16, then PIL bicubic
    to 96x96; x/255. Settled here, since the authors' code does not define them: a native 16x16 image is used
    as it is, and any other size is bicubic-resized straight to 16x16.
    """
    img = to_rgb_pil(image)
    if img.width > hr or img.height > hr:
        left, top = (img.width - hr) // 2, (img.height - hr) // 2
        img = img.crop((left, top, left + hr, top + hr))
    lr = img if img.size == (lr_size, lr_size) else img.resize((lr_size, lr_size), Image.BICUBIC)
    del img  # the HR image goes no further than this line
    up = lr.resize((sr_in, sr_in), Image.BICUBIC)
    return np.array(lr, dtype=np.uint8), _u8_to_tensor(np.array(up, dtype=np.uint8)).unsqueeze(0)


def prepare_run(image: Image.Image | np.ndarray, lr_size: int, hr_size: int,
                degradation: Degradation) -> tuple[np.ndarray, Tensor]:
    """A run's own chain: (ULR image uint8 (h, w, 3), (1, 3, h, w) float network input in [0, 1]).

    A native ULR image (the run's LR size) is used as it is. Any other image becomes the run's HR view the way
    the data were prepared: the centre square crop, resized (PIL bicubic) to the HR size when it is not that
    size already; then the run's own degradation (method, LR size, 8-bit quantization).
    """
    img = to_rgb_pil(image)
    if img.size == (lr_size, lr_size):
        lr = _u8_to_tensor(np.array(img, dtype=np.uint8))
    else:
        side = min(img.size)
        left, top = (img.width - side) // 2, (img.height - side) // 2
        img = img.crop((left, top, left + side, top + side))
        if side != hr_size:
            img = img.resize((hr_size, hr_size), Image.BICUBIC)
        hr = _u8_to_tensor(np.array(img, dtype=np.uint8))
        del img  # the HR image goes no further than its degradation
        lr = degradation(hr)
    lr_u8 = (lr.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    return lr_u8, lr.unsqueeze(0)


def depth_from_mm(depth_mm: np.ndarray) -> Tensor:
    """(H, W) uint16 millimetres -> (1, H, W) float in [0, 1] (mm / 10 m, 16-bit grid)."""
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ValueError(f"a depth frame must be (H, W) millimetres, got shape {depth_mm.shape}")
    return (torch.from_numpy(depth_mm.astype(np.float32)) / DEPTH_RANGE_MM).clamp(0, 1)[None]


@dataclass
class Preprocess:
    """A model's input contract: any RGB image -> its ULR frame and the network input.

    chain: "pil" (the authors' released checkpoint: their PIL bicubic chain) or "ulrzoo" (``degradation``).
    """

    chain: str
    lr_size: int
    hr_size: int
    sr_in: int | None = None
    degradation: Degradation | None = None

    def __call__(self, image: Image.Image | np.ndarray) -> tuple[np.ndarray, Tensor]:
        if self.chain == "pil":
            return prepare_pil(image, self.lr_size, int(self.sr_in), self.hr_size)
        return prepare_run(image, self.lr_size, self.hr_size, self.degradation)

    def depth(self, depth_mm: np.ndarray) -> Tensor:
        """A depth frame in mm -> the ULR depth frame (1, 1, h, w): native ULR as it is, else the centre square
        resized to the HR size (nearest, as prepared caches are) and reduced by the model's degradation."""
        if self.degradation is None:
            raise ValueError("this model takes no depth (the authors' checkpoint is RGB only)")
        depth = depth_from_mm(depth_mm)
        h, w = depth.shape[-2:]
        if (h, w) != (self.lr_size, self.lr_size):
            side = min(h, w)
            top, left = (h - side) // 2, (w - side) // 2
            depth = depth[:, top:top + side, left:left + side]
            if side != self.hr_size:
                depth = torch.nn.functional.interpolate(depth[None], size=(self.hr_size,) * 2, mode="nearest")[0]
            depth = self.degradation.depth(depth)
        return depth.unsqueeze(0)

    def describe(self) -> dict[str, Any]:
        if self.chain == "pil":
            return {"chain": "pil", "lr_size": self.lr_size, "sr_in": self.sr_in, "hr": self.hr_size}
        return {"chain": "ulrzoo", "lr_size": self.lr_size, "hr": self.hr_size, "degradation": repr(self.degradation)}


@dataclass
class Inference:
    """A loaded model on a device with its preprocessing: one image (and depth frame) -> its maps."""

    model: ULRModel
    preprocess: Preprocess
    device: torch.device

    def __call__(self, image: Image.Image | np.ndarray, depth_mm: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """-> dict(pred uint8 (H, W), sr float32 (3, H', W') (the SR image at its own size: H' = H but for
        sr=rrdb_native), logits float32 (C, H, W), lr uint8 (h, w, 3),
        gen_input float32 (3, h', w'): what the SR network saw, after the upsampling to its input size).
        pred and logits are None for an SR-only model."""
        lr, net_input = self.preprocess(image)
        depth = None
        if self.model.use_depth:
            if depth_mm is None:
                raise ValueError("this model segments RGB-D input (trained with data.depth=true): give a depth "
                                 "frame for every image (predict: depth=FILE|DIR, 16-bit PNG in millimetres)")
            depth = self.preprocess.depth(depth_mm).to(self.device)
        with torch.inference_mode():
            x = net_input.to(self.device)
            seen = x if self.model.sr_in_size is None or tuple(x.shape[-2:]) == (self.model.sr_in_size,) * 2 \
                else upsample_input(x, self.model.sr_in_size)
            sr, logits = self.model(seen, depth)
        segmented = logits is not None   # an SR-only model (sr_pretrain, the privacy attacker) has no labels
        return {"pred": logits.argmax(dim=1)[0].to(torch.uint8).cpu().numpy() if segmented else None,
                "sr": sr[0].float().cpu().numpy(), "logits": logits[0].float().cpu().numpy() if segmented else None,
                "lr": lr, "gen_input": seen[0].float().cpu().numpy()}

    predict = __call__


def resolve_device(device: str | torch.device) -> torch.device:
    """"auto" -> cuda when available, else cpu; a clear error for cuda without a GPU."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device=cuda requested but no CUDA device is available; use device=cpu")
    return device
