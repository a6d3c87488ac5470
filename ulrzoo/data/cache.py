"""The prepared cache: centre-cropped frames as memory-mappable .npy arrays plus a manifest.

Layout of a cache folder ``<out>``::

    manifest.json              format version, counts, class histograms, split, source, checksums...
    <split>/rgb.npy            (N,S,S,3) uint8
    <split>/label.npy          (N,S,S)   uint8, the paper's 14 classes
    <split>/depth.npy          (N,S,S)   uint16 millimetres (only when the source has depth)
    <split>/names.txt          one frame name per line

Writing goes to ``<out>.partial-<pid>/`` (held by an exclusive file lock while the writer runs)
and becomes ``<out>`` with one ``os.replace`` once every array and the manifest are on disk, so
``<out>`` is either absent or complete. A partial folder whose lock is free is a leftover of a
killed run and is removed by the next writer. Readers memory-map the arrays (``mmap_mode="r"``)
and check them against the manifest before use.
"""

from __future__ import annotations

import datetime as dt
import fcntl
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ulrzoo
from ulrzoo.core.io import atomic_write_json, atomic_write_text
from ulrzoo.data.classes import CLASS_NAMES, NUM_CLASSES

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPLITS = ("train", "val", "test")
_LOCK = ".writing.lock"
_HIST_CHUNK = 64   # label maps per bincount: bounded memory on 10k-frame caches


class CacheError(RuntimeError):
    """A prepared cache that is missing, incomplete, corrupt or in the way; the message says what to do."""


def _rerun(root: Path) -> str:
    return f"rerun `ulrzoo prepare ... out={root} force=true` to rebuild it"


# ----------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------
@dataclass
class SplitWriter:
    """The open arrays of one split being written; fill ``rgb[i]``, ``label[i]``, ``depth[i]``, ``names[i]``."""

    rgb: np.memmap
    label: np.memmap
    depth: np.memmap | None
    names: list[str]


def _lock_is_free(lock_path: Path) -> bool:
    try:
        fd = os.open(lock_path, os.O_RDWR)
    except FileNotFoundError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)   # closing releases any lock taken here


def _refuse_live_partial(out: Path) -> None:
    for partial in sorted(out.parent.glob(f"{out.name}.partial-*")):
        if not _lock_is_free(partial / _LOCK):
            raise CacheError(f"another prepare is writing {partial} right now; wait for it to finish")


def check_target(out: str | Path, force: bool = False) -> None:
    """Refuse an ``out`` that a prepare may not write, before any work: an existing cache without ``force``,
    anything else that is in the way, or a partial folder another prepare is writing.

    Raises:
        CacheError: naming ``out`` and what to do.
    """
    out = Path(os.path.abspath(out))
    if out.exists():
        if not out.is_dir() or (not (out / MANIFEST).is_file() and any(out.iterdir())):
            raise CacheError(f"{out} exists and is not a prepared cache; choose another out=or remove it")
        if (out / MANIFEST).is_file() and not force:
            raise CacheError(f"{out} already holds a prepared cache; pass force=true to replace it "
                             "(the old one is kept until the new one is complete)")
    _refuse_live_partial(out)


