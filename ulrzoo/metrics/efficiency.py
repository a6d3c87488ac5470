"""Model cost: parameter counts, FLOPs per image (torch's FlopCounterMode) and inference latency.

FLOPs follow torch.utils.flop_counter's convention: a multiply-add is 2 FLOPs (a Linear layer on
one input vector costs 2 * in * out) and element-wise ops (bias, activations, norms) are not counted.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor, nn
from torch.utils.flop_counter import FlopCounterMode

__all__ = ["count_parameters", "efficiency", "flops_per_image", "time_inference"]


def count_parameters(module: nn.Module) -> dict[str, int]:
    """Number of parameters of ``module``: {"total": all, "trainable": those with requires_grad}.

    Shared (tied) parameters are counted once.
    """
    if not isinstance(module, nn.Module):
        raise TypeError(f"count_parameters: expected an nn.Module, got {type(module).__name__}")
    params = list(module.parameters())  # parameters() already de-duplicates tied tensors
    return {"total": sum(p.numel() for p in params),
            "trainable": sum(p.numel() for p in params if p.requires_grad)}


def _as_args(example_input: Tensor | Sequence[Any], where: str) -> tuple[Any, ...]:
    if isinstance(example_input, Tensor):
        return (example_input,)
    if isinstance(example_input, (tuple, list)):
        return tuple(example_input)
    raise TypeError(f"{where}: example_input must be a Tensor or a tuple/list of positional arguments, "
                    f"got {type(example_input).__name__}")


def _batch_size(args: tuple[Any, ...], where: str) -> int:
    first = args[0] if args else None
    if not isinstance(first, Tensor) or first.dim() == 0:
        raise ValueError(f"{where}: the first input must be a batched tensor (B, ...) to know the batch size")
    return int(first.shape[0])


def flops_per_image(fn: Callable[..., Any], example_input: Tensor | Sequence[Any]) -> int:
    """FLOPs of one forward call ``fn(*example_input)`` divided by the batch size (first input's dim 0).

    Runs under ``torch.no_grad()``; use a batch of 1 for models whose cost is not linear in the batch.
    """
    args = _as_args(example_input, "flops_per_image")
    batch = _batch_size(args, "flops_per_image")
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        fn(*args)
    total = int(counter.get_total_flops())
    return total // batch if total % batch == 0 else round(total / batch)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_inference(fn: Callable[..., Any], example_input: Tensor | Sequence[Any], warmup: int = 3,
                   repeats: int = 10, device: str | torch.device | None = None) -> dict[str, float | int]:
    """Wall-clock latency of ``fn(*example_input)`` at batch 1 under ``torch.no_grad()``.

    Args:
        fn: the callable (e.g. an eval-mode nn.Module already on ``device``).
        example_input: one (1, ...) tensor or a tuple of positional arguments, first one batched.
        warmup: untimed calls first (cuDNN autotuning, caches).
        repeats: timed calls; CUDA is synchronised before and after each one.
        device: where tensors in ``example_input`` are moved; default: the first input's device.

    Returns {"median_s": median seconds per call, "mean_s": mean, "repeats": repeats}.
    """
    if int(warmup) < 0 or int(repeats) < 1:
        raise ValueError(f"time_inference: need warmup >= 0 and repeats >= 1, got {warmup}, {repeats}")
    args = _as_args(example_input, "time_inference")
    batch = _batch_size(args, "time_inference")
    if batch != 1:
        raise ValueError(f"time_inference: latency is measured at batch 1, got batch {batch}; "
                         f"pass example_input[:1]")
    target = torch.device(device) if device is not None else args[0].device
    args = tuple(a.to(target) if isinstance(a, Tensor) else a for a in args)
    times = []
    with torch.no_grad():
        for _ in range(int(warmup)):
            fn(*args)
        for _ in range(int(repeats)):
            _sync(target)
            start = time.perf_counter()
            fn(*args)
            _sync(target)
            times.append(time.perf_counter() - start)
    return {"median_s": float(statistics.median(times)), "mean_s": float(statistics.fmean(times)),
            "repeats": int(repeats)}


def efficiency(model: nn.Module, x: Tensor, depth: Tensor | None = None,
               device: str | torch.device = "cpu") -> dict[str, Any]:
    """What a run and an eval record of a deployable model (``ulrzoo.inference.model.ULRModel``): inference seconds
    per image (batch 1, LR -> HR logits, median after warm-up), FLOPs per image, parameters, device.

    ``x``: one input (1, 3, h, w); ``depth``: its depth frame for RGB-D models, else None."""
    device = torch.device(device)
    model.eval().to(device)
    x = x[:1].to(device)
    depth = None if depth is None else depth[:1].to(device)

    def run(inp):
        return model(inp, depth)

    deploy = [m for m in (getattr(model, "sr", None), getattr(model, "seg", None)) if m is not None]
    return {
        "seconds_per_image": time_inference(run, x, warmup=2, repeats=5, device=device)["median_s"],
        "flops_per_image": flops_per_image(run, x),
        "params": {k: sum(count_parameters(m)[k] for m in deploy) for k in ("total", "trainable")},
        "device": str(device),
    }
