"""Exporting a model file as one self-contained graph (``export``): the uint8 ULR frame in, labels (and logits,
SR image) out, kept only after it matches the eager model on the model's test split (fp32) or with its agreement
recorded (int8). The command is ``ulrzoo export`` (``ulrzoo/cli/export.py``, which documents its arguments)."""

from __future__ import annotations

import time
from pathlib import Path

from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write_json
from ulrzoo.deploy.formats import FORMATS, EagerRunner, export_file, load_runner
from ulrzoo.deploy.frame_model import frame_model
from ulrzoo.deploy.parity import LABEL_AGREEMENT, LOGIT_TOLERANCE, compare, fp32_parity_holds, load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.deploy.runners import CALIBRATION_FRAMES, check_combination
from ulrzoo.inference.checkpoint import load_checkpoint


def export(ckpt: str, fmt: str, out: str | Path, outputs: tuple[str, ...] = ("labels", "logits"),
           precision: str = "fp32", parity_images: int | None = None,
           calibration_images: int = CALIBRATION_FRAMES) -> dict:
    """Export, check against eager on the test split, keep the file only if fp32 parity holds."""
    out = Path(out)
    if out.suffix != FORMATS[fmt]:
        raise ConfigError(f"out={out}: a {fmt} file ends in {FORMATS[fmt]}")
    check_combination(fmt, precision)
    loaded = load_checkpoint(ckpt)
    model = frame_model(loaded, outputs)
    start = time.perf_counter()
    candidate = out.with_name(f".{out.name}.unchecked{out.suffix}")   # renamed onto `out` once checked
    if precision == "int8":
        fp32 = export_file(model, "onnx", out.with_name(f".{out.name}.fp32.onnx"), source=str(loaded.path))
        quantize_int8(fp32, candidate, load_split(loaded, "train", limit=calibration_images).frames)
        fp32.unlink()
    else:
        export_file(model, fmt, candidate, source=str(loaded.path))
    seconds = time.perf_counter() - start
    try:
        split = load_split(loaded, "test", limit=parity_images)
        reference = run_batches(EagerRunner(model), split.frames)
        result = compare(reference, run_batches(load_runner(candidate), split.frames), split.labels)
    except BaseException:
        candidate.unlink(missing_ok=True)
        raise
    result |= {"format": fmt, "precision": precision, "outputs": list(model.outputs), "ckpt": str(loaded.path),
               "data": split.name, "export_seconds": round(seconds, 1),
               "bar": {"max_logit_diff": LOGIT_TOLERANCE, "label_agreement": LABEL_AGREEMENT}}
    result["parity"] = fp32_parity_holds(result) if precision == "fp32" else None
    if result["parity"] is False:
        candidate.unlink()
    else:
        candidate.replace(out)
        atomic_write_json(out.with_name(out.name + ".parity.json"), result)
    return result


