"""ULRDataModule: loaders, the location prior, shuffling, Hydra construction."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from torch.utils.data import Dataset

from ulrzoo.data.datamodule import ULRDataModule
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.synthetic import SPLIT_OFFSETS, SyntheticScenes, render_scene

HR = 32


def _module(splits=None, **kw) -> ULRDataModule:
    factory = functools.partial(SyntheticScenes, hr_size=HR, seed=0)
    return ULRDataModule(factory, splits or {"train": 5, "val": 3, "test": 3}, Degradation(8), **kw)


@pytest.mark.parametrize("num_workers", [0, 2])
@pytest.mark.parametrize("batch_size", [1, 2])
def test_loaders_yield_well_formed_batches(batch_size, num_workers):
    dm = _module(batch_size=batch_size, num_workers=num_workers)
    dm.setup("fit")
    dm.setup("test")
    for loader, n in ((dm.train_dataloader(), 5), (dm.val_dataloader(), 3), (dm.test_dataloader(), 3)):
        batches = list(loader)
        assert len(batches) == -(-n // batch_size)  # drop_last=False keeps the short final batch
        assert sum(len(b["name"]) for b in batches) == n
        b = batches[0]
        assert set(b) == {"hr", "lr", "label", "name"}
        assert b["hr"].shape == (batch_size, 3, HR, HR) and b["hr"].dtype == torch.float32
        assert b["lr"].shape == (batch_size, 3, 8, 8) and b["lr"].dtype == torch.float32
        assert b["label"].shape == (batch_size, HR, HR) and b["label"].dtype == torch.int64
        assert isinstance(b["name"], list) and isinstance(b["name"][0], str)
    if num_workers:
        assert dm.train_dataloader().persistent_workers


def test_eval_loaders_keep_order_and_setup_builds_only_what_is_needed():
    dm = _module(batch_size=2)
    dm.setup("test")
    assert set(dm.datasets) == {"test"}
    names = [n for b in dm.test_dataloader() for n in b["name"]]
    assert names == [f"synthetic-test-{i:06d}" for i in range(3)]
    dm.setup("fit")
    assert set(dm.datasets) == {"train", "val", "test"}
    test_ds = dm.datasets["test"]
    dm.setup("test")
    assert dm.datasets["test"] is test_ds  # idempotent: no rebuild, caches survive


def test_train_shuffle_is_seeded():
    def order(seed):
        dm = _module(splits={"train": 12}, batch_size=4, seed=seed)
        dm.setup("fit")
        loader = dm.train_dataloader()
        return [[n for b in loader for n in b["name"]] for _ in range(2)]  # two epochs

    a, b, c = order(0), order(0), order(1)
    assert a == b
    assert a[0] != a[1]  # a new permutation every epoch
    assert a != c
    assert sorted(a[0]) == [f"synthetic-train-{i:06d}" for i in range(12)]


def test_location_prior_matches_numpy_histogram_argmax():
    dm = _module(splits={"train": 30})
    labels = np.stack([render_scene(0, SPLIT_OFFSETS["train"] + i, HR).label for i in range(30)])
    hist = np.stack([(labels == c).sum(0) for c in range(14)])  # (14,H,W)
    expected = hist.argmax(0)
    prior = dm.location_prior()
    assert prior.dtype == torch.int64 and prior.shape == (HR, HR)
    np.testing.assert_array_equal(prior.numpy(), expected)
    assert dm.location_prior() is prior  # cached


class _FixedLabels(Dataset):
    """Hand-made labels: each item is given; lets the test control ties exactly."""

    def __init__(self, split, num, degradation, labels):
        self.labels = labels[:num]

    def __len__(self):
        return len(self.labels)

    def __getitem__(self, i):
        lab = torch.as_tensor(self.labels[i], dtype=torch.int64)
        return {"hr": torch.zeros(3, *lab.shape), "lr": torch.zeros(3, 1, 1), "label": lab, "name": str(i)}


def test_location_prior_ties_go_to_lowest_class_and_ignore_is_skipped():
    labels = [np.array([[3, 5, 255]]), np.array([[2, 5, 7]]), np.array([[3, 1, 255]]), np.array([[2, 1, 255]])]
    factory = functools.partial(_FixedLabels, labels=labels)
    dm = ULRDataModule(factory, {"train": 4}, Degradation(1))
    # pixel 0: 3,2,3,2 -> tie 2/3 -> 2; pixel 1: 5,5,1,1 -> tie -> 1; pixel 2: only 7 is valid -> 7
    np.testing.assert_array_equal(dm.location_prior().numpy(), [[2, 1, 7]])


def test_hr_size_and_describe():
    dm = _module()
    assert dm.hr_size == (HR, HR)
    info = dm.describe()
    assert info["splits"] == {"train": 5, "val": 3, "test": 3}
    assert info["hr_size"] == [HR, HR] and info["lr_size"] == 8
    assert info["degradation"] == repr(Degradation(8))
    assert info["eval_batch_size"] == info["batch_size"] == 8


def test_bad_arguments():
    factory = functools.partial(SyntheticScenes, hr_size=HR)
    with pytest.raises(ValueError, match="unknown split"):
        ULRDataModule(factory, {"training": 3}, Degradation(8))
    with pytest.raises(TypeError, match="callable"):
        ULRDataModule("SyntheticScenes", {"train": 3}, Degradation(8))
    dm = ULRDataModule(factory, {"train": 3}, Degradation(8))
    with pytest.raises(KeyError, match="not configured"):
        dm.test_dataloader()
    with pytest.raises(ValueError, match="unknown stage"):
        dm.setup("train")


def test_built_from_the_hydra_data_config():
    from hydra.utils import instantiate

    from ulrzoo.config.validation import compose

    root = compose(["+pipeline=pp", "+seg=deeplab", f"scale.hr={HR}", "scale.batch_size=2", "degrade.lr_size=8"])
    root.data.splits = {"train": 2, "val": 1, "test": 1}
    dm = instantiate(root.data)
    assert isinstance(dm, ULRDataModule) and isinstance(dm.degradation, Degradation)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["hr"].shape == (2, 3, HR, HR) and batch["lr"].shape == (2, 3, 8, 8)
