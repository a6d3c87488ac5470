"""Export at the quick scale's sizes, of every pipeline, and what an export leaves behind (issue #26: bad 7,
doc-fail 2 and 3, and the export's weak cases). Models are untrained run files (tests/deploy/conftest.py)."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from torch.nn import functional as F

from ulrzoo.core.errors import CheckpointFormatError, ConfigError
from ulrzoo.deploy import export as export_module
from ulrzoo.deploy.export import export
from ulrzoo.deploy.formats import EagerRunner, _onnx_bytes, load_runner, metadata
from ulrzoo.deploy.frame_model import FixedResize, FrameModel, frame_model
from ulrzoo.deploy.parity import load_split, run_batches
from ulrzoo.deploy.precision import quantize_int8
from ulrzoo.inference.checkpoint import load_checkpoint
from ulrzoo.inference.model import ULRModel
from ulrzoo.models.sr import RRDBNet

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def quick_fjl(model_file, tmp_path_factory):
    """FJL at quick's sizes (SR input 16 = the frame, x4 to 64) with quick's bicubic skip; the tiny 32 (x2) did
    not show the failure."""
    path = model_file(tmp_path_factory.mktemp("fjl16"), "fjl", "scale.sr_in=16", "scale.hr=64")
    loaded = load_checkpoint(path)
    assert loaded.model.sr_in_size == 16 and loaded.model.sr.bicubic_skip and loaded.model.sr.scale == 4
    return path


def _cwd(tmp_path: Path, monkeypatch) -> Path:
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return cwd


def test_int8_export_at_quicks_sr_input_works_and_leaves_nothing_behind(quick_fjl, tmp_path, monkeypatch):
    """Was: "Incomplete symbolic shape inference", with a <uuid>.data, sym_shape_infer_temp.onnx and
    .m8.onnx.fp32.onnx left in the cwd and beside out."""
    cwd = _cwd(tmp_path, monkeypatch)
    out = tmp_path / "out" / "m8.onnx"
    result = export(str(quick_fjl), "onnx", out, precision="int8", parity_images=4, calibration_images=4)
    runner = load_runner(out)
    assert runner.meta["precision"]["calibration_frames"] == 4
    assert runner.meta["precision"]["shape_inference"] == "symbolic"   # ORT's own pre-processing ran in full
    assert {"QuantizeLinear", "DequantizeLinear"} <= {n.op_type for n in onnx.load(str(out)).graph.node}
    assert result["parity"] is None and result["images"] == 4
    # measured agreement of this untrained model (2026-12-21): 97.8% of the labels, logits within 1e-3
    assert result["label_agreement"] >= 0.9 and result["max_logit_diff"] < 0.05
    assert sorted(p.name for p in out.parent.iterdir()) == ["m8.onnx", "m8.onnx.parity.json"]
    assert list(cwd.iterdir()) == []


def test_a_failing_symbolic_shape_inference_falls_back_and_writes_nothing_in_the_cwd(tmp_path, monkeypatch):
    """When ORT's symbolic shape inference cannot finish it saves its partial model and a <uuid>.data into the cwd,
    then raises; int8 then quantizes with ONNX's shape inference, and the cwd stays empty."""
    from onnxruntime.tools import symbolic_shape_infer

    cwd = _cwd(tmp_path, monkeypatch)
    def gives_up(self, *args, **kwargs) -> bool:   # one pass that leaves shapes unknown, as on the quick graph
        self.run_ = False
        return False

    monkeypatch.setattr(symbolic_shape_infer.SymbolicShapeInference, "_infer_impl", gives_up)
    torch.manual_seed(0)
    model = FrameModel(ULRModel(RRDBNet(num_block=1, num_feat=8, growth=8, scale=2, bicubic_skip=True),
                                torch.nn.Conv2d(3, 14, 3, padding=1), 16, out_size=32), 16, ("labels", "logits"))
    fp32 = tmp_path / "m.onnx"
    fp32.write_bytes(_onnx_bytes(model.eval(), torch.zeros(2, 16, 16, 3, dtype=torch.uint8), metadata(model, "")))
    frames = np.random.default_rng(0).integers(0, 256, (4, 16, 16, 3), dtype=np.uint8)
    int8 = load_runner(quantize_int8(fp32, tmp_path / "m8.onnx", frames))
    assert int8.meta["precision"]["shape_inference"] == "onnx"
    reference, got = run_batches(EagerRunner(model), frames), run_batches(int8, frames)
    assert np.abs(reference["logits"] - got["logits"]).max() < 0.25 * np.ptp(reference["logits"])
    assert list(cwd.iterdir()) == []


