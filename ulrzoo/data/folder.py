"""``data=folder``: the user's own images and label PNGs, e.g. the paper's 90-image zero-shot set.

Layout: two flat folders (sub-folders are not searched, hidden files are skipped)::

    images/  <stem>.jpg | <stem>.jpeg | <stem>.png      (any case of the extension)
    labels/  <stem>.png  or  <stem><suffix>.png  for a suffix in LABEL_SUFFIXES (_label, _labels, _seg, _gt)

Label PNGs hold one class id per pixel (8-bit L, palette P read as its indices, or 16-bit) in the
label space named by ``label_map`` (see :data:`ulrzoo.data.labels.LABEL_MAPS`: paper14, nyu13,
nyu40, sun37) or an explicit table (entry i = the paper's class of source value i, 255 = ignore).

Both files of a pair are centre-cropped to ``hr_size`` (left = (W - hr)//2, top = (H - hr)//2, the
authors' crop), or with ``resize=True`` resized to ``hr_size`` x ``hr_size`` (PIL bicubic for the
image, nearest for the label; the aspect ratio is not kept). The LR input is always the
degradation of that HR crop, as in the paper's simulation.

Native ULR frames (images already at the degradation's ``lr_size``) are refused: every item must
carry ``hr`` for the image metrics, and labels must be at HR size. To segment unlabeled native
frames, run ``ulrzoo predict ckpt=PATH input=DIR out=DIR`` instead.

Splits: by default every pair is in ``test`` (``splits: {test: null}``). With
``fractions={train: .8, val: .1, test: .1}`` the pairs, sorted by name, are shuffled by
``numpy.random.default_rng(split_seed)`` and cut at round(cumulative fraction * N); each split
lists its items sorted by name. ``split_seed`` is separate from the training seed so that a seed
sweep keeps one test set.

Every pair is checked once at construction (the sets are small; the decoded labels stay in
memory): unpaired files, unreadable files, label size != image size, images smaller than the
crop, native-LR images and label values outside the map are reported together, naming the files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from PIL import Image
from torch.utils.data import Dataset

from ulrzoo.data.datamodule import ULRDataModule, make_item
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.labels import LABEL_MAPS, lookup_table

IMAGE_EXTENSIONS: tuple[str, ...] = (".jpg", ".jpeg", ".png")
LABEL_EXTENSIONS: tuple[str, ...] = (".png",)
LABEL_SUFFIXES: tuple[str, ...] = ("", "_label", "_labels", "_seg", "_gt")
SPLITS: tuple[str, ...] = ("train", "val", "test")
CROPS: tuple[str, ...] = ("center",)
_LIST_LIMIT = 20   # names shown per problem before "... and N more"
_UNREADABLE = (OSError, ValueError, SyntaxError, Image.DecompressionBombError)


class FolderDataError(ValueError):
    """The image/label folders cannot form a dataset; the message names every offending file."""


@dataclass(frozen=True)
class FolderPair:
    """One image and its label file; ``name`` is the image's stem."""

    name: str
    image: Path
    label: Path


def _listing(items: Sequence[str]) -> str:
    shown = ", ".join(items[:_LIST_LIMIT])
    return shown + (f", ... and {len(items) - _LIST_LIMIT} more" if len(items) > _LIST_LIMIT else "")


def _files(folder: Path, role: str) -> list[Path]:
    if not folder.is_dir():
        raise FileNotFoundError(f"FolderScenes: {role} folder {folder} does not exist (or is not a folder); "
                                f"set data.{role}=DIR to the folder holding the {role}")
    return sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))


def _by_stem(files: list[Path], extensions: tuple[str, ...], role: str) -> dict[str, Path]:
    stems: dict[str, list[Path]] = {}
    for p in files:
        if p.suffix.lower() in extensions:
            stems.setdefault(p.stem, []).append(p)
    dupes = [f"{s} ({', '.join(p.name for p in ps)})" for s, ps in stems.items() if len(ps) > 1]
    if dupes:
        raise FolderDataError(f"FolderScenes: {len(dupes)} {role} name(s) occur with several extensions, so "
                              f"the pairing is ambiguous: {_listing(dupes)}; keep one file per name")
    return {s: ps[0] for s, ps in stems.items()}


