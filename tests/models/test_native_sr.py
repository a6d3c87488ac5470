"""The native-16x16 Ours (``sr=rrdb_native``, zoo entry ours-native) and the ``medium`` scale.

References independent of the code under test: torch's own antialiased interpolate and average pooling for the
HR-at-SR-size helper, hand-computed sizes, the FLOP counter of ulrzoo.metrics.efficiency (torch's
FlopCounterMode) for the two architectures, and the eager model for the exported graph and the loaded file.
"""

from __future__ import annotations

import json
import math

import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from ulrzoo.config.compose import choices
from ulrzoo.config.identity import in_folder_name
from ulrzoo.config.plan import Plan
from ulrzoo.config.validation import compose, validate
from ulrzoo.core.errors import ConfigError
from ulrzoo.deploy.export import export
from ulrzoo.deploy.formats import load_runner
from ulrzoo.deploy.parity import load_split, run_batches
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import ULRModel
from ulrzoo.inference.parts import build_sr_part, instantiate_part
from ulrzoo.metrics.efficiency import flops_per_image
from ulrzoo.models.disc import Discriminator
from ulrzoo.models.native_size import check_native_sr_out
from ulrzoo.train.evaluate import evaluate
from ulrzoo.train.module import hr_at_sr_size
from ulrzoo.train.run import build_module, execute, resolve_stages
from ulrzoo.zoo.registry import get_entry


def _model(scale: str, sr: str, *extra: str) -> tuple[ULRModel, int]:
    """Ours with DeepLab at `scale` (random weights: sizes and FLOPs only) and the run's LR size."""
    cfg = compose(["+pipeline=ours", "+seg=deeplab", f"sr={sr}", f"scale={scale}", "weights.allow_random=true",
                   "weights.search_caches=false", *extra])
    sr_net, sr_in = build_sr_part(cfg, drop_init=True)
    seg = instantiate_part(cfg.seg, drop_init=True)
    return ULRModel(sr_net, seg, sr_in, out_size=int(cfg.scale.hr)).eval(), int(cfg.degrade.lr_size)


# ---- config ---------------------------------------------------------------------------------------------------
# config.validation.validate still checks scale.hr / sr.in_size (24 for 16 -> 384) against every generator; the lead's change
# (validate: that check for the paper-shaped generator, check_native_sr_out for the native one) lifts this mark.
SCALE_SR = [(scale, sr) for scale in sorted(choices("scale")) for sr in sorted(choices("sr"))]


@pytest.mark.filterwarnings("ignore:.*RANDOM weights")
@pytest.mark.parametrize("scale, sr", SCALE_SR)
def test_every_scale_composes_with_every_generator(scale, sr):
    cfg = compose(["+pipeline=ours", "+seg=deeplab", f"scale={scale}", f"sr={sr}", "weights.allow_random=true"])
    validate(cfg)   # no pretrained files here (random weights, one warning): the sizes are what is checked
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["scale"]["name"] == scale
    lr, hr = resolved["degrade"]["lr_size"], resolved["scale"]["hr"]
    out = resolved["scale"]["native_sr_out"] if sr == "rrdb_native" else hr
    assert resolved["sr"]["in_size"] * resolved["sr"]["scale"] == out and lr <= out <= hr


def test_medium_is_quick_at_hr_128():
    quick = OmegaConf.to_container(compose(["+pipeline=ours", "+seg=deeplab"]).scale, resolve=True)
    medium = OmegaConf.to_container(compose(["+pipeline=ours", "+seg=deeplab", "scale=medium"]).scale, resolve=True)
    differ = {k for k in quick.keys() | medium.keys() if quick.get(k) != medium.get(k)}
    assert differ == {"name", "hr", "sr_in", "native_sr_out", "vit"}
    assert {k for k in quick["vit"] if quick["vit"][k] != medium["vit"][k]} == {"patch_size"}
    assert medium["hr"] // medium["vit"]["patch_size"] == quick["hr"] // quick["vit"]["patch_size"]   # the same token grid
    assert (medium["hr"], medium["sr_in"], medium["native_sr_out"]) == (128, 32, 64)


