"""A run's self-describing weights.pt: rebuilt by ulrzoo.checkpoint, predicted on, evaluated zero-shot.

One tiny real run (FJL x DeepLab, 32 px) is shared by the file; eval on its own test split must give
its own test metrics back, which checks that the rebuilt networks and degradation are the trained ones.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from conftest import tiny_cfg
from ulrzoo.checkpoint import RUN_FORMAT, CheckpointFormatError, load_checkpoint
from ulrzoo.config import ConfigError
from ulrzoo.data.degrade import Degradation, resize
from ulrzoo.eval import evaluate
from ulrzoo.io import atomic_torch_save, safe_torch_load
from ulrzoo.predict import load_predictor
from ulrzoo.run import execute

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    cfg, over = tiny_cfg("fjl", "deeplab", root, "zoo=fjl-deep")
    results = execute(cfg, root / "run", over)
    return root / "run", results


def test_weights_file_is_self_describing(trained):
    run_dir, results = trained
    obj = safe_torch_load(run_dir / "weights.pt")
    assert obj["format"] == RUN_FORMAT
    assert obj["run"]["zoo"] == "fjl-deep" and obj["run"]["overrides"] == results["run"]["overrides"]
    assert obj["config"]["degrade"]["lr_size"] == 16 and obj["config"]["scale"]["hr"] == 32
    model = load_checkpoint(run_dir)  # the folder resolves to its weights.pt
    assert (model.format, model.pipeline, model.seg_name, model.hr_size, model.lr_size, model.sr_in) == \
        (RUN_FORMAT, "fjl", "deeplab", 32, 16, 8)
    for name, part in (("sr", model.sr), ("seg", model.seg)):
        for key, value in part.state_dict().items():
            torch.testing.assert_close(value, obj[name][key], rtol=0, atol=0)
        assert not part.training


def test_eval_on_the_runs_own_test_split_reproduces_its_test_metrics(trained, tmp_path):
    run_dir, results = trained
    out = evaluate(run_dir, ["data.splits.test=4"], out=tmp_path / "eval", device="cpu")
    for key in ("mIoU", "mAcc", "pixel_acc", "fwIoU", "ARI", "covering", "BF", "psnr", "ssim", "MPICD"):
        assert out["test"][key] == pytest.approx(results["test"][key], abs=1e-9), key
    written = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert written["test"]["per_class_iou"] == results["test"]["per_class_iou"]  # NaN classes are null in both
    assert written["eval"]["data"] == "synthetic" and written["eval"]["format"] == RUN_FORMAT
    assert written["run"]["zoo"] == "fjl-deep" and written["test"]["images"] == 4
    assert written["eval"]["degradation"] == repr(Degradation(16, "bicubic", True))


def test_eval_refuses_overrides_that_change_the_model(trained, tmp_path):
    with pytest.raises(ConfigError, match="degradation and sizes are the model's own"):
        evaluate(trained[0], ["degrade.lr_size=8"], out=tmp_path)
    with pytest.raises(ConfigError, match="model's own"):
        evaluate(trained[0], ["scale.hr=64"], out=tmp_path)


def _rgb(h, w, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_predict_uses_the_runs_own_degradation(trained):
    run_dir, _ = trained
    predictor = load_predictor(run_dir)
    model = predictor.model
    image = _rgb(40, 48)
    result = predictor.predict(image)
    # independent chain: centre 40x40 square, PIL bicubic to the run's HR size 32, the run's degradation
    square = Image.fromarray(image[:, 4:44]).resize((32, 32), Image.BICUBIC)
    hr = torch.from_numpy(np.array(square)).permute(2, 0, 1).float() / 255
    lr = Degradation(16, "bicubic", True)(hr)
    np.testing.assert_array_equal(result["lr"], (lr * 255).round().byte().permute(1, 2, 0).numpy())
    with torch.no_grad():
        logits = model.seg(model.sr(resize(lr[None], 8, "bicubic")))
    np.testing.assert_allclose(result["logits"], logits[0].numpy(), atol=1e-5)
    np.testing.assert_array_equal(result["pred"], logits[0].argmax(0).numpy())
    assert result["pred"].shape == (32, 32)


def test_predict_takes_a_native_ulr_frame_as_it_is(trained):
    predictor = load_predictor(trained[0])
    frame = _rgb(16, 16, seed=3)
    result = predictor.predict(frame)
    np.testing.assert_array_equal(result["lr"], frame)
    np.testing.assert_allclose(result["gen_input"], resize(torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255,
                                                           8, "bicubic")[0].numpy(), atol=1e-6)


def test_unloadable_files_say_what_they_are(trained, tmp_path):
    run_dir, _ = trained
    with pytest.raises(CheckpointFormatError, match="Lightning training checkpoint"):
        load_checkpoint(run_dir / "checkpoints" / "best.ckpt")
    old = atomic_torch_save(tmp_path / "old.pt", {k: v for k, v in safe_torch_load(run_dir / "weights.pt").items()
                                                 if k in ("sr", "seg")})
    with pytest.raises(CheckpointFormatError, match="no config inside"):
        load_checkpoint(old)
    with pytest.raises(FileNotFoundError, match="without weights.pt"):
        load_checkpoint(tmp_path)
    broken = dict(safe_torch_load(run_dir / "weights.pt"))
    broken["seg"] = {k: v for i, (k, v) in enumerate(broken["seg"].items()) if i}
    with pytest.raises(CheckpointFormatError, match="seg weights do not fit"):
        load_checkpoint(atomic_torch_save(tmp_path / "broken.pt", broken))


def test_eval_cli(trained, tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "ulrzoo.eval", *args], cwd=REPO, capture_output=True,
                              text=True, timeout=300)

    done = run(f"ckpt={trained[0]}", "data.splits.test=2", f"out={tmp_path / 'e'}", "device=cpu")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == f"results: {tmp_path / 'e' / 'results.json'}"
    assert json.loads((tmp_path / "e" / "results.json").read_text())["test"]["images"] == 2
    assert run("data=synthetic").returncode == 2            # no ckpt=
    missing = run(f"ckpt={tmp_path / 'nope.pt'}")
    assert missing.returncode == 1 and "nope.pt" in missing.stderr