def pair_files(images: str | Path, labels: str | Path) -> list[FolderPair]:
    """Pair the image files of ``images`` with the label PNGs of ``labels`` by stem, sorted by name.

    A label pairs with image ``<stem>.jpg|.jpeg|.png`` when it is ``<stem><suffix>.png`` for a
    suffix in :data:`LABEL_SUFFIXES` (the plain stem first).

    Raises:
        FileNotFoundError: a folder is missing.
        FolderDataError: no images; images and labels are the same folder; ambiguous names; or
            unpaired files (one message listing every unmatched image and label, with the counts).
    """
    images, labels = Path(images).expanduser(), Path(labels).expanduser()
    image_files, label_files = _files(images, "images"), _files(labels, "labels")
    if images.resolve() == labels.resolve():
        raise FolderDataError(f"FolderScenes: images and labels are the same folder {images}; "
                              "put the label PNGs in a folder of their own")
    image_of = _by_stem(image_files, IMAGE_EXTENSIONS, "image")
    label_of = _by_stem(label_files, LABEL_EXTENSIONS, "label")
    if not image_of:
        raise FolderDataError(f"FolderScenes: no images ({', '.join(IMAGE_EXTENSIONS)}) in {images} "
                              f"({len(image_files)} other file(s)); point data.images at the image folder")
    pairs, no_label, claimed, ambiguous = [], [], set(), []
    for stem in sorted(image_of):
        found = [stem + s for s in LABEL_SUFFIXES if stem + s in label_of]
        if len(found) > 1:
            ambiguous.append(f"{stem} ({', '.join(label_of[f].name for f in found)})")
        if found:
            claimed.add(found[0])
            pairs.append(FolderPair(stem, image_of[stem], label_of[found[0]]))
        else:
            no_label.append(image_of[stem].name)
    if ambiguous:
        raise FolderDataError(f"FolderScenes: {len(ambiguous)} image(s) match several label files: "
                              f"{_listing(ambiguous)}; keep one label per image")
    no_image = sorted(label_of[s].name for s in set(label_of) - claimed)
    if no_label or no_image:
        lines = [f"FolderScenes: {len(no_label) + len(no_image)} unpaired file(s) "
                 f"({len(pairs)} pair(s) found; images in {images}, labels in {labels})"]
        if no_label:
            lines.append(f"  {len(no_label)} image(s) without a label: {_listing(no_label)}")
        if no_image:
            lines.append(f"  {len(no_image)} label(s) without an image: {_listing(no_image)}")
        others = [p.name for p in label_files if p.suffix.lower() not in LABEL_EXTENSIONS]
        if others:
            lines.append(f"  labels must be .png (lossless); ignored in {labels}: {_listing(others)}")
        lines.append(f"  a label of image <stem>.jpg is named <stem>.png or <stem><suffix>.png with suffix in "
                     f"{[s for s in LABEL_SUFFIXES if s]}")
        raise FolderDataError("\n".join(lines))
    return pairs


def split_names(names: Sequence[str], fractions: Mapping[str, float] | None,
                seed: int = 0) -> dict[str, list[str]]:
    """Assign ``names`` to splits: all to ``test`` without fractions, else a seeded random cut.

    The names are sorted, permuted with ``numpy.random.default_rng(seed)`` and cut at
    round(cumulative fraction * N) in the order train, val, test; each split comes back sorted.
    Splits missing from ``fractions`` are empty.
    """
    names = sorted(names)
    if fractions is None:
        return {"test": names}
    fractions = {str(k): float(v) for k, v in dict(fractions).items()}
    unknown = set(fractions) - set(SPLITS)
    if unknown:
        raise ValueError(f"folder fractions: unknown split names {sorted(unknown)}; use {', '.join(SPLITS)}")
    if any(f < 0 for f in fractions.values()) or abs(sum(fractions.values()) - 1.0) > 1e-6:
        raise ValueError(f"folder fractions must be >= 0 and sum to 1, got {fractions}")
    order = [names[i] for i in np.random.default_rng(int(seed)).permutation(len(names))]
    cuts = np.rint(np.cumsum([fractions.get(s, 0.0) for s in SPLITS]) * len(names)).astype(int)
    cuts[-1] = len(names)
    starts = np.concatenate([[0], cuts[:-1]])
    return {s: sorted(order[a:b]) for s, a, b in zip(SPLITS, starts, cuts)}


def centre_box(width: int, height: int, size: int) -> tuple[int, int, int, int]:
    """PIL crop box (left, top, right, bottom) of the centred ``size`` x ``size`` square."""
    left, top = (width - size) // 2, (height - size) // 2
    return left, top, left + size, top + size


def _fit(image: Image.Image, size: int, resize: bool, resample: Image.Resampling) -> Image.Image:
    """Centre crop to size x size, or resize to it (the folder's two ways to reach HR size)."""
    if resize:
        return image if image.size == (size, size) else image.resize((size, size), resample)
    return image.crop(centre_box(image.width, image.height, size))


