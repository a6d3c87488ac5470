"""SUN RGB-D on disk: the official release, the DFormer layout and the 37/13-class PNG sets.

:func:`open_sunrgbd` detects which of these ``src`` holds (the official release and the common prepared layouts):

1. ``official``: ``SUNRGBD/`` (one folder per frame: ``image/*.jpg``, ``depth/``, ``depth_bfx/``)
   + ``SUNRGBDtoolbox/Metadata/SUNRGBDMeta.mat`` (frame folders and file names)
   + ``SUNRGBD2Dseg.mat`` (MATLAB v7.3, in ``SUNRGBDtoolbox/Metadata/`` or next to ``SUNRGBD/``;
   ``SUNRGBD2Dseg/seglabel[i][0]`` references frame i's (W,H) label map, values 0..37, in Meta order)
   + optionally ``SUNRGBDtoolbox/traintestSUNRGBD/allsplit.mat`` (``alltrain``/``alltest`` frame-folder
   paths, matched by the part after ``SUNRGBD/``). Depth is the toolbox's bit-rotated uint16 PNG:
   metres = (((d >> 3) | (d << 13)) & 0xFFFF) / 1000 (``read3dPoints.m``); ``depth_bfx/`` is preferred.
2. ``dformer``: ``RGB/<stem>.jpg``, ``labels/<stem>.png`` (0..37), optional ``Depth/<stem>.png``,
   ``train.txt``/``test.txt`` whose lines name files relative to the root (``RGB/x.jpg``) or bare stems.
   A 16-bit Depth PNG is read as millimetres; an 8-bit one has no metric scale and is skipped.
3. ``pngset``: images ``img-XXXXXX.{png,jpg}`` with labels, paired by number and by the sub-folders
   below the kind folder (so ``image/train/img-000001.jpg`` pairs ``label13/train/img13labels-000001.png``):
   37-class labels named ``img37labels-XXXXXX.png`` or ``label37-XXXXXX.png``, or ``img-XXXXXX.png`` inside a
   folder named ``label37``/``labels37``/``label``/``labels``; else 13-class ``img13labels-XXXXXX.png``.
   37-class labels win when both exist. No depth, no split file.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ulrzoo.data.sources import (
    TREE_CHECKSUM_NOTE,
    Frame,
    Source,
    SourceError,
    h5_cell_strings,
    image_size,
    listing,
    listing_sha256,
    mat_keys,
    mat_strings,
    open_mat,
    read_depth_png,
    read_label_png,
    read_rgb,
    require_files,
    sha256_file,
)

LAYOUTS = ("official", "dformer", "pngset")
OFFICIAL_HINT = ("The official SUN RGB-D release (SUNRGBD.zip, SUNRGBDtoolbox.zip) is at "
                 "https://rgbd.cs.princeton.edu/")
IMAGE_EXTS = (".jpg", ".jpeg", ".png")


def sun_depth_metres(raw: np.ndarray) -> np.ndarray:
    """The SUN RGB-D toolbox's depth decoding: rotate the uint16 bits right by 3, then mm -> metres."""
    if raw.dtype != np.uint16:
        raise SourceError(f"SUN RGB-D depth PNGs are 16-bit, got {raw.dtype}")
    d = raw.astype(np.uint32)
    return ((((d >> 3) | (d << 13)) & 0xFFFF).astype(np.float32) / 1000.0)


def _after_sunrgbd(path: str) -> str:
    """The part of a toolbox path after ``SUNRGBD/`` (``/n/fs/sun3d/data/SUNRGBD/kv1/...`` -> ``kv1/...``)."""
    path = path.replace("\\", "/")
    at = path.find("SUNRGBD/")
    return (path[at + len("SUNRGBD/"):] if at >= 0 else path.lstrip("/")).rstrip("/")


def detect_layout(src: Path) -> str:
    """Which SUN RGB-D layout ``src`` holds; SourceError listing what each layout needs otherwise."""
    src = Path(src)
    if not src.is_dir():
        raise SourceError(f"SUN RGB-D source {src} is not a folder")
    if _official_root(src) is not None:
        return "official"
    if (src / "RGB").is_dir() and (src / "labels").is_dir():
        return "dformer"
    if any(_PNGSET_IMAGE.match(p.name) for p in src.rglob("img-*")):
        return "pngset"
    raise SourceError(
        f"{src} holds no SUN RGB-D layout I know. Expected one of:\n"
        "  official: SUNRGBD/ + SUNRGBDtoolbox/Metadata/SUNRGBDMeta.mat + SUNRGBD2Dseg.mat\n"
        "  dformer:  RGB/*.jpg, labels/*.png, Depth/*.png, train.txt, test.txt\n"
        "  pngset:   img-XXXXXX.png images with img13labels-XXXXXX.png or 37-class label PNGs")


