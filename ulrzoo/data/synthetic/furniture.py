"""Furniture samplers: each piece is a few axis-aligned boxes written into a :class:`LayoutBuilder`.

Beds (with pillows, nightstands and lamps), sofas (with cushions, a rug and a coffee table),
tables with chairs, desks with monitors, TV units, bookcases with book runs, cabinets, floor
lamps and floor clutter. Pieces against a wall are built in the wall's local frame
(:class:`Frame`); labels follow the NYU-14 conventions (pillows and lamps are objects, desk
monitors are tv). The order of the random draws is part of the dataset: keep it when editing.
"""

from __future__ import annotations

import numpy as np

from ulrzoo.data.synthetic.layout import (
    BACKGROUND,
    BED,
    BOOKS,
    CHAIR,
    FLOOR,
    FURNITURE,
    OBJECTS,
    SOFA,
    SURF_FLOOR,
    TABLE,
    TV,
    Frame,
    LayoutBuilder,
)
from ulrzoo.data.synthetic.textures import TEX_BOOKS, TEX_HSTRIPES, TEX_SCREEN, TEX_STRIPES


def _screen_material(b: LayoutBuilder, on_share: float) -> int:
    """A TV / monitor screen: dark glass, or showing content (emissive) ``on_share`` of the time."""
    return b.mat.material("screen", TEX_SCREEN, amp=1.0, col3=b.mat.colour("painting"),
                          emissive=b.rng.random() < on_share)


def small_items(b: LayoutBuilder, x0, x1, z0, z1, y, n: int, books_share: float = 0.4) -> None:
    """Scatter small objects / book stacks / clutter on a horizontal surface at height y."""
    rng = b.rng
    for _ in range(n):
        sx, sz = rng.uniform(0.08, 0.3), rng.uniform(0.08, 0.3)
        if x1 - x0 < sx + 0.02 or z1 - z0 < sz + 0.02:
            continue
        ax = rng.uniform(x0, x1 - sx)
        az = rng.uniform(z0, z1 - sz)
        r = rng.random()
        if r < books_share:
            h = rng.uniform(0.03, 0.15)
            b.add_box((ax, y, az), (ax + max(sx, 0.15), y + h, az + max(sz, 0.2)), BOOKS,
                      b.mat.material("books", TEX_HSTRIPES, amp=0.6, freq=rng.uniform(60, 120)))
        elif r < 0.85:
            h = rng.uniform(0.05, 0.4)
            b.add_box((ax, y, az), (ax + sx, y + h, az + sz), OBJECTS, b.mat.fabric("objects"))
        else:
            h = rng.uniform(0.05, 0.3)
            b.add_box((ax, y, az), (ax + sx, y + h, az + sz), BACKGROUND, b.mat.material("clutter"))


def lamp(b: LayoutBuilder, x, z, y) -> None:
    """A table lamp at (x, z) on a surface at height y: base, stem and a bright shade (objects)."""
    b.add_box((x - 0.06, y, z - 0.06), (x + 0.06, y + 0.04, z + 0.06), OBJECTS, b.mat.material("objects"))
    b.add_box((x - 0.015, y, z - 0.015), (x + 0.015, y + 0.3, z + 0.015), OBJECTS, b.mat.material("objects"))
    b.add_box((x - 0.14, y + 0.28, z - 0.14), (x + 0.14, y + 0.5, z + 0.14), OBJECTS,
              b.mat.material("light", emissive=b.rng.random() < 0.5))


# --- beds ------------------------------------------------------------------------------------
def bed(b: LayoutBuilder) -> None:
    """A bed against a wall: frame, mattress, often a blanket, headboard, pillows, nightstands."""
    rng = b.rng
    w, length = rng.uniform(1.0, 1.9), rng.uniform(1.9, 2.2)
    spot = b.place.wall_frame(w, length)
    if spot is None:
        return
    f, _ = spot
    h = rng.uniform(0.45, 0.65)
    frame_mat = b.mat.wood_or("frame") if rng.random() < 0.6 else b.mat.fabric("bed")
    b.add_local(f, (0, 0, 0), (w, h - 0.18, length), BED, frame_mat)
    b.add_local(f, (0.03, h - 0.18, 0.03), (w - 0.03, h, length - 0.02), BED, b.mat.fabric("bed"))
    if rng.random() < 0.6:  # a blanket over the foot part
        b.add_local(f, (0.0, h - 0.2, length * 0.45), (w, h + 0.03, length), BED, b.mat.fabric("bed"))
    b.add_local(f, (0, 0, 0), (w, h + rng.uniform(0.3, 0.7), 0.07), BED, frame_mat)
    for k in range(int(rng.integers(1, 3)) if w > 1.3 else 1):  # pillows are objects in NYU
        n = 2 if w > 1.3 else 1
        b.add_local(f, (0.08 + k * w / n, h, 0.1), ((k + 1) * w / n - 0.08, h + 0.15, 0.45),
                    OBJECTS, b.mat.fabric("bed"))
    for side in (-1, 1):
        if rng.random() < 0.6:
            _nightstand(b, f, -0.5 if side < 0 else w + 0.05)


