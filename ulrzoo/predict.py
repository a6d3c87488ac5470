"""Run an ulrzoo model on images, folders or videos: ULR (16x16) RGB in, semantic map out.

    python -m ulrzoo.predict ckpt=PATH input=IMG|DIR|VIDEO out=DIR [depth=IMG|DIR] [save_sr=true]
                             [save_logits=true] [save_lr=true] [device=auto|cpu|cuda]
                             [backend=eager|onnx|torchscript|pt2] [precision=fp32|bf16|int8] [threads=N]

`ckpt` is a finished run's folder or its `weights.pt` (any pipeline x backbone ulrzoo trained), or the
authors' checkpoint converted by `python -m ulrzoo.convert ulr2ss`. Per image (or video frame
`<stem>_f000123`) it writes `<name>_pred.png` (uint8 class ids at the output size), `<name>_vis.png`
(colourised prediction with a legend of the classes present), and on request `<name>_sr.npy` /
`<name>_logits.npy` (raw float32 SR image and logits) and `<name>_lr.png` (the ULR input the networks
saw). It prints one timing line per image (`<name>: 123.4 ms`). An unreadable file in a folder is named on
stderr and skipped; the others are written, and the exit status is 1 at the end. In an input folder, files
named like predict's own image outputs (`*_pred.png`, `*_vis.png`, `*_lr.png`) are skipped (and counted on
stderr), so `out` may be the input folder itself: a re-run predicts the same images again, never its own
outputs (`x_pred_pred.png`). An `out` that cannot be written is one error line naming it (exit 1).

An RGB-D model (trained with data.depth=true) needs `depth=`: a 16-bit PNG of millimetres per image (a
folder: paired by file stem), native ULR (16x16) or HR, reduced by the model's own degradation.

Input handling. A native ULR image (16x16, as a ULR camera delivers it) is used as it is. Any other image
is reduced the way the model was trained: for a run's model, its centre square crop (resized to the run's
HR size when it is another size) goes through the run's own degradation, stored in weights.pt; for the
authors' checkpoint, their PIL chain below.

Privacy by construction: the high-resolution input is read only to be reduced to the 16x16 ULR image
and is never written or logged. The only images written are that ULR image (optional), the optional SR
reconstruction (which the networks compute from the 16x16 image alone) and the label maps.

The preprocessing (a run's degradation, the authors' PIL chain) and the forward are
``ulrzoo.inference``'s: the same path eval, the bench, privacy and navigation use. `backend` other than eager,
or `precision` other than fp32, runs the model's exported graph instead (``ulrzoo.deploy``: exported on first
use into the cache, int8 calibrated on the model's train split); on the CPU only. `threads` sets the
intra-op threads of any backend (0: the library's default).
"""

from __future__ import annotations

import io
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from ulrzoo.checkpoint import load_checkpoint
from ulrzoo.cli import KeyValueArgs, boolean
from ulrzoo.data.classes import CLASS_NAMES, PALETTE, colorize
from ulrzoo.deploy.formats import BACKENDS
from ulrzoo.deploy.precision import PRECISIONS
from ulrzoo.deploy.runners import DeployedPredictor, deployed
from ulrzoo.errors import CheckpointFormatError
from ulrzoo.inference import Inference, prepare_pil, prepare_run, resolve_device  # noqa: F401  (re-exported)
from ulrzoo.io import atomic_write_bytes
from ulrzoo.viz import save_image_atomic

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "OUTPUT_IMAGE_TAGS", "ARGS", "OutputFolderError", "load_predictor",
           "prepare_pil", "render_vis", "iter_inputs", "is_own_output", "write_outputs", "main"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov")
OUTPUT_IMAGE_TAGS = ("_pred", "_vis", "_lr")   # <name><tag>.png: the images write_outputs writes


class OutputFolderError(RuntimeError):
    """The output folder cannot be created or written; the message names it."""


def is_own_output(path: Path) -> bool:
    """Whether `path` is named like one of predict's own image outputs (<name>_pred.png, _vis.png, _lr.png)."""
    return path.suffix.lower() == ".png" and path.stem.endswith(OUTPUT_IMAGE_TAGS)

