"""Importing the authors' ULR2SS checkpoint (ulrzoo.inference.ulr2ss) and running it (ulrzoo.inference.predict).

The fixture comparison does one full-size forward (23-RRDB generator + DeepLabV3+ ResNet-101 at 384);
the CLI, video and usage tests run a tiny checkpoint in the same format so they stay fast.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.cli.convert import main as convert_main
from ulrzoo.cli.predict import main as predict_main
from ulrzoo.core.io import atomic_torch_save
from ulrzoo.data.classes import PALETTE
from ulrzoo.inference.model_file import INFERENCE_FORMAT, CheckpointMismatchError
from ulrzoo.inference.parts import build_seg, build_sr
from ulrzoo.inference.predict import load_predictor, prepare_pil, render_vis
from ulrzoo.inference.ulr2ss import convert_ulr2ss, make_inference_checkpoint

from helpers.paths import REPO
from helpers.ulr2ss import FIXTURE, layout, needs_fixture, stand_in_weights

# ---------------------------------------------------------------- the converted stand-in checkpoint

@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """The stand-in weights saved as the authors' file (plain keys and `module.` keys), each converted."""
    root = tmp_path_factory.mktemp("ulr2ss")
    gen_sd, seg_sd = stand_in_weights(0)
    plain, prefixed = root / "joint_checkpoint_best.pth", root / "prefixed" / "joint_checkpoint_best.pth"
    prefixed.parent.mkdir()
    torch.save({"gen_state_dict": gen_sd, "seg_state_dict": seg_sd}, plain)
    torch.save({"gen_state_dict": {f"module.{k}": v for k, v in gen_sd.items()},
                "seg_state_dict": {f"module.{k}": v for k, v in seg_sd.items()}}, prefixed)
    out_plain = convert_ulr2ss(plain, root / "plain.pt")
    out_prefixed = convert_ulr2ss(prefixed, root / "prefixed.pt")
    return {"gen": gen_sd, "seg": seg_sd, "src": plain, "src_prefixed": prefixed,
            "plain": out_plain, "prefixed": out_prefixed, "root": root}


@pytest.fixture(scope="module")
def fixture_prediction(converted):
    """The one full-size forward of this file: the converted checkpoint on the fixture input."""
    predictor = load_predictor(converted["plain"])
    return predictor.predict(Image.open(FIXTURE / "input.png"))


@needs_fixture
def test_converted_file_layout_and_weights(converted):
    for which in ("plain", "prefixed"):
        ckpt = torch.load(converted[which], map_location="cpu", weights_only=True)
        assert ckpt["format"] == INFERENCE_FORMAT
        assert (ckpt["pipeline"], ckpt["seg"]) == ("ours", "deeplab")
        assert ckpt["sr"] == {"num_block": 23, "num_feat": 64, "growth": 32, "scale": 4}
        assert ckpt["seg_args"]["num_classes"] == 14 and ckpt["seg_args"]["encoder_depth"] == 101
        assert ckpt["seg_args"]["input_norm"] == "none"
        assert ckpt["degradation"] == {"chain": "pil", "lr_size": 16, "sr_in": 96, "hr": 384}
        for part, fixture_part in (("sr", "gen"), ("seg", "seg")):
            weights = ckpt["weights"][part]
            assert {k: tuple(v.shape) for k, v in weights.items()} == layout(fixture_part)
            for key, value in converted[fixture_part].items():
                assert torch.equal(weights[key], value), key
        src = converted["src" if which == "plain" else "src_prefixed"]
        assert ckpt["source"] == {"file": "joint_checkpoint_best.pth",
                                  "sha256": hashlib.sha256(src.read_bytes()).hexdigest()}


@needs_fixture
def test_prediction_matches_authors_inference(fixture_prediction):
    expected = np.load(FIXTURE / "expected_seed0.npz")
    got = fixture_prediction
    assert Image.open(FIXTURE / "input.png").size == (384, 384)  # no crop involved
    # the exact PIL calls: 384 -> 16 -> 96 bicubic, /255
    np.testing.assert_array_equal(got["gen_input"], expected["gen_input"][0])
    np.testing.assert_allclose(got["sr"], expected["sr"][0], rtol=0, atol=1e-4)
    np.testing.assert_allclose(got["logits"], expected["logits"][0].astype(np.float32), rtol=0, atol=2e-3)
    assert got["pred"].dtype == np.uint8 and got["pred"].shape == (384, 384)
    assert (got["pred"] != expected["pred"][0]).sum() <= 10
    np.testing.assert_array_equal(got["pred"], got["logits"].argmax(0))
    hr = Image.open(FIXTURE / "input.png").convert("RGB")
    np.testing.assert_array_equal(got["lr"], np.array(hr.resize((16, 16), Image.BICUBIC)))
    assert got["sr"].dtype == np.float32 and got["logits"].dtype == np.float32


