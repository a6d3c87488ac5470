"""Decal samplers: flat rectangles on the room planes, written into a :class:`LayoutBuilder`.

Windows (frame, the view outside, blinds, curtains: all labelled window as in NYU), paintings,
doors (labelled wall), whiteboards / posters / unlabeled wall stuff, and ceiling lights. A
decal's in-plane coords are u along the wall (x on the far wall, z on side walls; x on floor
and ceiling) and v up (z on floor and ceiling). Later decals paint over earlier ones.
"""

from __future__ import annotations

from ulrzoo.data.synthetic.layout import BACKGROUND, OBJECTS, PAINTING, SURF_CEIL, WALL, WINDOW, LayoutBuilder
from ulrzoo.data.synthetic.textures import TEX_HSTRIPES, TEX_NOISE, TEX_OUTSIDE, TEX_PAINTING, TEX_STRIPES


def window(b: LayoutBuilder) -> None:
    """A window: frame, panes showing sky and ground, sometimes blinds, often curtains either side."""
    rng = b.rng
    width, height = rng.uniform(0.7, 2.0), rng.uniform(0.9, 1.6)
    r = b.place.wall_rect(width, height, (0.7, 1.1))
    if r is None:
        return
    s, u0, u1, v0, v1 = r
    fr = rng.uniform(0.04, 0.09)
    frame = b.mat.material("frame")
    b.add_decal(s, u0 - fr, u1 + fr, v0 - fr, v1 + fr, WINDOW, frame)
    panes = int(rng.integers(1, 4))
    origin = [u0, v0, u0]  # walls map (x or z) -> u and y -> v, so one origin serves every wall
    outside = b.mat.material("outside", TEX_OUTSIDE, amp=1.0, freq=panes, col2=b.layout.mats[frame]["base"],
                             col3=b.mat.colour("ground"), emissive=True, origin=origin,
                             scale=(1 / (u1 - u0), 1 / (v1 - v0), 1 / (u1 - u0)))
    b.add_decal(s, u0, u1, v0, v1, WINDOW, outside)
    if rng.random() < 0.3:  # blinds cover part of the glass
        cover = rng.uniform(0.2, 1.0) * (v1 - v0)
        b.add_decal(s, u0, u1, v1 - cover, v1, WINDOW,
                    b.mat.material("curtain", TEX_HSTRIPES, amp=0.4, freq=rng.uniform(20, 40)))
    if rng.random() < 0.5:  # curtains either side (NYU labels curtains as window)
        cw = rng.uniform(0.25, 0.6)
        top = min(b.layout.room[1] - 0.05, v1 + 0.3)
        bot = rng.uniform(0.0, v0)
        mat = b.mat.material("curtain", TEX_STRIPES, amp=0.35, freq=rng.uniform(8, 20))
        for a, c in ((u0 - cw, u0 + 0.1), (u1 - 0.1, u1 + cw)):
            b.add_decal(s, a, c, bot, top, WINDOW, mat)


def painting(b: LayoutBuilder) -> None:
    """A painting at eye height, with a frame most of the time."""
    rng = b.rng
    width, height = rng.uniform(0.3, 1.3), rng.uniform(0.3, 0.9)
    r = b.place.wall_rect(width, height, (1.1, 1.7))
    if r is None:
        return
    s, u0, u1, v0, v1 = r
    fr = rng.uniform(0.0, 0.06)
    if fr > 0.01:
        b.add_decal(s, u0 - fr, u1 + fr, v0 - fr, v1 + fr, PAINTING, b.mat.material("frame"))
    b.add_decal(s, u0, u1, v0, v1, PAINTING,
                b.mat.material("painting", TEX_PAINTING, amp=1.0, freq=rng.uniform(2, 12),
                               col2=b.mat.colour("painting"), col3=b.mat.colour("painting")))


def door(b: LayoutBuilder) -> None:
    """A door standing on the floor, with its frame; doors count as wall in the 14 classes."""
    r = b.place.wall_rect(b.rng.uniform(0.8, 0.95), b.rng.uniform(2.0, 2.1), (0.0, 0.001))
    if r is None:
        return
    s, u0, u1, v0, v1 = r
    frame = b.mat.material("door")
    b.add_decal(s, u0 - 0.06, u1 + 0.06, v0, v1 + 0.06, WALL, frame)
    b.add_decal(s, u0, u1, v0, v1, WALL, b.mat.wood_or("door"))


def wall_object(b: LayoutBuilder) -> None:
    """Whiteboards, mirrors, posters (objects) and unlabeled wall stuff (background)."""
    width, height = b.rng.uniform(0.3, 1.6), b.rng.uniform(0.3, 1.0)
    r = b.place.wall_rect(width, height, (0.9, 1.5))
    if r is None:
        return
    label = OBJECTS if b.rng.random() < 0.6 else BACKGROUND
    pal = "objects" if label == OBJECTS else "clutter"
    b.add_decal(*r, label, b.mat.material(pal, TEX_NOISE, amp=0.2, freq=5.0))


def ceiling_lights(b: LayoutBuilder) -> None:
    """Zero to two flat light panels on the ceiling (objects, unlit)."""
    rng = b.rng
    W, _, D = b.layout.room
    for _ in range(int(rng.integers(0, 3))):
        w, d = rng.uniform(0.3, 1.2), rng.uniform(0.3, 0.6)
        x, z = rng.uniform(0.3, W - w - 0.3), rng.uniform(0.3, max(0.31, D - d - 0.3))
        b.add_decal(SURF_CEIL, x, x + w, z, z + d, OBJECTS, b.mat.material("light", emissive=True))