class CacheWriter:
    """Writes one cache atomically (use as a context manager; call :meth:`commit` at the end).

    Args:
        out: the cache folder to create.
        force: replace an existing complete cache (only after the new one is complete).

    Raises:
        CacheError: ``out`` exists and ``force`` is off, ``out`` exists and is not a prepared cache,
            or another writer holds a partial folder of the same ``out``.
    """

    def __init__(self, out: str | Path, force: bool = False) -> None:
        self.out = Path(os.path.abspath(out))
        self.force = bool(force)
        self.partial = self.out.parent / f"{self.out.name}.partial-{os.getpid()}"
        self.splits: dict[str, SplitWriter] = {}
        self.size: int | None = None
        self._lock_fd: int | None = None
        self._committed = False

    # --- lifecycle ------------------------------------------------------------------------
    def __enter__(self) -> CacheWriter:
        self._refuse_existing()
        self._remove_stale_partials()
        self.partial.mkdir(parents=True)
        self._lock_fd = os.open(self.partial / _LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(self._lock_fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.splits.clear()   # drop memmaps before deleting their files
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        if not self._committed:
            shutil.rmtree(self.partial, ignore_errors=True)

    def _refuse_existing(self) -> None:
        check_target(self.out, self.force)

    def _remove_stale_partials(self) -> None:
        for stale in sorted(self.out.parent.glob(f"{self.out.name}.partial-*")):
            if not _lock_is_free(stale / _LOCK):
                raise CacheError(f"another prepare is writing {stale} right now; wait for it to finish")
            shutil.rmtree(stale, ignore_errors=True)

    # --- content ----------------------------------------------------------------------------
    def create_split(self, split: str, n: int, size: int, with_depth: bool) -> SplitWriter:
        """Open the (n, size, size) arrays of ``split`` for writing."""
        if split not in SPLITS:
            raise ValueError(f"CacheWriter: unknown split {split!r}; use one of {SPLITS}")
        if self.size not in (None, size):
            raise ValueError(f"CacheWriter: every split must have the same size ({self.size}), got {size}")
        self.size = int(size)
        folder = self.partial / split
        folder.mkdir()
        mm = np.lib.format.open_memmap
        self.splits[split] = SplitWriter(
            rgb=mm(folder / "rgb.npy", mode="w+", dtype=np.uint8, shape=(n, size, size, 3)),
            label=mm(folder / "label.npy", mode="w+", dtype=np.uint8, shape=(n, size, size)),
            depth=mm(folder / "depth.npy", mode="w+", dtype=np.uint16, shape=(n, size, size)) if with_depth else None,
            names=[""] * n)
        return self.splits[split]

    def commit(self, info: dict[str, Any]) -> dict[str, Any]:
        """Flush the arrays, write names + manifest (``info`` plus the computed fields), publish ``out``.

        Returns the manifest written.
        """
        if not self.splits:
            raise ValueError("CacheWriter.commit: no split was created")
        depth = {s.depth is not None for s in self.splits.values()}
        if len(depth) != 1:
            raise ValueError("CacheWriter.commit: either every split has depth or none has")
        for name, s in self.splits.items():
            if any(not n for n in s.names) or any("\n" in n for n in s.names):
                raise ValueError(f"CacheWriter.commit: split {name} has empty or multi-line frame names")
            for arr in (s.rgb, s.label, s.depth):
                if arr is not None:
                    arr.flush()
            atomic_write_text(self.partial / name / "names.txt", "".join(f"{n}\n" for n in s.names))
        manifest = {
            "format_version": FORMAT_VERSION,
            **info,
            "crop_size": self.size,
            "label_space": "paper14",
            "class_names": list(CLASS_NAMES),
            "has_depth": depth.pop(),
            "depth_unit": "uint16 millimetres (0 = no measurement)",
            "counts": {name: len(s.names) for name, s in self.splits.items()},
            "class_histogram": {name: class_histogram(s.label) for name, s in self.splits.items()},
            "ulrzoo_version": ulrzoo.__version__,
            "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        }
        atomic_write_json(self.partial / MANIFEST, manifest)
        self.splits.clear()
        (self.partial / _LOCK).unlink()
        self._publish()
        self._committed = True
        return manifest

    def _publish(self) -> None:
        old = None
        if self.out.exists():   # only a complete cache with force=true, or an empty folder, gets here
            old = self.out.parent / f"{self.out.name}.old-{os.getpid()}"
            os.replace(self.out, old)
        try:
            os.replace(self.partial, self.out)
        except BaseException:
            if old is not None:
                os.replace(old, self.out)   # put the previous cache back
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def class_histogram(label: np.ndarray, num_classes: int = NUM_CLASSES) -> list[int]:
    """Pixels per class over a stack of label maps (values >= num_classes are not counted)."""
    counts = np.zeros(max(num_classes, 256), dtype=np.int64)
    for start in range(0, len(label), _HIST_CHUNK):
        counts += np.bincount(np.asarray(label[start:start + _HIST_CHUNK]).ravel(), minlength=counts.size)
    return counts[:num_classes].tolist()


# ----------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------
@dataclass
class SplitArrays:
    """One split of an opened cache: read-only memmaps and the frame names."""

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray | None
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest of the cache at ``root``; CacheError when it is not a complete prepared cache."""
    import json

    root = Path(root)
    path = root / MANIFEST
    if not root.is_dir():
        partials = sorted(root.parent.glob(f"{root.name}.partial-*")) if root.parent.is_dir() else []
        extra = f" (an interrupted prepare left {partials[0]})" if partials else ""
        raise CacheError(f"prepared cache {root} does not exist{extra}; create it with "
                         f"`ulrzoo prepare {{sunrgbd,nyuv2}} src=SOURCE out={root}`")
    if not path.is_file():
        raise CacheError(f"{root} has no {MANIFEST}: not a prepared cache, or an interrupted prepare; "
                         f"rerun prepare ({_rerun(root)})")
    try:
        manifest = json.loads(path.read_text())
    except (ValueError, OSError) as err:
        raise CacheError(f"{path} is unreadable ({err}); {_rerun(root)}") from err
    if manifest.get("format_version") != FORMAT_VERSION:
        raise CacheError(f"{path}: cache format version {manifest.get('format_version')!r}, this ulrzoo reads "
                         f"version {FORMAT_VERSION}; {_rerun(root)}")
    for key in ("counts", "crop_size", "has_depth"):
        if key not in manifest:
            raise CacheError(f"{path} lacks {key!r}; {_rerun(root)}")
    return manifest


def _open_array(path: Path, shape: tuple[int, ...], dtype: np.dtype, root: Path) -> np.ndarray:
    if not path.is_file():
        raise CacheError(f"{path} is missing; {_rerun(root)}")
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:   # truncated data raises "mmap length is greater than file size"
        raise CacheError(f"{path} is truncated or corrupt ({err}); {_rerun(root)}") from err
    if arr.shape != shape or arr.dtype != dtype:
        raise CacheError(f"{path} holds {arr.dtype} {arr.shape}, the manifest says {np.dtype(dtype)} {shape}; "
                         f"{_rerun(root)}")
    return arr


def open_split(root: str | Path, split: str, manifest: dict[str, Any] | None = None) -> SplitArrays:
    """Memory-map one split of the cache at ``root``, verified against its manifest."""
    root = Path(root)
    manifest = read_manifest(root) if manifest is None else manifest
    counts = manifest["counts"]
    if split not in counts:
        raise CacheError(f"{root} has no split {split!r}; it has {sorted(counts)}")
    n, s = int(counts[split]), int(manifest["crop_size"])
    folder = root / split
    rgb = _open_array(folder / "rgb.npy", (n, s, s, 3), np.uint8, root)
    label = _open_array(folder / "label.npy", (n, s, s), np.uint8, root)
    depth = _open_array(folder / "depth.npy", (n, s, s), np.uint16, root) if manifest["has_depth"] else None
    names_path = folder / "names.txt"
    if not names_path.is_file():
        raise CacheError(f"{names_path} is missing; {_rerun(root)}")
    names = names_path.read_text().splitlines()
    if len(names) != n:
        raise CacheError(f"{names_path} lists {len(names)} names, the manifest counts {n}; {_rerun(root)}")
    return SplitArrays(rgb, label, depth, names)
