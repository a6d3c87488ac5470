"""The report's privacy tables (1, 7, 10, attack, calibration) and Table 8's P-non column, from hand-written
privacy evaluation results; the paper's numbers are typed here from the paper (Tables 1, 7, 10), not read
from the code under test."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

from ulrzoo.cli.report import main

from helpers.markdown import cell


def pn(value, n=10):
    return {"p_non": value, "n": n, "leaked": round((1 - value) * n), "skipped": 0}


def privacy_block(run_folder: Path) -> dict:
    def per(v):
        return {"all": pn(v), "face": pn(v, 4), "debit_card": pn(v, 2), "passport": pn(v, 2), "private_chat": pn(v, 2)}
    raw = [{"key": f"raw{r}", "source": "raw", "resolution": r, "model": None, "model_dir": None,
            "p_non": {"vlm/original": per(v), "vlm/readability": per(v + .05), "offline": per(v + .1)}}
           for r, v in ((384, .1), (32, .5), (16, .7), (8, .8))]
    sr = {"key": "sr16[ours]", "source": "sr", "resolution": 16, "model": str(run_folder / "weights.pt"),
          "model_dir": str(run_folder), "p_non": {"vlm/readability": per(.9), "offline": per(.95)},
          "segmentation": {"mIoU": 0.125, "mAcc": 0.25, "n": 10}}
    attack = {"key": "attack16[a]", "source": "attack", "resolution": 16, "model": "att", "model_dir": "att",
              "p_non": {"offline": per(.6)}}
    return {"set": {"data": "privacy_synthetic", "n": 10}, "show": "bicubic", "rows": [*raw, sr, attack],
            "rules": {"ocr": "r1", "face": "r2", "vlm": "r3"},
            "calibration": {"offline": {"recall_384": 0.5, "n": 10}, "vlm/readability": {"recall_384": .85, "n": 10}}}


def fake_ours16(folder: Path) -> Path:
    folder.mkdir(parents=True)
    results = {"run": {"pipeline": "ours", "seg": "deeplab", "scale": "quick", "seed": 0, "data": "synthetic",
                       "zoo": "ours", "is_stage": False, "overrides": ["+pipeline=ours", "+seg=deeplab"]},
               "test": {"mIoU": 0.2, "mAcc": 0.3}}
    (folder / "results.json").write_text(json.dumps(results))
    return folder


def report(*dirs, out):
    buf_out, buf_err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        rc = main([*map(str, dirs), f"out={out}"])
    return rc, buf_err.getvalue()


def test_privacy_tables_beside_the_paper_and_table8_p_non(tmp_path):
    run = fake_ours16(tmp_path / "runs" / "ours16")
    ev = tmp_path / "privacy"
    ev.mkdir()
    (ev / "results.json").write_text(json.dumps({"privacy": privacy_block(run)}))
    rc, err = report(tmp_path / "runs", ev, out=tmp_path / "rep")
    assert rc == 0, err
    t = tmp_path / "rep" / "tables"
    t1 = (t / "table1.md").read_text()
    assert cell(t1, "VLM, readability-aware prompt", "384px") == "0.1500"
    assert cell(t1, "VLM, readability-aware prompt", "384px paper") == "0.2692"      # paper Table 1
    assert cell(t1, "VLM, original prompt", "8px paper") == "0.6615"
    assert cell(t1, "offline readers (OCR or face)", "16px") == "0.8000"
    assert cell(t1, "offline readers (OCR or face)", "16px paper") == "—"
    assert "recall 0.500 at 384" in t1 and "means little" in t1                        # calibration warning
    t7 = (t / "table7.md").read_text()
    assert cell(t7, "VLM, readability-aware prompt", "from 16px") == "0.9000"
    assert cell(t7, "VLM, readability-aware prompt", "from 16px paper") == "1.0000"   # paper Table 7
    t10 = (t / "table10.md").read_text()
    assert cell(t10, "VLM, readability-aware prompt @ 32px", "face paper") == "0.5166"  # paper Table 10
    assert cell(t10, "VLM, original prompt @ 16px", "passport paper") == "0.5625"
    assert cell(t10, "VLM, original prompt @ 16px", "face") == "0.7000"
    ta = (t / "privacy_attack.md").read_text()
    assert cell(ta, "offline readers (OCR or face)", "from 16px") == "0.6000"
    # Table 8: the run's P-non is the readability-aware VLM's (the paper's choice) from the SR row.
    t8 = (t / "table8.md").read_text()
    assert cell(t8, "Ours", "P-non") == "0.9000" and cell(t8, "Ours", "P-non paper") == "1.0000"
    assert "vlm/readability" in t8
    # ... and its mIoU / mAcc are zero-shot on the same privacy set (as the paper's), not its own test split's .2/.3
    assert cell(t8, "Ours", "mIoU") == "0.1250" and cell(t8, "Ours", "mAcc") == "0.2500"
    assert cell(t8, "Ours", "mIoU paper") == "0.2719"
    assert (tmp_path / "rep" / "figures" / "privacy.png").stat().st_size > 0


def test_a_privacy_evaluation_alone_makes_a_report(tmp_path):
    ev = tmp_path / "privacy"
    ev.mkdir()
    (ev / "results.json").write_text(json.dumps({"privacy": privacy_block(tmp_path / "nowhere")}))
    rc, err = report(ev, out=tmp_path / "rep")
    assert rc == 0, err
    assert "privacy examples skipped" in err
    cal = (tmp_path / "rep" / "tables" / "privacy_calibration.md").read_text()
    assert cell(cal, "VLM, readability-aware prompt", "recall at 384") == "0.8500"


def test_model_rows_of_separate_evaluations_of_one_set_share_a_row(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    for folder, res, value in ((first, 16, .9), (second, 8, .95)):
        folder.mkdir()
        block = {"set": {"data": "privacy_synthetic", "n": 10}, "show": "bicubic", "rules": {}, "calibration": None,
                 "rows": [{"key": f"sr{res}", "source": "sr", "resolution": res, "model": f"m{res}",
                           "p_non": {"offline": {"all": pn(value)}}}]}
        (folder / "results.json").write_text(json.dumps({"privacy": block}))
    rc, err = report(first, second, out=tmp_path / "rep")
    assert rc == 0, err
    t7 = (tmp_path / "rep" / "tables" / "table7.md").read_text()
    assert cell(t7, "offline readers (OCR or face)", "from 16px") == "0.9000"
    assert cell(t7, "offline readers (OCR or face)", "from 8px") == "0.9500"
    # No VLM was run: the paper's VLM rows still show its numbers (paper Table 7), ours a dash.
    assert cell(t7, "VLM, original prompt", "from 16px paper") == "0.6114"
    assert cell(t7, "VLM, original prompt", "from 16px") == "—"
