"""`ulrzoo bench deploy=true` (old: `python -m ulrzoo.bench --deploy`) as the README gives it, and the bench's
settings checks (issue #26: bad 8 and the bench's weak cases)."""

from __future__ import annotations

import json

import pytest
import torch

from ulrzoo.cli import bench
from ulrzoo.config.compose import choices


def _error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("error:") or "Traceback" in line]


@pytest.mark.parametrize("args, message", [
    (["scales=bogus"], "error: scales=bogus: unknown 'bogus'; give a comma-separated list from medium, nav, paper, "
                       "quick"),
    (["--scales", "bogus"], "error: scales=bogus: unknown 'bogus'; give a comma-separated list from medium, nav, "
                            "paper, quick"),
    (["deploy=true", "archs=paper,native"], "error: archs=paper,native: unknown 'paper'; give a comma-separated list "
                                            "from paper-shaped, native"),
    (["threads=-1"], "error: threads=-1: give a whole number of at least 1"),
    (["--deploy", "--threads", "0"], "error: threads=0: give a whole number of at least 1"),
    (["deploy=true", "repeats=0"], "error: repeats=0: give a whole number of at least 1"),
    (["deploy=true", "ckpt=/no/such/run"], "error: ckpt=/no/such/run: no such run folder or model file (a run "
                                           "folder, its weights.pt, or a converted authors' checkpoint)"),
])
def test_bad_bench_settings_are_one_line_and_exit_2(args, message, capsys):
    """Was: a traceback for each (KeyError, a torch error, FileNotFoundError), after minutes of work for some."""
    assert bench.main(args) == 2
    assert _error_lines(capsys.readouterr().err) == [message]


@pytest.mark.parametrize("scale", sorted(choices("scale")))
@pytest.mark.parametrize("arch", sorted(bench.DEPLOY_ARCHS))
def test_the_random_weight_model_builds_at_every_scale(scale, arch):
    """Was: KeyError 'afe' at quick and medium (Ours' AFE there is the hr_seg stage's segmenter, which the bench
    has not got) before any ckpt= was read. The deployed network needs no AFE: it is built without one."""
    cfg, model = bench.random_model(scale, arch)
    assert model.input_shape == (16, 16, 3) and model.outputs == ("labels", "logits")
    assert int(cfg.scale.hr) == {"quick": 64, "nav": 64, "medium": 128, "paper": 384}[scale]
    if scale == "quick":   # the others are CPU-heavy: built, not run
        labels, logits = model(torch.zeros(1, 16, 16, 3, dtype=torch.uint8))
        assert labels.shape == (1, 64, 64) and logits.shape == (1, 14, 64, 64)


def test_bench_deploy_runs_its_quick_form_with_a_trained_model(model_file, tmp_path, capsys):
    """README: `ulrzoo bench deploy=true ckpt=RUN threads=1 out=DIR scales=quick`, one architecture, 1 frame timed."""
    ckpt = model_file(tmp_path / "run", "fjl", "scale.sr_in=16", "scale.hr=64")   # quick's sizes and bicubic skip
    out = tmp_path / "bench"
    assert bench.main(["deploy=true", f"ckpt={ckpt}", "threads=1", f"out={out}", "scales=quick",
                       "archs=paper-shaped", "repeats=1"]) == 0, capsys.readouterr().err
    rows = json.loads((out / "results.json").read_text())["deploy"]["rows"]
    backends = [(r["backend"], r["precision"]) for r in rows]
    assert backends == list(bench.DEPLOY_BACKENDS) * 2
    random, trained = rows[:6], rows[6:]
    assert {r["model"] for r in random} == {"ours (paper-shaped, random weights)"} and random[0]["scale"] == "quick"
    assert all(r["ckpt"] == str(ckpt) and r["ms"] > 0 for r in trained)
    for r in trained:   # every fp32 backend agrees with eager on the trained model's test split; int8 nearly
        assert r["label_agreement"] == 1.0 if r["precision"] == "fp32" else r["label_agreement"] >= 0.9
    printed = capsys.readouterr().out
    assert printed.count("onnx         int8") == 2 and f"results: {out / 'results.json'}" in printed