def _nightstand(b: LayoutBuilder, f: Frame, x0: float) -> None:
    """A nightstand beside the bed (local x' from x0), with a lamp or small items, if the spot is free."""
    x1 = x0 + 0.45
    c = f.to_world([[x0, 0.0], [x1, 0.45]])
    rect = (c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max())
    if not b.place.free(rect, margin=0.0):
        return
    b.place.claim(rect)
    hn = b.rng.uniform(0.45, 0.65)
    b.add_local(f, (x0, 0, 0), (x1, hn, 0.45), FURNITURE, b.mat.wood_or("furniture"))
    top = f.to_world([[x0 + 0.22, 0.22]])
    if b.rng.random() < 0.7:
        lamp(b, top[0, 0], top[0, 1], hn)
    else:
        small_items(b, rect[0], rect[2], rect[1], rect[3], hn, 2)


# --- sofas, tables, chairs -------------------------------------------------------------------
def sofa(b: LayoutBuilder) -> None:
    """A sofa against a wall: seat, back, arms, cushions; then a rug and coffee table in front."""
    rng = b.rng
    w, d = rng.uniform(1.5, 2.6), rng.uniform(0.8, 1.0)
    spot = b.place.wall_frame(w, d)
    if spot is None:
        return
    f, rect = spot
    mat = b.mat.fabric("sofa")
    seat, back = rng.uniform(0.38, 0.48), rng.uniform(0.75, 0.95)
    arm = rng.uniform(0.12, 0.25)
    b.add_local(f, (0, 0, 0), (w, seat, d), SOFA, mat)
    b.add_local(f, (0, 0, 0), (w, back, 0.22), SOFA, mat)
    b.add_local(f, (0, 0, 0), (arm, seat + 0.2, d), SOFA, mat)
    b.add_local(f, (w - arm, 0, 0), (w, seat + 0.2, d), SOFA, mat)
    for k in range(int(rng.integers(0, 3))):  # cushions
        x = arm + 0.05 + k * 0.5
        if x + 0.4 < w - arm:
            b.add_local(f, (x, seat, 0.22), (x + 0.4, seat + 0.35, 0.35), OBJECTS, b.mat.fabric("objects"))
    rug_and_table(b, rect, f)


def rug_and_table(b: LayoutBuilder, rect, f: Frame) -> None:
    """A coffee table (and often a rug) in front of a sofa."""
    cx, cz = (rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2
    dz = f.m @ np.array([0.0, 1.0])  # direction from the wall into the room: the local +z' axis
    near = (cx + dz[0] * 1.1, cz + dz[1] * 1.1)
    if b.rng.random() < 0.5:
        rw, rd = b.rng.uniform(1.2, 2.2), b.rng.uniform(0.9, 1.6)
        b.add_decal(SURF_FLOOR, near[0] - rw / 2, near[0] + rw / 2, near[1] - rd / 2, near[1] + rd / 2, FLOOR,
                    b.mat.fabric("floor"))
    if b.rng.random() < 0.8:
        table(b, near=near, low=True)


def table(b: LayoutBuilder, near=None, low: bool = False, against_wall: bool = False, chairs: int = 0) -> None:
    """A table (coffee table when ``low``, desk when ``against_wall``) with items on top and ``chairs``."""
    rng = b.rng
    w, d = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0)
    if low:
        w, d = rng.uniform(0.6, 1.2), rng.uniform(0.4, 0.7)
    spot = b.place.wall_frame(w, d) if against_wall else b.place.floor_frame(w, d, near=near)
    if spot is None:
        return
    f, rect = spot
    h = rng.uniform(0.38, 0.5) if low else rng.uniform(0.70, 0.78)
    mat = b.mat.wood_or("table")
    b.add_local(f, (0, h - 0.04, 0), (w, h, d), TABLE, mat)
    leg = rng.uniform(0.04, 0.07)
    for lx in (0.02, w - 0.02 - leg):
        for lz in (0.02, d - 0.02 - leg):
            b.add_local(f, (lx, 0, lz), (lx + leg, h - 0.04, lz + leg), TABLE, mat)
    small_items(b, rect[0] + 0.05, rect[2] - 0.05, rect[1] + 0.05, rect[3] - 0.05, h, int(rng.integers(0, 4)))
    if against_wall and rng.random() < 0.5:
        monitor_or_lamp(b, f, w, h)
    for k in range(chairs):
        chair_at(b, rect, k, facing_wall=against_wall)


