"""Atomic writes and safe loads: a crash or kill never leaves a half-written result or checkpoint."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

log = logging.getLogger(__name__)


def current_umask() -> int:
    """The process's umask. Read from /proc (Linux) when it can be: os.umask can only be read by setting it,
    which would briefly change it for every thread."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write) -> Path:
    """Write through `write(file_object)` to a temp file beside `path`, fsync, then rename over it: the one
    atomic writer every result, checkpoint and image goes through. The file gets the mode a plain open()
    would give it (0o666 less the umask), not mkstemp's private 0o600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write(Path(path), lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def _jsonable(obj: Any) -> Any:
    """NaN/Inf become null (JSON has no NaN); tensors and numpy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, torch.Tensor):
        return _jsonable(obj.tolist())
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n")


def atomic_torch_save(path: str | Path, obj: Any) -> Path:
    return atomic_write(Path(path), lambda f: torch.save(obj, f))


class CorruptFileError(RuntimeError):
    """A checkpoint or weights file that exists but cannot be read."""


# What to do about an unreadable file depends on who reads it: training can start that part again, while
# predict and eval were handed a file that is simply not a usable model.
TRAINING_HINT = "delete it (or set retrain=true) to start that part again"
MODEL_FILE_HINT = ("it is not a usable model file: re-export it (a finished run writes weights.pt; the authors' "
                   "checkpoint goes through `ulrzoo convert ulr2ss SRC OUT.pt`), or point ckpt= at a "
                   "finished run's folder")

# torch's own advice to reload with weights_only=False (or to allow-list globals) runs code from the file:
# never passed on. Sentences that mention these are dropped from the reason quoted.
_UNSAFE_ADVICE = re.compile(r"weights_only|safe_globals|trust|arbitrary code|file an issue|documentation of torch.load",
                            re.IGNORECASE)


def _load_failure(path: Path, err: Exception) -> str:
    """Why torch could not load `path`, in words, without torch's unsafe remedies."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(err))
    found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
    if found:
        return (f"it holds a Python object ({found.group(1)}) besides tensors and plain containers, and ulrzoo "
                "loads weights only, never code from a file")
    if isinstance(err, (KeyError, EOFError)) and not zipfile.is_zipfile(path):
        return "it is not a PyTorch file (neither torch's zip archive nor its legacy pickle format)"
    sentences = [s.strip() for s in re.split(r"(?<=[.!?])\s+|\n+", text) if s.strip()]
    kept = [s for s in sentences if not _UNSAFE_ADVICE.search(s)][:1]  # the cause; torch's remedies follow it
    cause = (kept[0] if kept else "unreadable").rstrip(".")
    if "zip archive" in cause:
        cause += " (the file is truncated or corrupt)"
    return f"{type(err).__name__}: {cause}"


def safe_torch_load(path: str | Path, map_location: str | torch.device = "cpu", hint: str = TRAINING_HINT) -> Any:
    """torch.load with weights_only=True and an error that says which file, why, and what to do.

    hint: the remedy for the caller (TRAINING_HINT for the files training writes and resumes from,
    MODEL_FILE_HINT for a model file handed to predict or eval).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        # from None: the chained torch error would print its unsafe advice in every traceback
        raise CorruptFileError(f"cannot read {path} as a weights-only PyTorch checkpoint: "
                               f"{_load_failure(path, err)}. {hint[0].upper()}{hint[1:]}.") from None


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 22) -> str:
    """Hex sha256 of a file's bytes, read in chunks (weights and data files can be gigabytes)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[bool]:
    """Hold ``folder``'s lock while ``what`` (a noun: "evaluation", "export") writes into it, so a second one into the same
    folder waits for the first: otherwise both read what is there and the later write silently drops the
    earlier one's. Yields whether it waited. The lock is ``flock`` on the folder itself, so nothing is left in it
    (a ``.lock`` file where there is no flock). ``folder`` must exist."""
    try:
        import fcntl
    except ImportError:   # no flock (Windows): a lock file in the folder
        from filelock import FileLock, Timeout

        lock = FileLock(str(Path(folder) / ".lock"))
        try:
            lock.acquire(timeout=0)
            waited = False
        except Timeout:
            log.info(f"another {what} is writing into {folder}; waiting for it to finish")
            lock.acquire()
            waited = True
        try:
            yield waited
        finally:
            lock.release()
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            waited = False
        except BlockingIOError:
            log.info(f"another {what} is writing into {folder} (it holds the folder's lock); waiting for it "
                     "to finish")
            fcntl.flock(fd, fcntl.LOCK_EX)
            waited = True
        except OSError as err:   # a file system without flock (some network mounts): say so, go on unlocked
            log.warning(f"{folder}: cannot lock the folder ({err.strerror or err}); do not run a second {what} "
                        "into it at the same time")
            waited = False
        yield waited
    finally:
        os.close(fd)   # releases the lock
