"""Model files for the deploy tests without training: a run's weights.pt holding freshly initialised parts (seeded)
and its resolved config at the tiny scale, so a test gets a loadable model in about a second."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch


def _model_file(tiny_cfg, folder: Path, pipeline: str, *extra: str) -> Path:
    from ulrzoo.inference.model_file import run_weights_file
    from ulrzoo.inference.parts import build_sr_part, instantiate_part

    folder.mkdir(parents=True, exist_ok=True)
    cfg, over = tiny_cfg(pipeline, "deeplab", folder, *extra)
    torch.manual_seed(0)
    parts = {}
    if cfg.pipeline.sr_from not in ("bicubic", "identity"):
        sr, _ = build_sr_part(cfg, drop_init=True)
        for p in sr.parameters():   # no zero-initialised last conv: the generator adds to its bicubic skip
            p.data.add_(0.01 * torch.randn_like(p))
        parts["sr"] = sr.state_dict()
    parts["seg"] = instantiate_part(cfg.seg, drop_init=True).state_dict()
    path = folder / "weights.pt"
    torch.save(run_weights_file(parts, cfg, over), path)
    return path


@pytest.fixture(scope="session")
def model_file(tiny_cfg):
    """model_file(folder, pipeline, *overrides) -> the path of an untrained run file of `pipeline` with DeepLab."""
    return lambda folder, pipeline, *extra: _model_file(tiny_cfg, Path(folder), pipeline, *extra)
