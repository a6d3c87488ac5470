"""Shared test settings: a tiny scale that runs every code path in seconds, with no dashboards."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")

from ulrzoo.config import compose  # noqa: E402

SEGS = ("deeplab", "sam", "dformer")
PIPELINES = ("pp", "sr_pp", "mmt_sr", "mmt_seg", "fjl", "ours")


def tiny(tmp_path, batch_size: int = 2) -> list[str]:
    """Overrides for a few-second run: 32 px HR, 8+4+4 images, 2 steps per epoch, no wandb."""
    return [
        "scale.hr=32", "scale.sr_in=8", f"scale.batch_size={batch_size}",
        "scale.epochs.hr_seg=1", "scale.epochs.sr_pretrain=1", "scale.epochs.joint=1",
        "scale.limit_train_batches=2", "data.splits.train=8", "data.splits.val=4", "data.splits.test=4",
        "scale.rrdb.num_block=1", "scale.rrdb.num_feat=8", "scale.rrdb.growth=8",
        "disc.base_channels=8", "disc.num_layers=2",
        "logger.wandb.enabled=false", "trainer.enable_progress_bar=false",
        f"paths.cache_dir={tmp_path}/cache", f"paths.output_dir={tmp_path}/out",
        f"paths.weights_dir={tmp_path}/weights", "weights.search_caches=false",  # the developer's caches stay out
    ]


def tiny_cfg(pipeline: str, seg: str, tmp_path, *extra: str, batch_size: int = 2):
    over = [f"+pipeline={pipeline}", f"+seg={seg}"] + tiny(tmp_path, batch_size) + list(extra)
    # disc.* overrides need a discriminator in the config; pipelines without one drop them
    cfg = compose([o for o in over if not o.startswith("disc.")])
    if cfg.get("disc") is not None:
        cfg = compose(over)
    return cfg, over


@pytest.fixture
def tiny_overrides(tmp_path):
    return tiny(tmp_path)
