"""The scene layout record and the tools that fill it: boxes in object frames, free floor and wall spots.

A :class:`Layout` is everything the renderer needs about one scene, drawn before rasterizing:
the room box, the camera, axis-aligned furniture boxes, flat decals on the room planes, the
materials, lighting and camera effects. World axes: x across the room (0..W), y up (0..H),
z away from the back wall (0..D); the camera stands near the back wall looking roughly +z.
:class:`LayoutBuilder` is what the furniture and decal samplers (:mod:`.furniture`,
:mod:`.decals`) write into; :func:`ulrzoo.data.synthetic.rooms.sample_layout` drives them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ulrzoo.data.classes import CLASS_INDEX
from ulrzoo.data.synthetic.materials import MaterialSampler

BACKGROUND = CLASS_INDEX["background"]
BED, BOOKS, CEILING, CHAIR = CLASS_INDEX["bed"], CLASS_INDEX["books"], CLASS_INDEX["ceiling"], CLASS_INDEX["chair"]
FLOOR, FURNITURE, OBJECTS = CLASS_INDEX["floor"], CLASS_INDEX["furniture"], CLASS_INDEX["objects"]
PAINTING, SOFA, TABLE, TV = CLASS_INDEX["painting"], CLASS_INDEX["sofa"], CLASS_INDEX["table"], CLASS_INDEX["tv"]
WALL, WINDOW = CLASS_INDEX["wall"], CLASS_INDEX["window"]

# Room surfaces: far wall (z=D), left (x=0), right (x=W), back (z=0, behind the camera), floor, ceiling.
SURF_FAR, SURF_LEFT, SURF_RIGHT, SURF_BACK, SURF_FLOOR, SURF_CEIL = range(6)


@dataclass
class Layout:
    """One scene's description, independent of the rendering size."""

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
    mats: list = field(default_factory=list)     # dicts, see MaterialSampler
    light_pos: np.ndarray | None = None
    light_dir: np.ndarray | None = None
    lighting: tuple = ()                  # ambient, point strength, point radius, directional strength
    field_waves: np.ndarray | None = None       # (k, 5) low-frequency illumination field: dir(3), freq, phase
    holes: list = field(default_factory=list)    # label holes: (cx, cy, rx, ry) in normalized image coords
    camera_fx: tuple = ()                 # exposure, white balance (3,), noise sigma, vignette


class Frame(NamedTuple):
    """An object's floor frame: local (x' along its width, z' away from its back) -> world (x, z).

    World = local @ m.T + (ox, oz); ``m`` is a signed permutation, so boxes stay axis-aligned.
    """

    ox: float
    oz: float
    m: np.ndarray

    def to_world(self, xz) -> np.ndarray:
        """(n,2) local (x', z') points -> (n,2) world (x, z) points."""
        return np.asarray(xz, float) @ self.m.T + np.array([self.ox, self.oz])


# Frames of objects standing against each wall, their back to it.
_FAR_WALL_M = np.array([[1.0, 0.0], [0.0, -1.0]])
_LEFT_WALL_M = np.array([[0.0, 1.0], [1.0, 0.0]])
_RIGHT_WALL_M = np.array([[0.0, -1.0], [1.0, 0.0]])


