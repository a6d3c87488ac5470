"""The report's privacy tables (1, 7, 10, attack, calibration, paired comparisons, private regions) and Table 8's
P-non column, from hand-written privacy evaluation results; the paper's numbers are typed here from the paper
(Tables 1, 7, 10), not read from the code under test."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

from ulrzoo.cli.report import main
from ulrzoo.report.collect import PrivacyResult, Stat
from ulrzoo.report.privacy import privacy_tables
from ulrzoo.report.tables import Cell, Column, Row, Table
from ulrzoo.report.writers import CSV_FIELDS, to_csv, to_latex, to_markdown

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
    assert cell(t1, "offline readers (any)", "16px") == "0.8000"
    assert cell(t1, "offline readers (any)", "16px paper") == "—"
    assert "recall 0.500 at 384" in t1 and "means little" in t1                        # calibration warning
    t7 = (t / "table7.md").read_text()
    assert cell(t7, "VLM, readability-aware prompt", "from 16px") == "0.9000"
    assert cell(t7, "VLM, readability-aware prompt", "from 16px paper") == "1.0000"   # paper Table 7
    t10 = (t / "table10.md").read_text()
    assert cell(t10, "VLM, readability-aware prompt @ 32px", "face paper") == "0.5166"  # paper Table 10
    assert cell(t10, "VLM, original prompt @ 16px", "passport paper") == "0.5625"
    assert cell(t10, "VLM, original prompt @ 16px", "face") == "0.7000"
    ta = (t / "privacy_attack.md").read_text()
    assert cell(ta, "offline readers (any)", "from 16px") == "0.6000"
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
    assert cell(t7, "offline readers (any)", "from 16px") == "0.9000"
    assert cell(t7, "offline readers (any)", "from 8px") == "0.9500"
    # No VLM was run: the paper's VLM rows still show its numbers (paper Table 7), ours a dash.
    assert cell(t7, "VLM, original prompt", "from 16px paper") == "0.6114"
    assert cell(t7, "VLM, original prompt", "from 16px") == "—"


# --- The schema of issue 24: intervals, more readers, output sizes, private-region figures, paired comparisons.

def pnci(value, n, low, high):
    return {**pn(value, n), "ci95": [low, high]}


def readers(v, n=43):
    """Every offline reader's P-non (whole set only) at v, with a hand-made interval."""
    names = ("ocr", "ocr/rapidocr", "ocr/tesseract", "face", "face_id", "offline")
    return {name: {"all": pnci(v, n, max(v - .15, 0.0), min(v + .12, 1.0))} for name in names}


def issue24_block(vlm: bool = False) -> dict:
    raw = [{"key": f"raw{r}", "source": "raw", "resolution": r, "model": None, "model_dir": None, "p_non": readers(v)}
           for r, v in ((384, .1), (32, .5), (16, .7), (8, .9))]
    raw[1]["p_non"]["face_id"] = {"all": pnci(27 / 43, 43, 0.4785980915968847, 0.7562366099034942)}  # 27 of 43
    raw[1]["regions"] = {"psnr": 20.5, "ssim": 0.61, "n": 72}
    raw[2]["regions"] = {"psnr": 17.25, "ssim": 0.42, "n": 72}
    if vlm:
        raw[0]["p_non"]["vlm/readability"] = {"all": pnci(.2, 43, .1, .3)}
    sr = [{"key": f"sr{r}[ours{r}]", "source": "sr", "resolution": r, "model": f"runs/ours{r}/weights.pt",
           "model_dir": f"runs/ours{r}", "label": f"ours{r}", "output_size": 64, "p_non": readers(.95)}
          for r in (32, 16)]
    sr[0]["regions"] = {"psnr": 19.0, "ssim": 0.55, "n": 72}
    attack = [{"key": f"attack{r}[att{r}]", "source": "attack", "resolution": r, "model": f"att{r}",
               "model_dir": f"att{r}", "label": f"att{r}", "output_size": 384, "p_non": readers(.4)}
              for r in (32, 16)]
    attack[0]["regions"] = {"psnr": 22.0, "ssim": 0.70, "n": 72}     # beats bicubic at 32 on both
    attack[1]["regions"] = {"psnr": 17.5, "ssim": 0.40, "n": 72}     # PSNR only at 16
    comparisons = [
        {"a": "raw32", "b": "sr32[ours32]", "evaluator": "face_id", "n": 43, "a_only": 5, "b_only": 0, "p": 0.0625,
         "verdict": "no difference at alpha 0.05"},
        {"a": "sr32[ours32]", "b": "attack32[att32]", "evaluator": "ocr/tesseract", "n": 29, "a_only": 0,
         "b_only": 9, "p": 0.00390625, "verdict": "b leaks more (p < 0.05)"},
    ]
    return {"set": {"data": "privacy_synthetic", "n": 130}, "show": "bicubic", "rows": [*raw, *sr, *attack],
            "rules": {"ocr": "r1", "face": "r2", "face_id": "r4"}, "comparisons": comparisons,
            "calibration": {"ocr/tesseract": {"recall_384": .7, "n": 58}, "face_id": {"recall_384": .93, "n": 43,
                                                                                     "chance": 1 / 43}}}