# ---------------------------------------------------------------- refused sources

@needs_fixture
def test_tampered_checkpoint_is_refused(converted, tmp_path):
    gen_sd, seg_sd = dict(converted["gen"]), dict(converted["seg"])
    gen_sd["pre_block.weight_renamed"] = gen_sd.pop("pre_block.weight")
    shape_key = next(k for k, v in seg_sd.items() if v.ndim == 4)
    seg_sd[shape_key] = torch.zeros(1, 2, 3, 3)
    src = tmp_path / "tampered.pth"
    torch.save({"gen_state_dict": gen_sd, "seg_state_dict": seg_sd}, src)
    out = tmp_path / "out.pt"
    with pytest.raises(CheckpointMismatchError) as info:
        convert_ulr2ss(src, out)
    message = str(info.value)
    assert "missing key 'pre_block.weight'" in message
    assert "unexpected key 'pre_block.weight_renamed'" in message
    assert f"wrong shape for {shape_key!r}: file 1x2x3x3, model " + "x".join(
        map(str, layout("seg")[shape_key])) in message
    assert "3 problems (1 missing key, 1 unexpected key, 1 wrong shape)" in message
    assert not out.exists()
    # the CLI says the same and exits non-zero
    assert convert_main(["ulr2ss", str(src), str(out)]) == 1 and not out.exists()


def test_pickled_objects_and_missing_files_are_refused(tmp_path):
    src = tmp_path / "pickled.pth"
    torch.save({"gen_state_dict": {}, "seg_state_dict": {}, "args": argparse.Namespace(lr=1e-4)}, src)
    with pytest.raises(ValueError, match="non-tensor Python objects"):
        convert_ulr2ss(src, tmp_path / "out.pt")
    torch.save({"model": {}}, src)
    with pytest.raises(ValueError, match="gen_state_dict"):
        convert_ulr2ss(src, tmp_path / "out.pt")
    with pytest.raises(FileNotFoundError, match="joint_checkpoint_best.pth"):
        convert_ulr2ss(tmp_path / "nope.pth", tmp_path / "out.pt")
    assert not (tmp_path / "out.pt").exists()
    with pytest.raises(ValueError, match="ulrzoo convert ulr2ss"):
        load_predictor(_raw_like(tmp_path))


def _raw_like(tmp_path: Path) -> Path:
    path = tmp_path / "raw.pth"
    torch.save({"gen_state_dict": {}, "seg_state_dict": {}}, path)
    return path


def test_convert_cli_usage():
    assert convert_main([]) == 2
    assert convert_main(["other", "a", "b"]) == 2


# ---------------------------------------------------------------- preprocessing (no networks)

