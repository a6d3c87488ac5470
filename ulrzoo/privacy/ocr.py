"""The offline OCR reader: rapidocr 3.x on onnxruntime with the det/rec models bundled in its wheel.

Only the wheel's default models work offline (any other model is downloaded on first use), so the engine is
built with them and its own settings below; nothing is fetched. One thread, so two readers on two cores do
not fight.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ulrzoo.privacy import score
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.synthetic import PrivacySample

try:
    from rapidocr import RapidOCR
except ImportError:  # reported when the reader is built, with the install line
    RapidOCR = None

INSTALL_HINT = 'pip install "rapidocr>=3,<4" onnxruntime'


@dataclass(frozen=True)
class OCRLine:
    text: str
    score: float


@register("ocr")
class OCRReader(EvaluatorBase):
    """``reader(rgb uint8 (H, W, 3)) -> [OCRLine]``: the recognised lines with their confidence; as the ``ocr``
    evaluator it reads the images whose truth holds a text secret (every image without ground truth).

    Args:
        text_score: the lowest recognition confidence a line needs to be returned (rapidocr's own default 0.5).
        det_side: the detector's input side. rapidocr upsamples the short side to 736 by default; 384 reads
            the 384 set as well (measured) at a third of the cost.
        threads: onnxruntime intra-op threads.
    """

    name = "ocr"
    offline = True
    rules = {k: score.RULES[k] for k in ("ocr", "ocr_fallback")}

    def __init__(self, text_score: float = 0.5, det_side: int = 384, threads: int = 1) -> None:
        if RapidOCR is None:
            raise ImportError(f"the ocr evaluator needs rapidocr 3.x and onnxruntime: {INSTALL_HINT}")
        self.text_score, self.det_side = float(text_score), int(det_side)
        params = {"Global.log_level": "error", "Global.text_score": self.text_score, "Global.use_cls": False,
                  "Det.limit_side_len": self.det_side, "Det.limit_type": "min",
                  "EngineConfig.onnxruntime.intra_op_num_threads": int(threads),
                  "EngineConfig.onnxruntime.inter_op_num_threads": 1}
        self.engine = RapidOCR(params=params)
        logging.getLogger("RapidOCR").setLevel(logging.ERROR)

    def settings(self) -> dict:
        return {"engine": "rapidocr (bundled PP-OCR det/rec, onnxruntime)", "text_score": self.text_score,
                "det_side": self.det_side, "use_cls": False}

    def applies(self, sample: PrivacySample) -> bool:
        return not sample.has_truth or bool(score.text_secrets(sample.secrets))

    def verdict(self, view: np.ndarray, sample: PrivacySample) -> dict:
        lines = [line.text for line in self(view)]
        v = score.ocr_verdict(lines, score.text_secrets(sample.secrets) if sample.has_truth else None)
        v["lines"] = lines
        return {"ocr": v}

    def __call__(self, rgb: np.ndarray) -> list[OCRLine]:
        out = self.engine(np.ascontiguousarray(rgb[..., ::-1]))  # rapidocr takes OpenCV's BGR order
        if out is None or not getattr(out, "txts", None):
            return []
        return [OCRLine(str(t), float(s)) for t, s in zip(out.txts, out.scores) if float(s) >= self.text_score]
