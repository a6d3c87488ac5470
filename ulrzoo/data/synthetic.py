"""The embedded dataset: procedurally rendered indoor scenes with the paper's 14 classes.

A scene is a box room seen by a pinhole camera with a random pose. Every pixel's ray is cast
against the room planes (floor, ceiling, four walls), against flat wall/floor/ceiling decals
(windows, curtains, paintings, doors, rugs, lights) and against axis-aligned boxes that build
the furniture (beds, sofas, tables, chairs, TVs on stands, shelves with books, cabinets,
small objects, unlabeled clutter). The nearest hit gives the class, the metric depth (along
the optical axis) and the material, which is then textured and lit. All random choices are
drawn from the scene's own generator before rasterizing, so the same (seed, index) renders
the same layout at every size.

Appearance is deliberately ambiguous: class colour distributions overlap (wood floors, tables,
chairs, cabinets and doors; white walls, ceilings, sheets and window frames), so a 16x16
image carries layout and context cues, not a colour lookup.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import Dataset

from ulrzoo.data.classes import CLASS_INDEX
from ulrzoo.data.datamodule import make_item
from ulrzoo.data.degrade import Degradation, quantize16

BACKGROUND = CLASS_INDEX["background"]
BED, BOOKS, CEILING, CHAIR = CLASS_INDEX["bed"], CLASS_INDEX["books"], CLASS_INDEX["ceiling"], CLASS_INDEX["chair"]
FLOOR, FURNITURE, OBJECTS = CLASS_INDEX["floor"], CLASS_INDEX["furniture"], CLASS_INDEX["objects"]
PAINTING, SOFA, TABLE, TV = CLASS_INDEX["painting"], CLASS_INDEX["sofa"], CLASS_INDEX["table"], CLASS_INDEX["tv"]
WALL, WINDOW = CLASS_INDEX["wall"], CLASS_INDEX["window"]

SPLIT_OFFSETS: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000}


@dataclass(frozen=True)
class Scene:
    """One rendered view: ``rgb`` (H,W,3) uint8, ``label`` (H,W) uint8 in 0..13, ``depth`` (H,W) float32 metres."""

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray


# ----------------------------------------------------------------------------------------
# Colours. Each entry is a list of modes (RGB in [0,1]); a material picks one and jitters it.
# Modes are shared across classes on purpose (wood, white, grey) so colour is ambiguous.
# ----------------------------------------------------------------------------------------
_WOOD = [(0.55, 0.38, 0.22), (0.70, 0.55, 0.36), (0.38, 0.25, 0.15), (0.80, 0.68, 0.50)]
_WHITE = [(0.88, 0.87, 0.84), (0.80, 0.80, 0.78)]
_GREY = [(0.55, 0.55, 0.55), (0.35, 0.35, 0.37), (0.68, 0.67, 0.65)]
_DARK = [(0.12, 0.12, 0.13), (0.20, 0.18, 0.17)]
_FABRIC = [(0.30, 0.36, 0.55), (0.58, 0.20, 0.20), (0.30, 0.48, 0.32), (0.72, 0.64, 0.50),
           (0.60, 0.55, 0.60), (0.75, 0.55, 0.30)]
_PASTEL = [(0.82, 0.74, 0.62), (0.66, 0.73, 0.80), (0.72, 0.78, 0.66), (0.88, 0.82, 0.62)]
_VIVID = [(0.80, 0.15, 0.12), (0.15, 0.30, 0.70), (0.15, 0.55, 0.25), (0.90, 0.75, 0.15),
          (0.90, 0.90, 0.88), (0.10, 0.10, 0.10), (0.55, 0.25, 0.55), (0.85, 0.45, 0.15)]

_PALETTES: dict[str, list[tuple[float, float, float]]] = {
    "wall": _WHITE * 3 + _PASTEL + [_GREY[2]],
    "ceiling": _WHITE * 2 + [(0.85, 0.82, 0.74), _GREY[2]],
    "floor": _WOOD + [_GREY[0], _GREY[2], (0.60, 0.55, 0.45), (0.40, 0.42, 0.50), _WHITE[1]],
    "bed": _WHITE + [(0.65, 0.72, 0.82), (0.75, 0.68, 0.56), _GREY[2], (0.75, 0.45, 0.50)] + _FABRIC[:2],
    "frame": _WOOD + _WHITE[:1] + _DARK[:1],
    "sofa": _FABRIC + [_GREY[0], _GREY[1], (0.40, 0.25, 0.15)],
    "chair": _WOOD[:3] + _DARK + [_GREY[0], _WHITE[1]] + _FABRIC[:2],
    "table": _WOOD * 2 + _WHITE[:1] + _DARK[:1] + [_GREY[2]],
    "furniture": _WOOD * 2 + _WHITE + _GREY[:2] + _DARK[:1],
    "books": _VIVID,
    "objects": _VIVID + _FABRIC + _WOOD[:2] + _GREY,
    "tv": _DARK,
    "screen": [(0.05, 0.05, 0.07), (0.10, 0.11, 0.13)],
    "outside": [(0.78, 0.86, 0.95), (0.92, 0.93, 0.95), (0.60, 0.72, 0.88), (0.18, 0.22, 0.35)],
    "ground": [(0.35, 0.45, 0.28), (0.55, 0.55, 0.55), (0.60, 0.52, 0.42)],
    "curtain": _FABRIC + _WHITE[:1] + [(0.85, 0.80, 0.68)],
    "painting": _VIVID + _PASTEL + _FABRIC,
    "door": _WOOD + _WHITE[:1],
    "clutter": _VIVID + _FABRIC + _GREY + _WOOD[:2],
    "light": [(1.0, 0.98, 0.92), (0.98, 0.95, 0.85)],
}

# Texture kinds (how the second/third colour of a material is mixed in).
TEX_PLAIN, TEX_NOISE, TEX_WOOD, TEX_STRIPES, TEX_HSTRIPES, TEX_TILES, TEX_PLANKS = range(7)
TEX_PAINTING, TEX_OUTSIDE, TEX_SCREEN, TEX_BOOKS = range(7, 11)


# ----------------------------------------------------------------------------------------
# Layout: a list of boxes, decals and materials, sampled from the scene's generator.
# ----------------------------------------------------------------------------------------
@dataclass
class _Layout:
    room: np.ndarray                      # (3,) width (x), height (y), depth (z) in metres
    cam_pos: np.ndarray                   # (3,)
    cam_axes: np.ndarray                  # (3,3) rows: right, up, forward
    tan_half_fov: float
    surface_mat: np.ndarray               # (6,) material of far wall, left, right, back wall, floor, ceiling
    box_lo: list = field(default_factory=list)
    box_hi: list = field(default_factory=list)
    box_label: list = field(default_factory=list)
    box_mat: list = field(default_factory=list)
    decals: list = field(default_factory=list)   # (surface, u0, u1, v0, v1, label, mat)
    mats: list = field(default_factory=list)     # dicts, see _LayoutBuilder.material
    light_pos: np.ndarray | None = None
    light_dir: np.ndarray | None = None
    lighting: tuple = ()                  # ambient, point strength, point radius, directional strength
    field_waves: np.ndarray | None = None       # (k, 5) low-frequency illumination field: dir(3), freq, phase
    holes: list = field(default_factory=list)    # label holes: (cx, cy, rx, ry) in normalized image coords
    camera_fx: tuple = ()                 # exposure, white balance (3,), noise sigma, vignette


# Room surfaces: far wall (z=D), left (x=0), right (x=W), back (z=0, behind the camera), floor, ceiling.
_SURF_FAR, _SURF_LEFT, _SURF_RIGHT, _SURF_BACK, _SURF_FLOOR, _SURF_CEIL = range(6)


class _LayoutBuilder:
    """Samples one room: camera, surfaces, furniture and decals. All randomness comes from ``rng``."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.footprints: list[tuple[float, float, float, float]] = []  # occupied floor rects x0,z0,x1,z1

    # --- materials -------------------------------------------------------------------
    def colour(self, palette: str, spread: float = 0.06) -> np.ndarray:
        """A colour drawn around one of the palette's modes (brightness and per-channel jitter)."""
        modes = _PALETTES[palette]
        r = self.rng.random(5)
        base = np.array(modes[int(r[0] * len(modes))])
        c = base * (0.85 + 0.27 * r[1]) + spread * 1.7 * (2 * r[2:] - 1)  # uniform jitter, std ~ spread
        return np.minimum(np.maximum(c, 0.02), 1.0)

    def material(self, palette: str, tex: int = TEX_PLAIN, amp: float = 0.0, freq: float = 1.0,
                 col2: np.ndarray | None = None, col3: np.ndarray | None = None, emissive: bool = False,
                 origin=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0)) -> int:
        """Register a material (colours, texture, local texture frame); returns its id."""
        base = self.colour(palette)
        if col2 is None:
            col2 = base * (0.55 + 0.3 * self.rng.random())
        self.layout.mats.append(dict(
            base=base, col2=np.asarray(col2, float), col3=base if col3 is None else np.asarray(col3, float),
            tex=tex, amp=amp, freq=freq, phase=2 * np.pi * self.rng.random(), emissive=emissive,
            origin=np.asarray(origin, float), scale=np.asarray(scale, float)))
        return len(self.layout.mats) - 1

    def surface_material(self, palette: str) -> int:
        r = self.rng.random()
        if palette == "floor":
            if r < 0.45:
                return self.material("floor", TEX_PLANKS, amp=0.5, freq=self.rng.uniform(5, 9))
            if r < 0.7:
                return self.material("floor", TEX_TILES, amp=0.6, freq=self.rng.uniform(1.5, 3.5))
            return self.material("floor", TEX_NOISE, amp=0.3, freq=self.rng.uniform(3, 10))
        if palette == "wall" and r < 0.15:
            return self.material("wall", TEX_STRIPES, amp=0.25, freq=self.rng.uniform(10, 25))
        if palette == "ceiling" and r < 0.3:
            return self.material("ceiling", TEX_TILES, amp=0.4, freq=self.rng.uniform(1.5, 2.0))
        return self.material(palette, TEX_NOISE, amp=self.rng.uniform(0.05, 0.2), freq=self.rng.uniform(1, 4))

    def wood_or(self, palette: str) -> int:
        """Furniture surface: wood grain half the time, else plain or mottled."""
        if self.rng.random() < 0.5:
            return self.material(palette, TEX_WOOD, amp=self.rng.uniform(0.2, 0.5), freq=self.rng.uniform(20, 60))
        return self.material(palette, TEX_NOISE, amp=self.rng.uniform(0.0, 0.15), freq=self.rng.uniform(5, 20))

    def fabric(self, palette: str) -> int:
        r = self.rng.random()
        if r < 0.25:
            return self.material(palette, TEX_STRIPES, amp=self.rng.uniform(0.2, 0.5), freq=self.rng.uniform(15, 50))
        return self.material(palette, TEX_NOISE, amp=self.rng.uniform(0.05, 0.25), freq=self.rng.uniform(8, 30))

    # --- geometry helpers ------------------------------------------------------------------
    def add_box(self, lo, hi, label: int, mat: int) -> None:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        self.layout.box_lo.append(np.minimum(lo, hi))
        self.layout.box_hi.append(np.maximum(lo, hi))
        self.layout.box_label.append(label)
        self.layout.box_mat.append(mat)

    def add_local(self, frame, lo, hi, label: int, mat: int) -> None:
        """Add a box given in an object's local frame (x' along its width, z' from its back, y up)."""
        ox, oz, m = frame
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        corners = np.array([[x0, z0], [x1, z1]]) @ m.T + np.array([ox, oz])
        self.add_box((corners[0, 0], y0, corners[0, 1]), (corners[1, 0], y1, corners[1, 1]), label, mat)

    def free(self, rect, margin: float = 0.05) -> bool:
        x0, z0, x1, z1 = rect
        W, _, D = self.layout.room
        if x0 < -1e-6 or z0 < -1e-6 or x1 > W + 1e-6 or z1 > D + 1e-6:
            return False
        cx, cz = self.layout.cam_pos[0], self.layout.cam_pos[2]
        if x0 - 0.5 < cx < x1 + 0.5 and z0 - 0.5 < cz < z1 + 0.5:
            return False
        return all(x1 + margin <= a0 or a1 + margin <= x0 or z1 + margin <= b0 or b1 + margin <= z0
                   for a0, b0, a1, b1 in self.footprints)

    def wall_frame(self, width: float, depth: float, wall: int | None = None, tries: int = 12):
        """Find a free spot against a visible wall for an object of (width, depth).

        Returns (frame, rect) where frame maps local (x', z') to world (x, z), or None.
        """
        W, _, D = self.layout.room
        zmin = self.layout.cam_pos[2] + 0.3
        for _ in range(tries):
            w = self.rng.choice([_SURF_FAR, _SURF_FAR, _SURF_LEFT, _SURF_RIGHT]) if wall is None else wall
            if w == _SURF_FAR:
                if width > W:
                    continue
                a = self.rng.uniform(0, W - width)
                frame = (a, D, np.array([[1.0, 0.0], [0.0, -1.0]]))
                rect = (a, D - depth, a + width, D)
            else:
                if width > D - zmin:
                    continue
                a = self.rng.uniform(zmin, D - width)
                if w == _SURF_LEFT:
                    frame, rect = (0.0, a, np.array([[0.0, 1.0], [1.0, 0.0]])), (0.0, a, depth, a + width)
                else:
                    frame, rect = (W, a, np.array([[0.0, -1.0], [1.0, 0.0]])), (W - depth, a, W, a + width)
            if self.free(rect):
                self.footprints.append(rect)
                return frame, rect
        return None

    def floor_frame(self, width: float, depth: float, tries: int = 12, near=None):
        """A free spot on the open floor (optionally near a point), axis-aligned either way round."""
        W, _, D = self.layout.room
        for _ in range(tries):
            swap = self.rng.random() < 0.5
            w, d = (depth, width) if swap else (width, depth)
            if near is None:
                x0 = self.rng.uniform(0.3, max(0.31, W - w - 0.3))
                z0 = self.rng.uniform(self.layout.cam_pos[2] + 0.6, max(self.layout.cam_pos[2] + 0.61, D - d - 0.3))
            else:
                x0 = near[0] + self.rng.uniform(-0.4, 0.4) - w / 2
                z0 = near[1] + self.rng.uniform(-0.4, 0.4) - d / 2
            rect = (x0, z0, x0 + w, z0 + d)
            if self.free(rect):
                self.footprints.append(rect)
                m = np.array([[0.0, 1.0], [1.0, 0.0]]) if swap else np.eye(2)
                return (x0, z0, m), rect
        return None

    # --- furniture -----------------------------------------------------------------------
    def small_items(self, x0, x1, z0, z1, y, n: int, books_share: float = 0.4) -> None:
        """Scatter small objects / book stacks / clutter on a horizontal surface at height y."""
        for _ in range(n):
            sx, sz = self.rng.uniform(0.08, 0.3), self.rng.uniform(0.08, 0.3)
            if x1 - x0 < sx + 0.02 or z1 - z0 < sz + 0.02:
                continue
            ax = self.rng.uniform(x0, x1 - sx)
            az = self.rng.uniform(z0, z1 - sz)
            r = self.rng.random()
            if r < books_share:
                h = self.rng.uniform(0.03, 0.15)
                self.add_box((ax, y, az), (ax + max(sx, 0.15), y + h, az + max(sz, 0.2)), BOOKS,
                             self.material("books", TEX_HSTRIPES, amp=0.6, freq=self.rng.uniform(60, 120)))
            elif r < 0.85:
                h = self.rng.uniform(0.05, 0.4)
                self.add_box((ax, y, az), (ax + sx, y + h, az + sz), OBJECTS, self.fabric("objects"))
            else:
                h = self.rng.uniform(0.05, 0.3)
                self.add_box((ax, y, az), (ax + sx, y + h, az + sz), BACKGROUND, self.material("clutter"))

    def lamp(self, x, z, y) -> None:
        """A table lamp: base, stem and a bright shade (objects)."""
        self.add_box((x - 0.06, y, z - 0.06), (x + 0.06, y + 0.04, z + 0.06), OBJECTS, self.material("objects"))
        self.add_box((x - 0.015, y, z - 0.015), (x + 0.015, y + 0.3, z + 0.015), OBJECTS, self.material("objects"))
        self.add_box((x - 0.14, y + 0.28, z - 0.14), (x + 0.14, y + 0.5, z + 0.14), OBJECTS,
                     self.material("light", emissive=self.rng.random() < 0.5))

    def bed(self) -> None:
        w, length = self.rng.uniform(1.0, 1.9), self.rng.uniform(1.9, 2.2)
        spot = self.wall_frame(w, length)
        if spot is None:
            return
        f, _ = spot
        h = self.rng.uniform(0.45, 0.65)
        frame_mat = self.wood_or("frame") if self.rng.random() < 0.6 else self.fabric("bed")
        self.add_local(f, (0, 0, 0), (w, h - 0.18, length), BED, frame_mat)
        self.add_local(f, (0.03, h - 0.18, 0.03), (w - 0.03, h, length - 0.02), BED, self.fabric("bed"))
        if self.rng.random() < 0.6:  # a blanket over the foot part
            self.add_local(f, (0.0, h - 0.2, length * 0.45), (w, h + 0.03, length), BED, self.fabric("bed"))
        self.add_local(f, (0, 0, 0), (w, h + self.rng.uniform(0.3, 0.7), 0.07), BED, frame_mat)
        for k in range(int(self.rng.integers(1, 3)) if w > 1.3 else 1):  # pillows are objects in NYU
            n = 2 if w > 1.3 else 1
            self.add_local(f, (0.08 + k * w / n, h, 0.1), ((k + 1) * w / n - 0.08, h + 0.15, 0.45),
                           OBJECTS, self.fabric("bed"))
        for side in (-1, 1):  # nightstands beside the bed
            if self.rng.random() < 0.6:
                x = -0.5 if side < 0 else w + 0.05
                x0, x1 = x, x + 0.45
                c = np.array([[x0, 0.0], [x1, 0.45]]) @ f[2].T + np.array([f[0], f[1]])
                rect = (c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max())
                if self.free(rect, margin=0.0):
                    self.footprints.append(rect)
                    hn = self.rng.uniform(0.45, 0.65)
                    self.add_local(f, (x0, 0, 0), (x1, hn, 0.45), FURNITURE, self.wood_or("furniture"))
                    top = np.array([[x0 + 0.22, 0.22]]) @ f[2].T + np.array([f[0], f[1]])
                    if self.rng.random() < 0.7:
                        self.lamp(top[0, 0], top[0, 1], hn)
                    else:
                        self.small_items(rect[0], rect[2], rect[1], rect[3], hn, 2)

    def sofa(self) -> None:
        w, d = self.rng.uniform(1.5, 2.6), self.rng.uniform(0.8, 1.0)
        spot = self.wall_frame(w, d)
        if spot is None:
            return
        f, rect = spot
        mat = self.fabric("sofa")
        seat, back = self.rng.uniform(0.38, 0.48), self.rng.uniform(0.75, 0.95)
        arm = self.rng.uniform(0.12, 0.25)
        self.add_local(f, (0, 0, 0), (w, seat, d), SOFA, mat)
        self.add_local(f, (0, 0, 0), (w, back, 0.22), SOFA, mat)
        self.add_local(f, (0, 0, 0), (arm, seat + 0.2, d), SOFA, mat)
        self.add_local(f, (w - arm, 0, 0), (w, seat + 0.2, d), SOFA, mat)
        for k in range(int(self.rng.integers(0, 3))):  # cushions
            x = arm + 0.05 + k * 0.5
            if x + 0.4 < w - arm:
                self.add_local(f, (x, seat, 0.22), (x + 0.4, seat + 0.35, 0.35), OBJECTS, self.fabric("objects"))
        self.rug_and_table(rect, f)

    def rug_and_table(self, rect, f) -> None:
        """A coffee table (and often a rug) in front of a sofa."""
        cx, cz = (rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2
        # direction from the wall into the room is the local +z' axis
        dz = f[2] @ np.array([0.0, 1.0])
        near = (cx + dz[0] * 1.1, cz + dz[1] * 1.1)
        if self.rng.random() < 0.5:
            rw, rd = self.rng.uniform(1.2, 2.2), self.rng.uniform(0.9, 1.6)
            self.layout.decals.append((_SURF_FLOOR, near[0] - rw / 2, near[0] + rw / 2, near[1] - rd / 2,
                                       near[1] + rd / 2, FLOOR, self.fabric("floor")))
        if self.rng.random() < 0.8:
            self.table(near=near, low=True)

    def table(self, near=None, low: bool = False, against_wall: bool = False, chairs: int = 0) -> None:
        w, d = self.rng.uniform(0.8, 1.8), self.rng.uniform(0.6, 1.0)
        if low:
            w, d = self.rng.uniform(0.6, 1.2), self.rng.uniform(0.4, 0.7)
        spot = self.wall_frame(w, d) if against_wall else self.floor_frame(w, d, near=near)
        if spot is None:
            return
        f, rect = spot
        h = self.rng.uniform(0.38, 0.5) if low else self.rng.uniform(0.70, 0.78)
        mat = self.wood_or("table")
        self.add_local(f, (0, h - 0.04, 0), (w, h, d), TABLE, mat)
        leg = self.rng.uniform(0.04, 0.07)
        for lx in (0.02, w - 0.02 - leg):
            for lz in (0.02, d - 0.02 - leg):
                self.add_local(f, (lx, 0, lz), (lx + leg, h - 0.04, lz + leg), TABLE, mat)
        self.small_items(rect[0] + 0.05, rect[2] - 0.05, rect[1] + 0.05, rect[3] - 0.05, h,
                         int(self.rng.integers(0, 4)))
        if against_wall and self.rng.random() < 0.5:
            self.monitor_or_lamp(f, w, h)
        # chairs around the table: in front of its long sides (world-space, axis-aligned)
        for k in range(chairs):
            self.chair_at(rect, k, facing_wall=against_wall)

    def monitor_or_lamp(self, f, w, h) -> None:
        if self.rng.random() < 0.5:  # desk monitors are labelled tv-like in our set
            mw = self.rng.uniform(0.45, 0.65)
            x = self.rng.uniform(0.05, max(0.06, w - mw - 0.05))
            self.add_local(f, (x + mw / 2 - 0.04, h, 0.1), (x + mw / 2 + 0.04, h + 0.12, 0.16), TV, self.material("tv"))
            self.add_local(f, (x, h + 0.1, 0.12), (x + mw, h + 0.1 + mw * 0.6, 0.16), TV, self.material("tv"))
            self.add_local(f, (x + 0.02, h + 0.12, 0.16), (x + mw - 0.02, h + 0.08 + mw * 0.6, 0.165), TV,
                           self.material("screen", TEX_SCREEN, amp=1.0, col3=self.colour("painting"),
                                         emissive=self.rng.random() < 0.5))
        else:
            c = np.array([[w * 0.8, 0.2]]) @ f[2].T + np.array([f[0], f[1]])
            self.lamp(c[0, 0], c[0, 1], h)

    def chair_at(self, rect, k: int, facing_wall: bool) -> None:
        x0, z0, x1, z1 = rect
        s = self.rng.uniform(0.42, 0.5)
        long_x = (x1 - x0) >= (z1 - z0)
        if facing_wall:  # desk chair on the room side of the desk
            W, _, D = self.layout.room
            if z1 >= D - 1e-6:
                sides = [("z-", (x0 + x1) / 2)]
            elif x0 <= 1e-6:
                sides = [("x+", (z0 + z1) / 2)]
            else:
                sides = [("x-", (z0 + z1) / 2)]
        else:
            lo, hi, a, b = (x0, x1, "z-", "z+") if long_x else (z0, z1, "x-", "x+")
            sides = [(sd, lo + (hi - lo) * q) for sd in (a, b) for q in (0.3, 0.7)]
        side, c = sides[k % len(sides)]
        c += self.rng.uniform(-0.1, 0.1)
        gap = self.rng.uniform(-0.15, 0.1)  # chairs tuck partly under the table
        if side == "z-":
            cr = (c - s / 2, z0 - s - gap, c + s / 2, z0 - gap)
        elif side == "z+":
            cr = (c - s / 2, z1 + gap, c + s / 2, z1 + s + gap)
        elif side == "x-":
            cr = (x0 - s - gap, c - s / 2, x0 - gap, c + s / 2)
        else:
            cr = (x1 + gap, c - s / 2, x1 + s + gap, c + s / 2)
        self.chair(cr, side)

    def chair(self, cr, side: str) -> None:
        """A chair in floor rect cr whose back is away from the table (side says where the table is)."""
        W, _, D = self.layout.room
        x0, z0, x1, z1 = cr
        if x0 < 0 or z0 < 0 or x1 > W or z1 > D:
            return
        cx, cz = self.layout.cam_pos[0], self.layout.cam_pos[2]
        if x0 - 0.4 < cx < x1 + 0.4 and z0 - 0.4 < cz < z1 + 0.4:
            return
        mat = self.wood_or("chair") if self.rng.random() < 0.5 else self.fabric("chair")
        seat = self.rng.uniform(0.42, 0.48)
        leg = 0.04
        self.add_box((x0, seat - 0.05, z0), (x1, seat, z1), CHAIR, mat)
        for lx in (x0, x1 - leg):
            for lz in (z0, z1 - leg):
                self.add_box((lx, 0, lz), (lx + leg, seat - 0.05, lz + leg), CHAIR, mat)
        top = seat + self.rng.uniform(0.35, 0.5)
        t = 0.05
        if side == "z-":      # table at +z of the chair: back at low z
            self.add_box((x0, seat, z0), (x1, top, z0 + t), CHAIR, mat)
        elif side == "z+":
            self.add_box((x0, seat, z1 - t), (x1, top, z1), CHAIR, mat)
        elif side == "x-":
            self.add_box((x0, seat, z0), (x0 + t, top, z1), CHAIR, mat)
        else:
            self.add_box((x1 - t, seat, z0), (x1, top, z1), CHAIR, mat)

    def tv_unit(self) -> None:
        w, d = self.rng.uniform(1.0, 2.0), self.rng.uniform(0.35, 0.5)
        spot = self.wall_frame(w, d)
        if spot is None:
            return
        f, rect = spot
        h = self.rng.uniform(0.4, 0.6)
        self.add_local(f, (0, 0, 0), (w, h, d), FURNITURE,
                       self.material("furniture", TEX_STRIPES, amp=0.3, freq=self.rng.uniform(2, 5)))
        tw = min(self.rng.uniform(0.8, 1.4), w - 0.1)
        th = tw * 0.58
        x = (w - tw) / 2
        self.add_local(f, (w / 2 - 0.15, h, 0.1), (w / 2 + 0.15, h + 0.06, 0.3), TV, self.material("tv"))
        self.add_local(f, (x, h + 0.05, 0.12), (x + tw, h + 0.05 + th, 0.18), TV, self.material("tv"))
        self.add_local(f, (x + 0.03, h + 0.08, 0.18), (x + tw - 0.03, h + 0.02 + th, 0.185), TV,
                       self.material("screen", TEX_SCREEN, amp=1.0, col3=self.colour("painting"),
                                     emissive=self.rng.random() < 0.4))
        for side in (0.05, w - 0.35):
            if self.rng.random() < 0.5:
                c = np.array([[side, 0.05], [side + 0.3, d - 0.05]]) @ f[2].T + np.array([f[0], f[1]])
                self.small_items(c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max(), h, 1, books_share=0.5)

    def bookcase(self) -> None:
        w, d = self.rng.uniform(0.6, 1.6), self.rng.uniform(0.28, 0.4)
        spot = self.wall_frame(w, d)
        if spot is None:
            return
        f, _ = spot
        h = self.rng.uniform(1.0, 2.1)
        mat = self.wood_or("furniture")
        t = 0.025
        self.add_local(f, (0, 0, 0), (t, h, d), FURNITURE, mat)
        self.add_local(f, (w - t, 0, 0), (w, h, d), FURNITURE, mat)
        self.add_local(f, (0, 0, 0), (w, h, 0.015), FURNITURE, mat)
        self.add_local(f, (0, h - t, 0), (w, h, d), FURNITURE, mat)
        gap = self.rng.uniform(0.28, 0.4)
        n_shelves = max(1, int((h - t) // gap))
        gap = (h - t) / n_shelves
        fill = self.rng.uniform(0.4, 1.0)
        for s in range(n_shelves):
            y = s * gap
            self.add_local(f, (0, y, 0), (w, y + t, d), FURNITURE, mat)
            x = t
            while x < w - t - 0.1:  # runs of books (one box per run, spines drawn by the texture)
                run = self.rng.uniform(0.1, 0.5) * fill
                run = min(run, w - t - x)
                if self.rng.random() < fill:
                    bh = min(self.rng.uniform(0.15, 0.3), gap - t - 0.02)
                    bd = self.rng.uniform(0.6, 0.95) * d
                    self.add_local(f, (x, y + t, 0.015), (x + run, y + t + bh, bd), BOOKS,
                                   self.material("books", TEX_BOOKS, amp=1.0, freq=self.rng.uniform(18, 40),
                                                 col2=self.colour("books"), col3=self.colour("books")))
                elif self.rng.random() < 0.4:
                    oh = min(self.rng.uniform(0.08, 0.25), gap - t - 0.02)
                    self.add_local(f, (x, y + t, 0.05), (x + min(run, 0.2), y + t + oh, d * 0.8), OBJECTS,
                                   self.material("objects"))
                x += run + self.rng.uniform(0.0, 0.15)

    def cabinet(self, tall: bool | None = None) -> None:
        """Wardrobes, dressers, counters: boxes with door/drawer lines (furniture)."""
        tall = self.rng.random() < 0.4 if tall is None else tall
        if tall:
            w, d, h = self.rng.uniform(0.8, 2.0), self.rng.uniform(0.5, 0.62), self.rng.uniform(1.7, 2.2)
        else:
            w, d, h = self.rng.uniform(0.8, 2.2), self.rng.uniform(0.4, 0.6), self.rng.uniform(0.75, 1.0)
        spot = self.wall_frame(w, d)
        if spot is None:
            return
        f, rect = spot
        tex = TEX_STRIPES if tall else TEX_HSTRIPES
        mat = self.material("furniture", tex, amp=self.rng.uniform(0.2, 0.5), freq=self.rng.uniform(2, 6))
        self.add_local(f, (0, 0, 0), (w, h, d), FURNITURE, mat)
        if not tall:
            if self.rng.random() < 0.25 and w > 1.0:  # a TV on the dresser
                tw = self.rng.uniform(0.6, min(1.0, w - 0.2))
                x = (w - tw) / 2
                self.add_local(f, (x, h, 0.1), (x + tw, h + tw * 0.58, 0.16), TV, self.material("tv"))
                self.add_local(f, (x + 0.03, h + 0.03, 0.16), (x + tw - 0.03, h + tw * 0.58 - 0.03, 0.165), TV,
                               self.material("screen", TEX_SCREEN, amp=1.0, col3=self.colour("painting"),
                                             emissive=self.rng.random() < 0.4))
            else:
                self.small_items(rect[0] + 0.05, rect[2] - 0.05, rect[1] + 0.05, rect[3] - 0.05, h,
                                 int(self.rng.integers(0, 4)), books_share=0.35)

    def floor_clutter(self, n: int) -> None:
        """Boxes, bags, bins on the floor: objects, or unlabeled (background) clutter."""
        for _ in range(n):
            sx, sz, h = self.rng.uniform(0.15, 0.6), self.rng.uniform(0.15, 0.6), self.rng.uniform(0.1, 0.8)
            spot = self.floor_frame(sx, sz, tries=4) if self.rng.random() < 0.5 else self.wall_frame(sx, sz, tries=4)
            if spot is None:
                continue
            _, rect = spot
            label = OBJECTS if self.rng.random() < 0.5 else BACKGROUND
            pal = "objects" if label == OBJECTS else "clutter"
            self.add_box((rect[0], 0, rect[1]), (rect[2], h, rect[3]), label, self.fabric(pal))

    def floor_lamp(self) -> None:
        spot = self.wall_frame(0.35, 0.35, tries=4)
        if spot is None:
            return
        _, (x0, z0, x1, z1) = spot
        cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
        h = self.rng.uniform(1.3, 1.8)
        mat = self.material("objects")
        self.add_box((cx - 0.15, 0, cz - 0.15), (cx + 0.15, 0.03, cz + 0.15), OBJECTS, mat)
        self.add_box((cx - 0.015, 0, cz - 0.015), (cx + 0.015, h, cz + 0.015), OBJECTS, mat)
        self.add_box((cx - 0.17, h - 0.05, cz - 0.17), (cx + 0.17, h + 0.25, cz + 0.17), OBJECTS,
                     self.material("light", emissive=self.rng.random() < 0.5))

    # --- decals on the room planes -----------------------------------------------------
    def wall_rect(self, width: float, height: float, bottom: tuple[float, float], walls=None, tries: int = 8):
        """A free rectangle (surface, u0, u1, v0, v1) on a visible wall, or None."""
        W, Hc, D = self.layout.room
        walls = [_SURF_FAR, _SURF_FAR, _SURF_LEFT, _SURF_RIGHT] if walls is None else walls
        for _ in range(tries):
            s = walls[self.rng.integers(len(walls))]
            length = W if s == _SURF_FAR else D
            lo_u = 0.1 if s == _SURF_FAR else self.layout.cam_pos[2]
            if width > length - lo_u - 0.1:
                continue
            u0 = self.rng.uniform(lo_u, length - width - 0.1)
            v0 = self.rng.uniform(*bottom)
            if v0 + height > Hc - 0.05:
                continue
            r = (s, u0, u0 + width, v0, v0 + height)
            if all(q[0] != s or r[2] + 0.1 <= q[1] or q[2] + 0.1 <= r[1] or r[4] <= q[3] or q[4] <= r[3]
                   for q in self.wall_rects):
                self.wall_rects.append(r)
                return r
        return None

    def window(self) -> None:
        width, height = self.rng.uniform(0.7, 2.0), self.rng.uniform(0.9, 1.6)
        r = self.wall_rect(width, height, (0.7, 1.1))
        if r is None:
            return
        s, u0, u1, v0, v1 = r
        fr = self.rng.uniform(0.04, 0.09)
        frame = self.material("frame")
        self.layout.decals.append((s, u0 - fr, u1 + fr, v0 - fr, v1 + fr, WINDOW, frame))
        panes = int(self.rng.integers(1, 4))
        origin = [u0, v0, u0]  # walls map (x or z) -> u and y -> v, so one origin serves every wall
        outside = self.material("outside", TEX_OUTSIDE, amp=1.0, freq=panes, col2=self.layout.mats[frame]["base"],
                                col3=self.colour("ground"), emissive=True, origin=origin,
                                scale=(1 / (u1 - u0), 1 / (v1 - v0), 1 / (u1 - u0)))
        self.layout.decals.append((s, u0, u1, v0, v1, WINDOW, outside))
        if self.rng.random() < 0.3:  # blinds cover part of the glass
            cover = self.rng.uniform(0.2, 1.0) * (v1 - v0)
            self.layout.decals.append((s, u0, u1, v1 - cover, v1, WINDOW,
                                       self.material("curtain", TEX_HSTRIPES, amp=0.4, freq=self.rng.uniform(20, 40))))
        if self.rng.random() < 0.5:  # curtains either side (NYU labels curtains as window)
            cw = self.rng.uniform(0.25, 0.6)
            top = min(self.layout.room[1] - 0.05, v1 + 0.3)
            bot = self.rng.uniform(0.0, v0)
            mat = self.material("curtain", TEX_STRIPES, amp=0.35, freq=self.rng.uniform(8, 20))
            for a, b in ((u0 - cw, u0 + 0.1), (u1 - 0.1, u1 + cw)):
                self.layout.decals.append((s, a, b, bot, top, WINDOW, mat))

    def painting(self) -> None:
        width, height = self.rng.uniform(0.3, 1.3), self.rng.uniform(0.3, 0.9)
        r = self.wall_rect(width, height, (1.1, 1.7))
        if r is None:
            return
        s, u0, u1, v0, v1 = r
        fr = self.rng.uniform(0.0, 0.06)
        if fr > 0.01:
            self.layout.decals.append((s, u0 - fr, u1 + fr, v0 - fr, v1 + fr, PAINTING, self.material("frame")))
        self.layout.decals.append((s, u0, u1, v0, v1, PAINTING,
                                   self.material("painting", TEX_PAINTING, amp=1.0, freq=self.rng.uniform(2, 12),
                                                 col2=self.colour("painting"), col3=self.colour("painting"))))

    def door(self) -> None:
        r = self.wall_rect(self.rng.uniform(0.8, 0.95), self.rng.uniform(2.0, 2.1), (0.0, 0.001))
        if r is None:
            return
        s, u0, u1, v0, v1 = r
        frame = self.material("door")
        self.layout.decals.append((s, u0 - 0.06, u1 + 0.06, v0, v1 + 0.06, WALL, frame))   # doors count as wall
        self.layout.decals.append((s, u0, u1, v0, v1, WALL, self.wood_or("door")))

    def wall_object(self) -> None:
        """Whiteboards, mirrors, posters (objects) and unlabeled wall stuff (background)."""
        width, height = self.rng.uniform(0.3, 1.6), self.rng.uniform(0.3, 1.0)
        r = self.wall_rect(width, height, (0.9, 1.5))
        if r is None:
            return
        label = OBJECTS if self.rng.random() < 0.6 else BACKGROUND
        pal = "objects" if label == OBJECTS else "clutter"
        self.layout.decals.append(r + (label, self.material(pal, TEX_NOISE, amp=0.2, freq=5.0)))

    def ceiling_lights(self) -> None:
        W, _, D = self.layout.room
        for _ in range(int(self.rng.integers(0, 3))):
            w, d = self.rng.uniform(0.3, 1.2), self.rng.uniform(0.3, 0.6)
            x, z = self.rng.uniform(0.3, W - w - 0.3), self.rng.uniform(0.3, max(0.31, D - d - 0.3))
            self.layout.decals.append((_SURF_CEIL, x, x + w, z, z + d, OBJECTS,
                                       self.material("light", emissive=True)))

    # --- the whole room ------------------------------------------------------------------
    def build(self) -> _Layout:
        rng = self.rng
        W, Hc, D = rng.uniform(3.0, 6.0), rng.uniform(2.4, 3.1), rng.uniform(3.2, 7.0)
        cam = np.array([rng.uniform(0.3, 0.7) * W, rng.uniform(0.9, 1.7), rng.uniform(0.12, 0.35) * D])
        yaw, pitch = np.radians(rng.uniform(-40, 40)), np.radians(rng.uniform(-38, 8))
        roll = np.radians(rng.normal(0, 2))
        fov = np.radians(rng.uniform(48, 68))
        fwd = np.array([np.cos(pitch) * np.sin(yaw), np.sin(pitch), np.cos(pitch) * np.cos(yaw)])
        right = np.array([np.cos(yaw), 0.0, -np.sin(yaw)])
        up = np.cross(fwd, right)
        right, up = np.cos(roll) * right + np.sin(roll) * up, -np.sin(roll) * right + np.cos(roll) * up
        self.layout = _Layout(room=np.array([W, Hc, D]), cam_pos=cam, cam_axes=np.stack([right, up, fwd]),
                              tan_half_fov=float(np.tan(fov / 2)), surface_mat=np.zeros(6, int))
        self.wall_rects: list = []
        wall = self.surface_material("wall")
        accent = self.surface_material("wall") if rng.random() < 0.2 else wall
        self.layout.surface_mat[:] = [accent, wall, wall, wall, self.surface_material("floor"),
                                      self.surface_material("ceiling")]

        kind = rng.choice(["bedroom", "living", "office", "dining", "study"], p=[0.25, 0.25, 0.2, 0.15, 0.15])
        if kind == "bedroom":
            self.bed()
            if rng.random() < 0.6:
                self.cabinet()
            if rng.random() < 0.3:
                self.bookcase()
            if rng.random() < 0.3:
                self.table(against_wall=True, chairs=1)
        elif kind == "living":
            self.sofa()
            if rng.random() < 0.7:
                self.tv_unit()
            if rng.random() < 0.5:
                self.bookcase()
            if rng.random() < 0.4:
                self.floor_lamp()
            if rng.random() < 0.4:  # an armchair
                spot = self.floor_frame(0.8, 0.8, tries=4)
                if spot is not None:
                    x0, z0, x1, z1 = spot[1]
                    self.chair((x0 + 0.15, z0 + 0.15, x1 - 0.15, z1 - 0.15), rng.choice(["z-", "z+", "x-", "x+"]))
            if rng.random() < 0.3:
                self.cabinet(tall=False)
        elif kind == "office":
            for _ in range(int(rng.integers(1, 3))):
                self.table(against_wall=True, chairs=1)
            for _ in range(int(rng.integers(0, 3))):
                self.bookcase() if rng.random() < 0.6 else self.cabinet()
            if rng.random() < 0.5:
                self.table(chairs=int(rng.integers(2, 5)))
        elif kind == "dining":
            self.table(chairs=int(rng.integers(2, 5)))
            if rng.random() < 0.5:
                self.table(chairs=int(rng.integers(1, 4)))
            for _ in range(int(rng.integers(1, 3))):
                self.cabinet(tall=rng.random() < 0.3)
            if rng.random() < 0.3:
                self.tv_unit()
        else:  # study / library
            for _ in range(int(rng.integers(1, 4))):
                self.bookcase()
            self.table(against_wall=rng.random() < 0.5, chairs=int(rng.integers(1, 3)))
            if rng.random() < 0.3:
                self.sofa()
        self.floor_clutter(int(rng.integers(0, 6)))

        for _ in range(int(rng.integers(0, 3))):
            self.window()
        for _ in range(int(rng.integers(0, 4))):
            self.painting()
        if rng.random() < 0.5:
            self.door()
        for _ in range(int(rng.integers(0, 3))):
            self.wall_object()
        self.ceiling_lights()

        L = self.layout
        L.light_pos = np.array([rng.uniform(0.2, 0.8) * W, Hc - 0.2, rng.uniform(0.3, 0.8) * D])
        ld = rng.normal(size=3)
        ld[1] = abs(ld[1]) + 0.5
        L.light_dir = ld / np.linalg.norm(ld)
        L.lighting = (rng.uniform(0.35, 0.55), rng.uniform(0.5, 0.9), rng.uniform(2.0, 4.0), rng.uniform(0.1, 0.3))
        k = 3
        dirs = rng.normal(size=(k, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        L.field_waves = np.concatenate([dirs, rng.uniform(0.3, 1.2, (k, 1)), rng.uniform(0, 2 * np.pi, (k, 1))], 1)
        L.holes = [(rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0.02, 0.08), rng.uniform(0.02, 0.08))
                   for _ in range(int(rng.poisson(1.2)))]
        wb = np.clip(1.0 + rng.normal(0, 0.05, 3), 0.85, 1.15)
        L.camera_fx = (rng.uniform(0.8, 1.2), wb, rng.uniform(0.006, 0.025), rng.uniform(0.0, 0.35))
        return L


def sample_layout(seed: int, index: int) -> _Layout:
    """The scene description for (seed, index), independent of the rendering size."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0]))
    return _LayoutBuilder(rng).build()


# ----------------------------------------------------------------------------------------
# Rendering: ray casting, texturing, lighting.
# ----------------------------------------------------------------------------------------
def _rays(L: _Layout, size: int):
    """Per-pixel ray directions (3 arrays (S,S)) scaled so the forward component is 1 (t = z-depth)."""
    c = ((np.arange(size, dtype=np.float32) + 0.5) / size * 2 - 1) * L.tan_half_fov
    right, up, fwd = L.cam_axes.astype(np.float32)
    un, vn = c[None, :], -c[:, None]
    return [fwd[a] + un * right[a] + vn * up[a] for a in range(3)]


def _project_bboxes(L: _Layout, lo: np.ndarray, hi: np.ndarray, size: int) -> np.ndarray:
    """Pixel bounding rectangles (r0, r1, c0, c1) of boxes; the whole image when a corner is behind the camera."""
    n = len(lo)
    sel = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=bool)  # (8,3)
    corners = np.where(sel[None], hi[:, None, :], lo[:, None, :]) - L.cam_pos  # (n,8,3)
    cam = corners @ L.cam_axes.T  # (n,8,3): x right, y up, z forward
    z = cam[..., 2]
    behind = (z < 0.05).any(axis=1)
    zs = np.maximum(z, 0.05)
    col = (cam[..., 0] / (zs * L.tan_half_fov) + 1) / 2 * size - 0.5
    row = (1 - cam[..., 1] / (zs * L.tan_half_fov)) / 2 * size - 0.5
    out = np.empty((n, 4), dtype=np.int64)
    out[:, 0] = np.floor(row.min(1)) - 1
    out[:, 1] = np.ceil(row.max(1)) + 2
    out[:, 2] = np.floor(col.min(1)) - 1
    out[:, 3] = np.ceil(col.max(1)) + 2
    out[behind] = (0, size, 0, size)
    return np.clip(out, 0, size)


def _noise2(u, v, freq, phase):
    """Smooth pseudo-noise in [0,1] from three rotated sinusoids (cheap, scale-consistent)."""
    f = freq
    n = (np.sin(f * (0.8 * u + 0.6 * v) + phase) + np.sin(1.7 * f * (-0.5 * u + 0.87 * v) + 2 * phase)
         + np.sin(2.9 * f * (0.3 * u - 0.95 * v) + 3 * phase)) / 3
    return 0.5 + 0.5 * n


def _hash(k):
    """Deterministic per-integer pseudo-random values in [0,1)."""
    return np.modf(np.abs(np.sin(k * 12.9898 + 78.233) * 43758.5453))[0]


def _texture(tex: int, m: dict, u, v):
    """Colour (n,3) of material m at local in-plane coords (u,v); v points up on walls."""
    base, c2, c3 = m["base"], m["col2"], m["col3"]
    f, ph, amp = m["freq"], m["phase"], m["amp"]
    if tex == TEX_PLAIN:
        return np.broadcast_to(base, u.shape + (3,))
    if tex == TEX_NOISE:
        p = amp * _noise2(u, v, f, ph)
    elif tex == TEX_WOOD:
        p = amp * (0.5 + 0.5 * np.sin(f * (v + 0.05 * np.sin(3.1 * u + ph) + 0.02 * np.sin(13 * u))))
    elif tex == TEX_STRIPES:
        p = amp * (np.sin(f * u + ph) > 0)
    elif tex == TEX_HSTRIPES:
        p = amp * (np.sin(f * v + ph) > 0)
    elif tex == TEX_TILES:
        p = amp * ((np.modf(np.abs(u * f))[0] < 0.05) | (np.modf(np.abs(v * f))[0] < 0.05))
    elif tex == TEX_PLANKS:
        k = np.floor(v * f)
        grain = 0.5 + 0.5 * np.sin(60 * (v + 0.03 * np.sin(4 * u + k)))
        p = amp * (0.6 * _hash(k + ph) + 0.4 * grain)
    elif tex == TEX_PAINTING:
        a = _noise2(u, v, f, ph)[..., None]
        b = _noise2(v + 3.1, u, 0.7 * f, 2 * ph)[..., None]
        return base * (1 - a) * (1 - b) + c2 * a + c3 * (1 - a) * b
    elif tex == TEX_OUTSIDE:  # u,v in [0,1] over the glass: sky above a horizon, frame bars between panes
        horizon = 0.25 + 0.25 * (np.sin(ph) + 1) / 2
        t = np.clip((v - horizon) / (1 - horizon), 0, 1)[..., None]
        col = np.where((v < horizon)[..., None], c3 * (0.8 + 0.2 * _noise2(u, v, 20, ph))[..., None],
                       base * (0.85 + 0.15 * t))
        bars = (np.abs(np.modf(u * f)[0]) < 0.03) | (np.abs(np.modf(u * f)[0]) > 0.97) | (np.abs(v - 0.5) < 0.02)
        return np.where(bars[..., None], c2, col)
    elif tex == TEX_SCREEN:  # dark glass with a reflection streak, or content when emissive (col3)
        if m["emissive"]:
            a = _noise2(u, v, 6, ph)[..., None]
            return c3 * (0.5 + a) * 0.8 + 0.1
        s = 0.5 + 0.5 * np.sin(2.0 * (u + v) + ph)
        return base[None] + (0.12 * s)[..., None]
    elif tex == TEX_BOOKS:  # spines along u with irregular widths, 3 colours, dark gaps
        x = u * f + 0.4 * np.sin(u * f * 0.7 + ph)
        k = np.floor(x)
        h = _hash(k + ph)
        col = np.where((h < 0.33)[..., None], base, np.where((h < 0.66)[..., None], c2, c3))
        col = col * (0.75 + 0.35 * _hash(k * 1.7 + 3.0))[..., None]
        gap = np.modf(x)[0] < 0.08
        return np.where(gap[..., None], col * 0.35, col)
    else:
        raise ValueError(f"unknown texture id {tex}")
    return base * (1 - p[..., None]) + c2 * p[..., None]


def render_layout(L: _Layout, size: int, noise_rng: np.random.Generator) -> Scene:
    """Rasterize a layout at size x size pixels."""
    S = int(size)
    d = _rays(L, S)
    o = L.cam_pos.astype(np.float32)
    # Sign-preserving guard against axis-parallel rays (1/0); the sign decides which plane is ahead.
    inv = [(1.0 / np.where(np.abs(x) < 1e-9, np.copysign(np.float32(1e-9), x), x)).astype(np.float32) for x in d]
    room = L.room.astype(np.float32)

    # Room: exit distance through the box [0,W]x[0,H]x[0,D], i.e. the nearest plane ahead on each axis.
    t_ax = [np.where(inv[a] > 0, room[a] - o[a], -o[a]) * inv[a] for a in range(3)]
    t = np.minimum(np.minimum(t_ax[0], t_ax[1]), t_ax[2])
    axis = np.where(t == t_ax[0], 0, np.where(t == t_ax[1], 1, 2)).astype(np.int8)
    surf = np.select([axis == 0, axis == 1], [np.where(inv[0] < 0, _SURF_LEFT, _SURF_RIGHT),
                                              np.where(inv[1] < 0, _SURF_FLOOR, _SURF_CEIL)],
                     np.where(inv[2] > 0, _SURF_FAR, _SURF_BACK)).astype(np.int8)
    surf_label = np.array([WALL, WALL, WALL, WALL, FLOOR, CEILING], dtype=np.uint8)
    label = surf_label[surf]
    mat = L.surface_mat[surf].astype(np.int32)

    # Decals on the room planes: in-plane coords (u along the wall / x on floors, v up / z on floors).
    px, py, pz = (o[a] + t * d[a] for a in range(3))
    wu = np.where((surf == _SURF_LEFT) | (surf == _SURF_RIGHT), pz, px)
    wv = np.where((surf == _SURF_FLOOR) | (surf == _SURF_CEIL), pz, py)
    for s, u0, u1, v0, v1, lab, m in L.decals:
        inside = (surf == s) & (wu >= u0) & (wu < u1) & (wv >= v0) & (wv < v1)
        label[inside] = lab
        mat[inside] = m

    # Boxes: slab test inside each box's projected bounding rectangle, z-buffered against t.
    if L.box_lo:
        lo, hi = np.array(L.box_lo, np.float32), np.array(L.box_hi, np.float32)
        rects = _project_bboxes(L, lo.astype(np.float64), hi.astype(np.float64), S)
        for b in range(len(lo)):
            r0, r1, c0, c1 = rects[b]
            if r1 <= r0 or c1 <= c0:
                continue
            win = (slice(r0, r1), slice(c0, c1))
            tmin = []
            tnear = tfar = None
            for a in range(3):
                ia = inv[a][win]
                t1, t2 = (lo[b, a] - o[a]) * ia, (hi[b, a] - o[a]) * ia
                mn, mx = np.minimum(t1, t2), np.maximum(t1, t2)
                tmin.append(mn)
                tnear = mn if tnear is None else np.maximum(tnear, mn)
                tfar = mx if tfar is None else np.minimum(tfar, mx)
            hit = (tnear <= tfar) & (tnear > 1e-3) & (tnear < t[win])
            if not hit.any():
                continue
            t[win][hit] = tnear[hit]
            axis[win][hit] = np.where(tnear == tmin[0], 0, np.where(tnear == tmin[1], 1, 2))[hit]
            label[win][hit] = L.box_label[b]
            mat[win][hit] = L.box_mat[b]

    # Shading inputs: hit points, face normals (facing the camera), per-material texture coords.
    p = np.stack([o[a] + t * d[a] for a in range(3)], -1)  # (S,S,3)
    dsel = np.choose(axis, d)
    nsign = np.where(dsel > 0, -1.0, 1.0).astype(np.float32)
    rgb = np.empty((S, S, 3), dtype=np.float32)
    emissive = np.zeros((S, S), dtype=bool)
    # in-plane axes per normal axis: x-normal -> (z, y), y-normal -> (x, z), z-normal -> (x, y)
    u_axis = np.array([2, 0, 0])[axis]
    v_axis = np.array([1, 2, 1])[axis]
    for m_id in np.unique(mat):
        sel = mat == m_id
        m = L.mats[m_id]
        q = (p[sel] - m["origin"]) * m["scale"]
        idx = np.arange(len(q))
        u, v = q[idx, u_axis[sel]], q[idx, v_axis[sel]]
        rgb[sel] = _texture(m["tex"], m, u, v)
        if m["emissive"]:
            emissive[sel] = True

    amb, k_point, r_point, k_dir = L.lighting
    lv = L.light_pos.astype(np.float32) - p
    dist2 = (lv ** 2).sum(-1)
    lsel = np.take_along_axis(lv, axis[..., None].astype(np.int64), -1)[..., 0]
    lambert = np.clip(nsign * lsel / np.sqrt(dist2 + 1e-6), 0, 1)
    dsel_light = L.light_dir.astype(np.float32)[axis]
    directional = np.clip(nsign * dsel_light, 0, 1)
    shade = amb + k_point * lambert / (1 + dist2 / r_point ** 2) + k_dir * directional
    wave = np.zeros((S, S), np.float32)
    for dx, dy, dz, fr, ph in L.field_waves:
        wave += np.sin(fr * (dx * p[..., 0] + dy * p[..., 1] + dz * p[..., 2]) + ph)
    shade = shade * (1 + 0.08 * wave)
    shade = np.where(emissive, 1.0, shade)
    img = rgb * shade[..., None]

    exposure, wb, sigma, vignette = L.camera_fx
    c = (np.arange(S, dtype=np.float32) + 0.5) / S * 2 - 1
    r2 = c[None, :] ** 2 + c[:, None] ** 2
    img = img * (exposure * (1 - vignette * r2 / 2))[..., None] * wb.astype(np.float32)
    img = img + noise_rng.normal(0.0, sigma, img.shape).astype(np.float32)
    rgb8 = np.clip(np.round(img * 255), 0, 255).astype(np.uint8)

    # Label holes (unannotated patches, as real label maps have), in normalized image coordinates.
    if L.holes:
        yy, xx = (np.arange(S) + 0.5) / S, (np.arange(S) + 0.5) / S
        for cx, cy, rx, ry in L.holes:
            label[((xx[None, :] - cx) / rx) ** 2 + ((yy[:, None] - cy) / ry) ** 2 < 1] = BACKGROUND
    return Scene(rgb=rgb8, label=label.astype(np.uint8), depth=t.astype(np.float32))


def render_scene(seed: int, index: int, size: int) -> Scene:
    """Render scene ``index`` of the synthetic set ``seed`` at ``size`` x ``size`` pixels.

    Deterministic in (seed, index, size); the layout depends on (seed, index) only, so the same
    scene rendered at 64 and 384 pixels shows the same room (only the camera noise differs).
    """
    if int(seed) < 0 or int(index) < 0:
        raise ValueError(f"render_scene: seed and index must be non-negative ints, got seed={seed}, index={index}")
    if int(size) < 1:
        raise ValueError(f"render_scene: size must be a positive int, got {size}")
    layout = sample_layout(seed, index)
    noise_rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 1, int(size)]))
    return render_layout(layout, int(size), noise_rng)


# ----------------------------------------------------------------------------------------
# The torch dataset.
# ----------------------------------------------------------------------------------------
class SyntheticScenes(Dataset):
    """A split of procedurally rendered indoor scenes.

    Args:
        split: "train", "val" or "test"; each uses its own disjoint range of scene indices.
        num: number of scenes in the split.
        hr_size: side of the square HR image and label map (the paper: 384).
        degradation: HR -> LR transform (a :class:`Degradation`).
        seed: which synthetic world; fixed per dataset, independent of the training seed.
        cache: keep rendered scenes (uint8 RGB + labels) in memory after the first access.
        with_depth: also return ``depth_hr`` (1,H,W) and ``depth_lr`` (1,h,w): metric depth divided by
            ``depth_range`` (metres) into [0,1], 16-bit quantized; the LR frame by the same degradation
            as the RGB image, as a 16x16 depth sensor would deliver it.
        depth_range: the depth (metres) that maps to 1.0.

    Items are dicts: ``hr`` float32 (3,H,W) in [0,1], ``lr`` float32 (3,h,w) = degradation(hr),
    ``label`` int64 (H,W), ``name`` "synthetic-<split>-<i:06d>".
    """

    def __init__(self, split: str, num: int, hr_size: int, degradation: Degradation, seed: int = 0,
                 cache: bool = True, with_depth: bool = False, depth_range: float = 10.0) -> None:
        if split not in SPLIT_OFFSETS:
            raise ValueError(f"SyntheticScenes: unknown split {split!r}; valid splits: {', '.join(SPLIT_OFFSETS)}")
        if int(num) != num or num < 0 or num > 1_000_000:
            raise ValueError(f"SyntheticScenes: num must be an int in [0, 1000000], got {num!r}")
        if int(hr_size) != hr_size or hr_size < 1:
            raise ValueError(f"SyntheticScenes: hr_size must be a positive int, got {hr_size!r}")
        if not callable(degradation):
            raise TypeError("SyntheticScenes: degradation must be callable (a Degradation), "
                            f"got {type(degradation).__name__}")
        self.split, self.num, self.hr_size = split, int(num), int(hr_size)
        self.degradation, self.seed = degradation, int(seed)
        self.cache, self.with_depth, self.depth_range = cache, with_depth, float(depth_range)
        self._store: dict[int, Scene] = {}

    def __len__(self) -> int:
        return self.num

    def scene_index(self, i: int) -> int:
        """Global scene index of item i (split offset + i)."""
        return SPLIT_OFFSETS[self.split] + i

    def scene(self, i: int) -> Scene:
        """The rendered scene of item i (cached when ``cache`` is on)."""
        if not 0 <= i < self.num:
            raise IndexError(f"SyntheticScenes[{self.split}]: index {i} out of range for {self.num} scenes")
        sc = self._store.get(i)
        if sc is None:
            sc = render_scene(self.seed, self.scene_index(i), self.hr_size)
            if self.cache:
                self._store[i] = sc
        return sc

    def __getitem__(self, i: int) -> dict:
        i = int(i)
        if i < 0:
            i += self.num
        sc = self.scene(i)
        depth = quantize16(torch.from_numpy(sc.depth)[None] / self.depth_range) if self.with_depth else None
        return make_item(sc.rgb, sc.label, f"synthetic-{self.split}-{i:06d}", self.degradation, depth)

    def __repr__(self) -> str:
        return (f"SyntheticScenes(split={self.split!r}, num={self.num}, hr_size={self.hr_size}, "
                f"degradation={self.degradation!r}, seed={self.seed})")