def open_sunrgbd(src: str | Path, use_depth: bool = True) -> Source:
    """Open a SUN RGB-D source in whichever supported layout ``src`` holds (see the module docstring)."""
    src = Path(src)
    layout = detect_layout(src)
    if layout == "official":
        return SunOfficial(_official_root(src), use_depth=use_depth)
    if layout == "dformer":
        return SunDFormer(src, use_depth=use_depth)
    return SunPngSet(src)


# ----------------------------------------------------------------------------------------
# 1. The official release
# ----------------------------------------------------------------------------------------
def _official_root(src: Path) -> Path | None:
    for root in (src, src.parent):
        if (root / "SUNRGBDtoolbox" / "Metadata" / "SUNRGBDMeta.mat").is_file():
            return root
    return None


def _struct_field(item: Any, field: str) -> str:
    value = getattr(item, field, "")
    return "" if value is None or (isinstance(value, np.ndarray) and value.size == 0) else str(value)


class SunOfficial(Source):
    """The official release: frames in SUNRGBDMeta.mat order, labels from SUNRGBD2Dseg.mat."""

    dataset, layout, label_space = "sunrgbd", "official", "sun37"

    def __init__(self, root: Path, use_depth: bool = True) -> None:
        self.root = Path(root)
        self.data_root = self.root / "SUNRGBD"
        self.meta_path = self.root / "SUNRGBDtoolbox" / "Metadata" / "SUNRGBDMeta.mat"
        seg_candidates = [self.root / "SUNRGBDtoolbox" / "Metadata" / "SUNRGBD2Dseg.mat", self.root / "SUNRGBD2Dseg.mat"]
        self.seg_path = next((p for p in seg_candidates if p.is_file()), None)
        if self.seg_path is None:
            raise SourceError(f"SUNRGBD2Dseg.mat (the 37-class labels) not found at {listing(seg_candidates)}. "
                              f"It ships in SUNRGBDtoolbox.zip. {OFFICIAL_HINT}")
        self.split_path = self.root / "SUNRGBDtoolbox" / "traintestSUNRGBD" / "allsplit.mat"
        self.folders, self.rgb_paths, depth_names = self._read_meta()
        self.names = self.folders
        self.depth_paths = [self._depth_path(folder, name) for folder, name in zip(self.folders, depth_names)]
        require_files(self.rgb_paths, "RGB images listed in SUNRGBDMeta.mat are",
                      f"Unpack SUNRGBD.zip into {self.data_root}. {OFFICIAL_HINT}")
        self._seg_file: h5py.File | None = None
        n_seg = self._seglabel().size
        if n_seg != len(self.folders):
            raise SourceError(f"frame count mismatch: {self.meta_path} lists {len(self.folders)} frames but "
                              f"{self.seg_path} holds {n_seg} label maps; both must come from the same toolbox")
        self.has_depth = use_depth and self._check_depth()
        self.official_split = self._read_split() if self.split_path.is_file() else None

    # --- metadata ----------------------------------------------------------------------
    def _read_meta(self) -> tuple[list[str], list[Path], list[str]]:
        mat = open_mat(self.meta_path, OFFICIAL_HINT)
        if "SUNRGBDMeta" not in mat.keys():
            raise SourceError(f"{self.meta_path} has no SUNRGBDMeta variable (it has {mat_keys(mat)})")
        if isinstance(mat, h5py.File):
            records = self._meta_records_h5(mat)
        else:
            records = [{f: _struct_field(item, f) for f in ("sequenceName", "rgbpath", "rgbname", "depthname", "depthpath")}
                       for item in np.atleast_1d(mat["SUNRGBDMeta"]).ravel()]
        folders, rgb_paths, depth_names = [], [], []
        for i, rec in enumerate(records):
            if rec["rgbpath"]:
                rgb_rel = _after_sunrgbd(rec["rgbpath"])
                folder = str(Path(rgb_rel).parent.parent.as_posix())
                rgb_name = rec["rgbname"] or Path(rgb_rel).name
            elif rec["sequenceName"] and rec["rgbname"]:
                folder, rgb_name = _after_sunrgbd(rec["sequenceName"]), rec["rgbname"]
            else:
                raise SourceError(f"{self.meta_path}: SUNRGBDMeta({i + 1}) has neither rgbpath nor sequenceName+rgbname")
            folders.append(folder)
            rgb_paths.append(self.data_root / folder / "image" / rgb_name)
            depth_names.append(rec["depthname"] or Path(rec["depthpath"]).name)
        if len(set(folders)) != len(folders):
            dup = sorted({f for f in folders if folders.count(f) > 1})
            raise SourceError(f"{self.meta_path}: frame folders listed more than once: {listing(dup)}")
        return folders, rgb_paths, depth_names

    @staticmethod
    def _meta_records_h5(f: h5py.File) -> list[dict[str, str]]:
        group = f["SUNRGBDMeta"]
        fields = {k: h5_cell_strings(f, group[k]) for k in ("sequenceName", "rgbpath", "rgbname", "depthname", "depthpath")
                  if k in group}
        n = max(len(v) for v in fields.values())
        return [{k: fields.get(k, [""] * n)[i] for k in ("sequenceName", "rgbpath", "rgbname", "depthname", "depthpath")}
                for i in range(n)]

    def _depth_path(self, folder: str, depth_name: str) -> Path | None:
        for sub in ("depth_bfx", "depth"):
            d = self.data_root / folder / sub
            if depth_name and (d / depth_name).is_file():
                return d / depth_name
            pngs = sorted(d.glob("*.png")) if d.is_dir() else []
            if len(pngs) == 1:
                return pngs[0]
        return None

    def _check_depth(self) -> bool:
        missing = [self.data_root / f for f, p in zip(self.folders, self.depth_paths) if p is None]
        if len(missing) == len(self.folders):
            return False
        if missing:
            raise SourceError(f"{len(missing)} frame folders have no depth PNG in depth_bfx/ or depth/: "
                              f"{listing(missing)}. Restore them, or prepare without depth (depth=false)")
        return True

    def _read_split(self) -> dict[str, list[int]]:
        mat = open_mat(self.split_path, OFFICIAL_HINT)
        index = {folder: i for i, folder in enumerate(self.folders)}
        split = {}
        for name, key in (("train", "alltrain"), ("test", "alltest")):
            if key not in mat.keys():
                raise SourceError(f"{self.split_path} has no {key!r} list (it has {mat_keys(mat)})")
            entries = h5_cell_strings(mat, mat[key]) if isinstance(mat, h5py.File) else mat_strings(mat[key])
            unknown = [e for e in entries if _after_sunrgbd(e) not in index]
            if unknown:
                raise SourceError(f"{len(unknown)} frames listed in {self.split_path} ({key}) are not in "
                                  f"{self.meta_path}: {listing(unknown)}")
            split[name] = sorted(index[_after_sunrgbd(e)] for e in entries)
        both = sorted(set(split["train"]) & set(split["test"]))
        if both:
            raise SourceError(f"{self.split_path}: frames in both alltrain and alltest: "
                              f"{listing([self.folders[i] for i in both])}")
        return split

    # --- frames ------------------------------------------------------------------------
    def _seglabel(self) -> h5py.Dataset:
        if self._seg_file is None:
            mat = open_mat(self.seg_path, OFFICIAL_HINT)
            if not isinstance(mat, h5py.File):
                raise SourceError(f"{self.seg_path} is not a MATLAB v7.3 (HDF5) file as the toolbox ships it")
            if "SUNRGBD2Dseg" not in mat or "seglabel" not in mat["SUNRGBD2Dseg"]:
                mat.close()
                raise SourceError(f"{self.seg_path} has no SUNRGBD2Dseg/seglabel dataset")
            self._seg_file = mat
        return self._seg_file["SUNRGBD2Dseg"]["seglabel"]

    def _label(self, i: int) -> np.ndarray:
        seglabel = self._seglabel()
        # MATLAB's N x 1 (or 1 x N) cell of references
        ref = seglabel[i] if seglabel.ndim == 1 else seglabel[i, 0] if seglabel.shape[1] == 1 else seglabel[0, i]
        try:
            return np.asarray(self._seg_file[ref]).T   # MATLAB stores (H,W) column-major: h5py reads (W,H)
        except (KeyError, ValueError, OSError) as err:
            raise SourceError(f"{self.seg_path}: label map {i + 1} ({self.folders[i]}) cannot be read ({err}); "
                              "the file may be truncated") from err

    def frame(self, i: int) -> Frame:
        depth = sun_depth_metres(read_depth_png(self.depth_paths[i])) if self.has_depth else None
        return Frame(self.folders[i], read_rgb(self.rgb_paths[i]), self._label(i), depth)

    def image_size(self, i: int) -> tuple[int, int]:
        return image_size(self.rgb_paths[i])

    def files(self, i: int) -> str:
        return f"{self.rgb_paths[i]} (label {i + 1} of {self.seg_path.name})"

    def checksums(self) -> dict[str, Any]:
        mats = [self.meta_path, self.seg_path] + ([self.split_path] if self.split_path.is_file() else [])
        images = self.rgb_paths + ([p for p in self.depth_paths if p is not None] if self.has_depth else [])
        return {"files": {p.relative_to(self.root).as_posix(): sha256_file(p) for p in mats},
                "image_tree": listing_sha256(self.root, images), "image_tree_method": TREE_CHECKSUM_NOTE}

    def close(self) -> None:
        if self._seg_file is not None:
            self._seg_file.close()
            self._seg_file = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_seg_file": None}   # HDF5 handles do not pickle: reopen lazily


