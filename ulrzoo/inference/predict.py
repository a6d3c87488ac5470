"""Prediction on images, folders and videos: loading a model file for inference (``load_predictor``: the eager
``ULRModel`` or an exported graph through ``ulrzoo.deploy``), reading inputs (``iter_inputs``: an image, a folder
with predict's own outputs skipped, or a video's frames), and writing the label map, its colourised view
(``render_vis``) and the optional SR image, logits and ULR input (``write_outputs``). The command is
``ulrzoo predict`` (``ulrzoo/cli/predict.py``, which documents its arguments and what it writes)."""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from ulrzoo.core.errors import CheckpointFormatError
from ulrzoo.core.io import atomic_write_bytes
from ulrzoo.core.viz import save_image_atomic
from ulrzoo.data.classes import CLASS_NAMES, PALETTE, colorize
from ulrzoo.deploy.runners import DeployedPredictor, deployed
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import Inference, prepare_pil, prepare_run, resolve_device  # noqa: F401  (re-exported)

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "OUTPUT_IMAGE_TAGS", "OutputFolderError", "load_predictor",
           "prepare_pil", "render_vis", "iter_inputs", "is_own_output", "write_outputs"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov")
OUTPUT_IMAGE_TAGS = ("_pred", "_vis", "_lr")   # <name><tag>.png: the images write_outputs writes


class OutputFolderError(RuntimeError):
    """The output folder cannot be created or written; the message names it."""


def is_own_output(path: Path) -> bool:
    """Whether `path` is named like one of predict's own image outputs (<name>_pred.png, _vis.png, _lr.png)."""
    return path.suffix.lower() == ".png" and path.stem.endswith(OUTPUT_IMAGE_TAGS)


def load_predictor(ckpt: str | Path, device: str | torch.device = "cpu", backend: str = "eager",
                   precision: str = "fp32", threads: int = 0) -> Inference | DeployedPredictor:
    """Load a model file (a run's weights.pt or folder, or a converted inference checkpoint) for inference."""
    try:
        loaded = load_checkpoint(ckpt)
    except CheckpointFormatError as err:
        raise ValueError(f"predict: {err}") from err
    if loaded.seg is None:
        raise ValueError(f"predict: {loaded.path} is an SR-only model ({loaded.pipeline}); predict needs a segmenter")
    if threads < 0:   # torch's own error would name set_num_threads, not the setting
        raise ValueError(f"predict: threads={threads}: must be >= 0 (0: the backend's default)")
    if threads:
        torch.set_num_threads(threads)
    if backend != "eager" or precision != "fp32":
        if resolve_device(device).type != "cpu" and str(device) != "auto":
            raise ValueError(f"predict: backend={backend} precision={precision} runs on the CPU; use device=cpu")
        return DeployedPredictor(loaded, deployed(loaded, backend, precision, threads or None))
    device = resolve_device(device)
    return Inference(loaded.model.to(device), loaded.preprocess, device)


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


_WIDE_MODES = ("I;16", "I;16B", "I;16L", "I;16N", "I")   # Pillow's 16-bit (and 32-bit) single-channel modes


def _is_16_bit(img: Image.Image) -> bool:
    """A 16-bit image: single-channel I;16 (Pillow would clip it to 255 on convert("RGB")), or a 16-bit RGB(A) PNG
    (RGB;16B: Pillow keeps the high byte, a truncation rather than the scale below)."""
    rawmode = next((str(t.args) for t in getattr(img, "tile", None) or [] if isinstance(t.args, str)), "")
    return img.mode in _WIDE_MODES or ";16" in rawmode


def to_rgb8(path: Path, img: Image.Image) -> Image.Image:
    """An RGB uint8 image. 16 bits per channel are scaled to 8 (round(v * 255 / 65535)), never clipped:
    a 16-bit PNG is decoded at full depth (OpenCV), its alpha dropped, a grey one repeated over RGB."""
    if not _is_16_bit(img):
        return img.convert("RGB")
    import cv2

    array = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise ValueError(f"predict: cannot decode the 16-bit image {path}")
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_BGRA2RGB if array.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    else:
        array = np.repeat(array[..., None], 3, axis=2)
    if array.dtype != np.uint16:
        raise ValueError(f"predict: {path} has {array.dtype} samples; expected 8 or 16 bits per channel")
    scaled = np.rint(array.astype(np.float64) * (255.0 / 65535.0)).astype(np.uint8)
    return Image.fromarray(np.ascontiguousarray(scaled), "RGB")


def _open_image(path: Path) -> Image.Image:
    try:
        with Image.open(path) as img:
            return to_rgb8(path, img)
    except OSError as err:
        raise ValueError(f"predict: cannot read image {path}: {err}") from err


def _open_or_error(path: Path) -> Image.Image | ValueError:
    """A folder's image, or the error that names it: one unreadable file must not stop the others."""
    try:
        return _open_image(path)
    except ValueError as err:
        return err


def _own_outputs_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and is_own_output(p))


def _folder_images(folder: Path) -> list[tuple[str, Path]]:
    # predict's own outputs are never inputs: with out = the input folder a re-run would segment its maps
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not is_own_output(p))
    if not files:
        skipped = len(_own_outputs_in(folder))
        also = f" (the {skipped} *_pred/_vis/_lr.png file(s) there are predict's outputs, skipped)" if skipped else ""
        raise ValueError(f"predict: no {'/'.join(IMAGE_SUFFIXES)} images in folder {folder}{also}")
    stems = [p.stem for p in files]
    # a.png and a.jpg would write the same outputs: keep the suffix in such names
    return [(p.stem if stems.count(p.stem) == 1 else f"{p.stem}_{p.suffix.lower()[1:]}", p) for p in files]


def iter_inputs(path: str | Path) -> tuple[int | None, Iterator[tuple[str, Image.Image]]]:
    """(count or None, iterator of (output name, RGB PIL image)) for an image, a folder or a video; in a folder,
    an unreadable file yields its ValueError in place of the image."""
    path = Path(path)
    if path.is_dir():
        items = _folder_images(path)
        return len(items), ((name, _open_or_error(p)) for name, p in items)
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


def _depth_lookup(depth: str) -> callable:
    """name -> the (H, W) uint16 depth frame in mm for that image (a file for one image, a folder by stem)."""
    path = Path(depth)
    if path.is_dir():
        files = {p.stem: p for p in path.iterdir() if p.suffix.lower() == ".png"}
    elif path.is_file():
        files = None
    else:
        raise FileNotFoundError(f"predict: depth not found: {path}")

    def lookup(name: str) -> np.ndarray:
        file = path if files is None else files.get(name)
        if file is None:
            raise ValueError(f"predict: no depth frame {name}.png in {path} (depth frames pair with images by stem)")
        with Image.open(file) as img:
            array = np.array(img)
        if array.ndim != 2 or array.dtype not in (np.uint16, np.int32, np.uint8):
            raise ValueError(f"predict: {file} is not a single-channel depth PNG (got {array.dtype} {array.shape})")
        return array

    return lookup