def read_label(path: Path) -> np.ndarray:
    """A label PNG as an integer (H,W) array of class ids (uint8 or wider for 16-bit files).

    Palette PNGs give their indices. An RGB/RGBA file is accepted only when its three channels
    are equal (a grey map saved as colour); colour-coded labels must be converted to ids first.
    """
    with Image.open(path) as im:
        im.load()
        mode = im.mode
        if mode == "1":
            return np.asarray(im.convert("L"))
        if mode in ("L", "P", "I", "I;16", "I;16B", "I;16L"):
            return np.asarray(im)
        if mode in ("RGB", "RGBA"):
            rgb = np.asarray(im.convert("RGB"))
            if (rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 0] == rgb[..., 2]).all():
                return rgb[..., 0].copy()
        raise FolderDataError(f"{path}: label PNG has mode {mode}; it must hold one class id per pixel "
                              "(8-bit grey, palette or 16-bit). Convert colour-coded labels to class ids")


def _read_image(path: Path) -> Image.Image:
    with Image.open(path) as im:
        return im.convert("RGB")   # no EXIF rotation, like the authors' inference


class FolderScenes(Dataset):
    """The pairs of an image folder and a label folder, as ``{hr, lr, label, name}`` items.

    Args:
        images: folder of ``.jpg``/``.jpeg``/``.png`` images.
        labels: folder of label PNGs named like the images (see :func:`pair_files`).
        hr_size: side of the HR crop (and of the labels).
        degradation: HR -> LR transform; ``lr = degradation(hr)``.
        split: ``train``, ``val`` or ``test``; without ``fractions`` everything is ``test``.
        num: items of the split to use (the first ``num`` by name); ``None`` = all.
        label_map: name in :data:`~ulrzoo.data.labels.LABEL_MAPS` or an explicit table.
        crop: how to reach HR size without resizing; only ``"center"``.
        resize: resize every pair to ``hr_size`` (bicubic / nearest) instead of cropping.
        fractions: optional ``{train, val, test}`` shares for a seeded split (see :func:`split_names`).
        split_seed: seed of that split.

    Items: ``hr`` float32 (3,H,W) in [0,1], ``lr`` float32 (3,h,w), ``label`` int64 (H,W) in the
    paper's 14 classes (255 = ignored source values), ``name`` the image stem.

    Raises:
        FileNotFoundError, FolderDataError: see :func:`pair_files` and the module docstring.
    """

    def __init__(self, images: str | Path, labels: str | Path, hr_size: int, degradation: Degradation,
                 split: str = "test", num: int | None = None, label_map: str | Sequence[int] = "paper14",
                 crop: str = "center", resize: bool = False, fractions: Mapping[str, float] | None = None,
                 split_seed: int = 0) -> None:
        if split not in SPLITS:
            raise ValueError(f"FolderScenes: unknown split {split!r}; valid splits: {', '.join(SPLITS)}")
        if int(hr_size) != hr_size or hr_size < 1:
            raise ValueError(f"FolderScenes: hr_size must be a positive int, got {hr_size!r}")
        if crop not in CROPS:
            raise ValueError(f"FolderScenes: crop={crop!r} is not supported; use {CROPS} or resize=True")
        if not callable(degradation):
            raise TypeError("FolderScenes: degradation must be callable (a Degradation), "
                            f"got {type(degradation).__name__}")
        if fractions is None and split != "test":
            raise ValueError(f"FolderScenes: split {split!r} is empty: without fractions every file of the folder "
                             "is in 'test'; set fractions={train: .8, val: .1, test: .1} to train on a folder")
        self.hr_size, self.degradation, self.resize, self.split = int(hr_size), degradation, bool(resize), split
        self.label_map = label_map if isinstance(label_map, str) else [int(v) for v in label_map]
        self.table = lookup_table(self.label_map)
        pairs = pair_files(images, labels)
        chosen = split_names([p.name for p in pairs], fractions, split_seed)[split]
        if num is not None:
            if int(num) != num or not 0 <= num <= len(chosen):
                raise ValueError(f"FolderScenes: num={num!r} but split {split!r} has {len(chosen)} item(s); "
                                 "use null for all of them")
            chosen = chosen[:int(num)]
        keep = set(chosen)
        self.pairs: list[FolderPair] = [p for p in pairs if p.name in keep]
        self._labels = self._scan(pairs, keep)

    def _scan(self, pairs: list[FolderPair], keep: set[str]) -> dict[str, np.ndarray]:
        """Decode and check every pair of the folder; return the HR-size mapped labels of ``keep``."""
        hr, lr = self.hr_size, getattr(self.degradation, "lr_size", None)
        problems: dict[str, list[str]] = {}
        labels: dict[str, np.ndarray] = {}
        for pair in pairs:
            try:
                with Image.open(pair.image) as im:
                    im.load()
                    size = im.size
            except _UNREADABLE as err:
                problems.setdefault("unreadable", []).append(f"{pair.image} ({type(err).__name__}: {err})")
                continue
            try:
                label = read_label(pair.label)
            except FolderDataError as err:
                problems.setdefault("label mode", []).append(str(err))
                continue
            except _UNREADABLE as err:
                problems.setdefault("unreadable", []).append(f"{pair.label} ({type(err).__name__}: {err})")
                continue
            if lr is not None and size == (lr, lr):
                problems.setdefault("native", []).append(pair.image.name)
                continue
            if label.shape != (size[1], size[0]):
                # full paths, each file's role named: label and image often share a file name
                problems.setdefault("size", []).append(
                    f"label {pair.label} is {label.shape[1]}x{label.shape[0]} "
                    f"but image {pair.image} is {size[0]}x{size[1]}")
                continue
            too_small = not self.resize and min(size) < hr
            if too_small:   # still check the values below, so one run reports both
                problems.setdefault("small", []).append(f"{pair.image.name} ({size[0]}x{size[1]})")
            outside = np.unique(label[(label < 0) | (label >= self.table.size)])   # 32-bit "I" PNGs can be negative
            if outside.size:
                problems.setdefault("values", []).append(f"{pair.label.name} {outside[:10].tolist()}")
                continue
            if pair.name in keep and not too_small:
                fitted = _fit(Image.fromarray(label.astype(np.int32)), hr, self.resize, Image.Resampling.NEAREST)
                labels[pair.name] = self.table[np.asarray(fitted)]
        if problems:
            raise FolderDataError(self._report(problems))
        return labels

    def _report(self, problems: dict[str, list[str]]) -> str:
        lr = getattr(self.degradation, "lr_size", None)
        map_name = self.label_map if isinstance(self.label_map, str) else "the given table"
        why = {
            "unreadable": "file(s) cannot be read as images",
            "label mode": "label file(s) are not class-id maps",
            "native": (f"image(s) are native {lr}x{lr} ULR frames: this dataset derives lr from an HR image, and "
                       "a native-LR set needs HR images with labels at HR size (hr is needed by the image "
                       "metrics); segment unlabeled native frames with `ulrzoo predict ckpt=PATH "
                       "input=DIR out=DIR`"),
            "size": "label(s) differ in size from their image",
            "small": (f"image(s) are smaller than the {self.hr_size}x{self.hr_size} crop; use data.resize=true "
                      "or a smaller scale.hr"),
            "values": (f"label(s) hold values outside label_map {map_name} (valid 0..{self.table.size - 1}; "
                       f"maps: {', '.join(sorted(LABEL_MAPS))})"),
        }
        lines = ["FolderScenes: the folder cannot be used as it is"]
        for key, items in problems.items():
            lines.append(f"  {len(items)} {why[key]}: {_listing(items)}")
        return "\n".join(lines)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> dict:
        pair = self.pairs[int(i)]   # list indexing: negatives count from the end, IndexError past it
        image = _fit(_read_image(pair.image), self.hr_size, self.resize, Image.Resampling.BICUBIC)
        return make_item(np.array(image), self._labels[pair.name], pair.name, self.degradation)

    def __repr__(self) -> str:
        return (f"FolderScenes(split={self.split!r}, items={len(self)}, hr_size={self.hr_size}, "
                f"label_map={self.label_map!r}, resize={self.resize}, degradation={self.degradation!r})")


