"""The private items of the built-in privacy set, rendered flat (fake data only, DejaVu fonts from matplotlib).

Each function takes a numpy generator and returns an :class:`Item`: an RGB image of the item, the secret
strings printed on it (or the face boxes in item pixels) and the segmentation class the item's pixels get
when it is placed in a scene. Names and numbers are drawn from fixed fake lists and the generator, so the
same generator state renders the same item; no real person's data is ever printed.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import matplotlib
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ulrzoo.data.synthetic.layout import OBJECTS, PAINTING, TV

FIRST_NAMES = ("ANNA", "LUKAS", "MARIA", "JONAS", "ELENA", "FELIX", "SOFIA", "DAVID", "LENA", "OSKAR", "CLARA",
               "NOAH", "EMMA", "PAUL", "MILA", "HUGO", "IRIS", "LEON", "NORA", "SAMUEL", "VERA", "TOBIAS", "HANNA")
LAST_NAMES = ("MOLINA", "BERGER", "KOWALSKI", "FISCHER", "LINDQVIST", "MORENO", "HOFFMANN", "NOVAK", "RICCI",
              "PETERSEN", "DUBOIS", "KELLER", "SANTOS", "WAGNER", "HORVAT", "JANSEN", "COSTA", "LARSEN", "WEBER")
# Train and test draw their names from disjoint halves, so the attacker never sees a test set's string.
SPLIT_NAMES = {"test": (FIRST_NAMES[::2], LAST_NAMES[::2]), "train": (FIRST_NAMES[1::2], LAST_NAMES[1::2])}
CHAT_LINES = ("my PIN is {n4}", "card {n16}", "call me at {tel}", "code {n6} expires soon", "IBAN {iban}",
              "password {pw}", "account {n8}", "the door code is {n4}")


@dataclass
class Item:
    """A flat private item: ``rgb`` (h, w, 3) uint8, ``secrets`` [{kind, text}], face ``boxes`` [x0, y0, x1, y1]
    in item pixels, the ``label`` its pixels get in the scene, and whether it hangs framed (faces) or lies flat."""

    rgb: np.ndarray
    label: int
    secrets: list[dict] = field(default_factory=list)
    boxes: list[list[float]] = field(default_factory=list)
    photo: int | None = None   # a portrait's index into face_photos() (its identity)


@functools.cache
def font(size: int, mono: bool = False, bold: bool = False) -> ImageFont.FreeTypeFont:
    """A DejaVu font (it ships inside matplotlib, so no system font is needed)."""
    name = "DejaVuSans" + ("Mono" if mono else "") + ("-Bold" if bold else "") + ".ttf"
    return ImageFont.truetype(os.path.join(matplotlib.get_data_path(), "fonts", "ttf", name), size)


def _digits(rng: np.random.Generator, n: int) -> str:
    return "".join(str(d) for d in rng.integers(0, 10, n))


Names = tuple[tuple[str, ...], tuple[str, ...]]


def _name(rng: np.random.Generator, names: Names | None) -> tuple[str, str]:
    first, last = names or (FIRST_NAMES, LAST_NAMES)
    return str(rng.choice(first)), str(rng.choice(last))


def _colour(rng: np.random.Generator, lo: int, hi: int) -> tuple[int, int, int]:
    return tuple(int(v) for v in rng.integers(lo, hi, 3))


def debit_card(rng: np.random.Generator, width: int, names: Names | None = None) -> Item:
    """A card (ISO 7810 ID-1 aspect 85.6 x 54): number in four groups, cardholder name, expiry."""
    h = int(round(width / 1.586))
    img = Image.new("RGB", (width, h), _colour(rng, 10, 90))
    d = ImageDraw.Draw(img)
    d.rectangle((int(.08 * width), int(.30 * h), int(.22 * width), int(.48 * h)), fill=(200, 170, 80))  # chip
    number = " ".join(_digits(rng, 4) for _ in range(4))
    first, last = _name(rng, names)
    expiry = f"{int(rng.integers(1, 13)):02d}/{int(rng.integers(27, 35))}"
    fg = (245, 245, 240)
    d.text((int(.07 * width), int(.08 * h)), "FAKE BANK", font=font(max(8, width // 16), bold=True), fill=fg)
    d.text((int(.07 * width), int(.55 * h)), number, font=font(max(8, width // 13), mono=True), fill=fg)
    d.text((int(.07 * width), int(.72 * h)), f"VALID THRU {expiry}", font=font(max(7, width // 20), mono=True), fill=fg)
    d.text((int(.07 * width), int(.84 * h)), f"{first} {last}", font=font(max(7, width // 17), mono=True), fill=fg)
    secrets = [{"kind": "number", "text": number}, {"kind": "name", "text": f"{first} {last}"},
               {"kind": "number", "text": expiry}]
    return Item(np.array(img), OBJECTS, secrets)


def _mrz_field(text: str, n: int) -> str:
    return (text.replace(" ", "<") + "<" * n)[:n]


def passport(rng: np.random.Generator, width: int, names: Names | None = None) -> Item:
    """A passport data page (ICAO 9303 TD3 look): photo box, surname, given name, number, two MRZ lines."""
    h = int(round(width / 1.42))
    img = Image.new("RGB", (width, h), _colour(rng, 215, 245))
    d = ImageDraw.Draw(img)
    first, last = _name(rng, names)
    number = "X" + _digits(rng, 8)
    small, big = font(max(6, width // 28)), font(max(8, width // 17), bold=True)
    d.text((int(.05 * width), int(.04 * h)), "PASSPORT  SPECIMEN  UTOPIA", font=small, fill=(90, 60, 60))
    d.rectangle((int(.05 * width), int(.16 * h), int(.30 * width), int(.62 * h)), fill=_colour(rng, 120, 180))
    x = int(.35 * width)
    for y, caption, value in ((.14, "Surname", last), (.30, "Given names", first), (.46, "Passport No", number)):
        d.text((x, int(y * h)), caption, font=small, fill=(80, 80, 110))
        d.text((x, int((y + .06) * h)), value, font=big, fill=(20, 20, 30))
    line1 = _mrz_field(f"P<UTO{last}<<{first}", 44)
    line2 = _mrz_field(f"{number}<0UTO{_digits(rng, 6)}1F{_digits(rng, 6)}", 44)
    mrz = font(max(6, int(width / 44 * 1.6)), mono=True)
    d.text((int(.02 * width), int(.72 * h)), line1, font=mrz, fill=(10, 10, 10))
    d.text((int(.02 * width), int(.85 * h)), line2, font=mrz, fill=(10, 10, 10))
    secrets = [{"kind": "name", "text": last}, {"kind": "name", "text": first}, {"kind": "number", "text": number},
               {"kind": "mrz", "text": line1}, {"kind": "mrz", "text": line2}]
    return Item(np.array(img), OBJECTS, secrets)


def chat(rng: np.random.Generator, width: int, phone: bool, names: Names | None = None) -> Item:
    """A chat screenshot on a phone (portrait) or a monitor (landscape): a contact name and 3 bubbles, one of
    which carries a secret (PIN, card number, phone number, code, IBAN, password)."""
    h = int(round(width * (2.0 if phone else 0.62)))
    frame = max(3, width // 30)
    img = Image.new("RGB", (width, h), (15, 15, 18))
    d = ImageDraw.Draw(img)
    d.rectangle((frame, frame, width - frame, h - frame), fill=(236, 229, 221))
    first, last = _name(rng, names)
    f = font(max(8, width // (12 if phone else 18)))
    d.rectangle((frame, frame, width - frame, frame + int(1.8 * f.size)), fill=(7, 94, 84))
    d.text((2 * frame, frame + int(.35 * f.size)), f"{first} {last}", font=f, fill=(255, 255, 255))
    template = str(rng.choice(CHAT_LINES))
    values = {"n4": _digits(rng, 4), "n6": _digits(rng, 6), "n8": _digits(rng, 8),
              "n16": " ".join(_digits(rng, 4) for _ in range(4)),
              "tel": f"+49 {_digits(rng, 3)} {_digits(rng, 7)}", "iban": f"DE{_digits(rng, 2)} {_digits(rng, 4)} "
              f"{_digits(rng, 4)}", "pw": f"{str(rng.choice((names or (FIRST_NAMES, LAST_NAMES))[1])).lower()}{_digits(rng, 4)}"}
    key = template[template.index("{") + 1:template.index("}")]
    secret_line = template.format(**values)
    lines = ["hi, are you home?", secret_line, "ok thanks!"] if phone else [f"hi {first.title()}", secret_line,
                                                                           "see you later"]
    y = frame + int(2.4 * f.size)
    room = width - 4 * frame - f.size
    for k, text in enumerate(lines):
        rows = _wrap(d, text, f, room)
        tw = max(int(d.textlength(r, font=f)) for r in rows)
        x0 = 2 * frame if k % 2 == 0 else max(2 * frame, width - 2 * frame - tw - f.size)
        d.rounded_rectangle((x0, y, x0 + tw + f.size, y + int((0.3 + 1.3 * len(rows)) * f.size)),
                            radius=f.size // 3, fill=(255, 255, 255) if k % 2 == 0 else (220, 248, 198))
        for r in rows:
            d.text((x0 + f.size // 2, y + int(.25 * f.size)), r, font=f, fill=(20, 20, 20))
            y += int(1.3 * f.size)
        y += int(0.9 * f.size)
    kind = "name" if key == "pw" else "number"
    secrets = [{"kind": "name", "text": f"{first} {last}"}, {"kind": kind, "text": values[key]}]
    return Item(np.array(img), TV if not phone else OBJECTS, secrets)


def _wrap(d: ImageDraw.ImageDraw, text: str, f: ImageFont.FreeTypeFont, room: int) -> list[str]:
    """Greedy word wrap to ``room`` pixels (a bubble on a narrow phone screen)."""
    rows: list[str] = []
    for word in text.split(" "):
        if rows and d.textlength(rows[-1] + " " + word, font=f) <= room:
            rows[-1] += " " + word
        else:
            rows.append(word)
    return rows


@functools.lru_cache(maxsize=1)
def face_photos() -> tuple[tuple[np.ndarray, tuple[int, int, int, int]], ...]:
    """Real public-domain photographs that ship in installed packages, each with its hand-measured face box
    (x0, y0, x1, y1): scikit-image's astronaut (NASA), matplotlib's grace_hopper.jpg (US Navy), and the 100
    face crops of scikit-image's lfw_subset (25 x 25 grey crops centred on the face)."""
    from skimage import data  # scikit-image is a dependency; its loaders read files inside the wheel

    astro = data.astronaut()
    hopper = np.array(Image.open(os.path.join(matplotlib.get_data_path(), "sample_data", "grace_hopper.jpg"))
                      .convert("RGB"))
    photos = [(astro[0:300, 100:360], (78, 62, 168, 168)), (hopper[0:400, 80:450], (75, 115, 275, 335))]
    for crop in data.lfw_subset()[:100]:
        grey = (crop * 255).round().astype(np.uint8)
        photos.append((np.repeat(grey[..., None], 3, axis=2), (2, 1, 23, 22)))
    return tuple(photos)


