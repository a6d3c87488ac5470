"""Segmenters for navigation: a trained model (through the one inference path) or the ground-truth oracle.

``load_segmenter("oracle")`` segments with the simulator's labels (the ceiling of the algorithm itself);
any other value is a model file or run folder, loaded with :func:`ulrzoo.inference.checkpoint.load_checkpoint` and run
through :class:`ulrzoo.inference.model.Inference`. A model trained on HR images (PP-384) sees the HR frame, as
the paper's upper bound does; every other model sees only the ULR frame.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import sha256_file
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.data.degrade import Degradation
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import Inference, Preprocess, ULRModel, resolve_device
from ulrzoo.nav.robot import Frame, SimRobot

log = logging.getLogger(__name__)


@dataclass
class Segmentation:
    pred: np.ndarray             # (S, S) uint8 class ids
    sr: np.ndarray | None        # (S, S, 3) uint8: what the segmenter saw (SR output / HR frame); None for the oracle
    seconds: float


class OracleSegmenter:
    """Ground truth in place of a model: the labels the engine rendered for the last frame."""

    name = "oracle"
    backend = "none"   # no model runs
    privacy = True
    class_names = CLASS_NAMES
    sha256 = None   # no model file

    def __init__(self, size: int = 64, lr_size: int = 16) -> None:
        self.size = int(size)
        degradation = Degradation(lr_size=int(lr_size))
        self.preprocess = Preprocess("ulrzoo", int(lr_size), self.size, None, degradation)

    def __call__(self, frame: Frame, robot: SimRobot) -> Segmentation:
        return Segmentation(robot.truth().copy(), None, 0.0)


class ModelSegmenter:
    """A trained model: ULR frame (or HR frame for an HR-trained model) -> its segmentation.

    ``backend`` (conf/nav ``model.backend``): ``eager`` runs the model in PyTorch; ``onnx``, ``torchscript`` or
    ``pt2`` run its export (``ulrzoo.deploy``: made on first use and cached), ``precision`` fp32, bf16 (eager) or
    int8 (onnx). An HR-trained model (PP-384) runs eagerly in fp32, with a warning: the exports take the ULR frame;
    so does a model the backend cannot export (a warning names the exporter's error). Episodes record which ran.
    """

    def __init__(self, path: str | Path, device: str = "cpu", backend: str = "eager", precision: str = "fp32") -> None:
        self.loaded = load_checkpoint(path)
        self.sha256 = sha256_file(self.loaded.path)   # which model file: an episode is reused only for the same one
        if self.loaded.seg is None:
            raise ConfigError(f"nav: {self.loaded.path} is an SR-only model ({self.loaded.pipeline}); navigation "
                              "needs a segmenter")
        self.class_names = model_class_names(self.loaded.config, self.loaded.path)
        self.name = str(self.loaded.run.get("zoo") or self.loaded.pipeline)
        self.preprocess = self.loaded.preprocess
        self.size = int(self.loaded.hr_size)
        self.privacy = self.loaded.input != "hr"   # PP-384 sees full-resolution frames (the paper's upper bound)
        dev = resolve_device(device)
        model = self.loaded.model if self.privacy else ULRModel(nn.Identity(), self.loaded.seg).eval()
        self.inference = Inference(model.to(dev), self.preprocess, dev)
        self.backend, self.runner = "eager", None
        if (backend != "eager" or precision != "fp32") and not self.privacy:
            log.warning("nav: %s segments the HR frame (PP-384) and the exports take the ULR frame: it runs eagerly "
                        "in fp32, not on model.backend=%s model.precision=%s", self.loaded.path, backend, precision)
        elif backend != "eager" or precision != "fp32":
            from ulrzoo.deploy.runners import check_combination, deployed
            check_combination(backend, precision)   # a wrong pair is the user's to fix: ConfigError
            try:
                self.runner = deployed(self.loaded, backend, precision, outputs=("labels", "sr"))
                self.backend = f"{backend} {precision}"
            except Exception as err:   # the exporters' errors share no base class (torch.onnx's, torch.jit's, ...)
                log.warning("nav: %s cannot be exported for model.backend=%s (%s: %s); it runs eagerly in fp32",
                            self.loaded.path, backend, type(err).__name__, str(err).splitlines()[0][:160])

    def __call__(self, frame: Frame, robot: SimRobot) -> Segmentation:
        t = time.perf_counter()
        if self.runner is not None:
            out = self.runner(frame.lr[None])
            pred, sr = out["labels"][0].astype(np.uint8), out["sr"][0].astype(np.float32)
            sr_u8 = (np.clip(sr, 0, 1) * 255).round().astype(np.uint8).transpose(1, 2, 0)
            return Segmentation(pred, sr_u8, time.perf_counter() - t)
        if self.privacy:
            out = self.inference(frame.lr)
            sr = out["sr"]
        else:   # the HR frame itself is the segmenter's input
            with torch.inference_mode():
                x = torch.from_numpy(frame.hr).permute(2, 0, 1).float().div(255)[None].to(self.inference.device)
                sr_t, logits = self.inference.model(x)
            out = {"pred": logits.argmax(1)[0].to(torch.uint8).cpu().numpy()}
            sr = sr_t[0].float().cpu().numpy()
        sr_u8 = (np.clip(sr, 0, 1) * 255).round().astype(np.uint8).transpose(1, 2, 0)
        return Segmentation(out["pred"], sr_u8, time.perf_counter() - t)


def model_class_names(config: dict | None, where) -> tuple[str, ...]:
    """The class names a model predicts: its config's ``class_names`` if any, else the paper's first
    ``num_classes``; ConfigError when ``floor`` is not among them (floor-based navigation needs it)."""
    config = config or {}
    names = config.get("class_names")
    if names is None:
        n = int(config.get("num_classes", len(CLASS_NAMES)))
        names = CLASS_NAMES[:n]
    names = tuple(str(c) for c in names)
    if "floor" not in names:
        raise ConfigError(f"nav: the model {where} predicts {list(names)}, without 'floor'; FloorBasedNavigation "
                          "needs a floor class: use a model trained on the paper's 14 classes (e.g. data=simworld)")
    return names


def load_segmenter(ckpt: str, device: str = "cpu", oracle_size: int = 64, backend: str = "eager",
                   precision: str = "fp32"):
    """``oracle`` -> OracleSegmenter; anything else -> ModelSegmenter of that model file / run folder, run by
    ``backend`` at ``precision``."""
    if str(ckpt) == "oracle":
        return OracleSegmenter(size=oracle_size)
    try:
        return ModelSegmenter(ckpt, device=device, backend=backend, precision=precision)
    except FileNotFoundError as err:   # a path that is no model: the user's to fix (the message says what is wanted)
        raise ConfigError(f"nav: ckpt={ckpt}: {err}") from None
