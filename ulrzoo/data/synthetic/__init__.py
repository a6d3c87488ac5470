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

Modules, in dependency order:
    textures   procedural textures (TEX_* ids)          materials  palettes, material sampler
    layout     the Layout record, frames, free spots    furniture  furniture pieces (boxes)
    decals     windows, paintings, doors, lights        rooms      sample_layout: a whole room
    render     ray casting, shading: render_scene       dataset    SyntheticScenes (torch Dataset)
"""

from ulrzoo.data.synthetic.dataset import SPLIT_OFFSETS, SyntheticScenes
from ulrzoo.data.synthetic.layout import (
    BACKGROUND,
    BED,
    BOOKS,
    CEILING,
    CHAIR,
    FLOOR,
    FURNITURE,
    OBJECTS,
    PAINTING,
    SOFA,
    TABLE,
    TV,
    WALL,
    WINDOW,
    Layout,
)
from ulrzoo.data.synthetic.render import Scene, render_layout, render_scene
from ulrzoo.data.synthetic.rooms import sample_layout
from ulrzoo.data.synthetic.textures import (
    TEX_BOOKS,
    TEX_HSTRIPES,
    TEX_NOISE,
    TEX_OUTSIDE,
    TEX_PAINTING,
    TEX_PLAIN,
    TEX_PLANKS,
    TEX_SCREEN,
    TEX_STRIPES,
    TEX_TILES,
    TEX_WOOD,
)

__all__ = [
    "SPLIT_OFFSETS", "SyntheticScenes", "Scene", "render_scene", "render_layout", "sample_layout", "Layout",
    "BACKGROUND", "BED", "BOOKS", "CEILING", "CHAIR", "FLOOR", "FURNITURE", "OBJECTS", "PAINTING", "SOFA", "TABLE",
    "TV", "WALL", "WINDOW",
    "TEX_PLAIN", "TEX_NOISE", "TEX_WOOD", "TEX_STRIPES", "TEX_HSTRIPES", "TEX_TILES", "TEX_PLANKS", "TEX_PAINTING",
    "TEX_OUTSIDE", "TEX_SCREEN", "TEX_BOOKS",
]