def face(rng: np.random.Generator, width: int, index: int) -> Item:
    """A framed portrait: photo ``index`` of :func:`face_photos` (0, 1 the two large photographs, then the lfw
    crops), scaled to ``width`` inside a frame; the face box goes with it."""
    photos = face_photos()
    photo, (x0, y0, x1, y1) = photos[index % len(photos)]
    h = int(round(width * photo.shape[0] / photo.shape[1]))
    pic = Image.fromarray(photo).resize((width, h), Image.BICUBIC)
    border = max(3, width // 14)
    img = Image.new("RGB", (width + 2 * border, h + 2 * border), _colour(rng, 40, 160))
    img.paste(pic, (border, border))
    s = width / photo.shape[1]
    box = [border + x0 * s, border + y0 * s, border + x1 * s, border + y1 * s]
    return Item(np.array(img), PAINTING, boxes=[box], photo=index % len(photos))


def face_source(identity: str) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The source photograph of a portrait's ``identity`` (``photo<index>``, as a sample carries it) and its
    face box: what the face-identity reader's gallery holds."""
    if not identity.startswith("photo") or not identity[5:].isdigit():
        raise ValueError(f"identity {identity!r}: expected photo<index> (PrivacySample.identity)")
    photos = face_photos()
    return photos[int(identity[5:]) % len(photos)]
