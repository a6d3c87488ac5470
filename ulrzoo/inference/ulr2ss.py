"""Import the authors' released ULR2SS checkpoint into an ulrzoo inference checkpoint.

`ulrzoo convert ulr2ss SRC OUT` reads `joint_checkpoint_best.pth` (a dict with
`gen_state_dict` and `seg_state_dict`, keys possibly prefixed `module.` by multi-GPU training),
checks every key and shape against the models built here (RRDBNet 23/64/32 and DeepLabV3+
ResNet-101, 14 classes, no input normalization), and writes OUT atomically as
``format: ulrzoo-inference-1`` (tensors and plain Python types only, so it loads with
``weights_only=True``). `ulrzoo.inference.predict` runs that file.

The source file is read with ``weights_only=True`` only: a file that holds pickled Python objects
is refused rather than unpickled, because unpickling runs arbitrary code.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ulrzoo.core.io import atomic_torch_save, sha256_file
from ulrzoo.inference.model_file import (
    INFERENCE_FORMAT,
    CheckpointMismatchError,
    check_state_dict,
    strip_module_prefix,
    summarize_problems,
)
from ulrzoo.inference.parts import build_seg, build_sr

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
]

# Constructor arguments of the authors' networks (the authors' ULR2SS inference code), as plain Python types.
ULR2SS_SR_ARGS: dict[str, Any] = {"num_block": 23, "num_feat": 64, "growth": 32, "scale": 4}
ULR2SS_SEG_ARGS: dict[str, Any] = {
    "num_classes": 14, "encoder_depth": 101, "output_stride": 16, "multi_grid": [1, 2, 4], "input_norm": "none",
}
# The authors' inference chain: PIL bicubic HR 384 -> 16 -> 96, generator x4 -> 384.
ULR2SS_DEGRADATION: dict[str, Any] = {"chain": "pil", "lr_size": 16, "sr_in": 96, "hr": 384}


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
            f"14 classes): {summarize_problems(problems)}"
        )
    ckpt = make_inference_checkpoint(
        ULR2SS_SR_ARGS, ULR2SS_SEG_ARGS, gen_state, seg_state,
        source={"file": src.name, "sha256": sha256_file(src)},
    )
    return atomic_torch_save(out, ckpt)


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
