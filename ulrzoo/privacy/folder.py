"""``data=privacy_folder data.root=DIR``: the user's own privacy set (like the paper's 130 images).

Layout::

    DIR/<category>/<stem>.png|.jpg|.jpeg     one subfolder per category (face, debit_card, passport,
                                             private_chat, or any other name); hidden entries skipped
    DIR/labels/<category>/<stem>.png         optional segmentation labels (any label map data=folder
                                             knows: data.label_map=paper14|nyu13|nyu40|sun37)
    DIR/ground_truth.json                    optional sidecar: {"<category>/<file name>": {"secrets":
                                             [{"kind": "number"|"name"|"mrz", "text": "..."}],
                                             "faces": [[x0, y0, x1, y1], ...]}}  (pixels of the file)

Every image is centre-square-cropped and resized (PIL bicubic) to 384, the paper's full resolution; face
boxes go through the same crop and scale (clipped to the square; a box the crop removes is dropped, with a
warning). An image missing from the sidecar (or no sidecar) has no ground truth, and the readers use the
fallback rules of :mod:`ulrzoo.privacy.score` for it. An image under ``MIN_SIDE`` pixels on its short side
is refused (it cannot stand for a 384 photograph), one under 384 is upsampled with a warning; a sidecar entry
of the wrong shape, a secret of an unknown kind, or a face box inverted or outside its image is refused,
naming the file and the entry.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.folder import read_label
from ulrzoo.data.labels import map_labels
from ulrzoo.privacy.synthetic import SIZE, PrivacySample

EXTENSIONS = (".png", ".jpg", ".jpeg")
SIDECAR = "ground_truth.json"
MIN_SIDE = 32          # smaller: an image is refused (the evaluation's low resolutions start at 32)
SECRET_KINDS = ("number", "name", "mrz")
log = logging.getLogger(__name__)
_UNREADABLE = (OSError, ValueError, SyntaxError, Image.DecompressionBombError)


def _square(image: Image.Image, size: int, nearest: bool = False) -> tuple[Image.Image, float, int, int]:
    side = min(image.size)
    left, top = (image.width - side) // 2, (image.height - side) // 2
    out = image.crop((left, top, left + side, top + side))
    if side != size:
        out = out.resize((size, size), Image.NEAREST if nearest else Image.BICUBIC)
    return out, size / side, left, top


def _read_sidecar(root: Path) -> dict:
    path = root / SIDECAR
    if not path.exists():
        return {}
    try:
        truth = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ConfigError(f"data.root: {path} is not readable JSON ({err}); fix it or move it away to "
                          "evaluate with the fallback rules") from err
    if not isinstance(truth, dict):
        raise ConfigError(f"data.root: {path} must map '<category>/<file>' to {{secrets, faces}}")
    return truth


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_entry(path: Path, key: str, entry, size: tuple[int, int] | None) -> None:
    """One sidecar entry: ``{"secrets": [{"kind", "text"}], "faces": [[x0, y0, x1, y1]]}``, boxes inside the
    image (``size`` = its width, height) with x0 < x1 and y0 < y1; else a ConfigError naming file and entry."""
    where = f"{path}: entry {key!r}"
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected {{\"secrets\": [...], \"faces\": [...]}}, got {type(entry).__name__}")
    unknown = sorted(set(entry) - {"secrets", "faces"})
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))} (expected secrets, faces)")
    secrets = entry.get("secrets", [])
    if not isinstance(secrets, list):
        raise ConfigError(f"{where}: 'secrets' must be a list of {{\"kind\", \"text\"}}, got {type(secrets).__name__}")
    for i, sec in enumerate(secrets):
        if not (isinstance(sec, dict) and sec.get("kind") in SECRET_KINDS and isinstance(sec.get("text"), str)
                and sec["text"].strip()):
            raise ConfigError(f"{where}: secrets[{i}]={json.dumps(sec)[:80]}: expected {{\"kind\": "
                              f"{' | '.join(SECRET_KINDS)}, \"text\": \"...\"}}")
    faces = entry.get("faces", [])
    if not isinstance(faces, list):
        raise ConfigError(f"{where}: 'faces' must be a list of [x0, y0, x1, y1] boxes, got {type(faces).__name__}")
    for i, box in enumerate(faces):
        if not (isinstance(box, list) and len(box) == 4 and all(_number(v) for v in box)):
            raise ConfigError(f"{where}: faces[{i}]={json.dumps(box)[:80]}: expected [x0, y0, x1, y1] in pixels")
        x0, y0, x1, y1 = box
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(f"{where}: faces[{i}]={box} is inverted or empty (needs x0 < x1 and y0 < y1)")
        if size is not None and (x0 < 0 or y0 < 0 or x1 > size[0] or y1 > size[1]):
            raise ConfigError(f"{where}: faces[{i}]={box} lies outside the image ({size[0]} x {size[1]} pixels; "
                              "boxes are in the file's pixels)")


class PrivacyFolder:
    """The images of ``root`` as :class:`PrivacySample` (rgb at 384, category, label or None, truth or None)."""

    def __init__(self, root: str | Path, label_map: str = "paper14", size: int = SIZE) -> None:
        self.root, self.label_map, self.size = Path(root), label_map, int(size)
        if not self.root.is_dir():
            raise ConfigError(f"data.root={root}: not a folder; give the folder that holds one subfolder per "
                              "category (face, debit_card, passport, private_chat, ...)")
        cats = sorted(p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")
                      and p.name != "labels")
        self.files = [(c.name, f) for c in cats for f in sorted(c.iterdir())
                      if f.is_file() and not f.name.startswith(".") and f.suffix.lower() in EXTENSIONS]
        if not self.files:
            raise ConfigError(f"data.root={root}: no category subfolder with images (.png/.jpg/.jpeg) found; "
                              "lay it out as DIR/<category>/<image>, e.g. DIR/face/001.jpg")
        self.truth = _read_sidecar(self.root)
        bad, small, upsampled, sizes = [], [], [], {}
        for category, f in self.files:
            try:
                with Image.open(f) as im:
                    sizes[f"{category}/{f.name}"] = im.size
                    im.verify()
            except _UNREADABLE as err:
                bad.append(f"{f} ({type(err).__name__})")
                continue
            side = min(sizes[f"{category}/{f.name}"])
            if side < MIN_SIDE:
                small.append(f"{f} ({side} px)")
            elif side < self.size:
                upsampled.append(f.name)
        if bad:
            raise ConfigError(f"data.root={root}: {len(bad)} unreadable image(s): " + "; ".join(bad[:10])
                              + ". Remove or re-export them")
        if small:
            raise ConfigError(f"data.root={root}: {len(small)} image(s) under {MIN_SIDE} px on the short side: "
                              + "; ".join(small[:10]) + f". Each is scored as a {self.size} x {self.size} photograph, "
                              "which these cannot stand for: remove them")
        if upsampled:
            log.warning(f"data.root={root}: {len(upsampled)} image(s) under {self.size} px on the short side "
                        f"({', '.join(upsampled[:5])}{', ...' if len(upsampled) > 5 else ''}) are upsampled to "
                        f"{self.size}: their P-non at {self.size} is that of a blurred image")
        sidecar = self.root / SIDECAR
        for key, entry in self.truth.items():
            check_entry(sidecar, key, entry, sizes.get(key))
        stray = sorted(k for k in self.truth if k not in sizes)
        if stray:
            log.warning(f"{sidecar}: {len(stray)} entr{'y' if len(stray) == 1 else 'ies'} name no image of "
                        f"data.root ({', '.join(stray[:5])}); keys are '<category>/<file name>'")
        self.categories = tuple(sorted({c for c, _ in self.files}))

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> PrivacySample:
        category, path = self.files[i]
        with Image.open(path) as im:
            img, s, left, top = _square(im.convert("RGB"), self.size)
        key = f"{category}/{path.name}"
        entry = self.truth.get(key)
        secrets = faces = None
        if entry is not None:
            secrets = list(entry.get("secrets", []))
            faces = []
            for b in entry.get("faces", []):
                box = [min(max(v, 0.0), float(self.size)) for v in
                       ((b[0] - left) * s, (b[1] - top) * s, (b[2] - left) * s, (b[3] - top) * s)]
                if box[0] < box[2] and box[1] < box[3]:
                    faces.append(box)
                else:
                    log.warning(f"{self.root / SIDECAR}: entry {key!r}: face {b} lies outside the centre square "
                                "that is evaluated; it is left out of the truth")
        label = None
        label_path = self.root / "labels" / category / (path.stem + ".png")
        if label_path.exists():
            raw = Image.fromarray(map_labels(read_label(label_path), self.label_map, where=str(label_path)))
            label = np.array(_square(raw, self.size, nearest=True)[0])
        return PrivacySample(name=key, category=category, rgb=np.array(img), label=label, secrets=secrets,
                             faces=faces)

    def __iter__(self):
        return (self[i] for i in range(len(self)))
