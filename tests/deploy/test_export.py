"""Export and deployment backends (ulrzoo.deploy, ulrzoo export, predict backend=...).

The references are independent of the code under test: PIL's own resize for the in-graph upsampling, the
eager ULRModel for every backend's outputs, and the authors' fixture outputs (slow test) for the converted
checkpoint.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.deploy import parity as parity_module
from ulrzoo.deploy.export import export
from ulrzoo.deploy.formats import FORMATS, EagerRunner, FrameInputError, export_file, load_runner
from ulrzoo.deploy.frame_model import FrameModel, frame_model
from ulrzoo.deploy.parity import load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.predict import load_predictor
from ulrzoo.inference.ulr2ss import convert_ulr2ss
from ulrzoo.train.run import execute

from helpers.ulr2ss import FIXTURE, needs_fixture, stand_in_weights


@pytest.fixture(scope="module")
def run(tmp_path_factory, tiny_cfg):
    """A trained tiny FJL run whose SR input (32) differs from the frame (16): the graph upsamples."""
    root = tmp_path_factory.mktemp("deploy")
    cfg, over = tiny_cfg("fjl", "deeplab", root, "zoo=fjl-deep", "scale.hr=64", "scale.sr_in=32",
                         "data.splits.test=6", "data.splits.train=12", "scale.limit_train_batches=4")
    execute(cfg, root / "run", over)
    return root / "run"


@pytest.fixture(scope="module")
def loaded(run):
    return load_checkpoint(run)


@pytest.fixture(scope="module")
def frames(loaded):
    return load_split(loaded, "test").frames


def test_in_graph_upsampling_is_pils_bicubic_on_8_bits(loaded, frames):
    model = frame_model(loaded)
    assert model.upsample and loaded.model.sr_in_size == 32
    ours = model.network_input(torch.from_numpy(frames)).mul(255).round().to(torch.uint8).permute(0, 2, 3, 1)
    pil = np.stack([np.asarray(Image.fromarray(f).resize((32, 32), Image.BICUBIC)) for f in frames])
    assert np.array_equal(ours.numpy(), pil)


@pytest.fixture(scope="module")
def exported(loaded, tmp_path_factory):
    """Each format's file of the run, with every output (written once for the tests below)."""
    folder, model = tmp_path_factory.mktemp("exported"), frame_model(loaded, ("labels", "logits", "sr"))
    return {fmt: export_file(model, fmt, folder / f"model{FORMATS[fmt]}", source=str(loaded.path)) for fmt in FORMATS}


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_every_format_matches_eager(loaded, frames, exported, fmt):
    runner = load_runner(exported[fmt])
    assert runner.meta["outputs"] == ["labels", "logits", "sr"] and runner.meta["input_shape"] == ["batch", 16, 16, 3]
    got = run_batches(runner, frames, batch=4)      # batches of 4 and 2: the batch axis is free
    with torch.no_grad():                            # the reference: the eager ULRModel on predict's input
        sr, logits = loaded.model(torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255)
    assert got["labels"].dtype == np.uint8 and got["labels"].shape == (len(frames), 64, 64)
    assert np.abs(got["logits"] - logits.numpy()).max() <= 1e-4
    assert np.abs(got["sr"] - sr.numpy()).max() <= 1e-4
    assert np.mean(got["labels"] == logits.argmax(1).numpy()) >= 0.9999


@pytest.mark.parametrize("fmt", ["eager", *sorted(FORMATS)])
def test_a_wrong_frame_is_refused_with_the_shape_it_needs(loaded, exported, fmt):
    runner = EagerRunner(frame_model(loaded)) if fmt == "eager" else load_runner(exported[fmt])
    for frame in (np.zeros((1, 16, 16, 3), np.float32), np.zeros((1, 3, 16, 16), np.uint8),
                  np.zeros((1, 32, 32, 3), np.uint8)):
        with pytest.raises(FrameInputError, match=r"uint8 frames of shape \(batch, 16, 16, 3\).*got"):
            runner(frame)