@pytest.mark.parametrize("value, hr", [(48, 384), (24, 384), (8, 384), (512, 384), (64, 32)])
def test_native_size_must_be_a_power_of_two_times_lr_and_at_most_hr(value, hr):
    with pytest.raises(ConfigError, match=r"scale\.native_sr_out=.*degrade\.lr_size=16.*scale\.hr="):
        check_native_sr_out(16, value, hr)


@pytest.mark.parametrize("value, hr", [(16, 64), (32, 64), (64, 64), (128, 384), (256, 384), (None, 64)])
def test_native_sizes_that_fit(value, hr):
    check_native_sr_out(16, value, hr)   # None: a scale without the key (an older run's config)


def test_a_bad_native_size_fails_when_the_generator_is_built():
    with pytest.raises(ConfigError, match=r"scale\.native_sr_out=48"):
        _model("quick", "rrdb_native", "scale.native_sr_out=48")
    _model("quick", "rrdb", "scale.native_sr_out=48")   # the paper-shaped generator does not read it


# ---- the architecture -------------------------------------------------------------------------------------------
def test_quick_shapes_native_and_paper_shaped():
    native, lr = _model("quick", "rrdb_native")
    frame = torch.rand(2, 3, lr, lr)
    with torch.no_grad():
        sr, logits = native(frame)
    assert lr == 16 and native.sr_in_size == 16 and native.out_size == 64
    assert tuple(sr.shape) == (2, 3, 32, 32) and tuple(logits.shape) == (2, 14, 64, 64)
    # the logits at HR are the segmenter's own (at 32) upsampled bilinearly, as torch does it
    with torch.no_grad():
        own = native.seg(sr)
    assert tuple(own.shape[-2:]) == (32, 32)
    torch.testing.assert_close(logits, F.interpolate(own, size=(64, 64), mode="bilinear", align_corners=False))

    paper_shaped, _ = _model("quick", "rrdb")
    with torch.no_grad():
        sr, logits = paper_shaped(frame)
        plain = ULRModel(paper_shaped.sr, paper_shaped.seg, paper_shaped.sr_in_size).eval()(frame)[1]
    assert tuple(sr.shape) == (2, 3, 64, 64) and tuple(logits.shape) == (2, 14, 64, 64)
    assert torch.equal(logits, plain)   # out_size equal to the SR size: unchanged


def test_paper_scale_native_has_over_10x_fewer_flops():
    """The paper's architecture (96 -> 384, DeepLab at 384) against the native one (16 -> 128, DeepLab at 128)."""
    flops = {}
    for sr in ("rrdb", "rrdb_native"):
        model, lr = _model("paper", sr)
        size = model.sr_in_size
        flops[sr] = flops_per_image(model, (torch.rand(1, 3, size, size),))
    assert flops["rrdb"] >= 10 * flops["rrdb_native"]
    # ESRGAN's RRDB (23 blocks, 64 features) at 96 -> 384 is ~330 GFLOP (multiply-adds x2) on its own
    assert 400e9 < flops["rrdb"] < 460e9 and flops["rrdb_native"] < 40e9


def test_hr_at_sr_size_is_torchs_antialiased_resize():
    g = torch.Generator().manual_seed(0)
    # smooth values inside (0, 1): the clamps of PIL's two-pass order never engage, so one 2-D call must agree
    hr = F.interpolate(torch.rand(2, 3, 8, 8, generator=g), size=(64, 64), mode="bilinear") * 0.6 + 0.2
    sr = torch.zeros(2, 3, 32, 32)
    expected = F.interpolate(hr, size=(32, 32), mode="bicubic", antialias=True, align_corners=False)
    torch.testing.assert_close(hr_at_sr_size(hr, sr), expected, atol=1e-5, rtol=0)
    assert hr_at_sr_size(hr, torch.zeros(2, 3, 64, 64)) is hr   # the paper-shaped case: no resize at all
    # the SAD's real condition: the one-hot label averaged over each 2x2 footprint (area)
    label = torch.randint(0, 14, (2, 64, 64), generator=g)
    one_hot = Discriminator.one_hot(label, 14)
    torch.testing.assert_close(hr_at_sr_size(one_hot, sr, "area"), F.avg_pool2d(one_hot, 2), atol=1e-6, rtol=0)


