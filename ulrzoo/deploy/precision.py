"""Lower precisions of a deployed model: bf16 (PyTorch autocast) and int8 (ONNX Runtime static quantization).

int8 is ONNX Runtime's static QDQ quantization, calibrated on frames of the model's train split: weights
per channel (int8), activations per tensor (uint8, min-max over the calibration frames). The frame's
upsampling stays in float64 (its matrices hold PIL's integer coefficients exactly; quantizing them would
undo the chain's bit-exactness), and so does everything after the last convolution (argmax on the logits).

ORT's pre-processing (symbolic shape inference, then graph optimisation) runs in a temporary folder that is also
its working directory: on failure it saves its partial model and a ``<uuid>.data`` there, never in the caller's.
"""

from __future__ import annotations

import contextlib
import json
import logging
import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto
from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from ulrzoo.core.io import atomic_write_bytes
from ulrzoo.deploy.formats import META_NAME

log = logging.getLogger(__name__)

PRECISIONS = ("fp32", "bf16", "int8")
QUANTIZED_OPS = ("Conv", "ConvTranspose", "MatMul", "Gemm")


def _float64_nodes(model) -> list[str]:
    """Nodes that compute in float64 (the PIL-exact upsampling): left unquantized."""
    doubles = {i.name for i in model.graph.initializer if i.data_type == TensorProto.DOUBLE}
    doubles |= {o for n in model.graph.node if n.op_type == "Cast"
                for a in n.attribute if a.name == "to" and a.i == TensorProto.DOUBLE for o in n.output}
    names, changed = [], True
    while changed:   # everything downstream of a float64 tensor until a Cast back to float32
        changed = False
        for node in model.graph.node:
            if node.name in names or not any(i in doubles for i in node.input):
                continue
            names.append(node.name)
            if node.op_type != "Cast":
                new = set(node.output) - doubles
                doubles |= new
                changed |= bool(new)
    return names


def _pre_process(source: Path, target: Path) -> str:
    """ORT's quantization pre-processing of ``source`` into ``target``; which shape inference it took."""
    try:
        # auto_merge: the batch is the graph's one free axis. ORT names it anew after each Resize by a scale factor
        # (floor(1.0*batch), equal to batch) and, unmerged, stops at the first node that joins the two (the quick
        # generator's bicubic skip: "Incomplete symbolic shape inference").
        quant_pre_process(str(source), str(target), auto_merge=True)
        return "symbolic"
    except Exception as err:  # ORT raises a bare Exception here
        if "shape inference" not in str(err):
            raise
        log.warning("int8: ONNX Runtime's symbolic shape inference failed (%s); quantizing with ONNX's shape "
                    "inference alone (the agreement with fp32 is measured either way)", err)
        quant_pre_process(str(source), str(target), skip_symbolic_shape=True)
        return "onnx"


def quantize_int8(fp32_path: str | Path, out_path: str | Path, calibration_frames: np.ndarray) -> Path:
    """Write the int8 model of an fp32 ONNX export, calibrated on ``calibration_frames`` (N, h, w, 3) uint8."""
    class Frames(CalibrationDataReader):
        def __init__(self) -> None:
            self.items = iter(calibration_frames[i:i + 1] for i in range(len(calibration_frames)))

        def get_next(self):
            frame = next(self.items, None)
            return None if frame is None else {"frame": frame}

    fp32_path = Path(fp32_path).resolve()   # the work below runs with a temporary folder as cwd
    model = onnx.load(str(fp32_path))
    meta = {p.key: p.value for p in model.metadata_props}
    with tempfile.TemporaryDirectory(prefix="ulrzoo-int8-") as tmp, contextlib.chdir(tmp):
        target, prepared = Path(tmp) / "int8.onnx", Path(tmp) / "prepared.onnx"
        shapes = _pre_process(fp32_path, prepared)
        quantize_static(str(prepared), str(target), Frames(), quant_format=QuantFormat.QDQ,
                        op_types_to_quantize=list(QUANTIZED_OPS), per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=_float64_nodes(onnx.load(str(prepared))))
        quantized = onnx.load(str(target))
    info = json.loads(meta[META_NAME])
    info["precision"] = {"name": "int8", "calibration_frames": int(len(calibration_frames)),
                         "method": "onnxruntime quantize_static QDQ, per-channel int8 weights, uint8 min-max "
                                   "activations", "shape_inference": shapes}
    del quantized.metadata_props[:]
    entry = quantized.metadata_props.add()
    entry.key, entry.value = META_NAME, json.dumps(info)
    return atomic_write_bytes(out_path, quantized.SerializeToString())
