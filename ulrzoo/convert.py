"""Import the authors' released ULR2SS checkpoint into an ulrzoo inference checkpoint.

`python -m ulrzoo.convert ulr2ss SRC OUT` reads `joint_checkpoint_best.pth` (a dict with
`gen_state_dict` and `seg_state_dict`, keys possibly prefixed `module.` by multi-GPU training),
checks every key and shape against the models built here (RRDBNet 23/64/32 and DeepLabV3+
ResNet-101, 14 classes, no input normalization), and writes OUT atomically as
``format: ulrzoo-inference-1`` (tensors and plain Python types only, so it loads with
``weights_only=True``). `ulrzoo.predict` runs that file.

The source file is read with ``weights_only=True`` only: a file that holds pickled Python objects
is refused rather than unpickled, because unpickling runs arbitrary code.
"""

from __future__ import annotations

import pickle
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ulrzoo.io import atomic_torch_save, sha256_file

__all__ = [
    "INFERENCE_FORMAT",
    "ULR2SS_SR_ARGS",
    "ULR2SS_SEG_ARGS",
    "ULR2SS_DEGRADATION",
    "CheckpointMismatchError",
    "build_sr",
    "build_seg",
    "strip_module_prefix",
    "check_state_dict",
    "make_inference_checkpoint",
    "convert_ulr2ss",
    "main",
]

INFERENCE_FORMAT = "ulrzoo-inference-1"
# Constructor arguments of the authors' networks (the authors' ULR2SS inference code), as plain Python types.
ULR2SS_SR_ARGS: dict[str, Any] = {"num_block": 23, "num_feat": 64, "growth": 32, "scale": 4}
ULR2SS_SEG_ARGS: dict[str, Any] = {
    "num_classes": 14, "encoder_depth": 101, "output_stride": 16, "multi_grid": [1, 2, 4], "input_norm": "none",
}
# The authors' inference chain: PIL bicubic HR 384 -> 16 -> 96, generator x4 -> 384.
ULR2SS_DEGRADATION: dict[str, Any] = {"chain": "pil", "lr_size": 16, "sr_in": 96, "hr": 384}

_MAX_LISTED = 10
_USAGE = "usage: python -m ulrzoo.convert ulr2ss SRC OUT\n" \
         "  SRC: the authors' joint_checkpoint_best.pth; OUT: the ulrzoo inference checkpoint to write"


class CheckpointMismatchError(ValueError):
    """A source checkpoint whose keys or shapes do not match the networks built here."""


def build_sr(args: Mapping[str, Any]) -> nn.Module:
    """The ESRGAN generator from constructor arguments stored in an inference checkpoint."""
    from ulrzoo.models.sr import RRDBNet

    return RRDBNet(**dict(args))


def build_seg(args: Mapping[str, Any]) -> nn.Module:
    """DeepLabV3+ from constructor arguments stored in an inference checkpoint (random init, no download)."""
    from ulrzoo.models.deeplab import DeepLabV3Plus

    kwargs = dict(args)
    if "multi_grid" in kwargs:
        kwargs["multi_grid"] = tuple(kwargs["multi_grid"])
    return DeepLabV3Plus(**kwargs, encoder_weights=None)


