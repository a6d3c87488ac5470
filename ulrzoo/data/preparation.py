"""SUN RGB-D or NYUv2 as downloaded -> a prepared cache (``prepare``; the format is ``ulrzoo.data.cache``): each
frame centre-cropped, its labels mapped to the paper's 14 classes (``ulrzoo.data.labels.map_labels``), and the
frames assigned to train/val/test by ``assign_splits`` (``paper``: a seeded split in the paper's 9000/668/667
proportions; ``official``: the layout's lists, then a seeded val carve-out). The manifest records the rule and
the seed. The command is ``ulrzoo prepare`` (``ulrzoo/cli/prepare.py``, which documents the split rules)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ulrzoo.data.cache import CacheWriter, check_target
from ulrzoo.data.labels import map_labels
from ulrzoo.data.sources import Source, listing

DATASETS = ("sunrgbd", "nyuv2")
SPLIT_MODES = ("paper", "official")
DEFAULT_SPLIT = {"sunrgbd": "paper", "nyuv2": "official"}
PAPER_SIZES = {"train": 9000, "val": 668, "test": 667}
PAPER_TOTAL = sum(PAPER_SIZES.values())   # 10,335 SUN RGB-D frames
NYU_TRAIN_SHARE = 795 / 1449              # the standard NYUv2 split's proportion


class PrepareError(ValueError):
    """Input that cannot be prepared as asked (frame sizes, split options...); the message names the files."""


def open_source(dataset: str, src: str | Path, labels40: str | Path | None = None,
                split_file: str | Path | None = None, use_depth: bool = True) -> Source:
    """Open ``src`` with the reader of ``dataset`` ("sunrgbd" or "nyuv2")."""
    if dataset == "sunrgbd":
        from ulrzoo.data.sources.sunrgbd import open_sunrgbd

        if labels40 or split_file:
            raise PrepareError("labels40=/ split_file=are NYUv2 options; SUN RGB-D takes its split from the layout")
        return open_sunrgbd(src, use_depth=use_depth)
    if dataset == "nyuv2":
        from ulrzoo.data.sources.nyuv2 import NyuLabeled

        return NyuLabeled(src, labels40=labels40, split_file=split_file, use_depth=use_depth)
    raise PrepareError(f"unknown dataset {dataset!r}; use one of {DATASETS}")


# ----------------------------------------------------------------------------------------
# Splits
# ----------------------------------------------------------------------------------------
def _share(n: int, part: int, minimum: int = 1) -> int:
    return max(round(n * part / PAPER_TOTAL), minimum if n >= 3 else 0)


def assign_splits(n: int, mode: str, seed: int, official: dict[str, list[int]] | None = None,
                  val_size: int | None = None, random_train_share: float | None = None,
                  ) -> tuple[dict[str, list[int]], dict[str, Any]]:
    """Frame indices per split (each sorted) and the manifest's description of how they were drawn.

    Args:
        n: number of frames.
        mode: "paper" (seeded random, the paper's proportions) or "official" (``official`` lists +
            a seeded val carve-out from train).
        seed: seed of every random choice.
        official: {"train": [...], "test": [...]} for mode "official"; None draws a seeded random
            train/test split with ``random_train_share`` instead (NYUv2 without splits.mat).
        val_size: val frames (default: the paper's val share of ``n``).
    """
    if mode not in SPLIT_MODES:
        raise PrepareError(f"unknown split={mode!r}; use one of {SPLIT_MODES}")
    rng = np.random.default_rng(seed)
    n_val = _share(n, PAPER_SIZES["val"]) if val_size is None else int(val_size)
    if mode == "paper":
        n_test = _share(n, PAPER_SIZES["test"])
        if n_val < 0 or n_val + n_test >= n:
            raise PrepareError(f"val_size={n_val} leaves no training frames out of {n} (test takes {n_test})")
        perm = rng.permutation(n)
        splits = {"train": perm[n_val + n_test:], "val": perm[:n_val], "test": perm[n_val:n_val + n_test]}
        rule = (f"seeded random split (numpy default_rng({seed}).permutation) in the paper's proportions "
                f"{PAPER_SIZES['train']}/{PAPER_SIZES['val']}/{PAPER_SIZES['test']} of {PAPER_TOTAL}: "
                f"val=round(N*668/10335), test=round(N*667/10335), train=rest; N={n}")
        if val_size is not None:
            rule += f"; val size set to {n_val} by val_size="
    else:
        if official is None:
            if random_train_share is None:
                raise PrepareError("split=official needs the layout's split lists, and this source has none; "
                                   "use split=paper (or a layout with a split file)")
            perm = rng.permutation(n)
            n_train = round(n * random_train_share)
            official = {"train": sorted(perm[:n_train].tolist()), "test": sorted(perm[n_train:].tolist())}
            origin = f"seeded random train/test ({n_train}/{n - n_train}, the standard {random_train_share:.4f} share)"
        else:
            origin = "the source's official train/test lists"
        train = np.asarray(official["train"], dtype=np.int64)
        if n_val < 0 or n_val >= len(train):
            raise PrepareError(f"val_size={n_val} must be smaller than the {len(train)} official training frames")
        val_pos = rng.choice(len(train), size=n_val, replace=False)
        keep = np.ones(len(train), dtype=bool)
        keep[val_pos] = False
        splits = {"train": train[keep], "val": train[val_pos], "test": np.asarray(official["test"], dtype=np.int64)}
        rule = (f"{origin}; val = {n_val} frames drawn from train with numpy default_rng({seed}).choice "
                f"(default val size: the paper's val share round(N*668/10335) of N={n})")
        unassigned = n - sum(len(v) for v in splits.values())
        if unassigned:
            rule += f"; {unassigned} frames are in neither official list and are left out"
    out = {k: sorted(int(i) for i in v) for k, v in splits.items()}
    return out, {"mode": mode, "seed": int(seed), "val_size": n_val, "rule": rule,
                 "sizes": {k: len(v) for k, v in out.items()}}


# ----------------------------------------------------------------------------------------
# Frames
# ----------------------------------------------------------------------------------------
def centre_crop(a: np.ndarray, size: int) -> np.ndarray:
    """The central size x size window of an (H,W,...) array (top/left offsets floor((H-size)/2))."""
    h, w = a.shape[:2]
    top, left = (h - size) // 2, (w - size) // 2
    return a[top:top + size, left:left + size]


def check_sizes(source: Source, indices: list[int], size: int) -> None:
    """Refuse frames smaller than the crop, listing every one of them, before anything is written."""
    small = []
    for i in indices:
        h, w = source.image_size(i)
        if h < size or w < size:
            small.append(f"{source.files(i)} ({h}x{w})")
    if small:
        raise PrepareError(f"{len(small)} frames are smaller than the {size}x{size} crop: {listing(small)}. "
                           "Use a smaller size=")


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Metres (float) -> uint16 millimetres, rounded; non-finite and negative become 0, far clipped at 65.535 m."""
    mm = np.nan_to_num(np.asarray(depth, dtype=np.float64) * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)


def _write_frame(source: Source, i: int, size: int, target, k: int) -> None:
    frame = source.frame(i)
    if frame.label.shape != frame.rgb.shape[:2]:
        raise PrepareError(f"{source.files(i)}: image is {frame.rgb.shape[:2]} but its label map is "
                           f"{frame.label.shape}; they must match")
    if frame.rgb.shape[0] < size or frame.rgb.shape[1] < size:
        raise PrepareError(f"{source.files(i)} ({frame.rgb.shape[0]}x{frame.rgb.shape[1]}) is smaller than the "
                           f"{size}x{size} crop; use a smaller size=")
    # the whole map is checked (not just the crop): a value outside the table means a wrong source or table
    label = centre_crop(map_labels(frame.label, source.label_space, where=source.files(i)), size)
    target.rgb[k] = centre_crop(frame.rgb, size)
    target.label[k] = label
    if target.depth is not None:
        if frame.depth is None or frame.depth.shape != frame.rgb.shape[:2]:
            got = None if frame.depth is None else frame.depth.shape
            raise PrepareError(f"{source.files(i)}: depth map {got} does not match the image {frame.rgb.shape[:2]}")
        target.depth[k] = depth_to_mm(centre_crop(frame.depth, size))
    target.names[k] = frame.name


def prepare(dataset: str, src: str | Path, out: str | Path, size: int = 384, split: str | None = None,
            seed: int = 0, val_size: int | None = None, split_file: str | Path | None = None,
            labels40: str | Path | None = None, force: bool = False, depth: bool = True,
            progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Prepare ``dataset`` from ``src`` into the cache folder ``out``; returns the manifest.

    See the module docstring for the crop, label mapping and split rules.

    Raises:
        SourceError: the source cannot be read (missing files, counts that do not match, corrupt .mat).
        LabelValueError: a label value outside the source's 37/40-class table (names the file).
        PrepareError: frames smaller than the crop, or split options that cannot be met.
        CacheError: ``out`` already exists (without ``force``), or another prepare is writing it.
    """
    if int(size) != size or size < 1:
        raise PrepareError(f"size= must be a positive int, got {size!r}")
    size = int(size)
    split = split or DEFAULT_SPLIT.get(dataset, "paper")
    say = progress or (lambda msg: None)
    check_target(out, force)   # an out=in the way is refused before the source is opened and checksummed
    source = open_source(dataset, src, labels40=labels40, split_file=split_file, use_depth=depth)
    try:
        say(f"{source!r}")
        splits, split_info = assign_splits(
            len(source), split, seed, source.official_split, val_size,
            random_train_share=NYU_TRAIN_SHARE if dataset == "nyuv2" else None)
        indices = [i for v in splits.values() for i in v]
        check_sizes(source, indices, size)
        say("checksumming the source")
        info = {"dataset": dataset, "split": split_info,
                "source": {"layout": source.layout, "path": str(Path(src).resolve()), "frames": len(source),
                           "label_space": source.label_space,
                           "label_map": f"ulrzoo.data.labels.LABEL_MAPS[{source.label_space!r}]",
                           "checksums": source.checksums()},
                "crop": "centre crop, offsets floor((H-S)/2), floor((W-S)/2)"}
        with CacheWriter(out, force=force) as writer:
            start, done = time.monotonic(), 0
            for name, idx in splits.items():
                target = writer.create_split(name, len(idx), size, source.has_depth)
                for k, i in enumerate(idx):
                    _write_frame(source, i, size, target, k)
                    done += 1
                    if done % 500 == 0:
                        say(f"{done}/{len(indices)} frames ({done / (time.monotonic() - start):.1f}/s)")
            manifest = writer.commit(info)
        say(f"wrote {writer.out}: {manifest['counts']}")
        return manifest
    finally:
        source.close()


