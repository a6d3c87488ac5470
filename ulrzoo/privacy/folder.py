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
boxes go through the same crop and scale. An image missing from the sidecar (or no sidecar) has no ground
truth, and the readers use the fallback rules of :mod:`ulrzoo.privacy.score` for it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.data.folder import read_label
from ulrzoo.data.labels import map_labels
from ulrzoo.privacy.synthetic import SIZE, PrivacySample

EXTENSIONS = (".png", ".jpg", ".jpeg")
SIDECAR = "ground_truth.json"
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
        bad = []
        for category, f in self.files:
            try:
                with Image.open(f) as im:
                    im.verify()
            except _UNREADABLE as err:
                bad.append(f"{f} ({type(err).__name__})")
        if bad:
            raise ConfigError(f"data.root={root}: {len(bad)} unreadable image(s): " + "; ".join(bad[:10])
                              + ". Remove or re-export them")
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
            faces = [[(b[0] - left) * s, (b[1] - top) * s, (b[2] - left) * s, (b[3] - top) * s]
                     for b in entry.get("faces", [])]
        label = None
        label_path = self.root / "labels" / category / (path.stem + ".png")
        if label_path.exists():
            raw = Image.fromarray(map_labels(read_label(label_path), self.label_map, where=str(label_path)))
            label = np.array(_square(raw, self.size, nearest=True)[0])
        return PrivacySample(name=key, category=category, rgb=np.array(img), label=label, secrets=secrets,
                             faces=faces)

    def __iter__(self):
        return (self[i] for i in range(len(self)))