@pytest.mark.parametrize("n_in, n_out", [(16, 64), (16, 384), (16, 32), (64, 16), (384, 16), (20, 7), (16, 16)])
def test_fixed_resize_is_torchs_antialiased_bicubic(n_in, n_out):
    x = torch.rand(2, 3, n_in, n_in, generator=torch.Generator().manual_seed(n_in + n_out))
    reference = F.interpolate(x, size=(n_out, n_out), mode="bicubic", align_corners=False, antialias=True)
    assert (FixedResize(n_in, n_out)(x) - reference).abs().max() <= 2e-6     # torch's own float32 rounding
    plain = F.interpolate(x, size=(n_out, n_out), mode="bicubic", align_corners=False)
    assert (FixedResize(n_in, n_out, antialias=False)(x) - plain).abs().max() <= 2e-6


def test_pp_exports_to_onnx_with_parity(model_file, tmp_path):
    """Was: UnsupportedOperatorError aten::_upsample_bicubic2d_aa (opset 17) for every PP run."""
    path = model_file(tmp_path / "pp", "pp")
    loaded = load_checkpoint(path)
    eager_sr = loaded.model.sr
    result = export(str(path), "onnx", tmp_path / "pp.onnx", outputs=("labels", "logits", "sr"))
    assert result["parity"] is True and result["max_logit_diff"] <= 1e-4 and result["label_agreement"] == 1.0
    resizes = [n for n in onnx.load(str(tmp_path / "pp.onnx")).graph.node if n.op_type == "Resize"]
    assert not [n for n in resizes if any(a.name == "mode" and a.s == b"cubic" for a in n.attribute)]
    frames = load_split(loaded, "test").frames
    got = load_runner(tmp_path / "pp.onnx")(frames)
    with torch.no_grad():   # the reference: torch's antialiased bicubic itself, on predict's input
        lr = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255
        sr = F.interpolate(lr, size=(32, 32), mode="bicubic", align_corners=False, antialias=True).clamp(0, 1)
    assert np.abs(got["sr"] - sr.numpy()).max() <= 1e-5
    assert frame_model(loaded).model.sr is eager_sr        # the eager model keeps torch's kernel


def test_a_bad_format_or_out_is_refused_before_the_model_loads(tmp_path):
    missing = str(tmp_path / "no-such-run")       # loading it would raise FileNotFoundError: the checks come first
    with pytest.raises(ConfigError, match="format=tflite: choose one of onnx, torchscript, pt2"):
        export(missing, "tflite", tmp_path / "m.tflite")
    with pytest.raises(ConfigError, match=r"out=.*m\.ts: a onnx file ends in \.onnx"):
        export(missing, "onnx", tmp_path / "m.ts")
    (tmp_path / "dir.onnx").mkdir()
    with pytest.raises(ConfigError, match="is a folder"):
        export(missing, "onnx", tmp_path / "dir.onnx")
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="cannot write to .*file"):
        export(missing, "onnx", tmp_path / "file" / "m.onnx")
    cli = subprocess.run([sys.executable, "-m", "ulrzoo", "export", f"ckpt={missing}", "format=tflite",
                          f"out={tmp_path}/m.tflite"], capture_output=True, text=True, timeout=120)
    assert cli.returncode == 2 and "invalid choice: 'tflite'" in cli.stderr and "Traceback" not in cli.stderr


NOBODY = 65534


