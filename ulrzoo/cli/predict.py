"""Run an ulrzoo model on images, folders or videos: ULR (16x16) RGB in, semantic map out.

    ulrzoo predict ckpt=PATH input=IMG|DIR|VIDEO out=DIR [depth=IMG|DIR] [save_sr=true]
                             [save_logits=true] [save_lr=true] [device=auto|cpu|cuda]
                             [backend=eager|onnx|torchscript|pt2] [precision=fp32|bf16|int8] [threads=N]

`ckpt` is a finished run's folder or its `weights.pt` (any pipeline x backbone ulrzoo trained), or the
authors' checkpoint converted by `ulrzoo convert ulr2ss`. Per image (or video frame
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
``ulrzoo.inference.model``'s: the same path eval, the bench, privacy and navigation use. `backend` other than eager,
or `precision` other than fp32, runs the model's exported graph instead (``ulrzoo.deploy``: exported on first
use into the cache, int8 calibrated on the model's train split); on the CPU only. `threads` sets the
intra-op threads of any backend (0: the library's default). An exported `.onnx` file is not a `ckpt=`: predict
makes and runs its own with backend=onnx from the run, and a file from `ulrzoo export` runs in onnxruntime.

16-bit PNGs (RGB or grey) are scaled to 8 bits (round(v * 255 / 65535)) before the reduction, never clipped.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import torch

from ulrzoo.cli.args import KeyValueArgs, boolean, non_negative_int, run_main
from ulrzoo.deploy.formats import BACKENDS
from ulrzoo.deploy.precision import PRECISIONS
from ulrzoo.inference.model import Inference, prepare_pil, prepare_run, resolve_device  # noqa: F401  (re-exported)
from ulrzoo.inference.predict import OutputFolderError, _depth_lookup, _own_outputs_in, iter_inputs, load_predictor, write_outputs

ARGS = KeyValueArgs(
    "ulrzoo predict",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint "
                      "(ulrzoo convert ulr2ss SRC OUT)",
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
    types={"save_sr": boolean, "save_logits": boolean, "save_lr": boolean, "threads": non_negative_int},
    choices={"backend": BACKENDS, "precision": PRECISIONS}, overrides=False)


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
    return run_main(ARGS, _predict, argv)


def _predict(settings: dict, _overrides: list[str]) -> int:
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
