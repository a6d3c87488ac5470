"""Readers of the real datasets' on-disk layouts: what every source gives ``ulrzoo.data.preparation``.

A source is opened once (layout detection, file lists, counts checked up front) and then yields
frames lazily, one at a time, so a 10k-frame dataset never sits in memory. Each frame is
``Frame(name, rgb uint8 HxWx3, label HxW int in the source's label space, depth float32 metres or None)``.

This module also holds what the dataset readers share: MATLAB file access (v5/v7 through scipy,
v7.3 = HDF5 through h5py), image decoding with errors that name the file, and the checksums the
prepared cache's manifest records.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
from PIL import Image

from ulrzoo.core.io import sha256_file  # noqa: F401  (re-exported: the source readers hash their files with it)

MAX_LISTED = 10   # offending files named in one error message


class SourceError(ValueError):
    """A dataset source that cannot be read as given; the message names the files and the fix."""


@dataclass(frozen=True)
class Frame:
    """One labelled view of a source dataset.

    ``rgb`` uint8 (H,W,3); ``label`` integer (H,W) in the source's label space (0 = unlabeled);
    ``depth`` float32 (H,W) metres (0 = no measurement) or None when the source has no depth.
    """

    name: str
    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray | None


class Source(ABC):
    """A dataset on disk, opened and checked. Subclasses fill the attributes in ``__init__``.

    Attributes:
        dataset: "sunrgbd" or "nyuv2".
        layout: which on-disk layout was detected (official, dformer, pngset, labeled_mat).
        label_space: the key of ``ulrzoo.data.labels.LABEL_MAPS`` the labels are in.
        root: the folder (or file) the source was opened from.
        names: one unique name per frame, in source order.
        has_depth: frames carry depth.
        official_split: {"train": [indices], "test": [indices]} from the layout's split lists, or None.
    """

    dataset: str
    layout: str
    label_space: str
    root: Path
    names: list[str]
    has_depth: bool
    official_split: dict[str, list[int]] | None = None

    def __len__(self) -> int:
        return len(self.names)

    @abstractmethod
    def frame(self, i: int) -> Frame:
        """Decode frame ``i`` (RGB, label and depth)."""

    @abstractmethod
    def image_size(self, i: int) -> tuple[int, int]:
        """(H, W) of frame ``i`` without decoding its pixels."""

    @abstractmethod
    def files(self, i: int) -> str:
        """The file(s) frame ``i`` comes from, for error messages."""

    @abstractmethod
    def checksums(self) -> dict[str, Any]:
        """What identifies the source's content, for the manifest (see :func:`sha256_file`, :func:`listing_sha256`)."""

    def frames(self, indices: Iterable[int] | None = None) -> Iterator[Frame]:
        """Frames in order (all, or the given indices), decoded one at a time."""
        for i in range(len(self)) if indices is None else indices:
            yield self.frame(int(i))

    def close(self) -> None:
        """Release open file handles (HDF5 files); the source can still be used afterwards."""

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(root={str(self.root)!r}, layout={self.layout!r}, frames={len(self)}, "
                f"label_space={self.label_space!r}, depth={self.has_depth})")


# ----------------------------------------------------------------------------------------
# Listing offending files
# ----------------------------------------------------------------------------------------
def listing(items: Sequence[Any], limit: int = MAX_LISTED) -> str:
    """A short, readable list: the first ``limit`` items, then how many more."""
    shown = ", ".join(str(x) for x in items[:limit])
    more = len(items) - limit
    return shown + (f" ... and {more} more" if more > 0 else "")


def require_files(paths: Sequence[Path], what: str, fix: str) -> None:
    """Raise SourceError naming every path in ``paths`` that is not a file."""
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise SourceError(f"{len(missing)} {what} missing: {listing(missing)}. {fix}")


# ----------------------------------------------------------------------------------------
# MATLAB files
# ----------------------------------------------------------------------------------------
def open_mat(path: str | Path, hint: str = "") -> dict[str, Any] | h5py.File:
    """Open a .mat file: v5/v7 -> dict of numpy values (scipy), v7.3 -> an open ``h5py.File``.

    scipy is tried first (it refuses v7.3 files), then h5py. A file neither can read raises
    SourceError naming it; ``hint`` says where the file comes from.
    """
    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise SourceError(f"MATLAB file not found: {path}. {hint}".strip())
    if h5py.is_hdf5(path):
        try:
            return h5py.File(path, "r")
        except OSError as err:
            raise SourceError(f"cannot open {path} as a MATLAB v7.3 (HDF5) file ({err}); it may be truncated. "
                              f"{hint}".strip()) from err
    try:
        return scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as err:  # scipy raises MatReadError, ValueError, OSError... for corrupt files
        raise SourceError(f"cannot read {path} as a MATLAB file: neither scipy (v5/v7) nor h5py (v7.3) can open it "
                          f"({type(err).__name__}: {err}); it may be truncated or corrupt, download it again. "
                          f"{hint}".strip()) from err


