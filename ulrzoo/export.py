"""Export a model as one self-contained file: uint8 ULR frame in, labels (and logits, SR image) out.

    python -m ulrzoo.export ckpt=RUN_OR_FILE format=onnx|torchscript|pt2 out=PATH
                            [outputs=labels,logits] [precision=fp32|int8] [parity_images=all|N]

`ckpt` is a run folder, its weights.pt, or the converted authors' checkpoint. The file takes frames
(batch, h, w, 3) uint8 as the camera delivers them (16x16 for a 16x16 model); the PIL-exact bicubic
upsampling to the SR input size is inside the graph (``ulrzoo.deploy.frame_model``). Before the file is
kept, it is run on the model's test split (the frames `predict` would make) against the eager model:
fp32 exports must agree to 1e-4 in the logits and on >= 99.99% of the labels, or nothing is written
(exit 1). int8 (format=onnx only) is calibrated on the train split; its agreement is printed, not enforced.
The check's numbers go to `<out>.parity.json`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ulrzoo.checkpoint import load_checkpoint
from ulrzoo.cli import KeyValueArgs
from ulrzoo.deploy.formats import FORMATS, EagerRunner, export_file, load_runner
from ulrzoo.deploy.frame_model import OUTPUTS, frame_model
from ulrzoo.deploy.parity import LABEL_AGREEMENT, LOGIT_TOLERANCE, compare, fp32_parity_holds, load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.deploy.runners import CALIBRATION_FRAMES, check_combination
from ulrzoo.errors import CheckpointFormatError, ConfigError
from ulrzoo.io import atomic_write_json

ARGS = KeyValueArgs(
    "python -m ulrzoo.export",
    required={"ckpt": "a run folder or its weights.pt, or a converted authors' checkpoint",
              "format": f"{' | '.join(FORMATS)}",
              "out": "the file to write (.onnx, .ts or .pt2)"},
    optional={"outputs": ("labels,logits", f"comma-separated, from {', '.join(OUTPUTS)}; labels always"),
              "precision": ("fp32", "fp32 | int8 (int8: format=onnx, calibrated on the train split)"),
              "parity_images": ("all", "test images for the parity check: all, or a number"),
              "calibration_images": (str(CALIBRATION_FRAMES), "int8: train images to calibrate on")},
    choices={"format": tuple(FORMATS), "precision": ("fp32", "int8")}, overrides=False)


def _limit(value: str, key: str) -> int | None:
    if value == "all":
        return None
    if not value.isdigit() or int(value) < 1:
        raise ConfigError(f"{key}={value}: give a positive number of images, or all")
    return int(value)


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


def summary(result: dict, out: Path) -> str:
    logits = ("not exported (labels only)" if result["max_logit_diff"] is None
              else f"{result['max_logit_diff']:.2e} (bar {LOGIT_TOLERANCE:g})")
    lines = [f"export: {result['format']} {result['precision']} in {result['export_seconds']} s",
             f"parity on {result['data']} ({result['images']} images) against eager fp32: max |logit diff| "
             f"{logits}; labels equal {100 * result['label_agreement']:.4f}% (bar {100 * LABEL_AGREEMENT:g}%); "
             f"mIoU {result['mIoU']:.4f} vs {result['mIoU_reference']:.4f} ({result['mIoU_change_points']:+.2f} points)"]
    if result["parity"] is False:
        lines.append(f"error: parity does not hold: nothing was written to {out}")
    else:
        lines.append(("parity holds" if result["parity"] else "int8: agreement printed, not enforced")
                     + f"; written: {out}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parsed = ARGS.parse(sys.argv[1:] if argv is None else argv)
    if isinstance(parsed, int):
        return parsed
    settings, _ = parsed
    try:
        outputs = tuple(o.strip() for o in settings["outputs"].split(",") if o.strip())
        result = export(settings["ckpt"], settings["format"], settings["out"], outputs, settings["precision"],
                        _limit(settings["parity_images"], "parity_images"),
                        _limit(settings["calibration_images"], "calibration_images") or CALIBRATION_FRAMES)
    except (ConfigError, CheckpointFormatError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2 if isinstance(err, ConfigError) else 1
    print(summary(result, Path(settings["out"])))
    return 1 if result["parity"] is False else 0


if __name__ == "__main__":
    sys.exit(main())
