"""Dashboards: wandb offline by default (and closed even when a run fails), TensorBoard on request."""

from __future__ import annotations

import pytest

from ulrzoo.train.loggers import wandb_mode
from ulrzoo.train.losses import NonFiniteLossError
from ulrzoo.train.run import execute


def test_wandb_mode_precedence(monkeypatch, tmp_path):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    assert wandb_mode(None) == "offline"
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    assert wandb_mode(None) == "online"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert wandb_mode(None) == "disabled"
    assert wandb_mode("offline") == "offline"


def test_offline_wandb_and_tensorboard_get_metrics_and_grid(monkeypatch, tmp_path, tiny_cfg):
    import wandb

    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path, "logger.wandb.enabled=true", "logger.tensorboard=true")
    run_dir = tmp_path / "run"
    execute(cfg, run_dir, over)
    assert wandb.run is None  # finished
    offline = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(offline) == 1 and list(offline[0].glob("*.wandb"))
    media = list(offline[0].glob("files/media/images/val/qualitative*.png"))
    assert media, "the validation grid was not logged to wandb"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "logs" / "tensorboard" / "version_0"), size_guidance={"images": 0})
    events.Reload()
    assert "val/qualitative" in events.Tags()["images"] and "val/mIoU" in events.Tags()["scalars"]


def test_wandb_is_finished_when_the_run_fails(monkeypatch, tmp_path, tiny_cfg):
    import wandb

    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg, over = tiny_cfg("hr_seg", "deeplab", tmp_path, "logger.wandb.enabled=true", "optim.lr=1e20",
                         "scale.epochs.hr_seg=30")
    with pytest.raises(NonFiniteLossError):
        execute(cfg, tmp_path / "run", over)
    assert wandb.run is None
    assert not (tmp_path / "run" / "results.json").exists()
