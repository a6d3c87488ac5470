"""Writing a ``FrameModel`` as one self-contained file, and running such a file: ONNX, TorchScript, torch.export.

Every file carries the same metadata (``ulrzoo.json``: the frame size, the outputs, the class names, the model
file it came from), so a runner knows what it takes without the ulrzoo config. The runners check every input
against it: ONNX Runtime's and torch.export's own messages for a wrong shape or dtype name neither the
camera frame nor the fix.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
import torch

from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write_bytes
from ulrzoo.data.classes import CLASS_NAMES
from ulrzoo.deploy.frame_model import FrameModel

FORMATS = {"onnx": ".onnx", "torchscript": ".ts", "pt2": ".pt2"}
BACKENDS = ("eager", *FORMATS)
META_NAME = "ulrzoo.json"
ONNX_OPSET = 17


class FrameInputError(ValueError):
    """A frame that the exported model cannot take (wrong shape or dtype)."""


def metadata(model: FrameModel, source: str) -> dict[str, Any]:
    return {"format": "ulrzoo-frame-model-1", "input": "frame", "input_shape": ["batch", *model.input_shape],
            "input_dtype": "uint8", "outputs": list(model.outputs), "classes": list(CLASS_NAMES), "source": source}


def check_frames(frames: np.ndarray, meta: dict[str, Any], where: str) -> np.ndarray:
    """The frames as the model takes them: uint8 (B, h, w, 3); one (h, w, 3) frame becomes a batch of 1."""
    frames = np.asarray(frames)
    want = tuple(meta["input_shape"][1:])
    if frames.ndim == 3:
        frames = frames[None]
    if frames.dtype != np.uint8 or frames.ndim != 4 or tuple(frames.shape[1:]) != want:
        raise FrameInputError(
            f"{where} takes uint8 frames of shape (batch, {', '.join(map(str, want))}) (height, width, RGB: the "
            f"camera's ULR frame as it is); got {frames.dtype} {tuple(frames.shape)}. Reduce an image with the "
            "model's own preprocessing (ulrzoo.inference.checkpoint.load_checkpoint(...).preprocess) and keep it uint8.")
    return np.ascontiguousarray(frames)


# ---------------------------------------------------------------------------------------------- writing
def _onnx_bytes(model: FrameModel, example: torch.Tensor, meta: dict) -> bytes:
    buffer = io.BytesIO()
    names = list(model.outputs)
    # The TorchScript-based exporter (dynamo=False): the dynamo one needs the onnxscript package and gains
    # nothing for these static convolutional / attention graphs.
    torch.onnx.export(model, (example,), buffer, dynamo=False, opset_version=ONNX_OPSET, input_names=["frame"],
                      output_names=names, dynamic_axes={n: {0: "batch"} for n in ["frame", *names]})
    proto = onnx.load_from_string(buffer.getvalue())
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_NAME, json.dumps(meta)
    return proto.SerializeToString()


def _torchscript_bytes(model: FrameModel, example: torch.Tensor, meta: dict) -> bytes:
    buffer = io.BytesIO()
    traced = torch.jit.trace(model, (example,), check_trace=False)
    torch.jit.save(traced, buffer, _extra_files={META_NAME: json.dumps(meta)})
    return buffer.getvalue()


def _pt2_bytes(model: FrameModel, example: torch.Tensor, meta: dict) -> bytes:
    buffer = io.BytesIO()
    batch = torch.export.Dim("batch", min=1, max=1024)
    program = torch.export.export(model, (example,), dynamic_shapes={"frame": {0: batch}})
    torch.export.save(program, buffer, extra_files={META_NAME: json.dumps(meta)})
    return buffer.getvalue()


_WRITERS: dict[str, Callable[[FrameModel, torch.Tensor, dict], bytes]] = {
    "onnx": _onnx_bytes, "torchscript": _torchscript_bytes, "pt2": _pt2_bytes}


def export_file(model: FrameModel, fmt: str, path: str | os.PathLike, source: str = "") -> Path:
    """Write ``model`` as one ``fmt`` file at ``path`` (atomically: a failed export leaves nothing behind)."""
    if fmt not in FORMATS:
        raise ConfigError(f"format={fmt}: choose one of {', '.join(FORMATS)}")
    example = torch.zeros(2, *model.input_shape, dtype=torch.uint8)   # batch 2: the batch axis stays free
    with torch.no_grad():   # the export form: every resize as fixed matrices (frame_model's docstring says why)
        data = _WRITERS[fmt](model.export_form().eval(), example, metadata(model, source))
    return atomic_write_bytes(path, data)


# ---------------------------------------------------------------------------------------------- running
class Runner:
    """An exported file (or the eager FrameModel) behind one call: uint8 frames -> {output name: array}."""

    backend: str
    meta: dict[str, Any]

    def __call__(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        frames = check_frames(frames, self.meta, f"{self.backend} model {self.where}")
        outputs = self._run(frames)
        return dict(zip(self.meta["outputs"], outputs, strict=True))

    def _run(self, frames: np.ndarray) -> list[np.ndarray]:
        raise NotImplementedError


class EagerRunner(Runner):
    """The FrameModel itself in PyTorch (``autocast``: bf16 on the networks, the upsampling stays exact)."""

    def __init__(self, model: FrameModel, dtype: torch.dtype | None = None, source: str = "") -> None:
        self.backend, self.model, self.dtype = "eager", model.eval(), dtype
        self.meta, self.where = metadata(model, source), source or "(in memory)"

    def _run(self, frames: np.ndarray) -> list[np.ndarray]:
        x = torch.from_numpy(frames)
        with torch.inference_mode(), torch.autocast("cpu", dtype=self.dtype, enabled=self.dtype is not None):
            outputs = self.model(x)
        return [o.float().numpy() if o.is_floating_point() else o.numpy() for o in outputs]


class OnnxRunner(Runner):
    def __init__(self, path: Path, threads: int | None = None) -> None:
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        self.backend, self.where = "onnx", str(path)
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.meta = json.loads(self.session.get_modelmeta().custom_metadata_map[META_NAME])

    def _run(self, frames: np.ndarray) -> list[np.ndarray]:
        return self.session.run(None, {"frame": frames})


class TorchRunner(Runner):
    """A TorchScript (.ts) or torch.export (.pt2) file."""

    def __init__(self, path: Path, fmt: str) -> None:
        extra = {META_NAME: ""}
        if fmt == "torchscript":
            self.module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        else:
            self.module = torch.export.load(str(path), extra_files=extra).module()
        self.backend, self.where, self.meta = fmt, str(path), json.loads(extra[META_NAME])

    def _run(self, frames: np.ndarray) -> list[np.ndarray]:
        with torch.inference_mode():
            outputs = self.module(torch.from_numpy(frames))
        return [o.numpy() for o in outputs]


def load_runner(path: str | os.PathLike, threads: int | None = None, fmt: str | None = None) -> Runner:
    """The runner of an exported file, by its suffix (.onnx, .ts, .pt2), or of a ``fmt`` file of any name (an
    export's unchecked file, which no suffix may pass off as a result)."""
    path = Path(path)
    fmt = fmt or next((f for f, suffix in FORMATS.items() if path.suffix == suffix), None)
    if fmt not in FORMATS:
        raise ConfigError(f"{path}: not an exported model (expected {', '.join(FORMATS.values())}); write one with "
                          "`ulrzoo export ckpt=... format=onnx out=PATH`")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such exported model; write it with `ulrzoo export`")
    try:
        return OnnxRunner(path, threads) if fmt == "onnx" else TorchRunner(path, fmt)
    except (KeyError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path}: a {fmt} file without ulrzoo's metadata ({err}); export it with "
                          "`ulrzoo export`") from err
    except Exception as err:  # a truncated or foreign file: ONNX Runtime's and torch's errors share no base class
        raise ConfigError(f"{path}: cannot be read as a {fmt} model ({type(err).__name__}: {str(err)[:200]}); "
                          "export it again with `ulrzoo export`") from err
