"""How fast the training loader feeds a prepared cache (images/s, degradation included).

    ulrzoo bench loader root=/tmp/fake384 make_fake=500      # write a fake 384 cache first
    ulrzoo bench loader root=/tmp/fake384 workers=2 batch=16 batches=50

The figure is the steady-state rate of ``train_dataloader()``: the first batch (worker start-up)
is not timed; the loader is cycled when it has fewer batches than asked.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ulrzoo.data.cache import CacheWriter
from ulrzoo.data.classes import NUM_CLASSES
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.prepared import prepared_datamodule


def make_fake_cache(root: str | Path, n: int, size: int = 384, seed: int = 0, force: bool = False,
                    with_depth: bool = False) -> dict:
    """Write a cache of ``n`` random training frames (plus 2 val, 2 test) at ``size``; returns its manifest.

    Images are smooth random fields (low-res noise upsampled) so the arrays are not trivially
    compressible; labels are random blocks of the 14 classes.
    """
    import cv2

    rng = np.random.default_rng(seed)
    with CacheWriter(root, force=force) as writer:
        for split, count in (("train", n), ("val", 2), ("test", 2)):
            target = writer.create_split(split, count, size, with_depth)
            for k in range(count):
                coarse = rng.integers(0, 256, (size // 16, size // 16, 3), dtype=np.uint8)
                target.rgb[k] = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_LINEAR)
                blocks = rng.integers(0, NUM_CLASSES, (8, 8), dtype=np.uint8)
                target.label[k] = cv2.resize(blocks, (size, size), interpolation=cv2.INTER_NEAREST)
                if target.depth is not None:
                    target.depth[k] = rng.integers(500, 8000, (size, size), dtype=np.uint16)
                target.names[k] = f"fake-{split}-{k:06d}"
        return writer.commit({"dataset": "fake", "split": {"mode": "fake", "seed": seed},
                              "source": {"layout": "fake", "frames": n + 4}})


def measure(root: str | Path, workers: int = 2, batch: int = 16, batches: int = 50, hr_size: int | None = None,
            lr_size: int = 16) -> dict:
    """Time ``batches`` training batches after one warm-up batch; returns images/s and the settings."""
    dm = prepared_datamodule(root, hr_size, Degradation(lr_size), batch_size=batch, num_workers=workers,
                             splits={"train": None})
    dm.setup("fit")
    loader = dm.train_dataloader()
    it = iter(loader)
    next(it)   # worker start-up and first memmap opens are not steady state
    images, start = 0, time.perf_counter()
    for _ in range(batches):
        try:
            b = next(it)
        except StopIteration:
            it = iter(loader)
            b = next(it)
        images += b["hr"].shape[0]
    seconds = time.perf_counter() - start
    return {"images_per_s": images / seconds, "images": images, "seconds": seconds, "workers": workers,
            "batch": batch, "hr_size": dm.hr_size[0], "lr_size": lr_size}


