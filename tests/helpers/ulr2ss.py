"""The authors' checkpoint fixture in ../shared/fixtures/ulr2ss: its key layout and stand-in weights."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from helpers.paths import SHARED

FIXTURE = SHARED / "fixtures/ulr2ss"
needs_fixture = pytest.mark.skipif(
    not (FIXTURE / "layout.tsv").is_file(),
    reason=f"ULR2SS checkpoint fixture not found at {FIXTURE} (shared/ must sit beside the repository)",
)


def layout(part: str) -> dict[str, tuple[int, ...]]:
    """Key -> shape of one part ("gen" or "seg") of layout.tsv, parsed independently of the fixture's helper."""
    rows = {}
    for line in (FIXTURE / "layout.tsv").read_text().splitlines():
        if line and not line.startswith("#"):
            p, key, shape = line.split("\t")
            if p == part:
                rows[key] = tuple(int(d) for d in shape.split("x")) if shape else ()
    return rows


def stand_in_weights(seed: int = 0) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(generator, DeepLab) state dicts from the fixture's own deterministic generator."""
    spec = importlib.util.spec_from_file_location("ulr2ss_fixture_weights", FIXTURE / "weights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    gen_sd, seg_sd = module.build_state_dicts(FIXTURE / "layout.tsv", seed=seed)
    as_torch = lambda sd: {k: torch.from_numpy(v) for k, v in sd.items()}  # noqa: E731
    return as_torch(gen_sd), as_torch(seg_sd)
