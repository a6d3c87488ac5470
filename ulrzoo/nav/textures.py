"""The world's surface textures, generated as PNG files (bytes) from a seed: no image assets to ship.

They are the world's materials (``World.textures()``: material name -> PNG bytes; MuJoCo loads them as
in-memory assets, another engine may sample them or take their mean colour). Each is a small
tileable pattern (planks, tiles, plaster, a ceiling grid) with per-world colours, so that floors, walls and
ceilings differ in texture as well as in colour (a segmenter cannot tell them apart by mean colour alone).
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

MATERIALS = ("floor", "wall", "ceiling")
SIZE = 128   # texels per side; repeated over the surface (texrepeat)


def _png(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8), mode="RGB").save(buf, format="PNG")
    return buf.getvalue()


def _noise(rng: np.random.Generator, scale: float) -> np.ndarray:
    """Smooth tileable noise in [-1, 1]: random low frequencies of a periodic grid."""
    y, x = np.mgrid[0:SIZE, 0:SIZE] / SIZE * 2 * np.pi
    out = np.zeros((SIZE, SIZE))
    for _ in range(6):
        fx, fy = rng.integers(1, 6, size=2)
        out += np.sin(fx * x + fy * y + rng.uniform(0, 2 * np.pi)) * rng.uniform(0.3, 1.0)
    out /= np.abs(out).max() + 1e-9
    return out * scale + rng.normal(0, scale * 0.4, size=out.shape)


def floor_png(rng: np.random.Generator) -> bytes:
    """Wooden planks or square tiles."""
    base = rng.uniform([110, 70, 40], [200, 150, 100]) if rng.random() < 0.6 else rng.uniform(120, 210, size=3)
    img = np.ones((SIZE, SIZE, 3)) * base
    img += _noise(rng, 12)[..., None]
    if rng.random() < 0.5:   # planks: dark seams every SIZE/4 rows, staggered ends
        rows = SIZE // 4
        img[::rows] *= 0.6
        for i in range(4):
            img[i * rows:(i + 1) * rows, (i * 37) % SIZE] *= 0.6
    else:                     # tiles: grout lines on a 4x4 grid
        img[::SIZE // 4] *= 0.75
        img[:, ::SIZE // 4] *= 0.75
    return _png(img)


def wall_png(rng: np.random.Generator) -> bytes:
    """Painted plaster: a light colour with faint mottling."""
    base = rng.uniform(150, 235, size=3)
    return _png(np.ones((SIZE, SIZE, 3)) * base + _noise(rng, 8)[..., None])


def ceiling_png(rng: np.random.Generator) -> bytes:
    """A near-white suspended ceiling with a panel grid."""
    img = np.ones((SIZE, SIZE, 3)) * rng.uniform(215, 250) + _noise(rng, 4)[..., None]
    img[::SIZE // 2] -= 40
    img[:, ::SIZE // 2] -= 40
    return _png(img)


def world_textures(seed: int) -> dict[str, bytes]:
    """{material: PNG bytes} of one world's floor, wall and ceiling textures (in this order: one random stream)."""
    rng = np.random.default_rng([int(seed), 77])
    return {"floor": floor_png(rng), "wall": wall_png(rng), "ceiling": ceiling_png(rng)}