# ----------------------------------------------------------------------------------------
# 2. The DFormer layout
# ----------------------------------------------------------------------------------------
def _by_stem(folder: Path, exts: tuple[str, ...]) -> dict[str, Path]:
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in exts} if folder.is_dir() else {}


def _check_paired(root: Path, images: dict, labels: dict, images_are: str, labels_are: str) -> None:
    """Images and labels keyed alike must pair one to one; otherwise one error listing the unpaired files."""
    only_img, only_label = sorted(set(images) - set(labels)), sorted(set(labels) - set(images))
    if only_img or only_label:
        raise SourceError(
            f"image/label count mismatch in {root}: {len(images)} {images_are}, {len(labels)} {labels_are}; "
            + (f"no label for {listing([images[k] for k in only_img])}; " if only_img else "")
            + (f"no image for {listing([labels[k] for k in only_label])}" if only_label else ""))


class _PairedFiles(Source):
    """A layout with one RGB file and one label PNG per frame (``rgb_paths``, ``label_paths``)."""

    rgb_paths: list[Path]
    label_paths: list[Path]

    def image_size(self, i: int) -> tuple[int, int]:
        return image_size(self.rgb_paths[i])

    def files(self, i: int) -> str:
        return f"{self.rgb_paths[i]} + {self.label_paths[i]}"


