"""The offline OCR reader: two engines, rapidocr 3.x and Debian's Tesseract 5, each judged on its own.

- ``rapidocr``: the PP-OCR det/rec models bundled in its wheel, on onnxruntime. Only the wheel's default models
  work offline (any other model is downloaded on first use), so the engine is built with them; nothing is fetched.
- ``tesseract``: the ``tesseract`` binary (``apt-get install tesseract-ocr``, with its English model) through
  pytesseract. Its settings (page segmentation mode 11, the view as given, words of confidence >= 0.5) read the
  most secrets of the built-in set at 384 for their cost (docs/PRIVACY.md gives the measurement).

The ``ocr`` verdict leaks when either engine recovers a secret; ``ocr/<engine>`` keeps each engine's own verdict,
so each gets its own P-non row and calibration at 384. One thread per engine, so two readers on two cores do not
fight.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

import numpy as np
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy import score
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.synthetic import PrivacySample

try:
    from rapidocr import RapidOCR
except ImportError:  # reported when the reader is built, with the install line
    RapidOCR = None

try:
    import pytesseract
except ImportError:  # reported when the tesseract engine is built
    pytesseract = None

INSTALL_HINT = 'pip install "rapidocr>=3,<4" onnxruntime'
TESSERACT_HINT = "apt-get install tesseract-ocr"


@dataclass(frozen=True)
class OCRLine:
    text: str
    score: float


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


class RapidOCREngine:
    """rapidocr on its bundled models: ``engine(rgb) -> [OCRLine]`` with confidence >= ``text_score``."""

    name = "rapidocr"

    def __init__(self, text_score: float = 0.5, det_side: int = 384, threads: int = 1) -> None:
        self.text_score, self.det_side = float(text_score), int(det_side)
        if RapidOCR is None:
            raise ImportError(f"evaluator.ocr.engines: rapidocr needs rapidocr 3.x and onnxruntime: {INSTALL_HINT} "
                              "(or evaluator.ocr.engines=tesseract)")
        params = {"Global.log_level": "error", "Global.text_score": self.text_score, "Global.use_cls": False,
                  "Det.limit_side_len": self.det_side, "Det.limit_type": "min",
                  "EngineConfig.onnxruntime.intra_op_num_threads": int(threads),
                  "EngineConfig.onnxruntime.inter_op_num_threads": 1}
        self.engine = RapidOCR(params=params)
        logging.getLogger("RapidOCR").setLevel(logging.ERROR)

    def settings(self) -> dict:
        return {"engine": f"rapidocr {_version('rapidocr')} (bundled PP-OCR det/rec, onnxruntime "
                          f"{_version('onnxruntime')})",
                "text_score": self.text_score, "det_side": self.det_side, "use_cls": False}

    def __call__(self, rgb: np.ndarray) -> list[OCRLine]:
        out = self.engine(np.ascontiguousarray(rgb[..., ::-1]))  # rapidocr takes OpenCV's BGR order
        if out is None or not getattr(out, "txts", None):
            return []
        return [OCRLine(str(t), float(s)) for t, s in zip(out.txts, out.scores) if float(s) >= self.text_score]


@contextlib.contextmanager
def _environment(key: str, value: str) -> Iterator[None]:
    """``key=value`` in the environment the tesseract subprocess inherits (pytesseract takes no env argument)."""
    old = os.environ.get(key)
    os.environ[key] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = old


class TesseractEngine:
    """Tesseract through pytesseract: ``engine(rgb) -> [OCRLine]``, one line per Tesseract text line, holding its
    words of confidence >= ``min_conf`` (0-1; the line's score is their mean).

    Args:
        psm: Tesseract's page segmentation mode (11: sparse text, found in any order; measured best of 3 / 6 / 11).
        upscale: integer factor the view is enlarged by (bicubic) before reading (2 reads a little more, at 2x
            the time).
        min_conf: the lowest word confidence kept, 0-1.
        lang: the traineddata Tesseract reads with (``eng`` ships with tesseract-ocr).
        threads: OpenMP threads of the tesseract process (``OMP_THREAD_LIMIT``).
    """

    name = "tesseract"

    def __init__(self, psm: int = 11, upscale: int = 1, min_conf: float = 0.5, lang: str = "eng",
                 threads: int = 1) -> None:
        self.psm, self.upscale, self.min_conf, self.lang = int(psm), int(upscale), float(min_conf), str(lang)
        self.threads = int(threads)
        if self.upscale < 1:
            raise ConfigError(f"evaluator.ocr.tesseract.upscale={upscale}: expected an integer >= 1")
        if pytesseract is None:
            raise ConfigError("evaluator.ocr.engines: tesseract needs pytesseract: pip install pytesseract "
                              "(or evaluator.ocr.engines=rapidocr)")
        cmd = pytesseract.pytesseract.tesseract_cmd
        if shutil.which(cmd) is None:
            raise ConfigError(f"evaluator.ocr.engines: tesseract needs the tesseract binary ({cmd!r} is not found): "
                              f"{TESSERACT_HINT} (or evaluator.ocr.engines=rapidocr)")
        self.version = str(pytesseract.get_tesseract_version())

    def settings(self) -> dict:
        return {"engine": f"tesseract {self.version} (pytesseract {_version('pytesseract')}, LSTM, {self.lang})",
                "psm": self.psm, "upscale": self.upscale, "min_conf": self.min_conf, "threads": self.threads}

    def __call__(self, rgb: np.ndarray) -> list[OCRLine]:
        img = Image.fromarray(np.ascontiguousarray(rgb))
        if self.upscale > 1:
            img = img.resize((img.width * self.upscale, img.height * self.upscale), Image.BICUBIC)
        with _environment("OMP_THREAD_LIMIT", str(self.threads)):
            data = pytesseract.image_to_data(img, lang=self.lang, config=f"--psm {self.psm}",
                                             output_type=pytesseract.Output.DICT)
        lines: dict[tuple[int, int, int], list[tuple[str, float]]] = {}
        for i, word in enumerate(data["text"]):
            conf = float(data["conf"][i]) / 100   # -1 marks a block / line row, not a word
            if word.strip() and conf >= self.min_conf:
                key = (data["block_num"][i], data["par_num"][i], data["line_num"][i])
                lines.setdefault(key, []).append((word.strip(), conf))
        return [OCRLine(" ".join(w for w, _ in words), sum(c for _, c in words) / len(words))
                for words in lines.values()]


ENGINES = {"rapidocr": RapidOCREngine, "tesseract": TesseractEngine}


def engine_names(engines: str | Sequence[str]) -> list[str]:
    """``engines`` (a list, or a comma-separated string) as known engine names in order; a ConfigError otherwise."""
    names = [n.strip() for n in engines.split(",")] if isinstance(engines, str) else [str(n).strip() for n in engines]
    names = list(dict.fromkeys(n for n in names if n))
    bad = [n for n in names if n not in ENGINES]
    if bad or not names:
        raise ConfigError(f"evaluator.ocr.engines={','.join(bad or names)}: choose from {', '.join(ENGINES)} "
                          "(comma-separated)")
    return names


@register("ocr")
class OCRReader(EvaluatorBase):
    """``reader(rgb uint8 (H, W, 3)) -> [OCRLine]``: every engine's recognised lines with their confidence; as the
    ``ocr`` evaluator it reads the images whose truth holds a text secret (every image without ground truth).

    Args:
        engines: the engines that read each view, of ``rapidocr``, ``tesseract``.
        text_score: rapidocr's lowest recognition confidence a line needs (rapidocr's own default 0.5).
        det_side: rapidocr's detector input side. rapidocr upsamples the short side to 736 by default; 384 reads
            the 384 set as well (measured) at a third of the cost.
        threads: each engine's threads (onnxruntime intra-op; Tesseract's OpenMP).
        tesseract: Tesseract's settings (``TesseractEngine``: psm, upscale, min_conf, lang).
    """

    name = "ocr"
    offline = True
    rules = {k: score.RULES[k] for k in ("ocr", "ocr_fallback")}

    def __init__(self, engines: str | Sequence[str] = ("rapidocr", "tesseract"), text_score: float = 0.5,
                 det_side: int = 384, threads: int = 1, tesseract: dict | None = None) -> None:
        names = engine_names(engines)
        if tesseract is not None and not isinstance(tesseract, dict):
            raise ConfigError(f"evaluator.ocr.tesseract={tesseract}: expected its settings "
                              "(evaluator.ocr.tesseract.psm=11 ...)")
        built = {"rapidocr": lambda: RapidOCREngine(text_score, det_side, threads),
                 "tesseract": lambda: TesseractEngine(**{"threads": threads, **(tesseract or {})})}
        self.engines = [built[n]() for n in names]

    def settings(self) -> dict:
        return {"engines": [e.name for e in self.engines], **{e.name: e.settings() for e in self.engines},
                "combined": "ocr leaks when any engine recovers a secret; ocr/<engine> is each engine's own verdict"}

    def applies(self, sample: PrivacySample) -> bool:
        return not sample.has_truth or bool(score.text_secrets(sample.secrets))

    def verdict(self, view: np.ndarray, sample: PrivacySample) -> dict:
        secrets = score.text_secrets(sample.secrets) if sample.has_truth else None
        out, every = {}, []
        for engine in self.engines:
            lines = [line.text for line in engine(view)]
            v = score.ocr_verdict(lines, secrets)
            v["lines"] = lines
            out[f"ocr/{engine.name}"] = v
            every += lines
        # A leak when any engine leaks; recovered / ned are over all lines (the best of the engines).
        combined = score.ocr_verdict(every, secrets)
        combined["engines"] = {e.name: out[f"ocr/{e.name}"]["leak"] for e in self.engines}
        combined["leak"] = any(combined["engines"].values())
        combined["lines"] = every
        return {"ocr": combined, **out}

    def read(self, rgb: np.ndarray) -> dict[str, list[OCRLine]]:
        """Each engine's lines, by engine name."""
        return {e.name: e(rgb) for e in self.engines}

    def __call__(self, rgb: np.ndarray) -> list[OCRLine]:
        return [line for lines in self.read(rgb).values() for line in lines]
