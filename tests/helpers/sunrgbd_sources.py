"""Fake SUN RGB-D sources written in each real layout, shared by tests/data/test_prepare_*.py and test_prepared.py.

The official release (scipy v5 or h5py v7.3 .mat files with real object references, JPEG images,
bit-rotated uint16 depth PNGs), the DFormer folder layout and the PNG sets; plus `cached`, which reads a
prepared cache back frame by frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np
import scipy.io

from ulrzoo.data.cache import open_split, read_manifest

# reference.md §3, typed in independently of ulrzoo.data.labels: NYU-40 id -> 13-class id.
NYU40_TO_13_REF = [0, 12, 5, 6, 1, 4, 9, 10, 12, 13, 6, 8, 6, 13, 10, 6, 13, 6, 7, 7, 5, 7, 3, 2, 6, 11, 7, 7, 7, 7,
                   7, 7, 6, 7, 7, 7, 7, 7, 7, 6, 7]
SIZES = [(40, 50), (44, 48), (36, 60), (48, 40), (40, 40), (42, 52)]
CROP = 32


def crop(a: np.ndarray, s: int = CROP) -> np.ndarray:
    h, w = a.shape[:2]
    return a[(h - s) // 2:(h - s) // 2 + s, (w - s) // 2:(w - s) // 2 + s]


def rotate_left3(mm: np.ndarray) -> np.ndarray:
    """How the SUN RGB-D toolbox stores millimetres in its depth PNGs (the inverse of read3dPoints)."""
    d = mm.astype(np.uint32)
    return (((d << 3) | (d >> 13)) & 0xFFFF).astype(np.uint16)


def _rgb(rng, h, w):
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def _write_rgb(path: Path, rgb: np.ndarray) -> np.ndarray:
    """Write RGB (JPEG or PNG by suffix) and return what a decoder reads back (JPEG is lossy)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), rgb[:, :, ::-1])
    return cv2.imread(str(path), cv2.IMREAD_COLOR)[:, :, ::-1] if path.suffix == ".jpg" else rgb


def write_png(path: Path, a: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), a)


def write_official(root: Path, sizes=SIZES, seed: int = 0, with_split: bool = True, n_test: int = 2,
                   v73: bool = False) -> list[dict]:
    """The official release: SUNRGBD/ tree, SUNRGBDMeta.mat, SUNRGBD2Dseg.mat (v7.3), allsplit.mat.

    Meta and allsplit are MATLAB v5 files (scipy), or v7.3 (h5py) with ``v73``.

    Returns per frame: name, rgb (as decoded), label37, mm (depth_bfx millimetres).
    """
    rng = np.random.default_rng(seed)
    frames = []
    fields = ("sequenceName", "rgbpath", "rgbname", "depthname", "depthpath")
    meta = np.zeros((1, len(sizes)), dtype=[(k, object) for k in fields])
    for k, (h, w) in enumerate(sizes):
        folder = f"kv1/NYUdata/NYU{k + 1:04d}"
        d = root / "SUNRGBD" / folder
        rgb = _write_rgb(d / "image" / f"NYU{k + 1:04d}.jpg", _rgb(rng, h, w))
        mm = rng.integers(300, 9000, (h, w)).astype(np.uint16)
        write_png(d / "depth_bfx" / f"NYU{k + 1:04d}.png", rotate_left3(mm))
        write_png(d / "depth" / f"NYU{k + 1:04d}.png", rotate_left3(mm + 1))   # must lose to depth_bfx
        label = rng.integers(0, 38, (h, w)).astype(np.uint16)
        frames.append({"name": folder, "rgb": rgb, "label": label, "mm": mm})
        base = f"/n/fs/sun3d/data/SUNRGBD/{folder}"
        meta[0, k] = (f"SUNRGBD/{folder}", f"{base}/image/NYU{k + 1:04d}.jpg", f"NYU{k + 1:04d}.jpg",
                      f"NYU{k + 1:04d}.png", f"{base}/depth/NYU{k + 1:04d}.png")
    tool = root / "SUNRGBDtoolbox"
    (tool / "Metadata").mkdir(parents=True)
    if v73:
        with h5py.File(tool / "Metadata" / "SUNRGBDMeta.mat", "w") as f:
            group = f.create_group("SUNRGBDMeta")
            for field in meta.dtype.names:
                _h5_cell(f, group, field, [str(v) for v in meta[field][0]])
    else:
        scipy.io.savemat(tool / "Metadata" / "SUNRGBDMeta.mat", {"SUNRGBDMeta": meta})
    write_2dseg(tool / "Metadata" / "SUNRGBD2Dseg.mat", [f["label"] for f in frames])
    if with_split:
        paths = [f"/n/fs/sun3d/data/SUNRGBD/{f['name']}/" for f in frames]
        (tool / "traintestSUNRGBD").mkdir()
        split = tool / "traintestSUNRGBD" / "allsplit.mat"
        lists = {"alltest": paths[:n_test], "alltrain": paths[n_test:]}   # toolbox order: the first frames are test
        if v73:
            with h5py.File(split, "w") as f:
                for key, values in lists.items():
                    _h5_cell(f, f, key, values)
        else:
            scipy.io.savemat(split, {k: np.array(v, dtype=object) for k, v in lists.items()})
    return frames