def monitor_or_lamp(b: LayoutBuilder, f: Frame, w, h) -> None:
    """On a desk of width w and height h: a monitor (labelled tv in our set) or a lamp."""
    rng = b.rng
    if rng.random() < 0.5:
        mw = rng.uniform(0.45, 0.65)
        x = rng.uniform(0.05, max(0.06, w - mw - 0.05))
        b.add_local(f, (x + mw / 2 - 0.04, h, 0.1), (x + mw / 2 + 0.04, h + 0.12, 0.16), TV, b.mat.material("tv"))
        b.add_local(f, (x, h + 0.1, 0.12), (x + mw, h + 0.1 + mw * 0.6, 0.16), TV, b.mat.material("tv"))
        b.add_local(f, (x + 0.02, h + 0.12, 0.16), (x + mw - 0.02, h + 0.08 + mw * 0.6, 0.165), TV,
                    _screen_material(b, 0.5))
    else:
        c = f.to_world([[w * 0.8, 0.2]])
        lamp(b, c[0, 0], c[0, 1], h)


def chair_at(b: LayoutBuilder, rect, k: int, facing_wall: bool) -> None:
    """Chair k around table rect (x0, z0, x1, z1): along its long sides, or on the room side of a desk."""
    x0, z0, x1, z1 = rect
    s = b.rng.uniform(0.42, 0.5)
    long_x = (x1 - x0) >= (z1 - z0)
    if facing_wall:  # desk chair on the room side of the desk
        D = b.layout.room[2]
        if z1 >= D - 1e-6:
            sides = [("z-", (x0 + x1) / 2)]
        elif x0 <= 1e-6:
            sides = [("x+", (z0 + z1) / 2)]
        else:
            sides = [("x-", (z0 + z1) / 2)]
    else:
        lo, hi, near_side, far_side = (x0, x1, "z-", "z+") if long_x else (z0, z1, "x-", "x+")
        sides = [(sd, lo + (hi - lo) * q) for sd in (near_side, far_side) for q in (0.3, 0.7)]
    side, c = sides[k % len(sides)]
    c += b.rng.uniform(-0.1, 0.1)
    gap = b.rng.uniform(-0.15, 0.1)  # chairs tuck partly under the table
    if side == "z-":
        cr = (c - s / 2, z0 - s - gap, c + s / 2, z0 - gap)
    elif side == "z+":
        cr = (c - s / 2, z1 + gap, c + s / 2, z1 + s + gap)
    elif side == "x-":
        cr = (x0 - s - gap, c - s / 2, x0 - gap, c + s / 2)
    else:
        cr = (x1 + gap, c - s / 2, x1 + s + gap, c + s / 2)
    chair(b, cr, side)


def chair(b: LayoutBuilder, cr, side: str) -> None:
    """A chair in floor rect cr whose back is away from the table (side says where the table is).

    Chairs may overlap other footprints (they tuck under tables) but not the room walls or the camera.
    """
    rng = b.rng
    W, _, D = b.layout.room
    x0, z0, x1, z1 = cr
    if x0 < 0 or z0 < 0 or x1 > W or z1 > D:
        return
    cx, cz = b.layout.cam_pos[0], b.layout.cam_pos[2]
    if x0 - 0.4 < cx < x1 + 0.4 and z0 - 0.4 < cz < z1 + 0.4:
        return
    mat = b.mat.wood_or("chair") if rng.random() < 0.5 else b.mat.fabric("chair")
    seat = rng.uniform(0.42, 0.48)
    leg = 0.04
    b.add_box((x0, seat - 0.05, z0), (x1, seat, z1), CHAIR, mat)
    for lx in (x0, x1 - leg):
        for lz in (z0, z1 - leg):
            b.add_box((lx, 0, lz), (lx + leg, seat - 0.05, lz + leg), CHAIR, mat)
    top = seat + rng.uniform(0.35, 0.5)
    t = 0.05
    if side == "z-":      # table at +z of the chair: back at low z
        b.add_box((x0, seat, z0), (x1, top, z0 + t), CHAIR, mat)
    elif side == "z+":
        b.add_box((x0, seat, z1 - t), (x1, top, z1), CHAIR, mat)
    elif side == "x-":
        b.add_box((x0, seat, z0), (x0 + t, top, z1), CHAIR, mat)
    else:
        b.add_box((x1 - t, seat, z0), (x1, top, z1), CHAIR, mat)


