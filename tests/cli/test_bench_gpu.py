"""`ulrzoo bench gpu=true` (old: `python -m ulrzoo.bench --gpu`), the GPU check of issue #27 (item 4), run here on
the CPU (device=cpu scale=quick, one timed call each) for its structure: what gpu.json holds, the GPU-hours
recomputed from the zoo file and the configs, the budget, and the error without a CUDA device."""

from __future__ import annotations

import contextlib
import io
import json
import math

import pytest
import torch
import yaml

from ulrzoo.cli import bench
from ulrzoo.config.compose import compose

from helpers.paths import REPO

SUNRGBD_TRAIN = 9000   # the paper's SUN RGB-D split (9000/668/667), which `ulrzoo prepare sunrgbd` makes by default
QUICK = ["gpu=true", "device=cpu", "scale=quick", "repeats=1", "warmup=0", "steps=1"]


def _bench(args: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = bench.main(args)
    return status, out.getvalue()


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    """(exit status, printed text, gpu.json) of one quick CPU run of the check."""
    out = tmp_path_factory.mktemp("bench-gpu")
    status, printed = _bench([*QUICK, f"out={out}"])
    return status, printed, json.loads((out / "gpu.json").read_text())


def test_it_exits_0_and_prints_every_part(checked):
    status, printed, results = checked
    assert status == 0, printed
    assert results["device"] == "cpu" and results["scale"] == "quick" and results["torch"] == torch.__version__
    assert results["command"].startswith("ulrzoo bench " + " ".join(QUICK) + " out=")
    assert results["device_name"] == bench.cpu_description() and results["device_name"] in printed.splitlines()[0]
    for line in ("ours      paper-shaped", "native    native", "training step of Ours (batch 8 at 64, fp32)",
                 "Table 3 at scale quick (9000 train images)", "CUDA forward test: ", "results: "):
        assert line in printed


def test_both_models_are_timed_at_fp32_and_bf16(checked):
    _, printed, results = checked
    assert set(results["inference"]) == {"ours", "native"}
    assert results["inference"]["ours"]["arch"] == "paper-shaped" and results["inference"]["native"]["arch"] == "native"
    for row in results["inference"].values():
        assert row["fp32"] > 0 and row["bf16"] > 0 and row["params_m"] > 0
    assert "distillation changes only its training" in results["inference_note"]
    assert results["inference_note"] in printed


def test_the_training_step_has_its_time_and_peak_memory(checked):
    _, _, results = checked
    step = results["train_step"]
    assert step["ms"] > 0 and step["batch"] == 8 and step["hr"] == 64 and step["steps"] == 1
    assert step["peak_memory_mb"] > 0 and "peak RSS" in step["peak_memory"]   # CPU: the process's, labelled so
    assert step["afe"].startswith("TimmFeatures") and not step["afe_stand_in"]   # quick: afe=timm stands in


def _steps(overrides: list[str]) -> int:
    cfg = compose([*overrides, "scale=quick"])
    per_epoch = min(math.ceil(SUNRGBD_TRAIN / cfg.scale.batch_size), cfg.scale.limit_train_batches)
    return int(cfg.pipeline.max_epochs) * per_epoch


def test_the_gpu_hours_are_table3s_steps_at_the_step_time(checked):
    """Recomputed from baselines/zoo.yaml and the composed configs: each table3 entry's own epochs, and the
    sr_pretrain stage once (the PP-384 entries are the hr_seg stages; PP and SR+PP train nothing themselves)."""
    _, _, results = checked
    table3 = [e for e in yaml.safe_load((REPO / "baselines" / "zoo.yaml").read_text())["entries"]
              if "table3" in e["tables"]]
    expected = {e["name"]: _steps(e["overrides"]) for e in table3} | {"sr_pretrain stage": _steps(["+pipeline=sr_pretrain"])}
    hours = results["table3"]
    assert {r["run"]: r["steps"] for r in hours["runs"]} == expected
    assert expected["pp-deep"] == 0 and expected["ours"] == 2 * 40 and expected["pp384-sam"] == 80 * 40
    assert hours["train_images"] == SUNRGBD_TRAIN and hours["step_ms"] == results["train_step"]["ms"]
    assert hours["steps"] == sum(expected.values())
    assert hours["gpu_hours"] == pytest.approx(sum(expected.values()) * results["train_step"]["ms"] / 3.6e6)
    assert "costed at Ours' measured step time" in hours["note"]


def test_the_cuda_forward_test_is_recorded(checked):
    _, printed, results = checked
    test = results["cuda_forward_test"]
    if torch.cuda.is_available():
        assert test["status"] == "passed" and test["passed"] >= 1
    else:
        assert test["status"] == "skipped" and test["skipped"] >= 1 and test["passed"] == test["failed"] == 0
        assert "needs a CUDA device" in test["detail"] and "CUDA forward test: skipped (needs a CUDA device" in printed


def test_device_cuda_without_cuda_is_one_clear_error(monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert bench.main(["gpu=true"]) == 2
    error = capsys.readouterr().err.strip()
    assert error == ("error: device=cuda: no CUDA device is visible (torch.cuda.is_available() is false); run this "
                     "on a GPU machine, or give device=cpu to check the command's structure on this CPU")


def test_a_spent_budget_skips_every_part(tmp_path):
    status, printed = _bench([*QUICK, "budget_s=0", f"out={tmp_path}"])
    results = json.loads((tmp_path / "gpu.json").read_text())
    assert status == 0, printed
    for part in (*results["inference"].values(), results["train_step"], results["cuda_forward_test"]):
        assert part["skipped"].startswith("budget_s=0 was spent") and "seconds" not in part
    assert results["table3"] == {"skipped": "needs the training step's time, which was not measured"}
    assert "training step of Ours: budget_s=0 was spent" in printed


def test_the_old_gpu_flag_is_gpu_true():
    assert bench.ARGS.split(["--gpu", "device=cpu"]) == bench.ARGS.split(["gpu=true", "device=cpu"])
    assert bench.ARGS.old_flags["--gpu"] == "gpu=true"
