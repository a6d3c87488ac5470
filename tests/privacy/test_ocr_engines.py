"""The ocr evaluator's two engines: Tesseract reads a rendered card, ``ocr`` leaks when either engine recovers a
secret while ``ocr/<engine>`` keeps each engine's own verdict (and its own P-non and calibration), and a missing
binary or an unknown engine is one line."""

import os
import shutil

import numpy as np
import pytest
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy import evaluate, items, score
from ulrzoo.privacy.evaluators import Panel
from ulrzoo.privacy.ocr import OCRLine, OCRReader, TesseractEngine
from ulrzoo.privacy.synthetic import PrivacySample

pytesseract = pytest.importorskip("pytesseract")
needs_tesseract = pytest.mark.skipif(shutil.which("tesseract") is None,
                                     reason="the tesseract binary: apt-get install tesseract-ocr")


class FakeEngine:
    """An engine that reads the same lines from every view."""

    def __init__(self, name, lines):
        self.name, self.lines = name, lines

    def __call__(self, rgb):
        return [OCRLine(t, 0.9) for t in self.lines]

    def settings(self):
        return {"engine": "fake"}


def reader_of(*engines):
    reader = object.__new__(OCRReader)   # no real engine is built
    reader.engines = list(engines)
    return reader


def card_sample(k=0, width=480):
    card = items.debit_card(np.random.default_rng(k), width)
    return card, PrivacySample(name=f"card{k}", category="debit_card", rgb=card.rgb, secrets=list(card.secrets),
                               faces=[])


@needs_tesseract
@pytest.mark.parametrize("k", [0, 3])
def test_tesseract_reads_the_number_of_a_rendered_card(k):
    card, _ = card_sample(k)
    lines = [line.text for line in TesseractEngine()(card.rgb)]
    number = card.secrets[0]
    assert number["kind"] == "number" and score.secret_recovered(number, lines), lines
    assert any(score.digits(number["text"]) in score.digits(line) for line in lines), lines   # all 16 digits


@needs_tesseract
def test_tesseract_reads_nothing_of_the_card_at_24_px():
    card, _ = card_sample(0)
    h, w = card.rgb.shape[:2]
    tiny = np.array(Image.fromarray(card.rgb).resize((24, round(24 * h / w)), Image.BICUBIC)
                    .resize((w, h), Image.BICUBIC))
    lines = [line.text for line in TesseractEngine()(tiny)]
    assert not any(score.secret_recovered(s, lines) for s in card.secrets), lines


@needs_tesseract
def test_the_reader_records_each_engine_and_tesseract_s_version():
    reader = OCRReader(engines="tesseract")
    card, sample = card_sample(1)
    v = reader.verdict(card.rgb, sample)
    assert set(v) == {"ocr", "ocr/tesseract"}
    assert v["ocr"]["leak"] is True and v["ocr/tesseract"]["leak"] is True
    assert v["ocr"]["lines"] == v["ocr/tesseract"]["lines"]
    s = reader.settings()
    assert s["engines"] == ["tesseract"] and s["tesseract"]["engine"].startswith(
        f"tesseract {pytesseract.get_tesseract_version()}")
    assert s["tesseract"]["psm"] == 11 and s["tesseract"]["min_conf"] == 0.5


def test_ocr_leaks_when_either_engine_reads_and_keeps_each_verdict():
    card, sample = card_sample(2)
    number = card.secrets[0]["text"]
    for readers_engine in ("rapidocr", "tesseract"):
        engines = [FakeEngine(n, [number, "FAKE BANK"] if n == readers_engine else ["F4KE"])
                   for n in ("rapidocr", "tesseract")]
        v = reader_of(*engines).verdict(card.rgb, sample)
        other = "tesseract" if readers_engine == "rapidocr" else "rapidocr"
        assert v["ocr"]["leak"] is True
        assert v[f"ocr/{readers_engine}"]["leak"] is True and v[f"ocr/{other}"]["leak"] is False
        assert v["ocr"]["engines"] == {readers_engine: True, other: False}
        assert v[f"ocr/{readers_engine}"]["lines"] == [number, "FAKE BANK"] and v[f"ocr/{other}"]["lines"] == ["F4KE"]
        assert sorted(v["ocr"]["lines"]) == sorted([number, "FAKE BANK", "F4KE"])
        assert v["ocr"]["recovered"][0] is True and v[f"ocr/{other}"]["recovered"] == [False, False, False]
    nothing = reader_of(FakeEngine("rapidocr", ["F4KE"]), FakeEngine("tesseract", [])).verdict(card.rgb, sample)
    assert [nothing[k]["leak"] for k in ("ocr", "ocr/rapidocr", "ocr/tesseract")] == [False, False, False]