def armchair(b: LayoutBuilder) -> None:
    """A free-standing armchair on the open floor, facing a random way."""
    spot = b.place.floor_frame(0.8, 0.8, tries=4)
    if spot is not None:
        x0, z0, x1, z1 = spot[1]
        chair(b, (x0 + 0.15, z0 + 0.15, x1 - 0.15, z1 - 0.15), b.rng.choice(["z-", "z+", "x-", "x+"]))


# --- storage and media -----------------------------------------------------------------------
def tv_unit(b: LayoutBuilder) -> None:
    """A low TV bench against a wall with a TV on a stand and sometimes small items either side."""
    rng = b.rng
    w, d = rng.uniform(1.0, 2.0), rng.uniform(0.35, 0.5)
    spot = b.place.wall_frame(w, d)
    if spot is None:
        return
    f, _ = spot
    h = rng.uniform(0.4, 0.6)
    b.add_local(f, (0, 0, 0), (w, h, d), FURNITURE,
                b.mat.material("furniture", TEX_STRIPES, amp=0.3, freq=rng.uniform(2, 5)))
    tw = min(rng.uniform(0.8, 1.4), w - 0.1)
    th = tw * 0.58
    x = (w - tw) / 2
    b.add_local(f, (w / 2 - 0.15, h, 0.1), (w / 2 + 0.15, h + 0.06, 0.3), TV, b.mat.material("tv"))
    b.add_local(f, (x, h + 0.05, 0.12), (x + tw, h + 0.05 + th, 0.18), TV, b.mat.material("tv"))
    b.add_local(f, (x + 0.03, h + 0.08, 0.18), (x + tw - 0.03, h + 0.02 + th, 0.185), TV, _screen_material(b, 0.4))
    for side in (0.05, w - 0.35):
        if rng.random() < 0.5:
            c = f.to_world([[side, 0.05], [side + 0.3, d - 0.05]])
            small_items(b, c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max(), h, 1, books_share=0.5)


