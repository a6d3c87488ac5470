"""``FrameModel``: the deployable graph, from the camera's uint8 ULR frame to the label map.

    frame (B, h, w, 3) uint8, HWC as a camera delivers it
      -> PIL-exact bicubic to the SR input size on 8 bits (the authors' chain and ulrzoo's ``upsample_input``:
         PIL's fixed-point coefficients as constant matrices, Pillow's rounding after each pass)
      -> ULRModel (SR network -> segmenter)
      -> labels (B, H, W) uint8 [, logits (B, C, H, W) float32] [, SR image (B, 3, H, W) float32]

The upsampling is matrix products, not an ONNX ``Resize``: ``Resize`` with ``cubic_coeff_a=-0.5`` is PIL's
kernel but neither its fixed-point coefficients nor its 8-bit rounding between the two passes, so it drifts
from the chain the networks were trained on. The matrices reproduce ``ulrzoo.data.degrade.upsample_input``
exactly (float64 holds PIL's integer arithmetic exactly), in every backend.

The exported file holds the model's ``export_form()``: PP's upsampler (torch's antialiased bicubic, which has no
ONNX operator) as fixed matrices too. They are torch's own kernel applied to unit vectors (a resize is linear), so
they equal ``F.interpolate`` to float64 rounding; the parity check compares the file with the eager model, which
keeps torch's kernel.
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.degrade import _clip8, _pil_coeffs
from ulrzoo.inference.checkpoint import LoadedModel
from ulrzoo.inference.model import ULRModel
from ulrzoo.models.sr import BicubicUpsampler

OUTPUTS = ("labels", "logits", "sr")


class FrameModel(nn.Module):
    """uint8 frames (B, lr, lr, 3) -> the chosen outputs of ``OUTPUTS``, in that order (labels always first)."""

    def __init__(self, model: ULRModel, lr_size: int, outputs: tuple[str, ...] = ("labels",)) -> None:
        super().__init__()
        unknown = [o for o in outputs if o not in OUTPUTS]
        if unknown or "labels" not in outputs:
            raise ConfigError(f"outputs={','.join(outputs)}: choose from {', '.join(OUTPUTS)}; labels is always one")
        if model.seg is None:
            raise ConfigError("this model file holds an SR network only (sr_pretrain): there are no labels to export")
        if model.use_depth:
            raise ConfigError("this model segments RGB-D input (data.depth=true): export takes the RGB frame only, "
                              "RGB-D models are not exportable yet")
        self.model = model.eval()
        self.lr_size = int(lr_size)
        self.outputs = tuple(o for o in OUTPUTS if o in outputs)
        size = model.sr_in_size
        self.upsample = size is not None and size != self.lr_size
        if self.upsample:   # PIL's coefficients for lr -> sr_in, horizontal pass then vertical, as Pillow runs them
            self.register_buffer("coeff_w", _pil_coeffs(self.lr_size, size, "bicubic").T.contiguous(), persistent=False)
            self.register_buffer("coeff_h", _pil_coeffs(self.lr_size, size, "bicubic").contiguous(), persistent=False)

    @property
    def input_shape(self) -> tuple[int, int, int]:
        return (self.lr_size, self.lr_size, 3)

    def network_input(self, frame: Tensor) -> Tensor:
        """uint8 (B, h, w, 3) -> the SR network's input (B, 3, s, s) float32 on the 8-bit grid."""
        levels = frame.permute(0, 3, 1, 2).to(torch.float64)
        if self.upsample:
            levels = _clip8(torch.matmul(levels, self.coeff_w))
            levels = _clip8(torch.matmul(self.coeff_h, levels))
        return (levels / 255.0).to(torch.float32)

    def forward(self, frame: Tensor) -> tuple[Tensor, ...]:
        sr, logits = self.model(self.network_input(frame))
        named = {"labels": logits.argmax(dim=1).to(torch.uint8), "logits": logits, "sr": sr}
        return tuple(named[o] for o in self.outputs)

    def export_form(self) -> FrameModel:
        """This graph with PP's antialiased upsampler as fixed matrices (what the export writers trace); the
        same weights, shared, and ``self`` unchanged. ``self`` when there is nothing to replace."""
        sr = _export_sr(self.model.sr, self.model.sr_in_size or self.lr_size)
        if sr is self.model.sr:
            return self
        # Shallow copies with their own module dicts: setting `.sr` on a plain copy would write into the
        # module dict it shares with the original.
        ulr = copy.copy(self.model)
        ulr.__dict__["_modules"] = {**self.model._modules, "sr": sr}
        frame = copy.copy(self)
        frame.__dict__["_modules"] = {**self._modules, "model": ulr}
        return frame


def resize_matrix(n_in: int, n_out: int, antialias: bool = True) -> Tensor:
    """(n_out, n_in) float64: torch's bicubic resize (align_corners=False) of one axis as a matrix, made by
    resizing the unit vectors with ``F.interpolate`` itself."""
    eye = torch.eye(n_in, dtype=torch.float64).reshape(n_in, 1, 1, n_in)
    out = F.interpolate(eye, size=(1, int(n_out)), mode="bicubic", align_corners=False, antialias=antialias)
    return out.reshape(n_in, n_out).T.contiguous()


class FixedResize(nn.Module):
    """A square bicubic resize n_in -> n_out as two float64 matrix products (ONNX: MatMul on constants; int8
    quantization leaves float64 nodes alone, as it does the frame's upsampling)."""

    def __init__(self, n_in: int, n_out: int, antialias: bool = True, clamp: bool = False) -> None:
        super().__init__()
        matrix = resize_matrix(n_in, n_out, antialias)
        self.register_buffer("rows", matrix, persistent=False)
        self.register_buffer("cols", matrix.T.contiguous(), persistent=False)
        self.clamp = clamp

    def forward(self, x: Tensor) -> Tensor:
        y = torch.matmul(torch.matmul(self.rows, x.to(torch.float64)), self.cols)
        return (y.clamp(0.0, 1.0) if self.clamp else y).to(x.dtype)


def _export_sr(sr: nn.Module, in_size: int) -> nn.Module:
    if isinstance(sr, BicubicUpsampler):        # PP: torch's antialiased bicubic, clamped
        return FixedResize(in_size, sr.out_size, antialias=True, clamp=True)
    return sr


def frame_model(loaded: LoadedModel, outputs: tuple[str, ...] = ("labels",)) -> FrameModel:
    """The deployable graph of a loaded model file (a run, a weights.pt, the converted authors' checkpoint)."""
    if loaded.input == "hr":
        raise ConfigError(f"{loaded.path} segments HR images (the hr_seg stage, PP-384): it takes no ULR frame, so "
                          "there is no frame model to export; export a pipeline that starts from the ULR frame")
    return FrameModel(loaded.model, loaded.preprocess.lr_size, outputs)
