"""A model file run by any backend at any precision: ``deployed(ckpt, backend, precision)``.

Exports are made on first use and kept in ``<cache>/deploy/<model sha256[:16]>/<backend>-<precision><suffix>``
(the cache of ``paths.cache_dir``), so ``predict backend=onnx`` pays the export once. int8 is calibrated on
the model's train split. ``DeployedPredictor`` gives ``predict`` the same per-image contract as
``ulrzoo.inference.model.Inference``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import sha256_file
from ulrzoo.deploy.formats import BACKENDS, FORMATS, EagerRunner, Runner, export_file, load_runner
from ulrzoo.deploy.frame_model import OUTPUTS, frame_model
from ulrzoo.deploy.parity import load_split
from ulrzoo.deploy.precision import PRECISIONS, quantize_int8
from ulrzoo.inference.checkpoint import LoadedModel

CALIBRATION_FRAMES = 32


def deploy_cache() -> Path:
    # The same default as conf/paths (paths.cache_dir): the stage cache's folder.
    return Path(os.environ.get("ULRZOO_CACHE", ".cache/ulrzoo")) / "deploy"


def check_combination(backend: str, precision: str) -> None:
    if backend not in BACKENDS:
        raise ConfigError(f"backend={backend}: choose one of {', '.join(BACKENDS)}")
    if precision not in PRECISIONS:
        raise ConfigError(f"precision={precision}: choose one of {', '.join(PRECISIONS)}")
    if precision == "bf16" and backend != "eager":
        raise ConfigError(f"precision=bf16 runs in PyTorch (autocast): use backend=eager, not {backend}")
    if precision == "int8" and backend != "onnx":
        raise ConfigError(f"precision=int8 is ONNX Runtime's static quantization: use backend=onnx, not {backend}")


def exported(loaded: LoadedModel, backend: str, precision: str = "fp32", outputs: tuple[str, ...] = OUTPUTS,
             cache: Path | None = None, calibration_frames: int = CALIBRATION_FRAMES) -> Path:
    """The exported file of ``loaded`` for ``backend`` x ``precision``, made now unless the cache has it."""
    check_combination(backend, precision)
    folder = (cache or deploy_cache()) / sha256_file(loaded.path)[:16]
    path = folder / f"{backend}-{precision}-{'-'.join(outputs)}{FORMATS[backend]}"
    if path.is_file():
        return path
    if precision == "int8":
        fp32 = exported(loaded, "onnx", "fp32", outputs, cache)
        frames = load_split(loaded, "train", limit=calibration_frames).frames
        return quantize_int8(fp32, path, frames)
    return export_file(frame_model(loaded, outputs), backend, path, source=str(loaded.path))


def deployed(loaded: LoadedModel, backend: str = "eager", precision: str = "fp32", threads: int | None = None,
             outputs: tuple[str, ...] = OUTPUTS, cache: Path | None = None) -> Runner:
    """A runner of ``loaded`` on ``backend`` at ``precision`` (exporting on first use)."""
    check_combination(backend, precision)
    if threads:
        torch.set_num_threads(threads)
    if backend == "eager":
        return EagerRunner(frame_model(loaded, outputs), torch.bfloat16 if precision == "bf16" else None,
                           source=str(loaded.path))
    return load_runner(exported(loaded, backend, precision, outputs, cache), threads)


@dataclass
class DeployedPredictor:
    """``Inference``'s contract (one image -> pred, sr, logits, lr) over a deployed runner."""

    loaded: LoadedModel
    runner: Runner
    device: torch.device = torch.device("cpu")

    @property
    def model(self):
        return self.loaded.model

    def __call__(self, image, depth_mm=None) -> dict[str, np.ndarray]:
        lr, _ = self.loaded.preprocess(image)
        out = self.runner(lr[None])
        return {"pred": out["labels"][0], "lr": lr,
                **{k: out[k][0].astype(np.float32) for k in ("sr", "logits") if k in out}}
