"""Run an ulrzoo model on images, folders or videos: ULR (16x16) RGB in, semantic map out.

    python -m ulrzoo.predict ckpt=PATH input=IMG|DIR|VIDEO out=DIR [save_sr=true] [save_logits=true]
                             [save_lr=true] [device=auto|cpu|cuda]

`ckpt` is a finished run's folder or its `weights.pt` (any pipeline x backbone ulrzoo trained), or the
authors' checkpoint converted by `python -m ulrzoo.convert ulr2ss`. Per image (or video frame
`<stem>_f000123`) it writes `<name>_pred.png` (uint8 class ids at the output size), `<name>_vis.png`
(colourised prediction with a legend of the classes present), and on request `<name>_sr.npy` /
`<name>_logits.npy` (raw float32 SR image and logits) and `<name>_lr.png` (the ULR input the networks
saw). It prints one timing line per image (`<name>: 123.4 ms`).

Input handling. A native ULR image (16x16, as a ULR camera delivers it) is used as it is. Any other image
is reduced the way the model was trained: for a run's model, its centre square crop (resized to the run's
HR size when it is another size) goes through the run's own degradation, stored in weights.pt; for the
authors' checkpoint, their PIL chain below.

Privacy by construction: the high-resolution input is read only to be reduced to the 16x16 ULR image
and is never written or logged. The only images written are that ULR image (optional), the optional SR
reconstruction (which the networks compute from the 16x16 image alone) and the label maps.

Preprocessing of a checkpoint with ``degradation.chain == "pil"`` (the authors' released checkpoint)
follows the authors' inference code exactly: open as RGB; if a side exceeds 384, crop the 384x384
box at left = (W-384)//2, top = (H-384)//2 (PIL's crop, which pads with black where the box leaves a
smaller side); PIL bicubic resize to 16x16, then PIL bicubic resize to 96x96; x/255 to [0,1]; generator;
DeepLab on the raw (unclamped) SR output; argmax. Two cases the authors' code does not define, settled
here: a native 16x16 image is used as it is (only the bicubic resize to 96), and any other size (neither
384x384 after the crop nor 16x16) is bicubic-resized straight to 16x16.
"""

from __future__ import annotations

import io
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image, ImageDraw
from torch import nn

from ulrzoo.checkpoint import CheckpointFormatError, LoadedModel, load_checkpoint
from ulrzoo.data.classes import CLASS_NAMES, PALETTE, colorize
from ulrzoo.data.degrade import resize
from ulrzoo.io import atomic_write_bytes
from ulrzoo.viz import save_image_atomic

__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "Predictor",
    "load_predictor",
    "prepare_pil",
    "prepare_run",
    "render_vis",
    "iter_inputs",
    "write_outputs",
    "parse_args",
    "UsageError",
    "main",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov")

USAGE = """usage: python -m ulrzoo.predict ckpt=PATH input=IMG|DIR|VIDEO out=DIR [save_sr=true] [save_logits=true]
                               [save_lr=true] [device=auto|cpu|cuda]
  ckpt    an ulrzoo inference checkpoint (python -m ulrzoo.convert ulr2ss SRC OUT makes one)
  input   an image (.png/.jpg/.jpeg), a folder of them, or a video (.mp4/.avi/.mov)
  out     output folder (<name>_pred.png, <name>_vis.png, optional <name>_sr.npy/_logits.npy/_lr.png)"""

_BOOL = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
_REQUIRED = ("ckpt", "input", "out")
_DEFAULTS: dict[str, Any] = {"save_sr": False, "save_logits": False, "save_lr": False, "device": "auto"}


class UsageError(ValueError):
    """Bad command-line arguments (exit status 2)."""