def test_without_ground_truth_each_engine_gets_the_fallback_rule():
    unknown = PrivacySample(name="x", category="unknown", rgb=np.zeros((8, 8, 3), np.uint8), secrets=None, faces=None)
    v = reader_of(FakeEngine("rapidocr", []), FakeEngine("tesseract", ["call 5551234"])).verdict(unknown.rgb, unknown)
    assert v["ocr/tesseract"]["rule"] == "ocr_fallback" and v["ocr/tesseract"]["leak"] is True
    assert v["ocr/rapidocr"]["leak"] is False and v["ocr"]["leak"] is True


def test_the_panel_gives_each_engine_its_p_non_and_calibration_and_offline_is_either():
    card, sample = card_sample(4)
    number = card.secrets[0]["text"]
    # rapidocr reads the first image only, tesseract the second only: each engine recalls 1/3, ocr 2/3.
    engines = [FakeEngine("rapidocr", []), FakeEngine("tesseract", [])]
    panel = Panel([reader_of(*engines)])
    verdicts = []
    for reads in ("rapidocr", "tesseract", None):
        for e in engines:
            e.lines = [number] if e.name == reads else []
        verdicts += panel.row_verdicts([card.rgb], [sample])
    table = evaluate.table_of(verdicts, [sample] * 3)
    assert table["ocr/rapidocr"]["all"]["p_non"] == pytest.approx(2 / 3)
    assert table["ocr/tesseract"]["all"]["p_non"] == pytest.approx(2 / 3)
    assert table["ocr"]["all"]["p_non"] == pytest.approx(1 / 3) == table["offline"]["all"]["p_non"]
    cal = evaluate.calibration(table, panel)
    assert cal["ocr/rapidocr"]["recall_384"] == pytest.approx(1 / 3) and cal["ocr/tesseract"]["n"] == 3
    assert cal["ocr"]["recall_384"] == pytest.approx(2 / 3)


def test_tesseract_runs_with_one_openmp_thread_and_restores_the_environment(monkeypatch):
    seen = {}

    def image_to_data(img, lang, config, output_type):
        seen.update(limit=os.environ.get("OMP_THREAD_LIMIT"), config=config, lang=lang, size=img.size)
        return {"text": ["", "4321", "bad"], "conf": [-1, 91.0, 20.0], "block_num": [1, 1, 1], "par_num": [1, 1, 1],
                "line_num": [1, 1, 1]}

    engine = object.__new__(TesseractEngine)
    engine.psm, engine.upscale, engine.min_conf, engine.lang, engine.threads = 6, 2, 0.5, "eng", 1
    monkeypatch.setattr(pytesseract, "image_to_data", image_to_data)
    monkeypatch.delenv("OMP_THREAD_LIMIT", raising=False)
    lines = engine(np.zeros((10, 20, 3), np.uint8))
    assert seen == {"limit": "1", "config": "--psm 6", "lang": "eng", "size": (40, 20)}
    assert "OMP_THREAD_LIMIT" not in os.environ
    assert lines == [OCRLine("4321", pytest.approx(0.91))]   # the 0.20 word is dropped


def test_a_missing_tesseract_binary_is_one_line(monkeypatch):
    monkeypatch.setattr(pytesseract.pytesseract, "tesseract_cmd", "/nonexistent/tesseract")
    with pytest.raises(ConfigError) as err:
        OCRReader(engines=["tesseract"])
    msg = str(err.value)
    assert "\n" not in msg and "tesseract" in msg and "/nonexistent/tesseract" in msg
    assert "apt-get install tesseract-ocr" in msg and "evaluator.ocr.engines=rapidocr" in msg


def test_a_missing_tesseract_binary_stops_the_command_with_one_line(monkeypatch, tmp_path, capsys):
    from ulrzoo.cli.privacy import main
    monkeypatch.setattr(pytesseract.pytesseract, "tesseract_cmd", "/nonexistent/tesseract")
    assert main(["evaluator=ocr", "evaluator.ocr.engines=tesseract", f"out={tmp_path / 'o'}"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and "apt-get install tesseract-ocr" in err[0]


@pytest.mark.parametrize("engines", [["rapidocr", "easyocr"], "easyocr", []])
def test_an_unknown_engine_is_one_line_listing_the_choices(engines):
    with pytest.raises(ConfigError) as err:
        OCRReader(engines=engines)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("evaluator.ocr.engines=") and "choose from rapidocr, tesseract" in msg
    if engines:
        assert "easyocr" in msg