def strip_module_prefix(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop the leading `module.` that nn.DataParallel / DDP put in front of every key."""
    prefix = "module."
    return {(k[len(prefix):] if k.startswith(prefix) else k): v for k, v in state.items()}


def _shape(shape: tuple[int, ...]) -> str:
    return "x".join(map(str, shape)) if shape else "scalar"


def check_state_dict(part: str, state: Mapping[str, Any], model: nn.Module) -> list[str]:
    """Every problem of `state` against `model.state_dict()`, one line each (empty = a perfect fit).

    Missing keys, unexpected keys, non-tensor values and wrong shapes are all reported; `part`
    names the source entry (e.g. "gen_state_dict") in each line.
    """
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    problems: list[str] = []
    for key, shape in expected.items():
        if key not in state:
            problems.append(f"{part}: missing key {key!r} (expected shape {_shape(shape)})")
    for key, value in state.items():
        if key not in expected:
            problems.append(f"{part}: unexpected key {key!r}")
        elif not isinstance(value, torch.Tensor):
            problems.append(f"{part}: {key!r} is a {type(value).__name__}, not a tensor")
        elif tuple(value.shape) != expected[key]:
            problems.append(f"{part}: wrong shape for {key!r}: file {_shape(tuple(value.shape))}, "
                            f"model {_shape(expected[key])}")
    return problems


def _summarize(problems: list[str]) -> str:
    counts = {kind: sum(kind in p for p in problems) for kind in ("missing key", "unexpected key", "wrong shape")}
    other = len(problems) - sum(counts.values())
    head = ", ".join(f"{n} {kind}{'s' if n != 1 else ''}" for kind, n in counts.items())
    if other:
        head += f", {other} non-tensor value{'s' if other != 1 else ''}"
    listed = "\n  ".join(problems[:_MAX_LISTED])
    more = f"\n  ... and {len(problems) - _MAX_LISTED} more" if len(problems) > _MAX_LISTED else ""
    return f"{len(problems)} problems ({head}); first {min(len(problems), _MAX_LISTED)}:\n  {listed}{more}"


def _load_source(src: Path) -> Mapping[str, Any]:
    if not src.is_file():
        raise FileNotFoundError(
            f"convert: source checkpoint not found: {src}. It is the authors' joint_checkpoint_best.pth, "
            "released with their ULR2SS inference code; download it and pass its path"
        )
    try:
        obj = torch.load(src, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        # torch's message is long; keep the line that names the refused object
        lines = [ln.strip() for ln in str(err).splitlines() if "Unsupported" in ln or "GLOBAL" in ln]
        reason = lines[0] if lines else str(err).splitlines()[0]
        raise ValueError(
            f"convert: {src} holds non-tensor Python objects that a weights-only load refuses to unpickle "
            f"({reason}). Only a file whose contents are tensors and plain Python types can be imported. If you "
            "trust the file, re-save just its two state dicts, e.g. torch.save({'gen_state_dict': ..., "
            "'seg_state_dict': ...}, path), and convert that"
        ) from err
    except Exception as err:  # truncated / not a torch file
        raise ValueError(f"convert: cannot read {src} as a PyTorch checkpoint ({type(err).__name__}: {err})") from err
    if not isinstance(obj, Mapping):
        raise ValueError(f"convert: {src} holds a {type(obj).__name__}, expected a dict with "
                         "'gen_state_dict' and 'seg_state_dict'")
    missing = [k for k in ("gen_state_dict", "seg_state_dict") if not isinstance(obj.get(k), Mapping)]
    if missing:
        raise ValueError(f"convert: {src} lacks {missing} (found top-level keys {sorted(map(str, obj))}); "
                         "expected the authors' joint checkpoint with 'gen_state_dict' and 'seg_state_dict'")
    return obj


def make_inference_checkpoint(
    sr_args: Mapping[str, Any],
    seg_args: Mapping[str, Any],
    sr_state: Mapping[str, torch.Tensor],
    seg_state: Mapping[str, torch.Tensor],
    degradation: Mapping[str, Any] = ULR2SS_DEGRADATION,
    source: Mapping[str, Any] | None = None,
    pipeline: str = "ours",
    seg: str = "deeplab",
) -> dict[str, Any]:
    """An ulrzoo inference checkpoint dict (format `ulrzoo-inference-1`) for an RRDBNet + DeepLabV3+ pair.

    The state dicts must already fit the models that `sr_args` / `seg_args` build (see `check_state_dict`).
    """
    return {
        "format": INFERENCE_FORMAT,
        "pipeline": pipeline,
        "seg": seg,
        "sr": dict(sr_args),
        "seg_args": dict(seg_args),
        "degradation": dict(degradation),
        "weights": {
            "sr": {k: v.detach().cpu().contiguous() for k, v in sr_state.items()},
            "seg": {k: v.detach().cpu().contiguous() for k, v in seg_state.items()},
        },
        "source": dict(source or {}),
    }


def convert_ulr2ss(src: str | Path, out: str | Path) -> Path:
    """Convert the authors' `joint_checkpoint_best.pth` at `src` into an inference checkpoint at `out`.

    Raises FileNotFoundError (no `src`), ValueError (unreadable or pickled-object file, missing parts)
    or CheckpointMismatchError (keys/shapes that do not fit; the message lists the first 10 and the counts).
    Nothing is written unless every key and shape fits.
    """
    src, out = Path(src), Path(out)
    obj = _load_source(src)
    gen_state = strip_module_prefix(obj["gen_state_dict"])
    seg_state = strip_module_prefix(obj["seg_state_dict"])
    with torch.device("meta"):  # shapes only: no memory, no random init
        sr_model, seg_model = build_sr(ULR2SS_SR_ARGS), build_seg(ULR2SS_SEG_ARGS)
    problems = check_state_dict("gen_state_dict", gen_state, sr_model)
    problems += check_state_dict("seg_state_dict", seg_state, seg_model)
    if problems:
        raise CheckpointMismatchError(
            f"convert: {src} does not match the ULR2SS networks (RRDBNet 23x64x32, DeepLabV3+ ResNet-101, "
            f"14 classes): {_summarize(problems)}"
        )
    ckpt = make_inference_checkpoint(
        ULR2SS_SR_ARGS, ULR2SS_SEG_ARGS, gen_state, seg_state,
        source={"file": src.name, "sha256": sha256_file(src)},
    )
    return atomic_torch_save(out, ckpt)


def main(argv: list[str] | None = None) -> int:
    """CLI entry: `ulr2ss SRC OUT`. Returns the exit status (0 ok, 1 refused file, 2 usage error)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 3 or argv[0] != "ulr2ss":
        print(_USAGE, file=sys.stderr)
        return 2
    try:
        out = convert_ulr2ss(argv[1], argv[2])
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
