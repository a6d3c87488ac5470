"""data=simworld: deterministic per seed, in the prepared-cache format, composed from conf/data/simworld.yaml."""

from __future__ import annotations

import numpy as np
import pytest
from hydra.utils import instantiate

from ulrzoo.config.validation import compose
from ulrzoo.core.errors import ConfigError
from ulrzoo.data.cache import open_split, read_manifest
from ulrzoo.data.classes import NUM_CLASSES
from ulrzoo.nav.simworld import ensure_simworld

SPLITS = {"train": 6, "val": 2, "test": 2}


def test_the_same_seed_renders_the_same_set_and_another_seed_another(tmp_path):
    a = ensure_simworld(tmp_path / "a", seed=0, size=32, splits=SPLITS)
    b = ensure_simworld(tmp_path / "b", seed=0, size=32, splits=SPLITS)
    c = ensure_simworld(tmp_path / "c", seed=1, size=32, splits=SPLITS)
    for split in SPLITS:
        sa, sb, sc = (open_split(x, split) for x in (a, b, c))
        assert np.array_equal(sa.rgb, sb.rgb) and np.array_equal(sa.label, sb.label)
        assert np.array_equal(sa.depth, sb.depth) and sa.names == sb.names
        assert not np.array_equal(sa.rgb, sc.rgb)
    m = read_manifest(a)
    assert m["counts"] == SPLITS and m["crop_size"] == 32 and m["has_depth"] and m["source"] == "simworld"
    labels = np.asarray(open_split(a, "train").label)
    assert labels.max() < NUM_CLASSES and (labels == 5).any() and (labels == 12).any()   # floor and wall
    assert ensure_simworld(tmp_path / "a", seed=0, size=32, splits=SPLITS) == a        # rendered once, then reused


def test_data_simworld_composes_into_a_datamodule_of_the_run_size(tmp_path):
    cfg = compose(["+pipeline=ours", "+seg=deeplab", "data=simworld", "scale.hr=32", f"paths.cache_dir={tmp_path}",
                   "data.splits.train=4", "data.splits.val=2", "data.splits.test=2"])
    dm = instantiate(cfg.data)
    dm.setup("fit")
    item = dm.datasets["train"][0]
    assert item["hr"].shape == (3, 32, 32) and item["lr"].shape == (3, 16, 16) and item["label"].shape == (32, 32)
    assert (tmp_path / "simworld" / "seed0-32px-train4-val2-test2" / "manifest.json").is_file()


def test_a_split_without_a_count_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="data.splits.train"):
        ensure_simworld(tmp_path, 0, 32, {"train": None, "val": 2, "test": 2})


def test_a_set_another_engine_rendered_is_not_reused(tmp_path):
    folder = ensure_simworld(tmp_path, seed=0, size=32, splits=SPLITS)
    manifest = folder / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"renderer": "mujoco"', '"renderer": "raycast"'))
    with pytest.raises(ConfigError, match="rendered by the raycast engine.*is mujoco"):
        ensure_simworld(tmp_path, seed=0, size=32, splits=SPLITS)