def test_a_read_only_out_is_one_line_before_the_model_loads():
    """Run as an unprivileged user (root writes anywhere): the folder's permissions, not a traceback after parity."""
    if os.geteuid() != 0 or not shutil.which("setpriv"):
        pytest.skip("needs root and setpriv to run the CLI as a user whom permissions bind")
    base = Path(tempfile.mkdtemp(prefix="ulrzoo-ro-export-", dir="/tmp"))
    try:
        home = base / "home"
        home.mkdir()
        os.chmod(home, 0o777)
        os.chmod(base, 0o755)   # readable, not writable, by nobody
        env = {**os.environ, "HOME": str(home), "MPLCONFIGDIR": str(home), "XDG_CACHE_HOME": str(home)}
        cli = subprocess.run(["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", sys.executable,
                              "-m", "ulrzoo", "export", "ckpt=/no/such/run", "format=onnx", f"out={base}/m.onnx"],
                             capture_output=True, text=True, timeout=120, cwd=REPO, env=env)
        if "ModuleNotFoundError" in cli.stderr or "Permission denied: '" + str(REPO) in cli.stderr:
            pytest.skip("the unprivileged user cannot start this checkout's interpreter")
        lines = [line for line in cli.stderr.splitlines() if line.startswith("error") or "Traceback" in line]
        assert cli.returncode == 2, cli.stderr
        assert lines == [f"error: out={base}/m.onnx: cannot write to {base} (permission denied); choose another "
                         "out= or make it writable"]
    finally:
        os.chmod(base, stat.S_IRWXU)
        shutil.rmtree(base, ignore_errors=True)


def test_unchecked_files_cannot_pass_for_a_result_and_a_rerun_clears_leftovers(quick_fjl, tmp_path, monkeypatch):
    """Was: a kill -9 during the parity check left a hidden .m.onnx.unchecked.onnx that loads, and one during
    the write a .m.onnx.*.tmp that the rerun kept."""
    out = tmp_path / "m.onnx"
    stale = [tmp_path / ".m.onnx.unchecked.onnx", tmp_path / ".m.onnx.fp32.onnx", tmp_path / ".m.onnx.k3j2x9.tmp",
             tmp_path / ".m.onnx.parity.json.a1b2.tmp", tmp_path / ".m.onnx.export-dead00" / "unchecked.onnx.part"]
    for path in stale:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"left by a killed export")
    (tmp_path / ".other.onnx.k3j2x9.tmp").write_bytes(b"another file's: kept")
    seen = {}
    compare = export_module.compare

    def at_parity(reference, candidate, truth=None):   # where a kill -9 would strike: what is on disk now
        seen["files"] = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
        return compare(reference, candidate, truth)

    monkeypatch.setattr(export_module, "compare", at_parity)
    assert export(str(quick_fjl), "onnx", out, parity_images=2)["parity"] is True
    work = [f for f in seen["files"] if f.startswith(".m.onnx.export-")]
    assert len(work) == 1 and work[0].endswith("/unchecked.onnx.part")
    assert [f for f in seen["files"] if not f.startswith(".m.onnx.export-")] == [".other.onnx.k3j2x9.tmp"]
    with pytest.raises(ConfigError, match="not an exported model"):   # the unchecked file: no runner takes it
        load_runner(tmp_path / work[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.onnx.k3j2x9.tmp", "m.onnx", "m.onnx.parity.json"]
    assert json.loads((tmp_path / "m.onnx.parity.json").read_text())["parity"] is True


def test_a_renamed_keys_checkpoint_is_refused_in_one_short_line(quick_fjl, tmp_path):
    obj = torch.load(quick_fjl, weights_only=False)
    obj["seg"] = {f"net.{k}": v for k, v in obj["seg"].items()}
    renamed = tmp_path / "renamed.pt"
    torch.save(obj, renamed)
    with pytest.raises(CheckpointFormatError) as err:
        load_checkpoint(renamed)
    message = str(err.value)
    assert "\n" not in message and len(message) < 600, message      # was 11.8 kB, one key per line
    assert f"{renamed}: the seg weights do not fit" in message
    assert "unexpected keys (net.backbone.conv1.weight, net.backbone.bn1.weight, net.backbone.bn1.bias, ...)" in message
    assert "missing keys (backbone.conv1.weight, " in message
    cli = subprocess.run([sys.executable, "-m", "ulrzoo", "export", f"ckpt={renamed}", "format=onnx",
                          f"out={tmp_path}/r.onnx"], capture_output=True, text=True, timeout=120)
    assert cli.returncode == 1 and cli.stderr.strip() == f"error: {message}"