def _to_rgb_pil(image: Image.Image | np.ndarray) -> Image.Image:
    if isinstance(image, Image.Image):
        return image if image.mode == "RGB" else image.convert("RGB")
    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"predict: expected an (H, W, 3) uint8 RGB array, got dtype {image.dtype} "
                             f"shape {image.shape}; convert it (e.g. np.asarray(img.convert('RGB')))")
        return Image.fromarray(image, mode="RGB")
    raise TypeError(f"predict: expected a PIL.Image or an (H, W, 3) uint8 numpy array, got {type(image).__name__}")


def prepare_pil(image: Image.Image | np.ndarray, lr_size: int = 16, sr_in: int = 96,
                hr: int = 384) -> tuple[np.ndarray, torch.Tensor]:
    """The authors' PIL chain: (16x16x3 uint8 ULR image, (1, 3, sr_in, sr_in) float generator input in [0,1]).

    See the module docstring for the crop rule and the two sizes the authors' code leaves open.
    """
    img = _to_rgb_pil(image)
    if img.width > hr or img.height > hr:
        left, top = (img.width - hr) // 2, (img.height - hr) // 2
        img = img.crop((left, top, left + hr, top + hr))
    lr = img if img.size == (lr_size, lr_size) else img.resize((lr_size, lr_size), Image.BICUBIC)
    del img  # the HR image goes no further than this line
    up = lr.resize((sr_in, sr_in), Image.BICUBIC)
    gen_input = torch.from_numpy(np.array(up, dtype=np.uint8)).permute(2, 0, 1).float().div(255).unsqueeze(0)
    return np.array(lr, dtype=np.uint8), gen_input


