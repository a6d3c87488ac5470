"""Opt-in downloads of registry files: ``ulrzoo weights download NAME... | all=true``; nothing else downloads.

A file goes where the offline lookup (``lookup.locate``) finds it first: a URL entry into ``weights_dir`` under its
canonical name (``torch.hub.download_url_to_file`` with the registry's sha256 prefix), a Hugging Face entry into
the Hugging Face hub cache (``huggingface_hub.hf_hub_download``). Every file is checked against its hash: the
registry's sha256 (or the prefix in the canonical name), and for a Hugging Face file also the hub's own sha256
(an LFS file's blob is named by it). A wrong hash deletes the file and names both hashes; a transfer that stops
early (a dropped connection, fewer bytes than the server announced) leaves no file, partial or whole.
"""

from __future__ import annotations

import http.client
import os
import re
import urllib.error
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path

from ulrzoo.core.io import sha256_file
from ulrzoo.weights.lookup import hf_hub_cache
from ulrzoo.weights.registry import WeightSpec

_SHA256 = re.compile(r"[0-9a-f]{64}")


class DownloadError(RuntimeError):
    """A download that failed or did not match its hash; the message names the file, both hashes or the cause."""


@dataclass(frozen=True)
class Fetched:
    """A downloaded (or already present) file: where it is, its sha256 and what it was checked against."""

    path: Path
    sha256: str
    checked: str   # e.g. "the registry's sha256 prefix f37072fd", or why it could not be checked


def how(spec: WeightSpec) -> str | None:
    """'url' or 'hf' when ``download`` can fetch the entry, None when it must be got by hand (``spec.source``)."""
    if spec.folder:
        return None   # a code clone (git clone), not a file
    if spec.hf_repo:
        return "hf"
    return "url" if spec.source.startswith(("https://", "http://")) else None


def expected_sha256(spec: WeightSpec) -> str | None:
    """The sha256 (or its prefix) the canonical file must have, lower case; None when the registry knows none."""
    value = spec.sha256_prefix
    return value.lower() if value else None


def _announced_size(url: str, timeout: float) -> int | None:
    """The Content-Length a HEAD request announces (None when the server gives none or refuses HEAD)."""
    request = urllib.request.Request(url, method="HEAD", headers={"User-Agent": "torch.hub"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            length = response.headers.get("Content-Length")
    except (urllib.error.URLError, OSError, ValueError):
        return None
    return int(length) if length and length.isdigit() else None


def _check_hash(key: str, path: Path, expected: str | None, source: str) -> str:
    digest = sha256_file(path)
    if expected and not digest.startswith(expected):
        path.unlink(missing_ok=True)
        raise DownloadError(f"{key}: wrong sha256 for {source}: expected {expected}, got {digest}; the file was "
                            "deleted (another version of the file, or a transfer cut short: try again)")
    return digest


def fetch_url(spec: WeightSpec, weights_dir: Path, *, progress: bool = True, timeout: float = 30.0) -> Fetched:
    """Download a URL entry to ``weights_dir/<canonical name>``, checked; raises DownloadError."""
    url, target = spec.source, Path(weights_dir) / spec.files[0]
    expected = expected_sha256(spec)
    target.parent.mkdir(parents=True, exist_ok=True)
    size = _announced_size(url, timeout)
    import torch.hub  # heavy: only when a download is asked for

    # torch writes its own .partial file and moves it here only when the transfer ended (and the prefix matched);
    # this name is ours, so a check that fails below leaves nothing under the canonical name either.
    part = target.with_name(f".{target.name}.{uuid.uuid4().hex}.download")
    try:
        try:
            torch.hub.download_url_to_file(url, str(part), hash_prefix=expected, progress=progress)
        except RuntimeError as err:
            found = re.search(r'got "([0-9a-f]+)"', str(err))
            if found is None:
                raise DownloadError(f"{spec.key}: download from {url} failed: {err}; nothing was kept") from err
            raise DownloadError(f"{spec.key}: wrong sha256 for {url}: expected {expected}, got {found.group(1)}; the "
                                "file was deleted (another version of the file, or a transfer cut short: try "
                                "again)") from err
        except (urllib.error.URLError, http.client.HTTPException, OSError, ValueError) as err:
            raise DownloadError(f"{spec.key}: download from {url} failed ({type(err).__name__}: {err}); nothing was "
                                "kept: try again") from err
        got = part.stat().st_size
        if size is not None and got != size:
            raise DownloadError(f"{spec.key}: download from {url} stopped at {got} of {size} bytes (the connection "
                                "dropped?); nothing was kept: try again")
        digest = _check_hash(spec.key, part, expected, url)
        os.replace(part, target)
    finally:
        part.unlink(missing_ok=True)
    checked = (f"the registry's sha256 {'prefix ' if len(expected) < 64 else ''}{expected}" if expected
               else "not checked: the registry has no sha256 for it (add this one as its sha256 to pin it)")
    return Fetched(target, digest, checked)


def _remove_incomplete(spec: WeightSpec, cache: Path) -> None:
    """huggingface_hub keeps ``blobs/*.incomplete`` to resume later: a failed download here leaves none."""
    blobs = cache / ("models--" + str(spec.hf_repo).replace("/", "--")) / "blobs"
    for leftover in blobs.glob("*.incomplete") if blobs.is_dir() else ():
        leftover.unlink(missing_ok=True)


def fetch_hf(spec: WeightSpec, *, progress: bool = True) -> Fetched:
    """Download a Hugging Face entry into the Hugging Face hub cache (where the lookup reads it), checked."""
    import huggingface_hub

    cache = hf_hub_cache()
    filename = (spec.hf_files or spec.files)[0]
    source = f"{spec.hf_repo}/{filename} (Hugging Face)"
    try:
        path = Path(huggingface_hub.hf_hub_download(str(spec.hf_repo), filename, cache_dir=str(cache)))
    except Exception as err:   # the hub's errors have no common base below Exception (HTTP, offline mode, OS)
        _remove_incomplete(spec, cache)
        raise DownloadError(f"{spec.key}: download of {source} failed ({type(err).__name__}: {err}); nothing was "
                            "kept: try again") from err
    blob = path.resolve()
    hub_sha = blob.name if _SHA256.fullmatch(blob.name) else None   # an LFS blob is named by its sha256
    expected = expected_sha256(spec) or hub_sha
    try:
        digest = _check_hash(spec.key, blob, expected, source)
    except DownloadError:
        path.unlink(missing_ok=True)   # the snapshot's link to the deleted blob
        raise
    checked = ("the registry's sha256" if expected_sha256(spec) else "the hub's sha256 (its LFS blob name)"
               if hub_sha else "not checked: the hub names no sha256 for it (not an LFS file)")
    return Fetched(path, digest, checked + (f" {expected}" if expected else ""))


def download(spec: WeightSpec, weights_dir: Path, *, progress: bool = True) -> Fetched:
    """Fetch ``spec``'s file where the lookup finds it; raises DownloadError (also for an entry got by hand)."""
    kind = how(spec)
    if kind == "url":
        return fetch_url(spec, weights_dir, progress=progress)
    if kind == "hf":
        return fetch_hf(spec, progress=progress)
    raise DownloadError(f"{spec.key} cannot be downloaded by ulrzoo: get it from {spec.source}")