def mat_keys(mat: dict[str, Any] | h5py.File) -> list[str]:
    """The variable names of an opened .mat file (without scipy's __header__ entries)."""
    return sorted(k for k in mat.keys() if not k.startswith("__") and k != "#refs#")


def h5_string(f: h5py.File, obj: Any) -> str:
    """A MATLAB char array stored in HDF5 (uint16 codes), given a dataset or an object reference."""
    if isinstance(obj, h5py.Reference):
        obj = f[obj]
    codes = np.asarray(obj).ravel()
    if codes.dtype.kind in "US":
        return "".join(str(c) for c in codes)
    return "".join(chr(int(c)) for c in codes if int(c))


def h5_cell_strings(f: h5py.File, dataset: Any) -> list[str]:
    """A MATLAB cell array of strings (or a struct-array field of strings) stored in HDF5."""
    refs = np.asarray(dataset)
    if refs.dtype != h5py.ref_dtype and refs.dtype != object:
        return [h5_string(f, refs)]   # a single char array
    return [h5_string(f, r) for r in refs.ravel()]


def mat_strings(value: Any) -> list[str]:
    """A scipy-loaded cell array of strings (squeeze_me=True: str or object ndarray) as a list."""
    if isinstance(value, str):
        return [value]
    return [str(np.asarray(v).item()) if not isinstance(v, str) else v for v in np.asarray(value, dtype=object).ravel()]


def mat_indices(mat: dict[str, Any] | h5py.File, key: str, path: Path) -> np.ndarray:
    """A numeric vector from an opened .mat file as int64, raising SourceError when absent."""
    if key not in mat.keys():
        raise SourceError(f"{path} has no variable {key!r} (it has {mat_keys(mat)})")
    values = np.asarray(mat[key]).ravel()
    if values.size and not np.all(np.equal(np.mod(values, 1), 0)):
        raise SourceError(f"{path}: {key} must hold integer indices, got {values[:5]}")
    return values.astype(np.int64)


# ----------------------------------------------------------------------------------------
# Images
# ----------------------------------------------------------------------------------------
def read_rgb(path: Path) -> np.ndarray:
    """A colour image file as uint8 RGB (H,W,3); grey images are replicated, alpha is dropped."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SourceError(f"cannot decode image {path} (missing, truncated or not an image)")
    if img.dtype != np.uint8:
        raise SourceError(f"{path}: expected an 8-bit colour image, got dtype {img.dtype}")
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        img = img[:, :, :3]
    return np.ascontiguousarray(img[:, :, ::-1])   # OpenCV decodes BGR


def read_label_png(path: Path) -> np.ndarray:
    """A single-channel 8/16-bit label PNG as an integer (H,W) array of class ids."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SourceError(f"cannot decode label image {path} (missing, truncated or not an image)")
    if img.ndim == 3:
        if img.shape[2] >= 3 and np.array_equal(img[:, :, 0], img[:, :, 1]) and np.array_equal(img[:, :, 1], img[:, :, 2]):
            img = img[:, :, 0]   # a grey label map saved as RGB
        else:
            raise SourceError(f"{path}: expected a single-channel label map of class ids, got {img.shape[2]} "
                              "different channels (a colour visualization?)")
    if img.dtype not in (np.uint8, np.uint16):
        raise SourceError(f"{path}: label PNGs must be 8- or 16-bit, got {img.dtype}")
    return img


def read_depth_png(path: Path) -> np.ndarray:
    """A depth PNG as stored (uint8 or uint16, (H,W)), raising SourceError on anything else."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SourceError(f"cannot decode depth image {path} (missing, truncated or not an image)")
    if img.ndim != 2:
        raise SourceError(f"{path}: expected a single-channel depth image, got shape {img.shape}")
    return img


def image_size(path: Path) -> tuple[int, int]:
    """(H, W) of an image file from its header (no pixel decoding)."""
    try:
        with Image.open(path) as im:
            w, h = im.size
    except Exception as err:
        raise SourceError(f"cannot read the size of image {path} ({type(err).__name__}: {err})") from err
    return h, w


# ----------------------------------------------------------------------------------------
# Checksums for the manifest
# ----------------------------------------------------------------------------------------
def listing_sha256(root: Path, paths: Iterable[Path]) -> str:
    """Hex sha256 of the sorted ``relative/path<TAB>size-in-bytes`` lines of ``paths`` (one per file).

    Cheap for trees of thousands of images: it changes when a file is added, removed, renamed or
    resized, not on an in-place edit of equal size.
    """
    lines = sorted(f"{Path(p).relative_to(root).as_posix()}\t{Path(p).stat().st_size}\n" for p in paths)
    return hashlib.sha256("".join(lines).encode()).hexdigest()


TREE_CHECKSUM_NOTE = "sha256 of the sorted 'relative/path<TAB>size' lines of the listed image files"