def tables_of(block: dict, tmp_path: Path) -> dict[str, Table]:
    return {t.name: t for t in privacy_tables([PrivacyResult(tmp_path, block)])}


def test_a_p_non_cell_shows_its_wilson_interval_in_markdown_latex_and_csv(tmp_path):
    t1 = tables_of(issue24_block(), tmp_path)["table1"]
    face_id = "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt)"
    md = to_markdown(t1)
    assert cell(md, face_id, "32px") == "0.6279 [0.48, 0.76]"
    assert cell(md, face_id, "32px paper") == "—" and cell(md, face_id, "n") == "43"
    assert "0.6279 [0.48, 0.76]" in to_latex(t1)
    rows = list(csv.DictReader(io.StringIO(to_csv(t1))))
    got = next(r for r in rows if r["label"] == face_id and r["metric"] == "r32")
    assert float(got["ours_mean"]) == 27 / 43
    assert float(got["ours_ci95_low"]) == 0.4785980915968847 and float(got["ours_ci95_high"]) == 0.7562366099034942
    assert list(rows[0])[6:10] == ["ours_mean", "ours_std", "ours_ci95_low", "ours_ci95_high"]
    # A VLM row not measured: empty interval columns, the paper's value beside it.
    vlm = next(r for r in rows if r["label"] == "VLM, original prompt" and r["metric"] == "r384")
    assert vlm["ours_ci95_low"] == "" and float(vlm["paper"]) == .0615


def test_tables_without_intervals_keep_their_csv_and_cells():
    table = Table("t", "T", (Column("mIoU", "mIoU"),), [Row("A", None, {"mIoU": Cell(Stat(0.5, 0.01, 2), 0.4)})], "c")
    text = to_csv(table)
    assert text.splitlines()[0] == ",".join(CSV_FIELDS)
    assert cell(to_markdown(table), "A", "mIoU") == "0.5000 ± 0.0100"


def test_reader_rows_are_named_for_what_they_measure_vlm_prompts_first(tmp_path):
    md = to_markdown(tables_of(issue24_block(), tmp_path)["table1"])
    labels = [line.split("|")[1].strip() for line in md.splitlines() if line.startswith("| ") and "method" not in line]
    assert labels == ["VLM, original prompt", "VLM, readability-aware prompt", "OCR, either engine (ground truth)",
                      "OCR, rapidocr", "OCR, Tesseract", "face presence (Haar cascade; akin to the original prompt)",
                      "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt)",
                      "offline readers (any)"]
    assert cell(md, "OCR, Tesseract", "16px") == "0.7000 [0.55, 0.82]"
    # face identity's calibration gives chance (1/N) beside its rank-1 rate at 384
    assert "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt): recall 0.930 at 384 " \
           "(n=43; chance 0.023)" in md
    assert "OCR, Tesseract: recall 0.700 at 384 (n=58) -- it misses secrets" in md
    cal = to_markdown(tables_of(issue24_block(), tmp_path)["privacy_calibration"])
    assert cell(cal, "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt)", "chance (1/N)") \
        == "0.0233"
    assert cell(cal, "OCR, Tesseract", "chance (1/N)") == "—"


def test_model_rows_say_their_output_size(tmp_path):
    tables = tables_of(issue24_block(), tmp_path)
    t7 = to_markdown(tables["table7"])
    assert cell(t7, "OCR, Tesseract (64 px output)", "from 32px") == "0.9500 [0.80, 1.00]"
    # the paper's VLM line holds no output of ours (no VLM ran), so it names no output size
    assert cell(t7, "VLM, readability-aware prompt", "from 16px paper") == "1.0000"
    assert "VLM, readability-aware prompt (64 px output)" not in t7
    assert "16px: runs/ours16/weights.pt (64 px output)" in t7 and "an output of 64 px alone caps" in t7
    ta = to_markdown(tables["privacy_attack"])
    assert cell(ta, "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt) (384 px output)",
                "from 16px") == "0.4000 [0.25, 0.52]"
    assert "caps what can be read" not in ta     # a 384 output is not resized
    block = issue24_block()
    block["rows"][-1]["output_size"] = 128       # the 16 px attacker outputs 128, the 32 px one 384
    ta = to_markdown(tables_of(block, tmp_path)["privacy_attack"])
    assert cell(ta, "offline readers (any) (384 px output from 32px, 128 px output from 16px)", "from 32px") \
        == "0.4000 [0.25, 0.52]"


