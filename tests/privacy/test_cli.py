"""`ulrzoo privacy` end to end with a real (tiny) trained run as ckpt=: its SR rows, zero-shot
segmentation on the set's labels, the results block, and that nothing is written outside out=."""

import json

import pytest

from ulrzoo.cli.privacy import main
from ulrzoo.train.run import execute


@pytest.mark.slow   # trains a tiny Ours run (three stages), ~1 min on a free core
def test_ckpt_rows_and_results_block(tmp_path, tiny_cfg, capsys):
    cfg, over = tiny_cfg("ours", "deeplab", tmp_path, "degrade.lr_size=8")
    run_dir = tmp_path / "run"
    execute(cfg, run_dir, over)
    capsys.readouterr()
    out = tmp_path / "ev"
    before = {p for p in tmp_path.rglob("*") if "ev" not in p.parts}
    assert main(["data.num=8", "evaluator=ocr,face", "resolutions=384,8", f"ckpt={run_dir}", f"out={out}"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == f"results: {out / 'results.json'}"
    block = json.loads((out / "results.json").read_text())["privacy"]
    keys = [r["key"] for r in block["rows"]]
    assert keys == ["raw384", "raw8", "sr8[run]"]
    sr = block["rows"][2]
    assert sr["model_dir"] == str(run_dir.resolve()) and 0 <= sr["segmentation"]["mIoU"] <= 1
    assert sr["segmentation"]["n"] == 8
    # 8 images in the paper's proportions: round(8 * 28/130) = round(8 * 32/130) = round(8 * 27/130) = 2, face the rest
    assert block["set"]["categories"] == {"face": 2, "debit_card": 2, "passport": 2, "private_chat": 2}
    # Per-image verdicts name every image, and the offline P-non is the share of images without a leak.
    images = block["images"]["raw384"]
    leaks = [v["offline"]["leak"] for v in images]
    assert block["rows"][0]["p_non"]["offline"]["all"]["p_non"] == pytest.approx(1 - sum(leaks) / len(leaks))
    assert {p for p in tmp_path.rglob("*") if "ev" not in p.parts} == before     # nothing written elsewhere