def prepare_run(image: Image.Image | np.ndarray, model: LoadedModel) -> tuple[np.ndarray, torch.Tensor]:
    """A run's own chain: (ULR image uint8 (h, w, 3), (1, 3, h, w) float network input in [0, 1]).

    A native ULR image (the run's LR size) is used as it is. Any other image becomes the run's HR view
    the way the data were prepared: the centre square crop, resized (PIL bicubic) to the HR size when it
    is not that size already; then the run's own degradation (method, LR size, 8-bit quantization).
    """
    img = _to_rgb_pil(image)
    if img.size == (model.lr_size, model.lr_size):
        lr = torch.from_numpy(np.array(img, dtype=np.uint8)).permute(2, 0, 1).float().div(255)
    else:
        side = min(img.size)
        left, top = (img.width - side) // 2, (img.height - side) // 2
        img = img.crop((left, top, left + side, top + side))
        if side != model.hr_size:
            img = img.resize((model.hr_size, model.hr_size), Image.BICUBIC)
        hr = torch.from_numpy(np.array(img, dtype=np.uint8)).permute(2, 0, 1).float().div(255)
        del img  # the HR image goes no further than its degradation
        lr = model.degradation(hr)
    lr_u8 = (lr.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    return lr_u8, lr.unsqueeze(0)


@dataclass
class Predictor:
    """A loaded model with its preprocessing; `predict` maps one RGB image to its maps."""

    model: LoadedModel
    device: torch.device

    @property
    def degradation(self) -> Mapping[str, Any]:
        return self.model.pil if self.model.chain == "pil" else {"lr_size": self.model.lr_size,
                                                                  "degradation": repr(self.model.degradation)}

    def predict(self, image: Image.Image | np.ndarray) -> dict[str, np.ndarray]:
        """One image -> dict(pred uint8 (H, W), sr float32 (3, H, W), logits float32 (C, H, W),
        lr uint8 (h, w, 3), gen_input float32 (3, h', w') (what the SR network saw)); H = W = the output size."""
        m = self.model
        if m.chain == "pil":
            d = m.pil
            lr, net_input = prepare_pil(image, int(d["lr_size"]), int(d["sr_in"]), int(d["hr"]))
        else:
            lr, net_input = prepare_run(image, m)
            if m.sr_in is not None and tuple(net_input.shape[-2:]) != (m.sr_in, m.sr_in):
                net_input = resize(net_input, m.sr_in, "bicubic")  # as ULRPipeline.super_resolve does
        with torch.inference_mode():
            sr = m.sr(net_input.to(self.device))
            logits = m.seg(sr)
            pred = logits.argmax(dim=1)
        return {
            "pred": pred[0].to(torch.uint8).cpu().numpy(),
            "sr": sr[0].float().cpu().numpy(),
            "logits": logits[0].float().cpu().numpy(),
            "lr": lr,
            "gen_input": net_input[0].numpy(),
        }


def _resolve_device(device: str | torch.device) -> torch.device:
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("predict: device=cuda requested but no CUDA device is available; use device=cpu")
    return device


def load_predictor(ckpt: str | Path, device: str | torch.device = "cpu") -> Predictor:
    """Load a model file (a run's weights.pt or folder, or a converted inference checkpoint) into a Predictor."""
    try:
        model = load_checkpoint(ckpt)
    except CheckpointFormatError as err:
        raise ValueError(f"predict: {err}") from err
    if model.seg is None:
        raise ValueError(f"predict: {model.path} is an SR-only model ({model.pipeline}); predict needs a segmenter")
    device = _resolve_device(device)
    model.sr.to(device)
    model.seg.to(device)
    return Predictor(model, device)


_SWATCH, _ROW, _ENTRY_W = 12, 18, 128


def render_vis(pred: np.ndarray) -> np.ndarray:
    """Colourised prediction with a legend strip below it listing (colour, name) of the classes present."""
    pred = np.asarray(pred)
    if pred.ndim != 2:
        raise ValueError(f"render_vis: expected an (H, W) class map, got shape {pred.shape}")
    present = [int(c) for c in np.unique(pred) if 0 <= c < len(CLASS_NAMES)]
    height, width = pred.shape
    cols = max(1, width // _ENTRY_W)
    rows = -(-len(present) // cols)
    canvas = Image.new("RGB", (width, height + rows * _ROW + 4), (255, 255, 255))
    canvas.paste(Image.fromarray(colorize(pred)), (0, 0))
    draw = ImageDraw.Draw(canvas)
    for i, cls in enumerate(present):
        x, y = (i % cols) * _ENTRY_W + 4, height + 4 + (i // cols) * _ROW
        draw.rectangle((x, y, x + _SWATCH - 1, y + _SWATCH - 1), fill=tuple(int(v) for v in PALETTE[cls]),
                       outline=(0, 0, 0))
        draw.text((x + _SWATCH + 4, y), CLASS_NAMES[cls], fill=(0, 0, 0))
    return np.array(canvas)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array, dtype=np.float32))
    return buffer.getvalue()


def write_outputs(out_dir: Path, name: str, result: Mapping[str, np.ndarray], save_sr: bool = False,
                  save_logits: bool = False, save_lr: bool = False) -> list[Path]:
    """Write one image's maps (and the requested extras) atomically; returns the paths written."""
    out_dir = Path(out_dir)
    written = [save_image_atomic(out_dir / f"{name}_pred.png", result["pred"]),
               save_image_atomic(out_dir / f"{name}_vis.png", render_vis(result["pred"]))]
    if save_lr:
        written.append(save_image_atomic(out_dir / f"{name}_lr.png", result["lr"]))
    if save_sr:
        written.append(atomic_write_bytes(out_dir / f"{name}_sr.npy", _npy_bytes(result["sr"])))
    if save_logits:
        written.append(atomic_write_bytes(out_dir / f"{name}_logits.npy", _npy_bytes(result["logits"])))
    return written


def _open_image(path: Path) -> Image.Image:
    try:
        with Image.open(path) as img:
            return img.convert("RGB")
    except OSError as err:
        raise ValueError(f"predict: cannot read image {path}: {err}") from err


def _folder_images(folder: Path) -> list[tuple[str, Path]]:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"predict: no {'/'.join(IMAGE_SUFFIXES)} images in folder {folder}")
    stems = [p.stem for p in files]
    # a.png and a.jpg would write the same outputs: keep the suffix in such names
    return [(p.stem if stems.count(p.stem) == 1 else f"{p.stem}_{p.suffix.lower()[1:]}", p) for p in files]


def iter_inputs(path: str | Path) -> tuple[int | None, Iterator[tuple[str, Image.Image]]]:
    """(count or None, iterator of (output name, RGB PIL image)) for an image, a folder or a video."""
    path = Path(path)
    if path.is_dir():
        items = _folder_images(path)
        return len(items), ((name, _open_image(p)) for name, p in items)
    if not path.is_file():
        raise FileNotFoundError(f"predict: input not found: {path}")
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return 1, iter([(path.stem, _open_image(path))])
    if suffix in VIDEO_SUFFIXES:
        import cv2

        capture = cv2.VideoCapture(str(path))
        if not capture.isOpened():
            raise ValueError(f"predict: OpenCV cannot open video {path} (unsupported codec or corrupt file)")
        total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) or None

        def frames() -> Iterator[tuple[str, Image.Image]]:
            index = 0
            try:
                while True:
                    ok, frame = capture.read()
                    if not ok:
                        break
                    yield f"{path.stem}_f{index:06d}", Image.fromarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
                    index += 1
            finally:
                capture.release()

        return total, frames()
    raise ValueError(f"predict: unsupported input {path}: use an image ({', '.join(IMAGE_SUFFIXES)}), "
                     f"a folder of them, or a video ({', '.join(VIDEO_SUFFIXES)})")