def _random_rgb(height: int, width: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def test_prepare_crops_large_images_at_the_pil_centre_box():
    array = _random_rgb(400, 500, 1)
    lr, gen_input = prepare_pil(Image.fromarray(array))
    # independent: numpy slice of the centre box (both sides exceed 384, so no padding)
    top, left = (400 - 384) // 2, (500 - 384) // 2
    crop = Image.fromarray(array[top:top + 384, left:left + 384])
    expected_lr = crop.resize((16, 16), Image.BICUBIC)
    np.testing.assert_array_equal(lr, np.array(expected_lr))
    expected_in = np.array(expected_lr.resize((96, 96), Image.BICUBIC)).astype(np.float32) / 255
    assert gen_input.shape == (1, 3, 96, 96) and gen_input.dtype == torch.float32
    np.testing.assert_array_equal(gen_input[0].permute(1, 2, 0).numpy(), expected_in)
    # a numpy array and a PIL image give the same input
    lr2, gen_input2 = prepare_pil(array)
    np.testing.assert_array_equal(lr2, lr)
    torch.testing.assert_close(gen_input2, gen_input, rtol=0, atol=0)


def test_prepare_keeps_a_native_16x16_image():
    array = _random_rgb(16, 16, 2)
    lr, gen_input = prepare_pil(array)
    np.testing.assert_array_equal(lr, array)
    expected = np.array(Image.fromarray(array).resize((96, 96), Image.BICUBIC)).astype(np.float32) / 255
    np.testing.assert_array_equal(gen_input[0].permute(1, 2, 0).numpy(), expected)


def test_prepare_rejects_bad_arrays():
    with pytest.raises(ValueError, match="uint8"):
        prepare_pil(np.zeros((16, 16, 3), np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        prepare_pil(np.zeros((16, 16), np.uint8))


def test_render_vis_shows_the_map_and_a_legend_of_present_classes():
    pred = np.zeros((64, 384), np.uint8)
    pred[:, 100:] = 5
    pred[:, 300:] = 12
    vis = render_vis(pred)
    assert vis.dtype == np.uint8 and vis.shape[1] == 384 and vis.shape[0] > 64
    np.testing.assert_array_equal(vis[:64, 50], np.tile(PALETTE[0], (64, 1)))
    np.testing.assert_array_equal(vis[:64, 200], np.tile(PALETTE[5], (64, 1)))
    legend = vis[64:].reshape(-1, 3)
    for cls in (0, 5, 12):
        assert (legend == PALETTE[cls]).all(1).any(), cls
    assert not (legend == PALETTE[9]).all(1).any()  # sofa is absent


# ---------------------------------------------------------------- CLI on a tiny checkpoint

@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    """A fast checkpoint in the same format: 1-RRDB 8-feature generator + DeepLabV3+ ResNet-18."""
    torch.manual_seed(0)
    sr_args = {"num_block": 1, "num_feat": 8, "growth": 8, "scale": 4}
    seg_args = {"num_classes": 14, "encoder_depth": 18, "output_stride": 16, "multi_grid": [1, 2, 4],
                "input_norm": "none"}
    ckpt = make_inference_checkpoint(sr_args, seg_args, build_sr(sr_args).state_dict(),
                                     build_seg(seg_args).state_dict(), source={"file": "tiny", "sha256": ""})
    return atomic_torch_save(tmp_path_factory.mktemp("tiny") / "tiny.pt", ckpt)


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ulrzoo", "predict", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


@needs_fixture
def test_cli_on_a_folder_writes_maps_and_nothing_high_resolution(tiny_ckpt, tmp_path):
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    (inputs / "input.png").write_bytes((FIXTURE / "input.png").read_bytes())
    native = _random_rgb(16, 16, 3)
    Image.fromarray(native).save(inputs / "native.png")
    (inputs / "notes.txt").write_text("not an image")
    done = _run_cli(f"ckpt={tiny_ckpt}", f"input={inputs}", f"out={out}", "save_sr=true", "save_logits=true",
                    "save_lr=true")
    assert done.returncode == 0, done.stderr
    for name in ("input", "native"):
        assert re.search(rf"^{name}: \d+\.\d ms$", done.stdout, re.M), done.stdout
    expected = {f"{n}_{kind}" for n in ("input", "native")
                for kind in ("pred.png", "vis.png", "lr.png", "sr.npy", "logits.npy")}
    assert {p.name for p in out.iterdir()} == expected

    predictor = load_predictor(tiny_ckpt)
    for name, source in (("input", Image.open(FIXTURE / "input.png")), ("native", native)):
        reference = predictor.predict(source)
        pred = Image.open(out / f"{name}_pred.png")
        assert pred.mode == "L" and pred.size == (384, 384)
        pred = np.array(pred)
        assert pred.max() <= 13
        np.testing.assert_array_equal(pred, reference["pred"])
        np.testing.assert_array_equal(np.load(out / f"{name}_sr.npy"), reference["sr"])
        np.testing.assert_array_equal(np.load(out / f"{name}_logits.npy"), reference["logits"])
        assert np.load(out / f"{name}_logits.npy").shape == (14, 384, 384)
        np.testing.assert_array_equal(np.array(Image.open(out / f"{name}_lr.png")), reference["lr"])
    np.testing.assert_array_equal(np.array(Image.open(out / "native_lr.png")), native)

    # privacy: the only RGB images are the 16x16 inputs and the colourised maps
    for path in out.glob("*.png"):
        with Image.open(path) as img:
            if img.mode != "L" and not path.name.endswith("_vis.png"):
                assert img.size[0] <= 16 and img.size[1] <= 16, path.name
    hr = np.array(Image.open(FIXTURE / "input.png").convert("RGB"))
    for path in out.glob("*_vis.png"):
        vis = np.array(Image.open(path).convert("RGB"))
        np.testing.assert_array_equal(vis[:384], PALETTE[np.array(Image.open(str(path)[:-8] + "_pred.png"))])
        assert not np.array_equal(vis[:384], hr)


def test_video_frames_are_predicted_one_by_one(tiny_ckpt, tmp_path, capsys):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (64, 48))
    assert writer.isOpened()
    for i in range(3):
        writer.write(np.full((48, 64, 3), 60 * i, np.uint8))
    writer.release()
    out = tmp_path / "out"
    assert predict_main([f"ckpt={tiny_ckpt}", f"input={video}", f"out={out}"]) == 0
    names = [f"clip_f{i:06d}" for i in range(3)]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}_{k}" for n in names for k in ("pred.png", "vis.png"))
    printed = capsys.readouterr().out
    assert all(re.search(rf"^{n}: \d+\.\d ms$", printed, re.M) for n in names), printed


@pytest.mark.parametrize("argv", [
    [],
    ["ckpt=a.pt", "input=b.png"],                      # out missing
    ["ckpt=a.pt", "input=b.png", "out=o", "colour=1"],  # unknown key
    ["ckpt=a.pt", "input=b.png", "out=o", "save_sr=maybe"],
    ["ckpt=a.pt", "b.png", "out=o"],                    # not key=value
])
def test_bad_cli_arguments_are_usage_errors(argv, capsys):
    assert predict_main(argv) == 2
    assert "usage: ulrzoo predict" in capsys.readouterr().err


def test_cli_usage_error_exit_status_in_a_subprocess():
    done = _run_cli("ckpt=x.pt")
    assert done.returncode == 2 and "missing required arguments: input, out" in done.stderr


def test_cli_missing_input_is_a_clear_error(tiny_ckpt, tmp_path, capsys):
    assert predict_main([f"ckpt={tiny_ckpt}", f"input={tmp_path / 'none.png'}", f"out={tmp_path}"]) == 1
    assert "input not found" in capsys.readouterr().err


def test_16_bit_pngs_are_scaled_to_8_bits_not_clipped(tiny_ckpt, tmp_path, capsys):
    """A native 16x16 frame is used as it is, so its ULR input (save_lr) shows the 8-bit values predict read."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 65536, (16, 16, 3), dtype=np.uint16)
    rgb[0, :4] = [[0, 200, 383], [65280, 32767, 65535], [257, 128, 129], [1000, 30000, 60000]]
    grey = rng.integers(0, 65536, (16, 16), dtype=np.uint16)
    folder = tmp_path / "in"
    folder.mkdir()
    assert cv2.imwrite(str(folder / "rgb.png"), rgb[..., ::-1]) and cv2.imwrite(str(folder / "grey.png"), grey)
    out = tmp_path / "out"
    assert predict_main([f"ckpt={tiny_ckpt}", f"input={folder}", f"out={out}", "save_lr=true"]) == 0, \
        capsys.readouterr().err
    got = np.array(Image.open(out / "rgb_lr.png"))
    want = np.rint(rgb * (255 / 65535)).astype(np.uint8)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[0, :4], [[0, 1, 1], [254, 127, 255], [1, 0, 1], [4, 117, 233]])
    np.testing.assert_array_equal(np.array(Image.open(out / "grey_lr.png")),
                                  np.repeat(np.rint(grey * (255 / 65535)).astype(np.uint8)[..., None], 3, axis=2))


def test_threads_and_an_onnx_ckpt_are_named_in_the_users_words(tiny_ckpt, tmp_path, capsys):
    image = tmp_path / "a.png"
    Image.fromarray(np.zeros((16, 16, 3), np.uint8)).save(image)
    assert predict_main([f"ckpt={tiny_ckpt}", f"input={image}", f"out={tmp_path / 'o'}", "threads=-1"]) == 2
    err = capsys.readouterr().err
    assert "error: argument threads: must be an integer >= 0, got '-1'" in err and "set_num_threads" not in err
    onnx = tmp_path / "model.onnx"
    onnx.write_bytes(b"\x08\x08\x12\x07pytorch")   # the head of an exported graph
    assert predict_main([f"ckpt={onnx}", f"input={image}", f"out={tmp_path / 'o'}"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is an exported ONNX graph" in err[0], err
    assert "backend=onnx" in err[0] and "onnxruntime" in err[0] and "re-export" not in err[0]