def test_paired_comparisons_table_names_rows_reader_counts_p_and_verdict(tmp_path):
    table = tables_of(issue24_block(), tmp_path)["privacy_comparisons"]
    assert table.title == "Paired comparisons of rows (McNemar's exact test)"
    md = to_markdown(table)
    row = "raw32 vs sr32[ours32]"
    assert cell(md, row, "evaluator") == "face identity (dlib ResNet, rank-1; akin to the readability-aware prompt)"
    assert [cell(md, row, h) for h in ("n", "leaks in a only", "leaks in b only", "p (two-sided)", "verdict")] == \
        ["43", "5", "0", "0.0625", "no difference at alpha 0.05"]
    other = "sr32[ours32] vs attack32[att32]"
    assert cell(md, other, "evaluator") == "OCR, Tesseract" and cell(md, other, "n") == "29"
    assert cell(md, other, "p (two-sided)") == "0.0039" and cell(md, other, "verdict") == "b leaks more (p < 0.05)"
    rows = list(csv.DictReader(io.StringIO(to_csv(table))))
    p = next(r for r in rows if r["label"] == other and r["metric"] == "p")
    assert float(p["ours_mean"]) == 0.00390625
    assert next(r for r in rows if r["label"] == other and r["metric"] == "verdict")["text"] == "b leaks more (p < 0.05)"
    assert "b leaks more (p < 0.05)" in to_latex(table)
    # an evaluation written before paired tests: an empty table that says why
    old = issue24_block()
    del old["comparisons"]
    empty = tables_of(old, tmp_path)["privacy_comparisons"]
    assert empty.rows == [] and "No comparison" in to_markdown(empty)


def test_private_regions_table_sets_attacker_and_sr_against_bicubic(tmp_path):
    md = to_markdown(tables_of(issue24_block(), tmp_path)["privacy_attack_regions"])
    labels = [line.split("|")[1].strip() for line in md.splitlines() if line.startswith("| ") and "method" not in line]
    assert labels == ["bicubic (raw 32px)", "attacker [att32] from 32px (384 px output)",
                      "SR [ours32] from 32px (64 px output)", "bicubic (raw 16px)",
                      "attacker [att16] from 16px (384 px output)"]
    assert [cell(md, "bicubic (raw 32px)", h) for h in ("n", "PSNR", "SSIM", "PSNR gain", "beats bicubic")] == \
        ["72", "20.50", "0.6100", "—", "—"]
    att = "attacker [att32] from 32px (384 px output)"
    assert [cell(md, att, h) for h in ("PSNR", "SSIM", "PSNR gain", "SSIM gain", "beats bicubic")] == \
        ["22.00", "0.7000", "1.50", "0.0900", "yes (PSNR and SSIM)"]
    assert cell(md, "attacker [att16] from 16px (384 px output)", "beats bicubic") == "PSNR only"
    sr = "SR [ours32] from 32px (64 px output)"
    assert cell(md, sr, "PSNR gain") == "-1.50" and cell(md, sr, "beats bicubic") == "no"
    old = issue24_block()
    for r in old["rows"]:
        r.pop("regions", None)
    assert "No row holds private-region PSNR/SSIM" in to_markdown(tables_of(old, tmp_path)["privacy_attack_regions"])


def test_captions_name_no_judge_model_and_say_when_no_vlm_ran(tmp_path):
    tables = tables_of(issue24_block(), tmp_path)
    for table in tables.values():
        assert "GPT" not in to_markdown(table), table.name
    for name in ("table1", "table7", "table10"):
        assert "the paper's VLM judge (model not named), two prompts" in tables[name].caption
        assert "No VLM was run here: the VLM rows hold the paper's numbers only." in tables[name].caption
    assert "No VLM was run" not in tables["privacy_attack"].caption   # it has no paper VLM rows
    measured = tables_of(issue24_block(vlm=True), tmp_path)
    assert "No VLM was run" not in measured["table1"].caption
    assert cell(to_markdown(measured["table1"]), "VLM, readability-aware prompt", "384px") == "0.2000 [0.10, 0.30]"


def test_the_report_writes_the_new_privacy_tables(tmp_path):
    ev = tmp_path / "privacy"
    ev.mkdir()
    (ev / "results.json").write_text(json.dumps({"privacy": issue24_block()}))
    rc, err = report(ev, out=tmp_path / "rep")
    assert rc == 0, err
    t = tmp_path / "rep" / "tables"
    assert cell((t / "privacy_comparisons.md").read_text(), "raw32 vs sr32[ours32]", "leaks in a only") == "5"
    assert cell((t / "privacy_attack_regions.md").read_text(), "bicubic (raw 16px)", "SSIM") == "0.4200"
    assert (t / "privacy_comparisons.csv").read_text().splitlines()[0].endswith(",text")
