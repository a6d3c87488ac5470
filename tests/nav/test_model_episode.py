"""A real (tiny) model trained on data=simworld navigates through the one inference path (slow: it trains).

Ours x DeepLab at 32 px on 8 simworld frames; then an episode with it, and one with the HR segmenter stage
(PP-384: it sees the HR frame, every other model only the ULR frame).
"""

from __future__ import annotations

import logging

import pytest

from ulrzoo.nav.config import load_nav_config
from ulrzoo.nav.episode import run_episode
from ulrzoo.nav.robot import Frame
from ulrzoo.nav.segmenter import ModelSegmenter
from ulrzoo.train.run import execute

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_cfg):
    root = tmp_path_factory.mktemp("navrun")
    cfg, over = tiny_cfg("ours", "deeplab", root, "data=simworld", "zoo=ours")
    execute(cfg, root / "run", over)
    return root


def test_a_simworld_model_runs_an_episode_on_ulr_frames_only(trained):
    seg = ModelSegmenter(trained / "run")
    assert seg.privacy and seg.size == 32 and seg.name == "ours"
    cfg = load_nav_config(["algorithm.max_steps=40", "world.rooms=[1,1]", "protocol.world_seed=2"])
    ep = run_episode(seg, cfg, "chair", "room", 0)
    r = ep.record
    assert r["privacy"] and r["render_size"] == 32 and r["steps"] <= 40 and r["frames_segmented"] >= 10
    look = ep.outcome.looks[0]
    assert look.lr.shape == (16, 16, 3) and look.pred.shape == (32, 32) and look.sr.shape == (32, 32, 3)
    assert r["seconds"]["model"] > 0 and 0.0 <= r["temporal_consistency"] <= 1.0


def test_the_hr_segmenter_stage_sees_full_resolution_frames(trained):
    stage = next(p for p in sorted((trained / "cache").glob("hr_seg-*")) if p.is_dir())   # not its lock files
    seg = ModelSegmenter(stage)
    assert not seg.privacy
    cfg = load_nav_config(["algorithm.max_steps=12", "world.rooms=[1,1]", "protocol.world_seed=2"])
    r = run_episode(seg, cfg, "sofa", "room", 0).record
    assert not r["privacy"] and r["frames_segmented"] >= 10


def test_the_onnx_backend_gives_the_eager_labels_on_recorded_frames(trained, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("ULRZOO_CACHE", str(tmp_path / "cache"))   # the export is made here, not in the user's cache
    eager = ModelSegmenter(trained / "run")
    cfg = load_nav_config(["algorithm.max_steps=30", "world.rooms=[1,1]", "protocol.world_seed=2"])
    ep = run_episode(eager, cfg, "chair", "room", 0)
    onnx = ModelSegmenter(trained / "run", backend="onnx")
    assert onnx.backend == "onnx fp32" and eager.backend == "eager"
    same = [float((onnx(Frame(lr=lk.lr), None).pred == lk.pred).mean()) for lk in ep.outcome.looks]
    assert len(same) >= 10 and min(same) >= 0.995 and sum(same) / len(same) >= 0.999
    r = run_episode(onnx, cfg, "chair", "room", 0).record
    assert r["seconds"]["backend"] == "onnx fp32" and r["seconds"]["model"] > 0
    hr = next(p for p in sorted((trained / "cache").glob("hr_seg-*")) if p.is_dir())
    with caplog.at_level(logging.WARNING, logger="ulrzoo.nav.segmenter"):
        assert ModelSegmenter(hr, backend="onnx").backend == "eager"   # PP-384 sees the HR frame: no export
    assert "segments the HR frame" in caplog.text
    from ulrzoo.deploy import runners

    def unexportable(*args, **kwargs):
        raise RuntimeError("Unsupported: ONNX export of operator adaptive_avg_pool2d")

    monkeypatch.setattr(runners, "deployed", unexportable)   # as DFormer at 64 px meets the ONNX exporter
    with caplog.at_level(logging.WARNING, logger="ulrzoo.nav.segmenter"):
        assert ModelSegmenter(trained / "run", backend="onnx").backend == "eager"
    assert "cannot be exported for model.backend=onnx (RuntimeError: Unsupported" in caplog.text
