"""`ulrzoo bench deploy=true` (old: `python -m ulrzoo.bench --deploy`) as the README gives it, and the bench's
settings checks (issue #26: bad 8 and the bench's weak cases)."""

from __future__ import annotations

import json

import pytest
import torch

from ulrzoo.cli import bench
from ulrzoo.config.compose import choices
from ulrzoo.report.deploy import lead_rows, lead_text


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
    test_frames = len(bench._frames(bench.random_model("quick")[0], "test", 8))
    for r in random:    # random weights: the agreement on (at most 8) synthetic test frames, no mIoU
        assert r["images"] == test_frames >= 1 and "mIoU" not in r and 0.9 <= r["label_agreement"] <= 1.0
    assert random[0]["label_agreement"] == 1.0   # eager fp32 against itself
    printed = capsys.readouterr().out
    assert printed.count("onnx         int8") == 2 and f"results: {out / 'results.json'}" in printed
    leads = [line for line in printed.splitlines() if line.startswith("lead, ")]
    assert leads == [f"lead, {lead_text(r)}" for r in lead_rows(rows)] and len(leads) == 2


def test_the_lead_is_the_fastest_backend_that_keeps_the_labels():
    def r(model, backend, fps, agreement):
        return {"model": model, "scale": "medium", "backend": backend, "precision": "fp32", "fps": fps,
                "threads": 2, "label_agreement": agreement}
    rows = [r("a", "eager", 10.0, 1.0), r("a", "onnx", 30.0, 0.999), r("a", "int8", 50.0, 0.98),
            r("b", "eager", 5.0, 1.0), r("b", "onnx", 4.0, 1.0), r("c", "eager", 9.0, None)]
    assert [(x["model"], x["backend"]) for x in lead_rows(rows)] == [("a", "onnx"), ("b", "eager")]
    assert [x["backend"] for x in lead_rows(rows, min_agreement=0.95)] == ["int8", "eager"]
    assert lead_text(rows[1]) == ("a [medium]: onnx fp32, 30.00 frames/s on 2 thread(s), labels 99.90% = fp32 "
                                  "(the fastest that keeps >= 99.5%)")


def test_a_trained_models_row_is_named_by_its_entry_and_what_it_changed():
    zoo_run = ["+pipeline=ours", "+seg=deeplab", "sr=rrdb_native", "zoo=ours-native", "scale=medium", "seed=0",
               "paths.output_dir=/tmp/o"]
    assert bench._model_name({"zoo": "ours-native", "overrides": zoo_run}, "x") == "ours-native"
    assert bench._model_name({"zoo": "ours-native", "overrides": [*zoo_run, "pipeline.max_epochs=8"]}, "x") == \
        "ours-native (pipeline.max_epochs=8)"
    assert bench._model_name({"zoo": None, "pipeline": "ours_teacher"}, "/c/ours_teacher-ab12") == "ours_teacher"
    assert bench._model_name({}, "/runs/r1/weights.pt") == "weights.pt"