class SunDFormer(_PairedFiles):
    """``RGB/``, ``labels/``, ``Depth/`` folders of same-stem files and ``train.txt`` / ``test.txt``."""

    dataset, layout, label_space = "sunrgbd", "dformer", "sun37"

    def __init__(self, root: Path, use_depth: bool = True) -> None:
        self.root = Path(root)
        rgb, labels = _by_stem(self.root / "RGB", IMAGE_EXTS), _by_stem(self.root / "labels", (".png",))
        _check_paired(self.root, rgb, labels, "RGB images", "label PNGs")
        if not rgb:
            raise SourceError(f"{self.root / 'RGB'} holds no images")
        self.names = sorted(rgb)
        self.rgb_paths = [rgb[s] for s in self.names]
        self.label_paths = [labels[s] for s in self.names]
        depth = _by_stem(self.root / "Depth", (".png",)) if use_depth else {}
        self.depth_paths = [depth.get(s) for s in self.names]
        self.has_depth = self._check_depth(depth)
        self.list_paths = [self.root / f"{s}.txt" for s in ("train", "test")]
        self.official_split = self._read_lists() if all(p.is_file() for p in self.list_paths) else None

    def _check_depth(self, depth: dict[str, Path]) -> bool:
        if not depth:
            return False
        missing = [self.root / "Depth" / f"{s}.png" for s, p in zip(self.names, self.depth_paths) if p is None]
        if missing:
            raise SourceError(f"{len(missing)} depth PNGs missing: {listing(missing)}; restore them, or prepare "
                              "without depth (depth=false)")
        if read_depth_png(self.depth_paths[0]).dtype != np.uint16:
            warnings.warn(f"{self.root / 'Depth'} holds 8-bit depth (normalized, no metric scale): the prepared "
                          "cache is written without depth", stacklevel=3)
            return False
        return True

    def _read_lists(self) -> dict[str, list[int]]:
        index = {s: i for i, s in enumerate(self.names)}
        split = {}
        for name, path in zip(("train", "test"), self.list_paths):
            tokens = [line.split()[0] for line in path.read_text().splitlines() if line.strip()]
            stems = [Path(t).stem for t in tokens]   # "RGB/x.jpg" and "x" both name stem x
            unknown = [t for t, s in zip(tokens, stems) if s not in index]
            if unknown:
                raise SourceError(f"{len(unknown)} entries of {path} name files that are not in {self.root / 'RGB'}: "
                                  f"{listing(unknown)}")
            split[name] = sorted({index[s] for s in stems})
        both = sorted(set(split["train"]) & set(split["test"]))
        if both:
            raise SourceError(f"frames listed in both train.txt and test.txt: {listing([self.names[i] for i in both])}")
        return split

    def frame(self, i: int) -> Frame:
        depth = None
        if self.has_depth:
            raw = read_depth_png(self.depth_paths[i])
            if raw.dtype != np.uint16:
                raise SourceError(f"{self.depth_paths[i]}: expected 16-bit depth like the other Depth PNGs, got {raw.dtype}")
            depth = raw.astype(np.float32) / 1000.0
        return Frame(self.names[i], read_rgb(self.rgb_paths[i]), read_label_png(self.label_paths[i]), depth)

    def checksums(self) -> dict[str, Any]:
        images = self.rgb_paths + self.label_paths + ([p for p in self.depth_paths if p] if self.has_depth else [])
        lists = [p for p in self.list_paths if p.is_file()]
        return {"files": {p.name: sha256_file(p) for p in lists},
                "image_tree": listing_sha256(self.root, images), "image_tree_method": TREE_CHECKSUM_NOTE}


