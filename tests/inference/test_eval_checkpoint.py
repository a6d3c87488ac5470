"""A run's self-describing weights.pt: rebuilt by ulrzoo.inference.checkpoint, predicted on, evaluated zero-shot.

One tiny real run (FJL x DeepLab, 32 px) is shared by the file; eval on its own test split must give
its own test metrics back, which checks that the rebuilt networks and degradation are the trained ones.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.config.validation import ConfigError
from ulrzoo.core.io import atomic_torch_save, safe_torch_load
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.sensor import SensorDegradation
from ulrzoo.inference.checkpoint import CheckpointFormatError, load_checkpoint
from ulrzoo.inference.model_file import RUN_FORMAT
from ulrzoo.inference.predict import load_predictor
from ulrzoo.train.evaluate import evaluate
from ulrzoo.train.run import execute

from helpers.paths import REPO


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_cfg):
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


def test_eval_under_the_sensor_model_scores_other_frames_of_the_same_images(trained, tmp_path):
    run_dir, _ = trained
    plain = evaluate(run_dir, ["data.splits.test=4"], out=tmp_path / "plain", device="cpu")
    noisy = evaluate(run_dir, ["data.splits.test=4"], out=tmp_path / "sensor", device="cpu", degrade_test="sensor")
    assert noisy["eval"]["degrade_test"] == "sensor" and noisy["eval"]["data_key"] != plain["eval"]["data_key"]
    assert noisy["eval"]["degradation"] == repr(SensorDegradation(16, 2000.0, 4.0, 2.2, 0))   # conf/degrade/sensor
    assert noisy["eval"]["model_degradation"] == repr(Degradation(16, "bicubic", True))
    assert noisy["test"]["images"] == 4 and noisy["test"]["psnr"] != plain["test"]["psnr"]
    with pytest.raises(ConfigError, match="degrade_test=fog: no .*choose one of area, bicubic, bilinear, sensor"):
        evaluate(run_dir, [], out=tmp_path / "x", degrade_test="fog")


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
        # the SR input: PIL's bicubic 16 -> 8 of the uint8 frame (the chain is 8-bit, as the authors' is)
        small = Image.fromarray((lr * 255).round().byte().permute(1, 2, 0).numpy()).resize((8, 8), Image.BICUBIC)
        logits = model.seg(model.sr(torch.from_numpy(np.array(small)).permute(2, 0, 1)[None].float() / 255))
    np.testing.assert_allclose(result["logits"], logits[0].numpy(), atol=1e-5)
    np.testing.assert_array_equal(result["pred"], logits[0].argmax(0).numpy())
    assert result["pred"].shape == (32, 32)


def test_predict_takes_a_native_ulr_frame_as_it_is(trained):
    predictor = load_predictor(trained[0])
    frame = _rgb(16, 16, seed=3)
    result = predictor.predict(frame)
    np.testing.assert_array_equal(result["lr"], frame)
    upsampled = np.array(Image.fromarray(frame).resize((8, 8), Image.BICUBIC))  # PIL's bicubic, 8-bit: the chain's
    np.testing.assert_allclose(result["gen_input"], upsampled.transpose(2, 0, 1) / 255.0, atol=1e-6)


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
        return subprocess.run([sys.executable, "-m", "ulrzoo", "eval", *args], cwd=REPO, capture_output=True,
                              text=True, timeout=300)

    done = run(f"ckpt={trained[0]}", "data.splits.test=2", f"out={tmp_path / 'e'}", "device=cpu")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == f"results: {tmp_path / 'e' / 'results.json'}"
    assert json.loads((tmp_path / "e" / "results.json").read_text())["test"]["images"] == 2
    assert run("data=synthetic").returncode == 2            # no ckpt=
    missing = run(f"ckpt={tmp_path / 'nope.pt'}")
    assert missing.returncode == 1 and "nope.pt" in missing.stderr


# ---------------------------------------------------------------- an RGB-D model through the one inference path
@pytest.fixture(scope="module")
def rgbd_run(tmp_path_factory, tiny_cfg):
    """A tiny `ours x dformer data.depth=true` run (its segmenter takes the 16x16 depth frame)."""
    root = tmp_path_factory.mktemp("rgbd")
    cfg, over = tiny_cfg("ours", "dformer", root, "data.depth=true")
    results = execute(cfg, root / "run", over)
    return root / "run", results


def test_eval_of_an_rgbd_run_uses_its_depth_and_reproduces_its_metrics(rgbd_run, tmp_path):
    run_dir, results = rgbd_run
    model = load_checkpoint(run_dir)
    assert model.use_depth and model.pipeline == "ours" and model.seg_name == "dformer"
    out = evaluate(run_dir, ["data.splits.test=4"], out=tmp_path / "eval", device="cpu")
    assert out["eval"]["depth"] is True
    for key in ("mIoU", "mAcc", "pixel_acc", "ARI", "BF"):
        assert out["test"][key] == pytest.approx(results["test"][key], abs=1e-9), key


def test_predict_of_an_rgbd_run_feeds_the_depth_frame(rgbd_run, tmp_path):
    run_dir, _ = rgbd_run
    predictor = load_predictor(run_dir)
    frame = _rgb(16, 16, seed=5)
    near, far = np.full((16, 16), 800, np.uint16), np.full((16, 16), 6000, np.uint16)
    with pytest.raises(ValueError, match="depth"):
        predictor.predict(frame)  # an RGB-D model refuses to run without its depth frame
    a, b = predictor.predict(frame, near), predictor.predict(frame, far)
    assert not np.allclose(a["logits"], b["logits"])  # the depth frame reaches the segmenter
    # the same numbers as the network called by hand on the frame, its 8-bit upsampling and depth (mm / 10 m)
    m = load_checkpoint(run_dir)
    up = np.array(Image.fromarray(frame).resize((8, 8), Image.BICUBIC)).transpose(2, 0, 1)[None] / 255.0
    depth = torch.full((1, 1, 16, 16), 0.08)
    with torch.no_grad():
        sr = m.sr(torch.from_numpy(up).float())
        logits = m.seg(sr, depth=torch.nn.functional.interpolate(depth, size=sr.shape[-2:], mode="bicubic",
                                                                   antialias=True).clamp(0, 1))
    np.testing.assert_allclose(a["logits"], logits[0].numpy(), atol=1e-5)

    # the CLI: a folder of images with depth PNGs paired by stem; a bad file is named, the others written
    images, depths, out = tmp_path / "rgb", tmp_path / "depth", tmp_path / "out"
    images.mkdir(), depths.mkdir()
    for i in range(2):
        Image.fromarray(_rgb(16, 16, seed=i)).save(images / f"f{i}.png")
        Image.fromarray(np.full((16, 16), 1000 * (i + 1), np.uint16)).save(depths / f"f{i}.png")
    (images / "broken.png").write_bytes(b"not a png")
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", "predict", f"ckpt={run_dir}", f"input={images}",
                           f"out={out}", f"depth={depths}"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1 and "broken" in proc.stderr
    assert sorted(p.name for p in out.glob("*_pred.png")) == ["f0_pred.png", "f1_pred.png"]
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", "predict", f"ckpt={run_dir}", f"input={images}",
                           f"out={tmp_path / 'out2'}"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1 and "depth=" in proc.stderr


def test_predict_on_an_hr_segmenter_upsamples_the_ulr_frame_as_pp_does(tiny_cfg, tmp_path):
    """The hr_seg stage was trained on HR images: a 16x16 frame goes through the PP contract (bicubic up to
    the HR size, then the segmenter), never straight into the segmenter at 16x16."""
    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path)
    run_dir = tmp_path / "run"
    execute(cfg, run_dir, over)
    predictor = load_predictor(run_dir)
    frame = _rgb(16, 16, seed=7)
    result = predictor.predict(frame)
    assert result["pred"].shape == (32, 32)  # the output size of the run, not the frame's
    m = load_checkpoint(run_dir)
    x = torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        up = torch.nn.functional.interpolate(x, size=(32, 32), mode="bicubic", antialias=True).clamp(0, 1)
        logits = m.seg(up)
    np.testing.assert_allclose(result["logits"], logits[0].numpy(), atol=1e-5)