def bookcase(b: LayoutBuilder) -> None:
    """An open bookcase against a wall: sides, back, top, shelves filled with book runs and objects."""
    rng = b.rng
    w, d = rng.uniform(0.6, 1.6), rng.uniform(0.28, 0.4)
    spot = b.place.wall_frame(w, d)
    if spot is None:
        return
    f, _ = spot
    h = rng.uniform(1.0, 2.1)
    mat = b.mat.wood_or("furniture")
    t = 0.025  # board thickness
    b.add_local(f, (0, 0, 0), (t, h, d), FURNITURE, mat)
    b.add_local(f, (w - t, 0, 0), (w, h, d), FURNITURE, mat)
    b.add_local(f, (0, 0, 0), (w, h, 0.015), FURNITURE, mat)
    b.add_local(f, (0, h - t, 0), (w, h, d), FURNITURE, mat)
    gap = rng.uniform(0.28, 0.4)
    n_shelves = max(1, int((h - t) // gap))
    gap = (h - t) / n_shelves
    fill = rng.uniform(0.4, 1.0)
    for s in range(n_shelves):
        y = s * gap
        b.add_local(f, (0, y, 0), (w, y + t, d), FURNITURE, mat)
        _fill_shelf(b, f, w, d, y + t, gap - t, t, fill)


def _fill_shelf(b: LayoutBuilder, f: Frame, w, d, y, clear, t, fill) -> None:
    """Runs of books (one box per run, spines drawn by the texture) and objects on a shelf at height y
    with ``clear`` metres above it; ``fill`` is the share of the shelf that holds books."""
    rng = b.rng
    x = t
    while x < w - t - 0.1:
        run = rng.uniform(0.1, 0.5) * fill
        run = min(run, w - t - x)
        if rng.random() < fill:
            bh = min(rng.uniform(0.15, 0.3), clear - 0.02)
            bd = rng.uniform(0.6, 0.95) * d
            b.add_local(f, (x, y, 0.015), (x + run, y + bh, bd), BOOKS,
                        b.mat.material("books", TEX_BOOKS, amp=1.0, freq=rng.uniform(18, 40),
                                       col2=b.mat.colour("books"), col3=b.mat.colour("books")))
        elif rng.random() < 0.4:
            oh = min(rng.uniform(0.08, 0.25), clear - 0.02)
            b.add_local(f, (x, y, 0.05), (x + min(run, 0.2), y + oh, d * 0.8), OBJECTS, b.mat.material("objects"))
        x += run + rng.uniform(0.0, 0.15)


def cabinet(b: LayoutBuilder, tall: bool | None = None) -> None:
    """Wardrobes, dressers, counters: boxes with door/drawer lines (furniture); low ones carry a TV or items."""
    rng = b.rng
    tall = rng.random() < 0.4 if tall is None else tall
    if tall:
        w, d, h = rng.uniform(0.8, 2.0), rng.uniform(0.5, 0.62), rng.uniform(1.7, 2.2)
    else:
        w, d, h = rng.uniform(0.8, 2.2), rng.uniform(0.4, 0.6), rng.uniform(0.75, 1.0)
    spot = b.place.wall_frame(w, d)
    if spot is None:
        return
    f, rect = spot
    tex = TEX_STRIPES if tall else TEX_HSTRIPES  # door lines vs drawer lines
    mat = b.mat.material("furniture", tex, amp=rng.uniform(0.2, 0.5), freq=rng.uniform(2, 6))
    b.add_local(f, (0, 0, 0), (w, h, d), FURNITURE, mat)
    if tall:
        return
    if rng.random() < 0.25 and w > 1.0:  # a TV on the dresser
        tw = rng.uniform(0.6, min(1.0, w - 0.2))
        x = (w - tw) / 2
        b.add_local(f, (x, h, 0.1), (x + tw, h + tw * 0.58, 0.16), TV, b.mat.material("tv"))
        b.add_local(f, (x + 0.03, h + 0.03, 0.16), (x + tw - 0.03, h + tw * 0.58 - 0.03, 0.165), TV,
                    _screen_material(b, 0.4))
    else:
        small_items(b, rect[0] + 0.05, rect[2] - 0.05, rect[1] + 0.05, rect[3] - 0.05, h,
                    int(rng.integers(0, 4)), books_share=0.35)


# --- free-standing floor things --------------------------------------------------------------
def floor_clutter(b: LayoutBuilder, n: int) -> None:
    """Boxes, bags, bins on the floor: objects, or unlabeled (background) clutter."""
    rng = b.rng
    for _ in range(n):
        sx, sz, h = rng.uniform(0.15, 0.6), rng.uniform(0.15, 0.6), rng.uniform(0.1, 0.8)
        spot = (b.place.floor_frame(sx, sz, tries=4) if rng.random() < 0.5
                else b.place.wall_frame(sx, sz, tries=4))
        if spot is None:
            continue
        _, rect = spot
        label = OBJECTS if rng.random() < 0.5 else BACKGROUND
        pal = "objects" if label == OBJECTS else "clutter"
        b.add_box((rect[0], 0, rect[1]), (rect[2], h, rect[3]), label, b.mat.fabric(pal))


def floor_lamp(b: LayoutBuilder) -> None:
    """A standing lamp by a wall: base, pole and a shade (objects)."""
    spot = b.place.wall_frame(0.35, 0.35, tries=4)
    if spot is None:
        return
    _, (x0, z0, x1, z1) = spot
    cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
    h = b.rng.uniform(1.3, 1.8)
    mat = b.mat.material("objects")
    b.add_box((cx - 0.15, 0, cz - 0.15), (cx + 0.15, 0.03, cz + 0.15), OBJECTS, mat)
    b.add_box((cx - 0.015, 0, cz - 0.015), (cx + 0.015, h, cz + 0.015), OBJECTS, mat)
    b.add_box((cx - 0.17, h - 0.05, cz - 0.17), (cx + 0.17, h + 0.25, cz + 0.17), OBJECTS,
              b.mat.material("light", emissive=b.rng.random() < 0.5))
