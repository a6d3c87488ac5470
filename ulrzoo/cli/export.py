"""Export a model as one self-contained file: uint8 ULR frame in, labels (and logits, SR image) out.

    ulrzoo export ckpt=RUN_OR_FILE format=onnx|torchscript|pt2 out=PATH
                            [outputs=labels,logits] [precision=fp32|int8] [parity_images=all|N]

`ckpt` is a run folder, its weights.pt, or the converted authors' checkpoint. The file takes frames
(batch, h, w, 3) uint8 as the camera delivers them (16x16 for a 16x16 model); the PIL-exact bicubic
upsampling to the SR input size is inside the graph (``ulrzoo.deploy.frame_model``). Before the file is
kept, it is run on the model's test split (the frames `predict` would make) against the eager model:
fp32 exports must agree to 1e-4 in the logits and on >= 99.99% of the labels, or nothing is written
(exit 1). int8 (format=onnx only) is calibrated on the train split; its agreement is printed, not enforced.
The check's numbers go to `<out>.parity.json`. The file is written and checked in a work folder beside out
(`.<name>.export-*/`, under a name no runner loads) and only then renamed onto out; an export killed midway
leaves nothing at out, and the next export into out removes its leftovers. out's folder is checked writable
before the model loads.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ulrzoo.cli.args import KeyValueArgs, run_main
from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.deploy.export import export
from ulrzoo.deploy.formats import FORMATS
from ulrzoo.deploy.frame_model import OUTPUTS
from ulrzoo.deploy.parity import LABEL_AGREEMENT, LOGIT_TOLERANCE
from ulrzoo.deploy.runners import CALIBRATION_FRAMES

ARGS = KeyValueArgs(
    "ulrzoo export",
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
    """CLI entry; returns the exit status (0 ok, 1 runtime error or parity failure, 2 usage or config error)."""
    return run_main(ARGS, _export, argv, errors=(ConfigError,),
                    runtime=(CheckpointFormatError, OSError, ValueError))   # OSError: e.g. the disk filled up


def _export(settings: dict, _overrides: list[str]) -> int:
    outputs = tuple(o.strip() for o in settings["outputs"].split(",") if o.strip())
    result = export(settings["ckpt"], settings["format"], settings["out"], outputs, settings["precision"],
                    _limit(settings["parity_images"], "parity_images"),
                    _limit(settings["calibration_images"], "calibration_images") or CALIBRATION_FRAMES)
    print(summary(result, Path(settings["out"])))
    return 1 if result["parity"] is False else 0


if __name__ == "__main__":
    sys.exit(main())
