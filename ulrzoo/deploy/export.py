"""Exporting a model file as one self-contained graph (``export``): the uint8 ULR frame in, labels (and logits,
SR image) out, kept only after it matches the eager model on the model's test split (fp32) or with its agreement
recorded (int8). The command is ``ulrzoo export`` (``ulrzoo/cli/export.py``, which documents its arguments)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from ulrzoo.config.validation import unwritable
from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write_json
from ulrzoo.deploy.formats import FORMATS, EagerRunner, export_file, load_runner
from ulrzoo.deploy.frame_model import frame_model
from ulrzoo.deploy.parity import LABEL_AGREEMENT, LOGIT_TOLERANCE, compare, fp32_parity_holds, load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.deploy.runners import CALIBRATION_FRAMES, check_combination
from ulrzoo.inference.checkpoint import load_checkpoint

WORK_SUFFIX = ".export-"   # the folder beside `out` an export works in: .<out name>.export-<random>/


def leftovers(out: Path) -> list[Path]:
    """What an export into ``out`` killed midway leaves beside it: its work folder, the atomic writers' temp files
    (``.<name>.<random>.tmp``, of the file and of its parity record) and the hidden files of earlier releases."""
    name = out.name
    return sorted({*out.parent.glob(f".{name}{WORK_SUFFIX}*"), *out.parent.glob(f".{name}.*.tmp"),
                   out.with_name(f".{name}.unchecked{out.suffix}"), out.with_name(f".{name}.fp32.onnx")})


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def check_output(out: Path, fmt: str) -> None:
    """``out`` names a file of ``fmt`` in a folder this process can write (made if missing): checked before the
    model loads, so that a bad out= costs nothing."""
    if out.suffix != FORMATS[fmt]:
        raise ConfigError(f"out={out}: a {fmt} file ends in {FORMATS[fmt]}")
    if out.is_dir():
        raise ConfigError(f"out={out} is a folder: name the file to write, e.g. out={out / ('model' + FORMATS[fmt])}")
    why = unwritable(out.parent)
    if why is None:
        try:   # os.access passes for root on any folder, and knows nothing of read-only mounts: a real probe
            out.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=out.parent):
                pass
        except OSError as err:
            why = err.strerror or type(err).__name__
    if why is not None:
        raise ConfigError(f"out={out}: cannot write to {out.parent.absolute()} ({why}); choose another out= or make "
                          "it writable")


def export(ckpt: str, fmt: str, out: str | Path, outputs: tuple[str, ...] = ("labels", "logits"),
           precision: str = "fp32", parity_images: int | None = None,
           calibration_images: int = CALIBRATION_FRAMES) -> dict:
    """Export, check against eager on the test split, keep the file only if fp32 parity holds.

    The file is written and checked in a work folder beside ``out`` (``.<name>.export-<random>/``, under a name no
    runner loads) and renamed onto ``out`` once it passes: a crash or kill leaves nothing at ``out``, and the next
    export into ``out`` removes what it left."""
    if fmt not in FORMATS:     # all of these before the model loads
        raise ConfigError(f"format={fmt}: choose one of {', '.join(FORMATS)}")
    check_combination(fmt, precision)
    out = Path(out)
    check_output(out, fmt)
    for stale in leftovers(out):
        _remove(stale)
    loaded = load_checkpoint(ckpt)
    model = frame_model(loaded, outputs)
    with tempfile.TemporaryDirectory(prefix=f".{out.name}{WORK_SUFFIX}", dir=out.parent) as work:
        candidate = Path(work) / f"unchecked{out.suffix}.part"   # no runner takes a .part file
        start = time.perf_counter()
        if precision == "int8":
            fp32 = export_file(model, "onnx", Path(work) / "fp32.onnx.part", source=str(loaded.path))
            quantize_int8(fp32, candidate, load_split(loaded, "train", limit=calibration_images).frames)
            fp32.unlink()
        else:
            export_file(model, fmt, candidate, source=str(loaded.path))
        seconds = time.perf_counter() - start
        split = load_split(loaded, "test", limit=parity_images)
        reference = run_batches(EagerRunner(model), split.frames)
        result = compare(reference, run_batches(load_runner(candidate, fmt=fmt), split.frames), split.labels)
        result |= {"format": fmt, "precision": precision, "outputs": list(model.outputs), "ckpt": str(loaded.path),
                   "data": split.name, "export_seconds": round(seconds, 1),
                   "bar": {"max_logit_diff": LOGIT_TOLERANCE, "label_agreement": LABEL_AGREEMENT}}
        result["parity"] = fp32_parity_holds(result) if precision == "fp32" else None
        if result["parity"] is not False:
            candidate.replace(out)
            atomic_write_json(out.with_name(out.name + ".parity.json"), result)
    return result
