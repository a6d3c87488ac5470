"""A privacy evaluator plugs in through the registry alone: a toy evaluator defined here (no edit of the
evaluation, the command, the scoring or the report, no config file) is chosen with evaluator=toy, beside a
built-in one, and its verdicts, P-non, calibration, settings and rule appear in the results and the table."""

import json

import numpy as np
import pytest

from ulrzoo.cli.privacy import main
from ulrzoo.privacy import evaluators
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.synthetic import PrivacySynthetic

SHARP = 2.0   # mean |horizontal gradient| of a view: ~5-8 at 384, < 1 bicubic-upsampled from 8 (measured)


class SharpnessJudge(EvaluatorBase):
    """Judges an image private when it is sharp; reads only the images without a face (its "speed rule")."""

    rules = {"toy": f"leak when the view's mean horizontal gradient is >= {SHARP}"}

    def applies(self, sample):
        return not sample.faces

    def verdict(self, view, sample):
        sharpness = float(np.abs(np.diff(view.astype(np.float32), axis=1)).mean())
        return {"toy": {"leak": sharpness >= SHARP, "sharpness": sharpness}}

    def calibration(self, table):
        return {"recall_384": 1 - table["all"]["p_non"], "n": table["all"]["n"], "judge": "toy"}

    def settings(self):
        return {"engine": "numpy gradient", "threshold": SHARP}


@pytest.fixture(scope="module", autouse=True)
def _registered():
    """Registered while this file's tests run (pytest imports every test file first: a registration at import
    would leak the toy into other files' evaluations)."""
    register("toy", SharpnessJudge)
    yield
    evaluators.REGISTRY.pop("toy", None)


def test_a_registered_evaluator_appears_in_the_results(tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["data.num=4", "evaluator=face,toy", "resolutions=384,8", f"out={out}"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1] == f"results: {out / 'results.json'}"
    assert any(line.split()[:2] == ["raw384", "toy"] for line in printed)          # the table has its rows
    block = json.loads((out / "results.json").read_text())["privacy"]
    assert block["evaluators"] == ["face", "toy"]
    assert block["settings"]["toy"] == {"engine": "numpy gradient", "threshold": SHARP}
    assert block["rules"]["toy"].startswith("leak when the view's mean horizontal gradient")
    assert "toy" in block["seconds"]
    raw384, raw8 = block["rows"]
    # 4 images, one a face: the toy reads the 3 others, sharp at 384 and blurred from 8.
    assert {k: v for k, v in raw384["p_non"]["toy"]["all"].items() if k != "ci95"} == \
        {"p_non": 0.0, "n": 3, "leaked": 3, "skipped": 1}
    assert {k: v for k, v in raw8["p_non"]["toy"]["all"].items() if k != "ci95"} == \
        {"p_non": 1.0, "n": 3, "leaked": 0, "skipped": 1}
    low, high = raw8["p_non"]["toy"]["all"]["ci95"]
    assert low < 0.5 and high == pytest.approx(1.0)                                   # 3 of 3 is not a certainty
    assert raw384["p_non"]["toy"]["face"]["n"] == 0
    assert block["calibration"]["toy"] == {"recall_384": 1.0, "n": 3, "judge": "toy"}
    # Per-image records: the toy's verdict where it applies; not an offline reader, so "offline" is the face's.
    images = block["images"]["raw384"]
    faces = [bool(s.faces) for s in PrivacySynthetic(num=4)]
    assert [("toy" in v) for v in images] == [not f for f in faces] and [("face" in v) for v in images] == faces
    assert all(v["offline"] == {"leak": v["face"]["leak"] if "face" in v else None} for v in images)
    assert list(images[0]) == ["name", "face", "offline"] and list(images[1])[-1] == "toy"


def test_unknown_evaluators_are_listed_with_the_registered_ones(capsys):
    assert main(["evaluator=toy,telepathy"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: evaluator=toy,telepathy: choose from ocr, face, ") and "toy" in err and "vlm" in err


def test_the_protocol_is_what_the_built_in_readers_implement():
    from ulrzoo.privacy.face import FaceDetector
    from ulrzoo.privacy.vlm import VLMEvaluator

    for cls in (FaceDetector, VLMEvaluator, SharpnessJudge):
        assert all(callable(getattr(cls, m)) for m in ("applies", "score", "calibration", "settings", "build"))
    assert evaluators.find("face") is FaceDetector and isinstance(FaceDetector(), evaluators.Evaluator)
    assert evaluators.REGISTRY["toy"] is SharpnessJudge and SharpnessJudge.name == "toy"
