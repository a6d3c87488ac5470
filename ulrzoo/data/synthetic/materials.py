"""Materials of the synthetic scenes: colour palettes and the sampler that registers materials.

Each palette is a list of colour modes (RGB in [0,1]); a material picks one mode, jitters it and
pairs it with a texture (:mod:`.textures`). Modes are shared across classes on purpose (wood,
white, grey) so that colour alone does not tell the classes apart.
"""

from __future__ import annotations

import numpy as np

from ulrzoo.data.synthetic.textures import TEX_NOISE, TEX_PLAIN, TEX_PLANKS, TEX_STRIPES, TEX_TILES, TEX_WOOD

_WOOD = [(0.55, 0.38, 0.22), (0.70, 0.55, 0.36), (0.38, 0.25, 0.15), (0.80, 0.68, 0.50)]
_WHITE = [(0.88, 0.87, 0.84), (0.80, 0.80, 0.78)]
_GREY = [(0.55, 0.55, 0.55), (0.35, 0.35, 0.37), (0.68, 0.67, 0.65)]
_DARK = [(0.12, 0.12, 0.13), (0.20, 0.18, 0.17)]
_FABRIC = [(0.30, 0.36, 0.55), (0.58, 0.20, 0.20), (0.30, 0.48, 0.32), (0.72, 0.64, 0.50),
           (0.60, 0.55, 0.60), (0.75, 0.55, 0.30)]
_PASTEL = [(0.82, 0.74, 0.62), (0.66, 0.73, 0.80), (0.72, 0.78, 0.66), (0.88, 0.82, 0.62)]
_VIVID = [(0.80, 0.15, 0.12), (0.15, 0.30, 0.70), (0.15, 0.55, 0.25), (0.90, 0.75, 0.15),
          (0.90, 0.90, 0.88), (0.10, 0.10, 0.10), (0.55, 0.25, 0.55), (0.85, 0.45, 0.15)]

PALETTES: dict[str, list[tuple[float, float, float]]] = {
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


class MaterialSampler:
    """Draws materials from ``rng`` and appends them to ``mats``; each method returns the new material's id.

    A material is a dict: ``base``/``col2``/``col3`` colours, ``tex`` (a TEX_* id), ``amp``, ``freq``,
    ``phase`` (texture parameters), ``emissive`` (unlit), ``origin``/``scale`` (its texture frame).
    """

    def __init__(self, rng: np.random.Generator, mats: list[dict]) -> None:
        self.rng = rng
        self.mats = mats

    def colour(self, palette: str, spread: float = 0.06) -> np.ndarray:
        """A colour drawn around one of the palette's modes (brightness and per-channel jitter)."""
        if palette not in PALETTES:
            raise KeyError(f"MaterialSampler.colour: unknown palette {palette!r}; known: {', '.join(PALETTES)}")
        modes = PALETTES[palette]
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
            col2 = base * (0.55 + 0.3 * self.rng.random())  # a darker shade of the base colour
        self.mats.append(dict(
            base=base, col2=np.asarray(col2, float), col3=base if col3 is None else np.asarray(col3, float),
            tex=tex, amp=amp, freq=freq, phase=2 * np.pi * self.rng.random(), emissive=emissive,
            origin=np.asarray(origin, float), scale=np.asarray(scale, float)))
        return len(self.mats) - 1

    def surface(self, palette: str) -> int:
        """A room surface ("wall", "floor", "ceiling"): planks / tiles / mottled floors, some striped walls."""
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
        """Textiles: striped a quarter of the time, else mottled."""
        r = self.rng.random()
        if r < 0.25:
            return self.material(palette, TEX_STRIPES, amp=self.rng.uniform(0.2, 0.5), freq=self.rng.uniform(15, 50))
        return self.material(palette, TEX_NOISE, amp=self.rng.uniform(0.05, 0.25), freq=self.rng.uniform(8, 30))