class Placement:
    """Finds free spots for furniture on the floor and for decals on the walls, and remembers them.

    ``footprints`` are the occupied floor rects (x0, z0, x1, z1); ``wall_rects`` the used wall
    rects (surface, u0, u1, v0, v1). Nothing is placed on or right around the camera.
    """

    def __init__(self, rng: np.random.Generator, room: np.ndarray, cam_pos: np.ndarray) -> None:
        self.rng, self.room, self.cam_pos = rng, room, cam_pos
        self.footprints: list[tuple[float, float, float, float]] = []
        self.wall_rects: list[tuple] = []

    def free(self, rect, margin: float = 0.05) -> bool:
        """Whether floor rect (x0, z0, x1, z1) is inside the room, off the camera and off every footprint."""
        x0, z0, x1, z1 = rect
        W, _, D = self.room
        if x0 < -1e-6 or z0 < -1e-6 or x1 > W + 1e-6 or z1 > D + 1e-6:
            return False
        cx, cz = self.cam_pos[0], self.cam_pos[2]
        if x0 - 0.5 < cx < x1 + 0.5 and z0 - 0.5 < cz < z1 + 0.5:
            return False
        return all(x1 + margin <= a0 or a1 + margin <= x0 or z1 + margin <= b0 or b1 + margin <= z0
                   for a0, b0, a1, b1 in self.footprints)

    def claim(self, rect) -> None:
        self.footprints.append(rect)

    def wall_frame(self, width: float, depth: float, wall: int | None = None, tries: int = 12):
        """Find a free spot against a visible wall for an object of (width, depth).

        Returns (frame, rect) and claims rect, or None after ``tries`` misses.
        """
        W, _, D = self.room
        zmin = self.cam_pos[2] + 0.3  # side walls: only the part in front of the camera
        for _ in range(tries):
            w = self.rng.choice([SURF_FAR, SURF_FAR, SURF_LEFT, SURF_RIGHT]) if wall is None else wall
            if w == SURF_FAR:
                if width > W:
                    continue
                a = self.rng.uniform(0, W - width)
                frame = Frame(a, D, _FAR_WALL_M)
                rect = (a, D - depth, a + width, D)
            else:
                if width > D - zmin:
                    continue
                a = self.rng.uniform(zmin, D - width)
                if w == SURF_LEFT:
                    frame, rect = Frame(0.0, a, _LEFT_WALL_M), (0.0, a, depth, a + width)
                else:
                    frame, rect = Frame(W, a, _RIGHT_WALL_M), (W - depth, a, W, a + width)
            if self.free(rect):
                self.claim(rect)
                return frame, rect
        return None

    def floor_frame(self, width: float, depth: float, tries: int = 12, near=None):
        """A free spot on the open floor (optionally near a point), axis-aligned either way round.

        Returns (frame, rect) and claims rect, or None after ``tries`` misses.
        """
        W, _, D = self.room
        for _ in range(tries):
            swap = self.rng.random() < 0.5
            w, d = (depth, width) if swap else (width, depth)
            if near is None:
                x0 = self.rng.uniform(0.3, max(0.31, W - w - 0.3))
                z0 = self.rng.uniform(self.cam_pos[2] + 0.6, max(self.cam_pos[2] + 0.61, D - d - 0.3))
            else:
                x0 = near[0] + self.rng.uniform(-0.4, 0.4) - w / 2
                z0 = near[1] + self.rng.uniform(-0.4, 0.4) - d / 2
            rect = (x0, z0, x0 + w, z0 + d)
            if self.free(rect):
                self.claim(rect)
                m = np.array([[0.0, 1.0], [1.0, 0.0]]) if swap else np.eye(2)
                return Frame(x0, z0, m), rect
        return None

    def wall_rect(self, width: float, height: float, bottom: tuple[float, float], walls=None, tries: int = 8):
        """A free rectangle (surface, u0, u1, v0, v1) on a visible wall with its bottom edge in ``bottom``,
        claimed; or None after ``tries`` misses."""
        W, Hc, D = self.room
        walls = [SURF_FAR, SURF_FAR, SURF_LEFT, SURF_RIGHT] if walls is None else walls
        for _ in range(tries):
            s = walls[self.rng.integers(len(walls))]
            length = W if s == SURF_FAR else D
            lo_u = 0.1 if s == SURF_FAR else self.cam_pos[2]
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


class LayoutBuilder:
    """Fills a :class:`Layout`: boxes, decals, materials (``mat``) and free spots (``place``).

    All randomness comes from ``rng``; the samplers that use a builder draw from it in a fixed order,
    which is what makes a layout a function of its generator's seed.
    """

    def __init__(self, rng: np.random.Generator, layout: Layout) -> None:
        self.rng = rng
        self.layout = layout
        self.mat = MaterialSampler(rng, layout.mats)
        self.place = Placement(rng, layout.room, layout.cam_pos)

    def add_box(self, lo, hi, label: int, mat: int) -> None:
        """An axis-aligned box between two opposite world corners (x, y, z), in either order."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        self.layout.box_lo.append(np.minimum(lo, hi))
        self.layout.box_hi.append(np.maximum(lo, hi))
        self.layout.box_label.append(label)
        self.layout.box_mat.append(mat)

    def add_local(self, frame: Frame, lo, hi, label: int, mat: int) -> None:
        """Add a box given in an object's local frame (x' along its width, z' from its back, y up)."""
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        corners = frame.to_world([[x0, z0], [x1, z1]])
        self.add_box((corners[0, 0], y0, corners[0, 1]), (corners[1, 0], y1, corners[1, 1]), label, mat)

    def add_decal(self, surface: int, u0, u1, v0, v1, label: int, mat: int) -> None:
        """A flat rectangle on a room plane: u along the wall (x on floor/ceiling), v up (z on floor/ceiling)."""
        self.layout.decals.append((surface, u0, u1, v0, v1, label, mat))
