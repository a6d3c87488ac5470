"""The built-in privacy set ``privacy_synthetic``: indoor scenes at 384 with one private item each.

A scene is the embedded renderer's room (``ulrzoo.data.synthetic.render_scene``: RGB and the 14-class
labels); the item (:mod:`.items`) is pasted into it with a small rotation, its pixels relabelled (objects,
tv or painting), and its ground truth (secret strings, face box in image pixels) recorded. Counts follow the
paper's set (Table 10's fractions of 130: face 43, debit card 28, passport 32, chat 27); every choice comes
from one generator per (seed, split, index), so a sample renders the same on every machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.synthetic import render_scene
from ulrzoo.privacy import items

CATEGORIES = ("face", "debit_card", "passport", "private_chat")
PAPER_COUNTS = {"face": 43, "debit_card": 28, "passport": 32, "private_chat": 27}   # 130 images
SPLIT_SEEDS = {"test": 0, "train": 1}     # different scenes, items and photos' placements per split
# The face photographs each split draws from (indices into items.face_photos()): test the two large photographs
# and lfw crops 0-59, train lfw crops 60-99, so the attacker never trains on a face it is evaluated on.
SPLIT_FACES = {"test": (0, 1, *range(2, 62)), "train": tuple(range(62, 102))}
SIZE = 384


@dataclass
class PrivacySample:
    """One privacy image: ``rgb`` (H, W, 3) uint8, ``label`` (H, W) uint8 (14 classes, or None), its
    ``category``, ground truth ``secrets`` [{kind, text}] and ``faces`` [[x0, y0, x1, y1]] (None: unknown); the
    private ``regions`` (the item's box for a text item, the face box for a portrait; what the attacker's loss and
    the region PSNR/SSIM weigh) and, for a face, the ``identity`` of its source photograph (``items.face_source``)."""

    name: str
    category: str
    rgb: np.ndarray
    label: np.ndarray | None = None
    secrets: list[dict] | None = field(default_factory=list)
    faces: list[list[float]] | None = field(default_factory=list)
    regions: list[list[float]] | None = None
    identity: str | None = None

    @property
    def has_truth(self) -> bool:
        return self.secrets is not None and self.faces is not None


def category_of(index: int, counts: dict[str, int]) -> str:
    """Categories in blocks (the paper's proportions), so the first N images of a split keep the order."""
    for category, n in counts.items():
        if index < n:
            return category
        index -= n
    raise IndexError(index)


def _place(scene_rgb: np.ndarray, scene_label: np.ndarray, item: items.Item, rng: np.random.Generator):
    """Paste the item at a random spot, rotated by up to 6 degrees; returns (rgb, label, face boxes, item box)."""
    angle = float(rng.uniform(-6, 6))
    img = Image.fromarray(item.rgb)
    mask = Image.new("L", img.size, 255)
    rot = img.rotate(angle, resample=Image.BICUBIC, expand=True)
    rmask = mask.rotate(angle, resample=Image.NEAREST, expand=True)
    size = scene_rgb.shape[0]
    x = int(rng.integers(0, max(1, size - rot.width)))
    y = int(rng.integers(0, max(1, size - rot.height)))
    out = Image.fromarray(scene_rgb)
    out.paste(rot, (x, y), rmask)
    label = scene_label.copy()
    m = np.zeros(label.shape, dtype=bool)
    mm = np.array(rmask) > 0
    h, w = min(mm.shape[0], size - y), min(mm.shape[1], size - x)
    m[y:y + h, x:x + w] = mm[:h, :w]
    label[m] = item.label
    # The face box through the same rotation (PIL rotates counter-clockwise about the centre, then expands).
    cx, cy = img.width / 2, img.height / 2
    t = np.deg2rad(angle)
    boxes = []
    for x0, y0, x1, y1 in item.boxes:
        corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]]) - (cx, cy)
        rx = corners[:, 0] * np.cos(t) + corners[:, 1] * np.sin(t) + rot.width / 2 + x
        ry = -corners[:, 0] * np.sin(t) + corners[:, 1] * np.cos(t) + rot.height / 2 + y
        boxes.append([float(np.clip(rx.min(), 0, size)), float(np.clip(ry.min(), 0, size)),
                      float(np.clip(rx.max(), 0, size)), float(np.clip(ry.max(), 0, size))])
    item_box = [float(x), float(y), float(min(size, x + rot.width)), float(min(size, y + rot.height))]
    return np.array(out), label, boxes, item_box


