"""The offline face detector: OpenCV's Haar frontal-face cascade (its XML ships inside opencv-python-headless).

A CNN detector with weights inside a wheel would be stronger; the only one found (mediapipe 0.10.14's
bundled face-detection model) pins an old mediapipe, so the cascade is the default. Its recall at 384 on the
set is reported with every result, so its P-non at low resolution can be read for what it is.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ulrzoo.privacy import score
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.synthetic import PrivacySample

CASCADE = "haarcascade_frontalface_default.xml"


@register("face")
class FaceDetector(EvaluatorBase):
    """``detector(rgb uint8 (H, W, 3)) -> [[x0, y0, x1, y1]]`` in image pixels; as the ``face`` evaluator it looks
    at the images whose truth holds a face box (every image without ground truth).

    Args:
        scale_factor, min_neighbors: the cascade's pyramid step and the votes a detection needs (OpenCV's
            documented defaults 1.1 and 3; 5 keeps the wall textures of the scenes from firing).
        min_size: the smallest face side in pixels the cascade looks for.
    """

    name = "face"
    offline = True
    rules = {k: score.RULES[k] for k in ("face", "face_fallback")}

    def __init__(self, scale_factor: float = 1.1, min_neighbors: int = 5, min_size: int = 20) -> None:
        path = Path(cv2.data.haarcascades) / CASCADE
        self.cascade = cv2.CascadeClassifier(str(path))
        if self.cascade.empty():
            raise FileNotFoundError(f"OpenCV's {CASCADE} did not load from {path}: reinstall "
                                    "opencv-python-headless>=4")
        self.scale_factor, self.min_neighbors, self.min_size = float(scale_factor), int(min_neighbors), int(min_size)

    def settings(self) -> dict:
        return {"engine": f"opencv {cv2.__version__} {CASCADE}", "scale_factor": self.scale_factor,
                "min_neighbors": self.min_neighbors, "min_size": self.min_size}

    def applies(self, sample: PrivacySample) -> bool:
        return not sample.has_truth or bool(sample.faces)

    def verdict(self, view: np.ndarray, sample: PrivacySample) -> dict:
        return {"face": score.face_verdict(self(view), sample.faces if sample.has_truth else None)}

    def __call__(self, rgb: np.ndarray) -> list[list[float]]:
        grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        found = self.cascade.detectMultiScale(grey, scaleFactor=self.scale_factor, minNeighbors=self.min_neighbors,
                                              minSize=(self.min_size, self.min_size))
        return [[float(x), float(y), float(x + w), float(y + h)] for x, y, w, h in np.asarray(found).reshape(-1, 4)]
