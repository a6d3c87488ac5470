"""The model-file formats ulrzoo writes and reads, and the checks a state dict gets before it is loaded.

- ``ulrzoo-run-1`` (``RUN_FORMAT``): a run's ``weights.pt``: the trained parts (``sr``, ``seg``: what the stages hand
  on) plus the run's resolved config and identity, so the file alone rebuilds the networks and the run's own
  degradation (``run_weights_file``).
- ``ulrzoo-inference-1`` (``INFERENCE_FORMAT``): constructor arguments, state dicts and a degradation spec, as the
  authors' released checkpoint becomes after ``ulrzoo convert ulr2ss`` (``ulrzoo.inference.ulr2ss``).

Both hold tensors and plain Python types only, so they load with ``weights_only=True``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

RUN_FORMAT = "ulrzoo-run-1"


def run_identity(cfg: DictConfig, overrides: list[str] | None) -> dict[str, Any]:
    """Who a run is: pipeline, backbone, scale, seed, data, zoo entry and its overrides."""
    return {"pipeline": str(cfg.pipeline.name), "seg": str(cfg.seg.name), "scale": str(cfg.scale.name),
            "seed": int(cfg.seed), "data": cfg.data.get("name"), "zoo": cfg.get("zoo"),
            "is_stage": bool(cfg.pipeline.is_stage), "overrides": list(overrides or [])}


def run_weights_file(parts: Mapping[str, Mapping], cfg: DictConfig, overrides: list[str] | None) -> dict[str, Any]:
    """The content of a run's weights.pt: trained parts + resolved config + identity (plain types only)."""
    return {"format": RUN_FORMAT, **parts, "config": OmegaConf.to_container(cfg, resolve=True),
            "run": run_identity(cfg, overrides)}


INFERENCE_FORMAT = "ulrzoo-inference-1"


_MAX_LISTED = 10


class CheckpointMismatchError(ValueError):
    """A source checkpoint whose keys or shapes do not match the networks built here."""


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


def summarize_problems(problems: list[str]) -> str:
    counts = {kind: sum(kind in p for p in problems) for kind in ("missing key", "unexpected key", "wrong shape")}
    other = len(problems) - sum(counts.values())
    head = ", ".join(f"{n} {kind}{'s' if n != 1 else ''}" for kind, n in counts.items())
    if other:
        head += f", {other} non-tensor value{'s' if other != 1 else ''}"
    listed = "\n  ".join(problems[:_MAX_LISTED])
    more = f"\n  ... and {len(problems) - _MAX_LISTED} more" if len(problems) > _MAX_LISTED else ""
    return f"{len(problems)} problems ({head}); first {min(len(problems), _MAX_LISTED)}:\n  {listed}{more}"


