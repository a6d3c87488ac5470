"""Train and test on a prepared cache: ``data=sunrgbd data.root=PATH`` (or ``data=nyuv2``).

:class:`PreparedScenes` gives the same items as ``SyntheticScenes`` from the memory-mapped arrays
of ``ulrzoo.data.cache`` (no image decoding at load time), resized on load when the run's HR size
differs from the cache's crop (``scale=quick`` on a 384 cache). :func:`prepared_datamodule` wraps
it in the ``ULRDataModule`` every pipeline uses.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from ulrzoo.data.cache import CacheError, SplitArrays, open_split, read_manifest
from ulrzoo.data.classes import NUM_CLASSES
from ulrzoo.data.datamodule import ULRDataModule, make_item
from ulrzoo.data.degrade import Degradation, quantize16

DEPTH_RANGE_MM = 10000.0   # depth_hr = mm / 10 m, clamped to [0, 1]


class PreparedScenes(Dataset):
    """One split of a prepared cache as ``{hr, lr, label, name}`` items (plus depth when asked).

    Args:
        split: "train", "val" or "test".
        num: the first ``num`` items, or None for all of them.
        degradation: HR -> LR transform (``Degradation``).
        root: the cache folder written by ``ulrzoo prepare``.
        hr_size: side of the items; None = the cache's crop size, else resized on load
            (cv2 INTER_AREA for RGB, INTER_NEAREST for labels and depth).
        with_depth: add ``depth_hr`` (1,H,W) = mm/10000 clamped to [0,1], 16-bit quantized, and
            ``depth_lr`` = ``degradation.depth(depth_hr)``.

    Items: ``hr`` float32 (3,H,W) in [0,1], ``lr`` float32 (3,h,w), ``label`` int64 (H,W), ``name`` str.
    """

    def __init__(self, split: str, num: int | None, degradation: Degradation, root: str | Path,
                 hr_size: int | None = None, with_depth: bool = False) -> None:
        if not callable(degradation):
            raise TypeError(f"PreparedScenes: degradation must be callable (a Degradation), got {type(degradation).__name__}")
        self.root, self.split = Path(root), split
        self.manifest = read_manifest(self.root)
        arrays = open_split(self.root, split, self.manifest)   # verifies shapes, dtypes and counts now
        available = len(arrays)
        if num is not None and (int(num) != num or not 0 <= num <= available):
            raise ValueError(f"PreparedScenes: split {split!r} of {self.root} has {available} items; "
                             f"num must be an int in [0, {available}] or None (all), got {num!r}")
        if with_depth and arrays.depth is None:
            raise CacheError(f"PreparedScenes: with_depth=True but {self.root} was prepared without depth "
                             "(its source had none, or depth=false); set data.depth=false or prepare from a source with depth")
        self.crop_size = int(self.manifest["crop_size"])
        if hr_size is not None and (int(hr_size) != hr_size or hr_size < 1):
            raise ValueError(f"PreparedScenes: hr_size must be a positive int or None, got {hr_size!r}")
        self.hr_size = self.crop_size if hr_size is None else int(hr_size)
        self.num = available if num is None else int(num)
        self.degradation, self.with_depth = degradation, bool(with_depth)
        self._arrays: SplitArrays | None = arrays

    def __getstate__(self) -> dict:
        # Memmaps would pickle as full copies of the arrays: workers reopen the files instead.
        return {**self.__dict__, "_arrays": None}

    def arrays(self) -> SplitArrays:
        """The split's memory-mapped arrays (opened lazily in each loader worker)."""
        if self._arrays is None:
            self._arrays = open_split(self.root, self.split, self.manifest)
        return self._arrays

    def __len__(self) -> int:
        return self.num

    def _resize(self, a: np.ndarray, interpolation: int) -> np.ndarray:
        if self.hr_size == self.crop_size:
            return a
        return cv2.resize(a, (self.hr_size, self.hr_size), interpolation=interpolation)

    def __getitem__(self, i: int) -> dict:
        i = int(i)
        if i < 0:
            i += self.num
        if not 0 <= i < self.num:
            raise IndexError(f"PreparedScenes[{self.split}]: index {i} out of range for {self.num} items")
        a = self.arrays()
        rgb = self._resize(np.array(a.rgb[i]), cv2.INTER_AREA)
        label = self._resize(np.array(a.label[i]), cv2.INTER_NEAREST)
        depth = None
        if self.with_depth:
            mm = self._resize(np.array(a.depth[i]), cv2.INTER_NEAREST)
            depth = quantize16(torch.from_numpy(mm.astype(np.float32))[None] / DEPTH_RANGE_MM)
        return make_item(rgb, label, a.names[i], self.degradation, depth)

    def __repr__(self) -> str:
        return (f"PreparedScenes(split={self.split!r}, num={self.num}, root={str(self.root)!r}, "
                f"hr_size={self.hr_size}, with_depth={self.with_depth})")


def prepared_datamodule(root: str | Path, hr_size: int | None, degradation: Degradation, batch_size: int = 8,
                        num_workers: int = 0, eval_batch_size: int | None = None, num_classes: int = NUM_CLASSES,
                        seed: int = 0, depth: bool = False, name: str | None = None,
                        splits: dict[str, int | None] | None = None, pin_memory: bool = False) -> ULRDataModule:
    """The ULRDataModule over a prepared cache (every item of train/val/test unless ``splits`` caps them).

    ``splits`` (optional) maps split names to item counts (None = all), e.g. ``{"train": 8, "val": 4, "test": 4}``
    for a quick check; a split missing from it is not loaded.
    """
    if root is None or str(root) in ("", "???"):
        raise CacheError("data.root is not set: pass data.root=PATH of a cache made by ulrzoo prepare")
    manifest = read_manifest(root)   # fail at construction, not in the first training step
    if int(num_classes) != NUM_CLASSES:
        raise ValueError(f"prepared_datamodule: {root} holds the paper's {NUM_CLASSES} classes "
                         f"({manifest.get('label_space')}), but num_classes={num_classes}")
    if depth and not manifest["has_depth"]:
        raise CacheError(f"data.depth=true but {root} was prepared without depth; set data.depth=false or "
                         "prepare from a source with depth")
    splits = {"train": None, "val": None, "test": None} if splits is None else dict(splits)
    factory = functools.partial(PreparedScenes, root=str(root), hr_size=hr_size)
    return ULRDataModule(factory, splits, degradation, batch_size=batch_size, num_workers=num_workers,
                         eval_batch_size=eval_batch_size, num_classes=num_classes, pin_memory=pin_memory,
                         seed=seed, depth=depth, name=name)
