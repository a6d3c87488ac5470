"""Training from a prepared cache: PreparedScenes items, the Hydra data configs, and a reader that refuses bad caches."""

from __future__ import annotations

import pickle

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from ulrzoo.config.validation import compose
from ulrzoo.data.cache import CacheError, open_split
from ulrzoo.data.degrade import Degradation, quantize16
from ulrzoo.data.loader_speed import make_fake_cache, measure
from ulrzoo.data.preparation import prepare
from ulrzoo.data.prepared import PreparedScenes, prepared_datamodule

from helpers.sunrgbd_sources import CROP, write_dformer, write_pngset


@pytest.fixture(scope="module")
def depth_cache(tmp_path_factory):
    """A DFormer-layout source with depth, prepared at CROP: 10 frames -> 8 train, 1 val, 1 test."""
    tmp = tmp_path_factory.mktemp("prepared")
    write_dformer(tmp / "src", sizes=[(40, 44)] * 10)
    prepare("sunrgbd", tmp / "src", tmp / "cache", size=CROP, split="paper", seed=0)
    return tmp / "cache"


@pytest.fixture(scope="module")
def rgb_cache(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prepared_rgb")
    write_pngset(tmp / "src", n=5)
    prepare("sunrgbd", tmp / "src", tmp / "cache", size=CROP, split="paper")
    return tmp / "cache"


def test_items_match_the_stored_arrays(depth_cache):
    deg = Degradation(8)
    ds = PreparedScenes("train", None, deg, depth_cache, with_depth=True)
    arrays = open_split(depth_cache, "train")
    assert len(ds) == len(arrays.names) == 8
    item = ds[3]
    assert set(item) == {"hr", "lr", "label", "name", "depth_hr", "depth_lr"}
    hr = torch.from_numpy(np.array(arrays.rgb[3])).permute(2, 0, 1).float() / 255
    assert item["hr"].shape == (3, CROP, CROP) and item["hr"].dtype == torch.float32
    assert torch.equal(item["hr"], hr)
    assert torch.equal(item["lr"], deg(hr)) and item["lr"].shape == (3, 8, 8)
    assert item["label"].dtype == torch.int64 and torch.equal(item["label"], torch.from_numpy(arrays.label[3].astype(np.int64)))
    assert item["name"] == arrays.names[3]
    mm = torch.from_numpy(arrays.depth[3].astype(np.float32))
    assert torch.equal(item["depth_hr"], quantize16((mm / 10000.0)[None]))
    assert item["depth_hr"].max() <= 1.0 and torch.equal(item["depth_lr"], deg.depth(item["depth_hr"]))
    assert ds[-1]["name"] == arrays.names[-1]
    with pytest.raises(IndexError):
        ds[8]


def test_resize_on_load_and_first_num_items(depth_cache):
    ds = PreparedScenes("train", 3, Degradation(4), depth_cache, hr_size=16, with_depth=True)
    arrays = open_split(depth_cache, "train")
    assert len(ds) == 3
    item = ds[1]
    rgb = cv2.resize(np.array(arrays.rgb[1]), (16, 16), interpolation=cv2.INTER_AREA)
    label = cv2.resize(np.array(arrays.label[1]), (16, 16), interpolation=cv2.INTER_NEAREST)
    depth = cv2.resize(np.array(arrays.depth[1]), (16, 16), interpolation=cv2.INTER_NEAREST)
    assert torch.equal(item["hr"], torch.from_numpy(rgb).permute(2, 0, 1).float() / 255)
    assert np.array_equal(item["label"].numpy(), label)
    assert torch.equal(item["depth_hr"][0], quantize16(torch.from_numpy(depth.astype(np.float32)) / 10000.0))
    with pytest.raises(ValueError, match="has 8 items"):
        PreparedScenes("train", 9, Degradation(4), depth_cache)


def test_depth_on_a_cache_without_depth_and_unknown_split(rgb_cache):
    with pytest.raises(CacheError, match="without depth"):
        PreparedScenes("train", None, Degradation(8), rgb_cache, with_depth=True)
    with pytest.raises(CacheError, match="without depth"):
        prepared_datamodule(rgb_cache, None, Degradation(8), depth=True)
    with pytest.raises(CacheError, match="no split 'extra'"):
        PreparedScenes("extra", None, Degradation(8), rgb_cache)


def test_dataset_pickles_without_its_arrays(depth_cache):
    ds = PreparedScenes("train", None, Degradation(8), depth_cache)
    blob = pickle.dumps(ds)
    assert len(blob) < 20_000 < open_split(depth_cache, "train").rgb.nbytes   # workers reopen the memmaps
    clone = pickle.loads(blob)
    assert torch.equal(clone[2]["hr"], ds[2]["hr"])


def test_hydra_data_config_builds_loaders(depth_cache, tmp_path):
    cfg = compose(["+pipeline=pp", "+seg=deeplab", "data=sunrgbd", f"data.root={depth_cache}",
                   f"scale.hr={CROP}", "scale.batch_size=3", "data.num_workers=0", f"paths.cache_dir={tmp_path}"])
    assert cfg.data.name == "sunrgbd" and cfg.data.hr_size == CROP
    dm = instantiate(cfg.data)
    dm.setup("fit")
    dm.setup("test")
    assert dm.name == "sunrgbd" and {k: len(v) for k, v in dm.datasets.items()} == {"train": 8, "val": 1, "test": 1}
    batch = next(iter(dm.train_dataloader()))
    assert batch["hr"].shape == (3, 3, CROP, CROP) and batch["lr"].shape == (3, 3, 16, 16)
    assert batch["label"].shape == (3, CROP, CROP) and batch["label"].dtype == torch.int64
    assert next(iter(dm.test_dataloader()))["hr"].shape == (1, 3, CROP, CROP)

    # quick scale on a bigger cache: resized on load; split caps and depth through the same config
    cfg = compose(["+pipeline=pp", "+seg=dformer", "data=nyuv2", f"data.root={depth_cache}", "scale.hr=16",
                   "degrade.lr_size=4", "data.splits.train=4", "data.depth=true", "data.num_workers=2"])
    dm = instantiate(cfg.data)
    dm.setup("fit")
    assert len(dm.datasets["train"]) == 4
    batch = next(iter(dm.train_dataloader()))
    assert batch["hr"].shape[1:] == (3, 16, 16) and batch["depth_hr"].shape[1:] == (1, 16, 16)
    assert batch["lr"].shape[1:] == (3, 4, 4)


def test_missing_root_is_a_clear_error():
    cfg = compose(["+pipeline=pp", "+seg=deeplab", "data=sunrgbd"])
    from omegaconf.errors import MissingMandatoryValue

    with pytest.raises(MissingMandatoryValue, match="data.root"):
        instantiate(cfg.data)


# ----------------------------------------------------------------------------------------
# The reader refuses caches it cannot trust
# ----------------------------------------------------------------------------------------
@pytest.fixture
def fake_cache(tmp_path):
    make_fake_cache(tmp_path / "fake", 6, size=16, with_depth=True)
    return tmp_path / "fake"


def test_missing_manifest(fake_cache, tmp_path):
    (fake_cache / "manifest.json").unlink()
    with pytest.raises(CacheError, match="not a prepared cache, or an interrupted prepare"):
        PreparedScenes("train", None, Degradation(4), fake_cache)
    with pytest.raises(CacheError, match="does not exist"):
        prepared_datamodule(tmp_path / "nowhere", None, Degradation(4))


@pytest.mark.parametrize("name", ["rgb.npy", "label.npy", "depth.npy"])
def test_truncated_array(fake_cache, name):
    path = fake_cache / "train" / name
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    with pytest.raises(CacheError, match=rf"train/{name}.*truncated"):
        PreparedScenes("train", None, Degradation(4), fake_cache)


def test_array_shape_or_names_disagree_with_manifest(fake_cache):
    np.save(fake_cache / "val" / "label.npy", np.zeros((3, 16, 16), np.uint8))
    with pytest.raises(CacheError, match=r"val/label\.npy holds uint8 \(3, 16, 16\).*\(2, 16, 16\)"):
        PreparedScenes("val", None, Degradation(4), fake_cache)
    (fake_cache / "test" / "names.txt").write_text("only-one\n")
    with pytest.raises(CacheError, match="lists 1 names"):
        PreparedScenes("test", None, Degradation(4), fake_cache)


def test_loader_bench_measures_a_fake_cache(fake_cache):
    from ulrzoo.data.cache import read_manifest

    arrays = open_split(fake_cache, "train")
    assert len(arrays) == 6
    hist = np.bincount(np.array(arrays.label).ravel(), minlength=14).tolist()
    assert read_manifest(fake_cache)["class_histogram"]["train"] == hist
    r = measure(fake_cache, workers=0, batch=4, batches=3, lr_size=4)
    # 6 items in batches of 4: the untimed first batch (4), then 2, then a new epoch: 4, 2
    assert r["images"] == 2 + 4 + 2 and r["images_per_s"] > 0 and r["hr_size"] == 16


@pytest.mark.slow   # ~60 s on the shared 2-core CPU: trains the hr_seg stage, then tests pp
def test_a_run_trains_and_tests_on_a_prepared_cache(depth_cache, tmp_path, tiny_cfg):
    from ulrzoo.train.run import execute

    cfg, over = tiny_cfg("pp", "deeplab", tmp_path, "data=sunrgbd", f"data.root={depth_cache}", "data.num_workers=0",
                         "data.splits.val=1", "data.splits.test=1")
    res = execute(cfg, tmp_path / "run", over)
    assert res["run"]["data"] == "sunrgbd" and res["test"]["images"] == 1   # the cache's single test frame
    assert 0.0 <= res["test"]["mIoU"] <= 1.0