def _h5_cell(f: h5py.File, parent, name: str, strings: list[str]) -> None:
    """A MATLAB v7.3 cell of strings (or struct field): N x 1 references to uint16 char arrays."""
    refs = parent.create_dataset(name, (len(strings), 1), dtype=h5py.ref_dtype)
    for i, text in enumerate(strings):
        chars = f.create_dataset(f"#refs#/{parent.name.strip('/')}_{name}_{i}",
                                 data=np.array([[ord(c)] for c in text], np.uint16))
        chars.attrs["MATLAB_class"] = np.bytes_("char")
        refs[i, 0] = chars.ref


def write_2dseg(path: Path, labels: list[np.ndarray]) -> None:
    """SUNRGBD2Dseg.mat as MATLAB v7.3 writes it: seglabel = an N x 1 cell of references to (W,H) arrays."""
    with h5py.File(path, "w") as f:
        refs = f.create_group("#refs#")
        seglabel = f.create_group("SUNRGBD2Dseg").create_dataset("seglabel", (len(labels), 1), dtype=h5py.ref_dtype)
        for i, label in enumerate(labels):
            seglabel[i, 0] = refs.create_dataset(f"l{i}", data=label.T.astype(np.float64)).ref


def write_dformer(root: Path, sizes=SIZES, seed: int = 1, depth: bool = True) -> list[dict]:
    """DFormer style: RGB/*.png, labels/*.png, Depth/*.png (uint16 mm), train.txt (paths) / test.txt (stems)."""
    rng = np.random.default_rng(seed)
    frames = []
    for k, (h, w) in enumerate(sizes):
        stem = f"{k:05d}"
        rgb = _write_rgb(root / "RGB" / f"{stem}.png", _rgb(rng, h, w))
        label = rng.integers(0, 38, (h, w)).astype(np.uint8)
        write_png(root / "labels" / f"{stem}.png", label)
        mm = rng.integers(300, 12000, (h, w)).astype(np.uint16)
        if depth:
            write_png(root / "Depth" / f"{stem}.png", mm)
        frames.append({"name": stem, "rgb": rgb, "label": label, "mm": mm})
    names = [f["name"] for f in frames]
    (root / "train.txt").write_text("".join(f"RGB/{s}.png labels/{s}.png\n" for s in names[2:]))
    (root / "test.txt").write_text("".join(f"{s}\n" for s in names[:2]))
    return frames


def write_pngset(root: Path, n: int = 5, seed: int = 2, kind: str = "13") -> list[dict]:
    """img-XXXXXX.png images with img13labels-XXXXXX.png (kind "13") or label37/img-XXXXXX.png (kind "37")."""
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(1, n + 1):
        rgb = _write_rgb(root / "image" / f"img-{k:06d}.png", _rgb(rng, 40, 44))
        top = 14 if kind == "13" else 38
        label = rng.integers(0, top, (40, 44)).astype(np.uint8)
        write_png(root / ("label13" if kind == "13" else "label37") /
                   (f"img13labels-{k:06d}.png" if kind == "13" else f"img-{k:06d}.png"), label)
        frames.append({"name": f"image/img-{k:06d}", "rgb": rgb, "label": label})
    return frames


def cached(out: Path) -> dict[str, dict]:
    """Every frame of a cache by name: split, rgb, label, depth."""
    manifest = read_manifest(out)
    frames = {}
    for split in manifest["counts"]:
        a = open_split(out, split)
        for i, name in enumerate(a.names):
            frames[name] = {"split": split, "rgb": np.array(a.rgb[i]), "label": np.array(a.label[i]),
                            "depth": None if a.depth is None else np.array(a.depth[i])}
    return frames