ARGS = KeyValueArgs(
    "python -m ulrzoo.predict",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint "
                      "(python -m ulrzoo.convert ulr2ss SRC OUT)",
              "input": "an image (.png/.jpg/.jpeg), a folder of them, or a video (.mp4/.avi/.mov)",
              "out": "output folder (<name>_pred.png, <name>_vis.png, optional <name>_sr.npy/_logits.npy/_lr.png)"},
    optional={"depth": ("", "RGB-D models: a 16-bit depth PNG in mm, or a folder of them paired by stem"),
              "save_sr": (False, "also write the SR image (<name>_sr.npy)"),
              "save_logits": (False, "also write the logits (<name>_logits.npy)"),
              "save_lr": (False, "also write the ULR input (<name>_lr.png)"),
              "device": ("auto", "auto | cpu | cuda[:N]"),
              "backend": ("eager", "eager | onnx | torchscript | pt2 (an exported graph, made on first use)"),
              "precision": ("fp32", "fp32 | bf16 (eager) | int8 (onnx)"),
              "threads": (0, "intra-op threads (0: the backend's default)")},
    types={"save_sr": boolean, "save_logits": boolean, "save_lr": boolean, "threads": int},
    choices={"backend": BACKENDS, "precision": PRECISIONS}, overrides=False)


def load_predictor(ckpt: str | Path, device: str | torch.device = "cpu", backend: str = "eager",
                   precision: str = "fp32", threads: int = 0) -> Inference | DeployedPredictor:
    """Load a model file (a run's weights.pt or folder, or a converted inference checkpoint) for inference."""
    try:
        loaded = load_checkpoint(ckpt)
    except CheckpointFormatError as err:
        raise ValueError(f"predict: {err}") from err
    if loaded.seg is None:
        raise ValueError(f"predict: {loaded.path} is an SR-only model ({loaded.pipeline}); predict needs a segmenter")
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


def _open_image(path: Path) -> Image.Image:
    try:
        with Image.open(path) as img:
            return img.convert("RGB")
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


def _writable_folder(folder: Path) -> Path:
    """Create `folder` and prove it writable with a throw-away file, or one error naming it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise OutputFolderError(f"predict: cannot write to the output folder {folder} "
                                f"({err.strerror or type(err).__name__}); choose another out= or make it writable") from None
    return folder


def main(argv: list[str] | None = None) -> int:
    """CLI entry; returns the exit status (0 ok, 1 runtime error or a skipped file, 2 usage error)."""
    parsed = ARGS.parse(sys.argv[1:] if argv is None else argv)
    if isinstance(parsed, int):
        return parsed
    settings, _ = parsed
    from tqdm import tqdm

    failed: list[str] = []
    try:
        total, items = iter_inputs(settings["input"])
        if Path(settings["input"]).is_dir() and (skipped := _own_outputs_in(Path(settings["input"]))):
            print(f"predict: skipping {len(skipped)} file(s) named like predict's own outputs "
                  f"(*_pred.png, *_vis.png, *_lr.png) in {settings['input']}", file=sys.stderr)
        out_dir = _writable_folder(Path(settings["out"]))   # before the model loads: a bad out costs nothing
        predictor = load_predictor(settings["ckpt"], settings["device"], settings["backend"], settings["precision"],
                                   settings["threads"])
        depth_of = _depth_lookup(settings["depth"]) if settings["depth"] else None
        if predictor.model.use_depth and depth_of is None:
            raise ValueError("predict: this model segments RGB-D input (trained with data.depth=true); give "
                             "depth=FILE|DIR (16-bit PNG in millimetres, paired with the images by stem)")
        for name, image in tqdm(items, total=total, desc="predict", unit="img", file=sys.stderr):
            try:
                if isinstance(image, Exception):
                    raise image
                start = time.perf_counter()
                result = predictor(image, depth_of(name) if depth_of and predictor.model.use_depth else None)
                if predictor.device.type == "cuda":
                    torch.cuda.synchronize(predictor.device)
                elapsed_ms = (time.perf_counter() - start) * 1000
                try:
                    write_outputs(out_dir, name, result, settings["save_sr"], settings["save_logits"],
                                  settings["save_lr"])
                except OSError as err:  # the folder, not this image: stop (OutputFolderError is not caught below)
                    raise OutputFolderError(f"predict: cannot write {name}'s outputs to {out_dir} "
                                            f"({err.strerror or err}); choose another out=") from None
                tqdm.write(f"{name}: {elapsed_ms:.1f} ms", file=sys.stdout)
            except (ValueError, OSError) as err:  # one bad file: name it, keep going with the others
                failed.append(name)
                tqdm.write(f"error: {name}: {err}", file=sys.stderr)
    except (FileNotFoundError, ValueError, TypeError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if failed:
        print(f"error: {len(failed)} input(s) failed and were skipped: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
