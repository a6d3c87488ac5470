"""Label spaces of the real datasets and the one lookup table that maps them to the paper's 14 classes.

SUN RGB-D's 37 classes are NYU-40 ids 1..37, so a single NYU-40 -> 13 table (Couprie et al.'s
13-class grouping, as published with the NYUv2 toolbox) serves both datasets. The 13-class ids
are in the paper's order 1..13, and "unlabeled" (0) becomes the paper's class 0, background.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ulrzoo.data.classes import NUM_CLASSES

# Index = NYU-40 id (0 = unlabeled), value = 13-class id = the paper's class id (0 = background).
NYU40_TO_13: tuple[int, ...] = (
    0, 12, 5, 6, 1, 4, 9, 10, 12, 13, 6, 8, 6, 13, 10, 6, 13, 6, 7, 7, 5,
    7, 3, 2, 6, 11, 7, 7, 7, 7, 7, 7, 6, 7, 7, 7, 7, 7, 7, 6, 7,
)
SUN37_TO_13: tuple[int, ...] = NYU40_TO_13[:38]   # SUN RGB-D ids 0..37 are NYU-40 ids 0..37

# The label spaces a user's label PNGs may be in, and the table that takes each to the paper's 14.
LABEL_MAPS: dict[str, tuple[int, ...]] = {
    "paper14": tuple(range(NUM_CLASSES)),   # already 0 background + the 13 classes
    "nyu13": tuple(range(NUM_CLASSES)),     # NYU 13-class ids 0..13 (0 unlabeled) are the paper's ids
    "nyu40": NYU40_TO_13,
    "sun37": SUN37_TO_13,
}


class LabelValueError(ValueError):
    """A label map holds values the chosen label space does not define."""


def lookup_table(label_map: str | Sequence[int]) -> np.ndarray:
    """The uint8 lookup array for a label-space name in :data:`LABEL_MAPS` or an explicit table.

    An explicit table is a sequence whose entry ``i`` is the paper's class of source value ``i``;
    255 marks a source value to ignore.
    """
    if isinstance(label_map, str):
        if label_map not in LABEL_MAPS:
            raise ValueError(f"unknown label_map {label_map!r}; use one of {sorted(LABEL_MAPS)} "
                             "or an explicit list (entry i = the paper's class of source value i)")
        table = LABEL_MAPS[label_map]
    else:
        table = tuple(int(v) for v in label_map)
    arr = np.asarray(table, dtype=np.int64)
    bad = arr[(arr != 255) & ((arr < 0) | (arr >= NUM_CLASSES))]
    if arr.ndim != 1 or arr.size == 0 or bad.size:
        raise ValueError(f"label_map table must list classes in 0..{NUM_CLASSES - 1} (or 255 = ignore); "
                         f"got {list(table)[:12]}...")
    return arr.astype(np.uint8)


def map_labels(label: np.ndarray, label_map: str | Sequence[int], where: str = "label") -> np.ndarray:
    """Map a source label array to the paper's 14 classes (uint8), refusing values outside the table.

    Raises:
        LabelValueError: ``label`` holds values the table does not cover; the message names ``where``
            and the offending values.
    """
    table = lookup_table(label_map)
    label = np.asarray(label)
    if not np.issubdtype(label.dtype, np.integer):
        if not np.all(np.equal(np.mod(label, 1), 0)):
            raise LabelValueError(f"{where}: label values must be integers, got dtype {label.dtype} "
                                  "with fractional values")
        label = label.astype(np.int64)
    outside = np.unique(label[(label < 0) | (label >= table.size)])
    if outside.size:
        name = label_map if isinstance(label_map, str) else "the given table"
        raise LabelValueError(f"{where}: values {outside[:10].tolist()} are outside label_map {name} "
                              f"(valid 0..{table.size - 1}); pick the label_map the files are in "
                              f"({', '.join(sorted(LABEL_MAPS))})")
    return table[label]
