"""The LightningDataModule every pipeline trains and tests on.

It turns a dataset factory (a Hydra ``_partial_`` of SyntheticScenes, SUN RGB-D, a folder...)
into train/val/test loaders of ``{hr, lr, label, name}`` batches and computes the location
prior (the most frequent training class per pixel), the floor any ULR model must beat.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ulrzoo.data.degrade import Degradation

def make_item(rgb: np.ndarray, label: np.ndarray, name: str, degradation: Degradation,
              depth: torch.Tensor | None = None) -> dict[str, Any]:
    """The sample every dataset returns: ``hr`` float (3,H,W) in [0,1], ``lr`` = degradation(hr), ``label``
    int64 (H,W), ``name``; with ``depth`` ((1,H,W) in [0,1], 16-bit), also ``depth_hr`` and ``depth_lr``
    (the same degradation: what a 16x16 depth sensor would deliver).

    rgb: (H,W,3) uint8; label: (H,W) integer class ids.
    """
    hr = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0)
    item = {"hr": hr, "lr": degradation(hr).float(), "label": torch.from_numpy(label.astype(np.int64)), "name": name}
    if depth is not None:
        item["depth_hr"] = depth
        item["depth_lr"] = degradation.depth(depth).float()
    return item


_STAGE_SPLITS: dict[str | None, tuple[str, ...]] = {
    "fit": ("train", "val"),
    "validate": ("val",),
    "test": ("test",),
    "predict": ("test",),
    None: ("train", "val", "test"),
}


class ULRDataModule(L.LightningDataModule):
    """Train/val/test loaders over datasets built by ``dataset(split=..., num=..., degradation=...)``.

    Args:
        dataset: factory called as ``dataset(split=name, num=n, degradation=degradation)``.
        splits: items per split, e.g. ``{"train": 900, "val": 67, "test": 67}``; a ``null`` size means
            "every item the dataset has for that split" (prepared caches, folders).
        degradation: the HR -> LR transform handed to every split.
        batch_size: training batch size.
        num_workers: loader worker processes (persistent when > 0).
        eval_batch_size: val/test batch size (defaults to ``batch_size``).
        num_classes: label space size; labels outside [0, num_classes) are ignored by the prior.
        pin_memory: pin host memory in the loaders (useful on GPU).
        seed: seed of the training shuffle (reproducible sample order across runs).
        depth: also load ``depth_hr`` / ``depth_lr`` (the dataset must support ``with_depth``).
        name: the data config's name (synthetic, sunrgbd, nyuv2, folder), for results and logs.
    """

    def __init__(self, dataset: Callable[..., Dataset], splits: dict[str, int], degradation: Degradation,
                 batch_size: int = 8, num_workers: int = 0, eval_batch_size: int | None = None,
                 num_classes: int = 14, pin_memory: bool = False, seed: int = 0, depth: bool = False,
                 name: str | None = None) -> None:
        super().__init__()
        if not callable(dataset):
            raise TypeError("ULRDataModule: dataset must be a callable factory (a Hydra _partial_), "
                            f"got {type(dataset).__name__}")
        splits = dict(splits)
        unknown = set(splits) - {"train", "val", "test"}
        if unknown:
            raise ValueError(f"ULRDataModule: unknown split names {sorted(unknown)}; use train, val, test")
        for split, n in splits.items():
            if n is not None and (int(n) != n or n < 0):
                raise ValueError(f"ULRDataModule: split {split!r} size must be a non-negative int or null "
                                 f"(all items), got {n!r}")
        if batch_size < 1 or (eval_batch_size is not None and eval_batch_size < 1):
            raise ValueError(f"ULRDataModule: batch sizes must be >= 1, got {batch_size}, {eval_batch_size}")
        if num_workers < 0:
            raise ValueError(f"ULRDataModule: num_workers must be >= 0, got {num_workers}")
        self.dataset_factory = dataset
        self.splits = {k: None if v is None else int(v) for k, v in splits.items()}
        self.degradation = degradation
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size) if eval_batch_size is not None else self.batch_size
        self.num_workers = int(num_workers)
        self.num_classes = int(num_classes)
        self.pin_memory = bool(pin_memory)
        self.seed = int(seed)
        self.depth = bool(depth)
        self.name = name
        self.datasets: dict[str, Dataset] = {}
        self._location_prior: torch.Tensor | None = None

    # --- datasets ----------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        """Build the configured datasets this stage needs (idempotent: built splits are kept)."""
        if stage not in _STAGE_SPLITS:
            raise ValueError(f"ULRDataModule.setup: unknown stage {stage!r}; expected one of {list(_STAGE_SPLITS)}")
        for name in _STAGE_SPLITS[stage]:
            if name in self.splits:
                self._build(name)

    def _build(self, name: str) -> Dataset:
        if name not in self.datasets:
            if name not in self.splits:
                raise KeyError(f"ULRDataModule: split {name!r} is not configured; splits are {self.splits}")
            extra = {"with_depth": True} if self.depth else {}  # only datasets that can give depth are asked for it
            self.datasets[name] = self.dataset_factory(split=name, num=self.splits[name], degradation=self.degradation,
                                                       **extra)
        return self.datasets[name]

    # --- loaders ----------------------------------------------------------------------
    def _loader(self, name: str, batch_size: int, shuffle: bool) -> DataLoader:
        ds = self._build(name)
        generator = torch.Generator().manual_seed(self.seed) if shuffle else None
        return DataLoader(ds, batch_size=batch_size, shuffle=shuffle, drop_last=False, generator=generator,
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
                          pin_memory=self.pin_memory)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", self.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", self.eval_batch_size, shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()

    # --- summaries ------------------------------------------------------------------------
    def _first_dataset(self) -> Dataset:
        for name in ("train", "val", "test"):
            if name in self.splits and self.splits[name] != 0 and len(self._build(name)) > 0:
                return self._build(name)
        raise RuntimeError(f"ULRDataModule: every split is empty ({self.splits}); nothing to read sizes from")

    @property
    def hr_size(self) -> tuple[int, int]:
        """(H, W) of the label maps (and HR images)."""
        label = self._first_dataset()[0]["label"]
        return int(label.shape[-2]), int(label.shape[-1])

    def location_prior(self) -> torch.Tensor:
        """(H,W) int64: the most frequent training class at each pixel (ties -> lowest class id).

        Counted over the whole train split once, then cached on the instance.
        """
        if self._location_prior is None:
            ds = self._build("train")
            if len(ds) == 0:
                raise RuntimeError("ULRDataModule.location_prior: the train split is empty")
            counts = None
            for i in range(len(ds)):
                label = np.asarray(ds[i]["label"], dtype=np.int64)
                if counts is None:
                    hw = label.shape
                    counts = np.zeros((self.num_classes, label.size), dtype=np.int64)
                    pixel = np.arange(label.size)
                elif label.shape != hw:
                    raise ValueError(f"location_prior: train label {i} has shape {label.shape}, expected {hw}; "
                                     "the prior needs equal-sized label maps")
                flat = label.ravel()
                valid = (flat >= 0) & (flat < self.num_classes)
                counts += np.bincount(flat[valid] * flat.size + pixel[valid],
                                      minlength=self.num_classes * flat.size).reshape(self.num_classes, -1)
            self._location_prior = torch.from_numpy(counts.argmax(axis=0).reshape(hw))  # argmax: first max
        return self._location_prior

    def describe(self) -> dict[str, Any]:
        """Split sizes, image sizes and degradation, e.g. for logs and results.json."""
        return {
            "name": self.name,
            "splits": {name: len(self._build(name)) for name in self.splits},
            "hr_size": list(self.hr_size),
            "lr_size": getattr(self.degradation, "lr_size", None),
            "degradation": repr(self.degradation),
            "batch_size": self.batch_size,
            "eval_batch_size": self.eval_batch_size,
            "num_classes": self.num_classes,
        }
