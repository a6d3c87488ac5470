"""Procedural textures: how a material colours a surface point from its local in-plane coords.

A material (see :mod:`.materials`) names one of the texture ids below. Most textures mix the
material's second colour into its base colour by a pattern weight in [0,1]; a few (paintings,
the view through a window, screens, book spines) compute the colour directly.
"""

from __future__ import annotations

import numpy as np

TEX_PLAIN, TEX_NOISE, TEX_WOOD, TEX_STRIPES, TEX_HSTRIPES, TEX_TILES, TEX_PLANKS = range(7)
TEX_PAINTING, TEX_OUTSIDE, TEX_SCREEN, TEX_BOOKS = range(7, 11)


def noise2(u, v, freq, phase):
    """Smooth pseudo-noise in [0,1] from three rotated sinusoids (cheap, scale-consistent)."""
    f = freq
    n = (np.sin(f * (0.8 * u + 0.6 * v) + phase) + np.sin(1.7 * f * (-0.5 * u + 0.87 * v) + 2 * phase)
         + np.sin(2.9 * f * (0.3 * u - 0.95 * v) + 3 * phase)) / 3
    return 0.5 + 0.5 * n


def hash01(k):
    """Deterministic per-integer pseudo-random values in [0,1)."""
    return np.modf(np.abs(np.sin(k * 12.9898 + 78.233) * 43758.5453))[0]


# --- patterns: the weight of the second colour over the base colour ---------------------------
def _noise(m, u, v):
    return m["amp"] * noise2(u, v, m["freq"], m["phase"])


def _wood(m, u, v):
    ph = m["phase"]
    return m["amp"] * (0.5 + 0.5 * np.sin(m["freq"] * (v + 0.05 * np.sin(3.1 * u + ph) + 0.02 * np.sin(13 * u))))


def _stripes(m, u, v):
    return m["amp"] * (np.sin(m["freq"] * u + m["phase"]) > 0)


def _hstripes(m, u, v):
    return m["amp"] * (np.sin(m["freq"] * v + m["phase"]) > 0)


def _tiles(m, u, v):
    f = m["freq"]
    return m["amp"] * ((np.modf(np.abs(u * f))[0] < 0.05) | (np.modf(np.abs(v * f))[0] < 0.05))


def _planks(m, u, v):
    k = np.floor(v * m["freq"])  # plank index along v; each plank gets its own brightness
    grain = 0.5 + 0.5 * np.sin(60 * (v + 0.03 * np.sin(4 * u + k)))
    return m["amp"] * (0.6 * hash01(k + m["phase"]) + 0.4 * grain)


_PATTERNS = {TEX_NOISE: _noise, TEX_WOOD: _wood, TEX_STRIPES: _stripes, TEX_HSTRIPES: _hstripes,
             TEX_TILES: _tiles, TEX_PLANKS: _planks}


# --- textures that compute the colour directly -----------------------------------------------
def _painting(m, u, v):
    f, ph = m["freq"], m["phase"]
    a = noise2(u, v, f, ph)[..., None]
    b = noise2(v + 3.1, u, 0.7 * f, 2 * ph)[..., None]
    return m["base"] * (1 - a) * (1 - b) + m["col2"] * a + m["col3"] * (1 - a) * b


def _outside(m, u, v):
    """u,v in [0,1] over the glass: sky above a horizon, ground below, frame bars between panes."""
    base, c2, c3, f, ph = m["base"], m["col2"], m["col3"], m["freq"], m["phase"]
    horizon = 0.25 + 0.25 * (np.sin(ph) + 1) / 2
    t = np.clip((v - horizon) / (1 - horizon), 0, 1)[..., None]
    col = np.where((v < horizon)[..., None], c3 * (0.8 + 0.2 * noise2(u, v, 20, ph))[..., None],
                   base * (0.85 + 0.15 * t))
    bars = (np.abs(np.modf(u * f)[0]) < 0.03) | (np.abs(np.modf(u * f)[0]) > 0.97) | (np.abs(v - 0.5) < 0.02)
    return np.where(bars[..., None], c2, col)


def _screen(m, u, v):
    """Dark glass with a reflection streak, or content (col3) when the screen is on (emissive)."""
    if m["emissive"]:
        a = noise2(u, v, 6, m["phase"])[..., None]
        return m["col3"] * (0.5 + a) * 0.8 + 0.1
    s = 0.5 + 0.5 * np.sin(2.0 * (u + v) + m["phase"])
    return m["base"][None] + (0.12 * s)[..., None]


def _books(m, u, v):
    """Spines along u with irregular widths, three colours, dark gaps between them."""
    ph = m["phase"]
    x = u * m["freq"] + 0.4 * np.sin(u * m["freq"] * 0.7 + ph)
    k = np.floor(x)
    h = hash01(k + ph)
    col = np.where((h < 0.33)[..., None], m["base"], np.where((h < 0.66)[..., None], m["col2"], m["col3"]))
    col = col * (0.75 + 0.35 * hash01(k * 1.7 + 3.0))[..., None]
    gap = np.modf(x)[0] < 0.08
    return np.where(gap[..., None], col * 0.35, col)


_DIRECT = {TEX_PAINTING: _painting, TEX_OUTSIDE: _outside, TEX_SCREEN: _screen, TEX_BOOKS: _books}


def texture(m: dict, u, v):
    """Colour (n,3) of material ``m`` at local in-plane coords (u,v) (n,); v points up on walls."""
    tex = m["tex"]
    if tex == TEX_PLAIN:
        return np.broadcast_to(m["base"], u.shape + (3,))
    if tex in _DIRECT:
        return _DIRECT[tex](m, u, v)
    if tex not in _PATTERNS:
        raise ValueError(f"texture: unknown texture id {tex}; valid ids are 0..{TEX_BOOKS} (see TEX_* in "
                         f"{__name__})")
    p = _PATTERNS[tex](m, u, v)
    return m["base"] * (1 - p[..., None]) + m["col2"] * p[..., None]