def parse_args(argv: list[str]) -> dict[str, Any]:
    """key=value arguments -> settings dict; raises UsageError on anything malformed, unknown or missing."""
    settings: dict[str, Any] = dict(_DEFAULTS)
    seen: set[str] = set()
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep or not key:
            raise UsageError(f"argument {arg!r} is not key=value")
        if key not in _REQUIRED and key not in _DEFAULTS:
            raise UsageError(f"unknown argument {key!r} (known: {', '.join(_REQUIRED + tuple(_DEFAULTS))})")
        if key in seen:
            raise UsageError(f"argument {key!r} given twice")
        seen.add(key)
        if key.startswith("save_"):
            if value.lower() not in _BOOL:
                raise UsageError(f"{key} must be true or false, got {value!r}")
            settings[key] = _BOOL[value.lower()]
        elif key == "device":
            if value not in ("auto", "cpu", "cuda") and not value.startswith("cuda:"):
                raise UsageError(f"device must be auto, cpu or cuda[:N], got {value!r}")
            settings[key] = value
        else:
            if not value:
                raise UsageError(f"{key} needs a value")
            settings[key] = value
    missing = [k for k in _REQUIRED if k not in seen]
    if missing:
        raise UsageError(f"missing required argument{'s' if len(missing) > 1 else ''}: {', '.join(missing)}")
    return settings


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 1 runtime error, 2 usage error)."""
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        print(USAGE)
        return 0
    try:
        settings = parse_args(argv)
    except UsageError as err:
        print(f"error: {err}\n{USAGE}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    try:
        total, items = iter_inputs(settings["input"])
        predictor = load_predictor(settings["ckpt"], settings["device"])
        out_dir = Path(settings["out"])
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, image in tqdm(items, total=total, desc="predict", unit="img", file=sys.stderr):
            start = time.perf_counter()
            result = predictor.predict(image)
            if predictor.device.type == "cuda":
                torch.cuda.synchronize(predictor.device)
            elapsed_ms = (time.perf_counter() - start) * 1000
            write_outputs(out_dir, name, result, settings["save_sr"], settings["save_logits"], settings["save_lr"])
            tqdm.write(f"{name}: {elapsed_ms:.1f} ms", file=sys.stdout)
    except (FileNotFoundError, ValueError, TypeError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