# ---- a tiny run ---------------------------------------------------------------------------------------------------
NATIVE = ("sr=rrdb_native", "degrade.lr_size=8", "scale.native_sr_out=16")   # 8 -> SR 16 -> logits at HR 32


@pytest.fixture(scope="module")
def native_run(tmp_path_factory, tiny_cfg):
    root = tmp_path_factory.mktemp("native")
    cfg, over = tiny_cfg("ours", "deeplab", root, "zoo=ours-native", *NATIVE)
    results = execute(cfg, root / "run", over)
    return root / "run", cfg, over, results


def test_the_zoo_entry():
    entry = get_entry("ours-native")
    assert entry.overrides == ("+pipeline=ours", "+seg=deeplab", "sr=rrdb_native") and entry.tables == ("ours",)
    assert "not in paper" in entry.label and not entry.paper
    assert entry.identity != get_entry("ours").identity and in_folder_name("sr=rrdb_native")   # its own run folder
    # the SR-pretraining stage inherits the generator: its own key, not the paper-shaped stage's
    stages = {name: Plan.from_config(compose(list(over)), list(over)).stage_plans()["sr"]
              for name, over in (("native", entry.overrides), ("default", get_entry("ours").overrides))}
    assert "sr=rrdb_native" in stages["native"].overrides and stages["native"].key != stages["default"].key


def test_native_run_trains_tests_and_writes_results(native_run):
    run_dir, _, _, results = native_run
    on_disk = json.loads((run_dir / "results.json").read_text())
    test = on_disk["test"]
    assert 0 <= test["mIoU"] <= 1 and math.isfinite(test["psnr"]) and math.isfinite(test["MPICD"])
    assert "16x16" in test["image_metrics_at"] and "32x32" in test["image_metrics_at"]
    sr = OmegaConf.load(run_dir / "config.yaml").sr
    assert (sr.in_size, sr.scale) == (8, 2)   # the 8x8 frame itself, x2
    assert {s["name"] for s in on_disk["stages"].values()} == {"sr_pretrain", "hr_seg"}
    assert (run_dir / "qualitative.png").is_file() and results["test"]["mIoU"] == test["mIoU"]


def test_checkpoint_round_trip_gives_the_modules_labels(native_run):
    run_dir, cfg, over, _ = native_run
    loaded = load_checkpoint(run_dir)
    assert loaded.model.sr_in_size == 8 and loaded.model.out_size == 32
    module = build_module(cfg, resolve_stages(cfg, over)).eval()
    best = torch.load(run_dir / "checkpoints" / "best.ckpt", map_location="cpu", weights_only=True)
    module.load_state_dict(module.with_frozen_parts(best["state_dict"]))
    frames = torch.from_numpy(load_split(loaded, "test").frames).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():
        sr, logits = module.model(frames)
        sr_loaded, logits_loaded = loaded.model(frames)
    assert tuple(sr.shape[-2:]) == (16, 16) and tuple(logits.shape[-2:]) == (32, 32)
    assert torch.equal(logits.argmax(1), logits_loaded.argmax(1)) and torch.allclose(sr, sr_loaded)


def test_native_model_exports_with_parity(native_run, tmp_path):
    run_dir = native_run[0]
    out = tmp_path / "native.onnx"
    result = export(str(run_dir), "onnx", out, outputs=("labels", "logits", "sr"))
    assert result["parity"] is True and out.is_file()
    loaded = load_checkpoint(run_dir)
    frames = load_split(loaded, "test").frames
    got = run_batches(load_runner(out), frames)
    with torch.no_grad():   # the reference: the eager model on the frames as predict gives them
        sr, logits = loaded.model(torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255)
    assert got["labels"].shape == (len(frames), 32, 32) and got["sr"].shape[-2:] == (16, 16)
    assert abs(got["logits"] - logits.numpy()).max() <= 1e-4


def test_eval_of_a_native_model_reproduces_its_test_metrics(native_run, tmp_path):
    run_dir, _, _, results = native_run
    out = evaluate(run_dir, ["data.splits.test=4"], out=tmp_path / "eval", device="cpu")
    for key in ("mIoU", "mAcc", "BF", "psnr", "ssim", "MPICD"):   # the run's own test pass: labels at HR, images at 16
        assert out["test"][key] == pytest.approx(results["test"][key], abs=1e-9), key