def folder_datamodule(images: str | Path, labels: str | Path, label_map: str | Sequence[int], hr_size: int,
                      degradation: Degradation, batch_size: int, eval_batch_size: int | None = None,
                      num_workers: int = 0, num_classes: int = 14, seed: int = 0, depth: bool = False,
                      name: str = "folder", fractions: Mapping[str, float] | None = None,
                      resize: bool = False, split_seed: int = 0) -> ULRDataModule:
    """The :class:`~ulrzoo.data.datamodule.ULRDataModule` of a folder (``data=folder``).

    Without ``fractions`` the datamodule has only a ``test`` split holding every pair; with them,
    the splits named in ``fractions``. ``seed`` orders the training shuffle; ``split_seed`` the split.
    """
    if depth:
        raise ValueError("data=folder: depth=true, but a folder of images and labels carries no depth frames; "
                         "set data.depth=false (or use a dataset with depth: data=synthetic, data=sunrgbd)")
    split_names([], fractions)   # refuse bad fractions now, not when a split is first built
    names = ["test"] if fractions is None else [s for s in SPLITS if s in dict(fractions)]
    dataset = partial(FolderScenes, images=str(images), labels=str(labels), hr_size=int(hr_size),
                      label_map=label_map if isinstance(label_map, str) else [int(v) for v in label_map],
                      resize=bool(resize), fractions=None if fractions is None else dict(fractions),
                      split_seed=int(split_seed))
    return ULRDataModule(dataset, splits={s: None for s in names}, degradation=degradation,
                         batch_size=batch_size, num_workers=num_workers, eval_batch_size=eval_batch_size,
                         num_classes=num_classes, seed=seed, depth=False, name=name)
