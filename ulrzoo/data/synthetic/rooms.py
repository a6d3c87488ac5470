"""Room sampling: from a scene's generator to a complete :class:`Layout`.

:func:`sample_layout` draws, in this order: the room box and camera pose, the wall / floor /
ceiling materials, the room kind and its furniture (:mod:`.furniture`), floor clutter, the
decals (:mod:`.decals`), then lighting, label holes and camera effects. The order of the draws
is part of the dataset (same (seed, index) -> same scene): append new draws at the end.
"""

from __future__ import annotations

import numpy as np

from ulrzoo.data.synthetic import decals, furniture
from ulrzoo.data.synthetic.layout import Layout, LayoutBuilder

ROOM_KINDS = ("bedroom", "living", "office", "dining", "study")
_KIND_P = (0.25, 0.25, 0.2, 0.15, 0.15)


def _room_and_camera(rng: np.random.Generator) -> Layout:
    """The room box and a pinhole camera near the back wall, looking in with some yaw, pitch and roll."""
    W, Hc, D = rng.uniform(3.0, 6.0), rng.uniform(2.4, 3.1), rng.uniform(3.2, 7.0)
    cam = np.array([rng.uniform(0.3, 0.7) * W, rng.uniform(0.9, 1.7), rng.uniform(0.12, 0.35) * D])
    yaw, pitch = np.radians(rng.uniform(-40, 40)), np.radians(rng.uniform(-38, 8))
    roll = np.radians(rng.normal(0, 2))
    fov = np.radians(rng.uniform(48, 68))
    fwd = np.array([np.cos(pitch) * np.sin(yaw), np.sin(pitch), np.cos(pitch) * np.cos(yaw)])
    right = np.array([np.cos(yaw), 0.0, -np.sin(yaw)])
    up = np.cross(fwd, right)
    right, up = np.cos(roll) * right + np.sin(roll) * up, -np.sin(roll) * right + np.cos(roll) * up
    return Layout(room=np.array([W, Hc, D]), cam_pos=cam, cam_axes=np.stack([right, up, fwd]),
                  tan_half_fov=float(np.tan(fov / 2)), surface_mat=np.zeros(6, int))


def _surfaces(b: LayoutBuilder) -> None:
    """Wall, floor and ceiling materials; the far wall is sometimes an accent wall."""
    wall = b.mat.surface("wall")
    accent = b.mat.surface("wall") if b.rng.random() < 0.2 else wall
    b.layout.surface_mat[:] = [accent, wall, wall, wall, b.mat.surface("floor"), b.mat.surface("ceiling")]


# --- furniture by room kind --------------------------------------------------------------------
def _bedroom(b: LayoutBuilder) -> None:
    rng = b.rng
    furniture.bed(b)
    if rng.random() < 0.6:
        furniture.cabinet(b)
    if rng.random() < 0.3:
        furniture.bookcase(b)
    if rng.random() < 0.3:
        furniture.table(b, against_wall=True, chairs=1)


def _living(b: LayoutBuilder) -> None:
    rng = b.rng
    furniture.sofa(b)
    if rng.random() < 0.7:
        furniture.tv_unit(b)
    if rng.random() < 0.5:
        furniture.bookcase(b)
    if rng.random() < 0.4:
        furniture.floor_lamp(b)
    if rng.random() < 0.4:
        furniture.armchair(b)
    if rng.random() < 0.3:
        furniture.cabinet(b, tall=False)


def _office(b: LayoutBuilder) -> None:
    rng = b.rng
    for _ in range(int(rng.integers(1, 3))):
        furniture.table(b, against_wall=True, chairs=1)  # desks
    for _ in range(int(rng.integers(0, 3))):
        if rng.random() < 0.6:
            furniture.bookcase(b)
        else:
            furniture.cabinet(b)
    if rng.random() < 0.5:
        furniture.table(b, chairs=int(rng.integers(2, 5)))  # a meeting table


def _dining(b: LayoutBuilder) -> None:
    rng = b.rng
    furniture.table(b, chairs=int(rng.integers(2, 5)))
    if rng.random() < 0.5:
        furniture.table(b, chairs=int(rng.integers(1, 4)))
    for _ in range(int(rng.integers(1, 3))):
        furniture.cabinet(b, tall=rng.random() < 0.3)
    if rng.random() < 0.3:
        furniture.tv_unit(b)


def _study(b: LayoutBuilder) -> None:  # study / library
    rng = b.rng
    for _ in range(int(rng.integers(1, 4))):
        furniture.bookcase(b)
    furniture.table(b, against_wall=rng.random() < 0.5, chairs=int(rng.integers(1, 3)))
    if rng.random() < 0.3:
        furniture.sofa(b)


_FURNISH = {"bedroom": _bedroom, "living": _living, "office": _office, "dining": _dining, "study": _study}


def _decals(b: LayoutBuilder) -> None:
    rng = b.rng
    for _ in range(int(rng.integers(0, 3))):
        decals.window(b)
    for _ in range(int(rng.integers(0, 4))):
        decals.painting(b)
    if rng.random() < 0.5:
        decals.door(b)
    for _ in range(int(rng.integers(0, 3))):
        decals.wall_object(b)
    decals.ceiling_lights(b)


def _lighting_and_camera_fx(rng: np.random.Generator, L: Layout) -> None:
    """A ceiling point light, a directional light, a low-frequency illumination field, label holes,
    and the camera's exposure, white balance, noise level and vignetting."""
    W, Hc, D = L.room
    L.light_pos = np.array([rng.uniform(0.2, 0.8) * W, Hc - 0.2, rng.uniform(0.3, 0.8) * D])
    ld = rng.normal(size=3)
    ld[1] = abs(ld[1]) + 0.5  # light comes from above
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


def build_layout(rng: np.random.Generator) -> Layout:
    """One complete room drawn from ``rng`` (see the module docstring for the order of the draws)."""
    b = LayoutBuilder(rng, _room_and_camera(rng))
    _surfaces(b)
    kind = rng.choice(list(ROOM_KINDS), p=list(_KIND_P))
    _FURNISH[str(kind)](b)
    furniture.floor_clutter(b, int(rng.integers(0, 6)))
    _decals(b)
    _lighting_and_camera_fx(rng, b.layout)
    return b.layout


def sample_layout(seed: int, index: int) -> Layout:
    """The scene description for (seed, index), independent of the rendering size."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0]))
    return build_layout(rng)