# ----------------------------------------------------------------------------------------
# 3. 37-class / 13-class PNG sets
# ----------------------------------------------------------------------------------------
_PNGSET_IMAGE = re.compile(r"^img-(\d+)\.(jpg|jpeg|png)$", re.IGNORECASE)
_PNGSET_LABEL37 = re.compile(r"^(?:img37labels|label37)-(\d+)\.png$", re.IGNORECASE)
_PNGSET_LABEL13 = re.compile(r"^img13labels-(\d+)\.png$", re.IGNORECASE)
_LABEL37_FOLDERS = {"label37", "labels37", "label", "labels"}
_KIND_FOLDERS = {"image", "images", "rgb", "img", "label13", "labels13", "depth"} | _LABEL37_FOLDERS


def _pair_key(root: Path, path: Path, number: str) -> tuple[tuple[str, ...], int]:
    """(sub-folders below the kind folder, frame number): what pairs an image with its label."""
    parts = tuple(p for p in path.parent.relative_to(root).parts if p.lower() not in _KIND_FOLDERS)
    return parts, int(number)


class SunPngSet(_PairedFiles):
    """``img-XXXXXX`` images paired with 37-class (preferred) or 13-class label PNGs; see the module docstring."""

    dataset, layout = "sunrgbd", "pngset"

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        images: dict[tuple, Path] = {}
        labels37: dict[tuple, Path] = {}
        labels13: dict[tuple, Path] = {}
        for p in sorted(self.root.rglob("*")):
            if not p.is_file():
                continue
            in_label_folder = p.parent.name.lower() in _LABEL37_FOLDERS
            if m := _PNGSET_LABEL37.match(p.name):
                labels37[_pair_key(self.root, p, m.group(1))] = p
            elif m := _PNGSET_LABEL13.match(p.name):
                labels13[_pair_key(self.root, p, m.group(1))] = p
            elif (m := _PNGSET_IMAGE.match(p.name)) and in_label_folder and p.suffix.lower() == ".png":
                labels37[_pair_key(self.root, p, m.group(1))] = p
            elif m := _PNGSET_IMAGE.match(p.name):
                images[_pair_key(self.root, p, m.group(1))] = p
        labels, self.label_space = (labels37, "sun37") if labels37 else (labels13, "nyu13")
        if not images or not labels:
            raise SourceError(f"{self.root}: found {len(images)} img-XXXXXX images and {len(labels)} label PNGs; "
                              "a PNG set needs both (labels: img13labels-XXXXXX.png, img37labels-XXXXXX.png, "
                              "label37-XXXXXX.png, or img-XXXXXX.png inside a label37/ folder)")
        _check_paired(self.root, images, labels, "images", "labels")
        keys = sorted(images)
        self.rgb_paths = [images[k] for k in keys]
        self.label_paths = [labels[k] for k in keys]
        self.names = [p.relative_to(self.root).with_suffix("").as_posix() for p in self.rgb_paths]
        self.has_depth = False

    def frame(self, i: int) -> Frame:
        return Frame(self.names[i], read_rgb(self.rgb_paths[i]), read_label_png(self.label_paths[i]), None)

    def checksums(self) -> dict[str, Any]:
        return {"files": {}, "image_tree": listing_sha256(self.root, self.rgb_paths + self.label_paths),
                "image_tree_method": TREE_CHECKSUM_NOTE}