def test_int8_is_calibrated_and_agrees_within_the_stated_bar(loaded, frames, tmp_path):
    model = frame_model(loaded, ("labels", "logits"))
    fp32 = export_file(model, "onnx", tmp_path / "m.onnx")
    calibration = load_split(loaded, "train", limit=8).frames
    int8 = load_runner(quantize_int8(fp32, tmp_path / "m8.onnx", calibration))


    ops = {n.op_type for n in onnx.load(str(tmp_path / "m8.onnx")).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert int8.meta["precision"]["calibration_frames"] == 8
    reference, got = run_batches(EagerRunner(model), frames), run_batches(int8, frames)
    # Bars for a tiny, barely trained model: its logits are close together, so int8's error is set against their
    # spread (measured 2026-12-18 under the quick recipe: 1.03 of 7.96, 75% equal labels; the earlier lr 1e-4
    # model gave < 1.0 and >= 90%). A quantization with wrong scales misses them.
    error = np.abs(reference["logits"] - got["logits"]).max()
    assert 0 < error < 0.25 * np.ptp(reference["logits"])
    assert np.mean(reference["labels"] == got["labels"]) >= 0.6


def test_export_checks_parity_and_writes_only_when_it_holds(run, tmp_path, monkeypatch):
    out = tmp_path / "m.onnx"
    result = export(str(run), "onnx", out)
    assert result["parity"] is True and out.is_file()
    recorded = json.loads((tmp_path / "m.onnx.parity.json").read_text())
    assert recorded["images"] == 6 and recorded["label_agreement"] >= 0.9999 and recorded["max_logit_diff"] <= 1e-4
    monkeypatch.setattr(parity_module, "LOGIT_TOLERANCE", -1.0)   # a bar no export can meet
    refused = tmp_path / "refused.onnx"
    assert export(str(run), "onnx", refused)["parity"] is False
    assert not refused.exists() and not list(tmp_path.glob(".refused*"))


def test_export_cli_prints_the_parity(run, tmp_path):
    out = tmp_path / "m.ts"
    proc = subprocess.run([sys.executable, "-m", "ulrzoo", "export", f"ckpt={run}", "format=torchscript", f"out={out}",
                           "outputs=labels"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "labels equal 100.0000%" in proc.stdout and "not exported (labels only)" in proc.stdout
    assert load_runner(out).meta["outputs"] == ["labels"]
    bad = subprocess.run([sys.executable, "-m", "ulrzoo", "export", f"ckpt={run}", "format=onnx", f"out={tmp_path}/m.ts"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "ends in .onnx" in bad.stderr


@pytest.mark.parametrize("backend, precision", [("onnx", "fp32"), ("pt2", "fp32"), ("eager", "bf16"),
                                                ("onnx", "int8")])
def test_predict_runs_any_backend_with_the_eager_labels(run, backend, precision, tmp_path, monkeypatch):
    monkeypatch.setenv("ULRZOO_CACHE", str(tmp_path / "cache"))
    image = np.random.default_rng(0).integers(0, 256, (90, 120, 3), dtype=np.uint8)
    eager = load_predictor(run)(image)
    other = load_predictor(run, "cpu", backend, precision)(image)
    assert np.array_equal(other["lr"], eager["lr"])
    agreement = np.mean(other["pred"] == eager["pred"])
    assert agreement == 1.0 if precision == "fp32" else agreement >= 0.9
    if backend != "eager":   # exported once, into the cache
        assert len(list((tmp_path / "cache" / "deploy").rglob(f"*{FORMATS[backend]}"))) >= 1


def test_unusable_combinations_and_files_are_clear_errors(run, loaded, tmp_path):
    with pytest.raises(ConfigError, match="precision=int8 is ONNX Runtime's"):
        load_predictor(run, "cpu", "pt2", "int8")
    with pytest.raises(ConfigError, match="precision=bf16 runs in PyTorch"):
        load_predictor(run, "cpu", "onnx", "bf16")
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="cannot be read as a onnx model"):
        load_runner(broken)
    with pytest.raises(ConfigError, match="not an exported model"):
        load_runner(tmp_path / "model.bin")
    with pytest.raises(ConfigError, match="outputs=labels,depth"):
        FrameModel(loaded.model, 16, ("labels", "depth"))


@pytest.mark.slow
@needs_fixture
def test_onnx_of_the_authors_checkpoint_reproduces_their_outputs(tmp_path):
    """The converted authors' checkpoint (fixture weights) exported to ONNX, fed the 16x16 frame of the fixture
    image: its generator input is their PIL chain exactly, and its labels are their expected outputs."""
    gen_sd, seg_sd = stand_in_weights(0)
    torch.save({"gen_state_dict": gen_sd, "seg_state_dict": seg_sd}, tmp_path / "joint_checkpoint_best.pth")
    converted = load_checkpoint(convert_ulr2ss(tmp_path / "joint_checkpoint_best.pth", tmp_path / "authors.pt"))
    expected = np.load(FIXTURE / "expected_seed0.npz")
    lr = np.asarray(Image.open(FIXTURE / "input.png").convert("RGB").resize((16, 16), Image.BICUBIC))
    model = frame_model(converted, ("labels", "logits", "sr"))
    gen_input = model.network_input(torch.from_numpy(lr[None])).numpy()
    assert np.array_equal(gen_input, expected["gen_input"])      # PIL 384 -> 16 -> 96, in the graph
    runner = load_runner(export_file(model, "onnx", tmp_path / "authors.onnx"))
    out = runner(lr)
    agreement = float(np.mean(out["labels"] == expected["pred"]))
    print(f"ONNX labels equal to the authors' expected outputs on {100 * agreement:.4f}% of the pixels")
    assert np.abs(out["sr"] - expected["sr"]).max() <= 1e-3
    assert agreement >= 0.9999