def face_photo(split: str, rng: np.random.Generator, index: int) -> int:
    """The photograph a face image of ``split`` shows: in test every fifth the astronaut, the next the
    Hopper portrait, the rest an lfw crop; in train an lfw crop of its own half."""
    photos = SPLIT_FACES[split]
    if split == "test" and index % 5 < 2:
        return photos[index % 5]
    rest = photos[2:] if split == "test" else photos
    return rest[int(rng.integers(0, len(rest)))]


def make_item(category: str, rng: np.random.Generator, index: int, split: str = "test") -> items.Item:
    """The category's item at a size where the paper's photographs show it (a prominent object), with the
    split's own names and faces."""
    names = items.SPLIT_NAMES[split]
    if category == "debit_card":
        return items.debit_card(rng, int(rng.integers(190, 250)), names)
    if category == "passport":
        return items.passport(rng, int(rng.integers(250, 310)), names)
    if category == "private_chat":
        phone = bool(rng.random() < 0.5)
        return items.chat(rng, int(rng.integers(130, 165)) if phone else int(rng.integers(260, 330)), phone, names)
    if category == "face":
        return items.face(rng, int(rng.integers(110, 170)), face_photo(split, rng, index))
    raise ValueError(f"unknown privacy category {category!r}; expected one of {CATEGORIES}")


class PrivacySynthetic:
    """``data=privacy_synthetic``: ``num`` images (default 130, the paper's counts; other sizes keep its
    proportions) of split ``test`` (evaluation) or ``train`` (the attack's training images)."""

    def __init__(self, split: str = "test", num: int | None = None, seed: int = 0, size: int = SIZE) -> None:
        if split not in SPLIT_SEEDS:
            raise ConfigError(f"data.split={split}: expected one of {', '.join(sorted(SPLIT_SEEDS))}")
        if num is not None and int(num) < 1:
            raise ConfigError(f"data.num={num}: expected a positive number of images (default: the paper's 130)")
        self.split, self.seed, self.size = split, int(seed), int(size)
        total = sum(PAPER_COUNTS.values())
        num = total if num is None else int(num)
        counts = {c: int(round(n * num / total)) for c, n in PAPER_COUNTS.items()}
        counts["face"] += num - sum(counts.values())
        self.counts = counts
        self.num = num

    def __len__(self) -> int:
        return self.num

    def __getitem__(self, i: int) -> PrivacySample:
        if not 0 <= i < self.num:
            raise IndexError(i)
        category = category_of(i, self.counts)
        key = [self.seed, SPLIT_SEEDS[self.split], i]
        rng = np.random.default_rng(key)
        # The renderer's own seed space: offset so the privacy rooms are not the segmentation set's rooms.
        scene = render_scene(10_000 + 97 * self.seed + SPLIT_SEEDS[self.split], i, self.size)
        item = make_item(category, rng, i, self.split)
        if self.size != items_scale_reference():
            item = _rescale(item, self.size / items_scale_reference())
        rgb, label, boxes, item_box = _place(scene.rgb, scene.label, item, rng)
        return PrivacySample(name=f"{self.split}_{i:04d}_{category}", category=category, rgb=rgb, label=label,
                             secrets=list(item.secrets), faces=boxes, regions=boxes if boxes else [item_box],
                             identity=f"photo{item.photo}" if item.photo is not None else None)

    def __iter__(self):
        return (self[i] for i in range(self.num))


def items_scale_reference() -> int:
    return SIZE


def _rescale(item: items.Item, s: float) -> items.Item:
    """An item drawn for 384 resized for another scene size (tests use small sizes)."""
    img = Image.fromarray(item.rgb)
    w, h = max(2, int(img.width * s)), max(2, int(img.height * s))
    return items.Item(np.array(img.resize((w, h), Image.BICUBIC)), item.label, item.secrets,
                      [[v * s for v in b] for b in item.boxes])
