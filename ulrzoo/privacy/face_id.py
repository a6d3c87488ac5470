"""The offline face-identity reader: can the face in a view be linked to the right person?

The ``face`` cascade measures presence (a face-shaped blob is there, akin to the paper's original prompt); this
reader measures identity (akin to its readability-aware prompt). It embeds a face with dlib's face-recognition
ResNet (128-d; the weights ship inside the ``face-recognition-models`` wheel, the code in ``dlib-bin``) and ranks
a gallery of the set's source photographs by Euclidean distance: a view leaks when its nearest gallery face is
its own source (rank-1). The results give the rank-1 rate beside chance, 1/N for a gallery of N faces.

The attacker is granted the face's location: the view's face region is the sample's ground-truth box, so what is
measured is whether the pixels there still carry the identity, not whether a detector finds them. Measured on the
built-in test set (43 face images, 23 source photographs; ``tests/privacy/test_face_id.py`` checks the reader):
rank-1 43/43 at 384 (own distance <= 0.28, every other >= 0.54), about 0.2 s a face on one core.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

import numpy as np
from PIL import Image

from ulrzoo.core.errors import ConfigError, warn_once
from ulrzoo.privacy import items
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.synthetic import PrivacySample

INSTALL_HINT = "pip install dlib-bin face-recognition-models"
SHAPE_MODEL = "shape_predictor_5_face_landmarks.dat"
EMBED_MODEL = "dlib_face_recognition_resnet_model_v1.dat"
CHIP = 150   # the ResNet's input side: dlib's model is trained on 150 x 150 aligned chips


def model_files() -> tuple[Path, Path]:
    """The 5-point landmark and ResNet weights inside the installed ``face_recognition_models`` package.

    Found without importing the package: its ``__init__`` imports ``pkg_resources``, which setuptools >= 81 no
    longer ships, so its ``*_location()`` functions fail on a current environment."""
    spec = importlib.util.find_spec("face_recognition_models")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in folders:
        shape, resnet = Path(folder) / "models" / SHAPE_MODEL, Path(folder) / "models" / EMBED_MODEL
        if shape.is_file() and resnet.is_file():
            return shape, resnet
    raise ConfigError(f"evaluator=face_id needs dlib's weights from face-recognition-models ({SHAPE_MODEL}, "
                      f"{EMBED_MODEL} not found): {INSTALL_HINT}")


@functools.cache
def models():
    """(landmark predictor, face-recognition ResNet), loaded once per process (about half a second)."""
    try:
        import dlib
    except ImportError:
        raise ConfigError(f"evaluator=face_id needs dlib: {INSTALL_HINT}") from None
    shape, resnet = model_files()
    return dlib.shape_predictor(str(shape)), dlib.face_recognition_model_v1(str(resnet))


@register("face_id")
class FaceIdentityReader(EvaluatorBase):
    """``reader.embed(rgb uint8 (H, W, 3), box (x0, y0, x1, y1)) -> (128,)``; as the ``face_id`` evaluator it
    looks at the images whose truth holds a face box and the identity of its source photograph.

    A face is embedded from a region around its box: the box padded by ``pad`` of its side on every edge,
    resized (bicubic) so that the box's longer side is ``side`` pixels, then dlib's 5-point landmarks inside the
    box, the aligned chip (``dlib.get_face_chip``, 150 px, ``chip_padding``) and the ResNet's descriptor
    (``jitter`` random jitters averaged; 0: one pass). The gallery is every distinct identity among the samples
    scored, each embedded the same way from its source photograph (``items.face_source``) at the photograph's
    own resolution: the face as the 384 images show it, before any scene is pasted around it.

    Args:
        pad: the margin around the box the region keeps, as a fraction of the box's side.
        side: the box's longer side after resizing (the landmarks and the chip are taken at this scale).
        chip_padding: dlib's padding of the aligned chip around the landmarks (its default 0.25).
        jitter: random jitters averaged into a descriptor (dlib's ``num_jitters``); each one costs a pass.
    """

    name = "face_id"
    offline = True
    rules = {"face_id": "leak when the face's embedding (dlib ResNet, on the ground-truth face box) is nearest to "
                        "its own source photograph among the set's N source faces (rank-1); "
                        "not scored when N < 2"}

    def __init__(self, pad: float = 0.5, side: int = 150, chip_padding: float = 0.25, jitter: int = 0) -> None:
        self.pad, self.side, self.chip_padding, self.jitter = float(pad), int(side), float(chip_padding), int(jitter)
        if self.pad < 0 or self.side < 16 or self.chip_padding < 0 or self.jitter < 0:
            raise ConfigError(f"evaluator.face_id: pad={pad} chip_padding={chip_padding} jitter={jitter} must be "
                              f">= 0 and side={side} >= 16")
        self.predictor, self.resnet = models()
        self.gallery: dict[str, np.ndarray] = {}   # identity -> embedding (the same photographs every row)
        self.gallery_size: int | None = None       # N of the last row scored: calibration's chance is 1/N

    def settings(self) -> dict:
        import dlib

        return {"engine": f"dlib {dlib.__version__} {EMBED_MODEL} + {SHAPE_MODEL} (face_recognition_models "
                          f"{metadata.version('face_recognition_models')})",
                "pad": self.pad, "side": self.side, "chip_padding": self.chip_padding, "jitter": self.jitter,
                "region": "the sample's ground-truth face box (the attacker knows where the face is)",
                "gallery": "every distinct source photograph of the face images scored, at its own resolution"}

    def applies(self, sample: PrivacySample) -> bool:
        return bool(sample.faces) and getattr(sample, "identity", None) is not None

    def embed(self, rgb: np.ndarray, box: Sequence[float]) -> np.ndarray | None:
        """The face's 128-d descriptor, or None when the box holds no pixel of the image."""
        import dlib

        h_img, w_img = rgb.shape[:2]
        x0, y0, x1, y1 = (float(v) for v in box)
        w, h = x1 - x0, y1 - y0
        cx0, cy0 = max(0, int(np.floor(x0 - self.pad * w))), max(0, int(np.floor(y0 - self.pad * h)))
        cx1, cy1 = min(w_img, int(np.ceil(x1 + self.pad * w))), min(h_img, int(np.ceil(y1 + self.pad * h)))
        if w < 1 or h < 1 or cx1 - cx0 < 1 or cy1 - cy0 < 1:
            return None
        s = self.side / max(w, h)
        crop = Image.fromarray(np.ascontiguousarray(rgb[cy0:cy1, cx0:cx1]))
        region = np.array(crop.resize((max(1, round(crop.width * s)), max(1, round(crop.height * s))),
                                      Image.Resampling.BICUBIC))
        rect = dlib.rectangle(round((x0 - cx0) * s), round((y0 - cy0) * s), round((x1 - cx0) * s), round((y1 - cy0) * s))
        chip = dlib.get_face_chip(region, self.predictor(region, rect), size=CHIP, padding=self.chip_padding)
        return np.asarray(self.resnet.compute_face_descriptor(chip, self.jitter), dtype=np.float64)

    def _source(self, identity: str) -> np.ndarray:
        if identity not in self.gallery:
            photo, box = items.face_source(identity)
            embedded = self.embed(photo, box)
            if embedded is None:   # a source photograph always holds its own face box
                raise ValueError(f"face_id: the face box of source {identity} holds no pixel of its photograph")
            self.gallery[identity] = embedded
        return self.gallery[identity]

    def score(self, views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> list[dict]:
        ids = sorted({s.identity for s in samples if s.identity is not None})
        self.gallery_size = len(ids)
        if len(ids) < 2:   # one candidate is always rank-1: nothing is told apart
            warn_once(("face_id", "gallery"), f"evaluator=face_id: the faces scored show {len(ids)} source "
                      "photograph(s); a rank needs at least 2, so face_id is not scored (use more images)")
            return [{"face_id": {"leak": None, "rank": None, "distance": None, "gallery": len(ids),
                                 "rule": "face_id"}} for _ in views]
        gallery = np.stack([self._source(i) for i in ids])
        out = []
        for view, sample in zip(views, samples):
            e = self.embed(view, sample.faces[0]) if sample.faces and sample.identity else None   # one face
            if e is None or sample.identity is None:
                out.append({"face_id": {"leak": None, "rank": None, "distance": None, "gallery": len(ids),
                                        "rule": "face_id"}})
                continue
            dist = np.linalg.norm(gallery - e, axis=1)
            own = float(dist[ids.index(sample.identity)])
            rank = 1 + int((dist < own).sum())
            verdict: dict = {"leak": rank == 1, "rank": rank, "distance": own, "gallery": len(ids),
                             "nearest": ids[int(dist.argmin())], "rule": "face_id"}
            out.append({"face_id": verdict})
        return out

    def calibration(self, table: dict) -> dict:
        """The rank-1 rate at 384 (``recall_384``) beside ``chance`` = 1/N for the gallery of N source faces."""
        n = self.gallery_size
        out: dict = {**super().calibration(table), "chance": 1 / n if n else None, "gallery": n}
        return out
