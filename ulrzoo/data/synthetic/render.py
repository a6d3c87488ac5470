"""Rendering: ray cast a :class:`Layout` into an RGB image, a label map and a depth map.

Every pixel's ray is intersected with the room planes, then with the decals on them, then with
the boxes (slab test inside each box's projected bounding rectangle, z-buffered). The nearest
hit gives the class, the metric depth (along the optical axis) and the material, which is then
textured (:mod:`.textures`), lit (ambient, a point light, a directional light, a low-frequency
illumination field) and passed through the camera (exposure, white balance, vignetting, noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ulrzoo.data.synthetic.layout import (
    BACKGROUND,
    CEILING,
    FLOOR,
    SURF_BACK,
    SURF_CEIL,
    SURF_FAR,
    SURF_FLOOR,
    SURF_LEFT,
    SURF_RIGHT,
    WALL,
    Layout,
)
from ulrzoo.data.synthetic.rooms import sample_layout
from ulrzoo.data.synthetic.textures import texture


@dataclass(frozen=True)
class Scene:
    """One rendered view: ``rgb`` (H,W,3) uint8, ``label`` (H,W) uint8 in 0..13, ``depth`` (H,W) float32 metres."""

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray


_SURF_LABEL = np.array([WALL, WALL, WALL, WALL, FLOOR, CEILING], dtype=np.uint8)  # indexed by SURF_* id


def _rays(L: Layout, size: int):
    """Per-pixel ray directions (3 arrays (S,S)) scaled so the forward component is 1 (t = z-depth)."""
    c = ((np.arange(size, dtype=np.float32) + 0.5) / size * 2 - 1) * L.tan_half_fov
    right, up, fwd = L.cam_axes.astype(np.float32)
    un, vn = c[None, :], -c[:, None]
    return [fwd[a] + un * right[a] + vn * up[a] for a in range(3)]


def _project_bboxes(L: Layout, lo: np.ndarray, hi: np.ndarray, size: int) -> np.ndarray:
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


def _cast_room(L: Layout, o, d, inv):
    """Exit distance t through the room box (the nearest plane ahead on each axis), the hit's normal
    axis (0 x, 1 y, 2 z) and its SURF_* id."""
    room = L.room.astype(np.float32)
    t_ax = [np.where(inv[a] > 0, room[a] - o[a], -o[a]) * inv[a] for a in range(3)]
    t = np.minimum(np.minimum(t_ax[0], t_ax[1]), t_ax[2])
    axis = np.where(t == t_ax[0], 0, np.where(t == t_ax[1], 1, 2)).astype(np.int8)
    surf = np.select([axis == 0, axis == 1], [np.where(inv[0] < 0, SURF_LEFT, SURF_RIGHT),
                                              np.where(inv[1] < 0, SURF_FLOOR, SURF_CEIL)],
                     np.where(inv[2] > 0, SURF_FAR, SURF_BACK)).astype(np.int8)
    return t, axis, surf


def _paint_decals(L: Layout, o, d, t, surf, label, mat) -> None:
    """Overwrite label / material where a decal covers the room-plane hit (in place, in layout order)."""
    px, py, pz = (o[a] + t * d[a] for a in range(3))
    wu = np.where((surf == SURF_LEFT) | (surf == SURF_RIGHT), pz, px)  # u along the wall / x on floors
    wv = np.where((surf == SURF_FLOOR) | (surf == SURF_CEIL), pz, py)  # v up / z on floors
    for s, u0, u1, v0, v1, lab, m in L.decals:
        inside = (surf == s) & (wu >= u0) & (wu < u1) & (wv >= v0) & (wv < v1)
        label[inside] = lab
        mat[inside] = m


def _cast_boxes(L: Layout, o, inv, size: int, t, axis, label, mat) -> None:
    """Slab test of every box inside its projected bounding rectangle; nearer hits overwrite (in place)."""
    if not L.box_lo:
        return
    lo, hi = np.array(L.box_lo, np.float32), np.array(L.box_hi, np.float32)
    rects = _project_bboxes(L, lo.astype(np.float64), hi.astype(np.float64), size)
    for b in range(len(lo)):
        r0, r1, c0, c1 = rects[b]
        if r1 <= r0 or c1 <= c0:
            continue
        win = (slice(r0, r1), slice(c0, c1))  # basic slices: views, so writes reach the full maps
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


def _albedo(L: Layout, p, axis, mat):
    """Texture colour (S,S,3) of every hit, and which hits are emissive (unlit)."""
    S = mat.shape[0]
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
        rgb[sel] = texture(m, u, v)
        if m["emissive"]:
            emissive[sel] = True
    return rgb, emissive


def _shading(L: Layout, p, d, axis, emissive):
    """Light reaching each hit (S,S): ambient + point light (Lambert, falloff) + directional light,
    modulated by a low-frequency field; 1 on emissive surfaces."""
    S = axis.shape[0]
    dsel = np.choose(axis, d)
    nsign = np.where(dsel > 0, -1.0, 1.0).astype(np.float32)  # face normals point back at the camera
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
    return np.where(emissive, 1.0, shade)


def _camera(L: Layout, img, noise_rng: np.random.Generator) -> np.ndarray:
    """Exposure, white balance, vignetting and sensor noise; then 8-bit quantization."""
    S = img.shape[0]
    exposure, wb, sigma, vignette = L.camera_fx
    c = (np.arange(S, dtype=np.float32) + 0.5) / S * 2 - 1
    r2 = c[None, :] ** 2 + c[:, None] ** 2
    img = img * (exposure * (1 - vignette * r2 / 2))[..., None] * wb.astype(np.float32)
    img = img + noise_rng.normal(0.0, sigma, img.shape).astype(np.float32)
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)


def _punch_label_holes(L: Layout, label) -> None:
    """Unannotated patches (as real label maps have): ellipses in normalized image coords -> background."""
    S = label.shape[0]
    yy, xx = (np.arange(S) + 0.5) / S, (np.arange(S) + 0.5) / S
    for cx, cy, rx, ry in L.holes:
        label[((xx[None, :] - cx) / rx) ** 2 + ((yy[:, None] - cy) / ry) ** 2 < 1] = BACKGROUND


def render_layout(L: Layout, size: int, noise_rng: np.random.Generator) -> Scene:
    """Rasterize a layout at size x size pixels; ``noise_rng`` draws the sensor noise."""
    S = int(size)
    d = _rays(L, S)
    o = L.cam_pos.astype(np.float32)
    # Sign-preserving guard against axis-parallel rays (1/0); the sign decides which plane is ahead.
    inv = [(1.0 / np.where(np.abs(x) < 1e-9, np.copysign(np.float32(1e-9), x), x)).astype(np.float32) for x in d]

    t, axis, surf = _cast_room(L, o, d, inv)
    label = _SURF_LABEL[surf]
    mat = L.surface_mat[surf].astype(np.int32)
    _paint_decals(L, o, d, t, surf, label, mat)
    _cast_boxes(L, o, inv, S, t, axis, label, mat)

    p = np.stack([o[a] + t * d[a] for a in range(3)], -1)  # (S,S,3) hit points
    rgb, emissive = _albedo(L, p, axis, mat)
    img = rgb * _shading(L, p, d, axis, emissive)[..., None]
    rgb8 = _camera(L, img, noise_rng)
    if L.holes:
        _punch_label_holes(L, label)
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
