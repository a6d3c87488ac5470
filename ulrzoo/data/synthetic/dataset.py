"""The torch Dataset of the synthetic scenes: what ``conf/data/synthetic.yaml`` instantiates.

Each split reads its own disjoint range of scene indices of one synthetic world (``seed``),
renders them at ``hr_size`` (:func:`render_scene`), optionally keeps them in memory, and
turns them into the shared ``{hr, lr, label, name[, depth_hr, depth_lr]}`` item.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from ulrzoo.data.datamodule import make_item
from ulrzoo.data.degrade import Degradation, quantize16
from ulrzoo.data.synthetic.render import Scene, render_scene

SPLIT_OFFSETS: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000}


class SyntheticScenes(Dataset):
    """A split of procedurally rendered indoor scenes.

    Args:
        split: "train", "val" or "test"; each uses its own disjoint range of scene indices.
        num: number of scenes in the split.
        hr_size: side of the square HR image and label map (the paper: 384).
        degradation: HR -> LR transform (a :class:`Degradation`).
        seed: which synthetic world; fixed per dataset, independent of the training seed.
        cache: keep rendered scenes (uint8 RGB + labels) in memory after the first access.
        with_depth: also return ``depth_hr`` (1,H,W) and ``depth_lr`` (1,h,w): metric depth divided by
            ``depth_range`` (metres) into [0,1], 16-bit quantized; the LR frame by the same degradation
            as the RGB image, as a 16x16 depth sensor would deliver it.
        depth_range: the depth (metres) that maps to 1.0.

    Items are dicts: ``hr`` float32 (3,H,W) in [0,1], ``lr`` float32 (3,h,w) = degradation(hr),
    ``label`` int64 (H,W), ``name`` "synthetic-<split>-<i:06d>".
    """

    def __init__(self, split: str, num: int, hr_size: int, degradation: Degradation, seed: int = 0,
                 cache: bool = True, with_depth: bool = False, depth_range: float = 10.0) -> None:
        if split not in SPLIT_OFFSETS:
            raise ValueError(f"SyntheticScenes: unknown split {split!r}; valid splits: {', '.join(SPLIT_OFFSETS)}")
        if int(num) != num or num < 0 or num > 1_000_000:
            raise ValueError(f"SyntheticScenes: num must be an int in [0, 1000000], got {num!r}")
        if int(hr_size) != hr_size or hr_size < 1:
            raise ValueError(f"SyntheticScenes: hr_size must be a positive int, got {hr_size!r}")
        if not callable(degradation):
            raise TypeError("SyntheticScenes: degradation must be callable (a Degradation), "
                            f"got {type(degradation).__name__}")
        self.split, self.num, self.hr_size = split, int(num), int(hr_size)
        self.degradation, self.seed = degradation, int(seed)
        self.cache, self.with_depth, self.depth_range = cache, with_depth, float(depth_range)
        self._store: dict[int, Scene] = {}

    def __len__(self) -> int:
        return self.num

    def scene_index(self, i: int) -> int:
        """Global scene index of item i (split offset + i)."""
        return SPLIT_OFFSETS[self.split] + i

    def scene(self, i: int) -> Scene:
        """The rendered scene of item i (cached when ``cache`` is on)."""
        if not 0 <= i < self.num:
            raise IndexError(f"SyntheticScenes[{self.split}]: index {i} out of range for {self.num} scenes")
        sc = self._store.get(i)
        if sc is None:
            sc = render_scene(self.seed, self.scene_index(i), self.hr_size)
            if self.cache:
                self._store[i] = sc
        return sc

    def __getitem__(self, i: int) -> dict:
        i = int(i)
        if i < 0:
            i += self.num
        sc = self.scene(i)
        depth = quantize16(torch.from_numpy(sc.depth)[None] / self.depth_range) if self.with_depth else None
        return make_item(sc.rgb, sc.label, f"synthetic-{self.split}-{i:06d}", self.degradation, depth)

    def __repr__(self) -> str:
        return (f"SyntheticScenes(split={self.split!r}, num={self.num}, hr_size={self.hr_size}, "
                f"degradation={self.degradation!r}, seed={self.seed})")
