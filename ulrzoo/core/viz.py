"""Qualitative grid: 16x16 input | SR output | prediction | ground truth, one row per sample, with a legend.

Rendered off-screen with matplotlib's Agg canvas (no display, no pyplot global state). Every panel is
resized in numpy to exactly ``panel_px`` pixels and drawn at exactly that many screen pixels with
nearest interpolation, so label colours in the returned image are the exact palette colours and
the 16x16 input stays visibly blocky.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from PIL import Image

from ulrzoo.core.io import atomic_write
from ulrzoo.data.classes import CLASS_NAMES, NUM_CLASSES, PALETTE, colorize

__all__ = ["COLUMN_TITLES", "GridLayout", "grid_layout", "qualitative_grid", "save_image_atomic",
           "upsample_nearest"]

COLUMN_TITLES: tuple[str, ...] = ("16x16 input", "SR output", "prediction", "ground truth")

_DPI = 100
_PAD = 8          # px between panels and around the grid
_COL_TITLE = 26   # px above the first row for the column titles
_TITLE = 34       # px for the optional figure title
_LEGEND_ROW = 22  # px per legend row
_LEGEND_ENTRY = 118  # px budgeted per legend entry (patch + longest class name)


@dataclass(frozen=True)
class GridLayout:
    """Pixel geometry of a grid: figure size and, per (row, column), the panel box (y0, y1, x0, x1)."""

    width: int
    height: int
    legend_cols: int
    legend_top: int
    boxes: dict[tuple[int, int], tuple[int, int, int, int]]


def grid_layout(rows: int, panel_px: int, title: bool = False, legend_entries: int = NUM_CLASSES) -> GridLayout:
    """Where every panel lands in the rendered image (row-major, top-left origin, end-exclusive)."""
    cols = len(COLUMN_TITLES)
    width = _PAD + cols * (panel_px + _PAD)
    legend_cols = max(1, min(legend_entries, (width - 2 * _PAD) // _LEGEND_ENTRY))
    legend_rows = math.ceil(legend_entries / legend_cols)
    top = (_TITLE if title else 0) + _COL_TITLE
    legend_top = top + rows * (panel_px + _PAD)
    height = legend_top + legend_rows * _LEGEND_ROW + 2 * _PAD
    boxes = {}
    for r in range(rows):
        for c in range(cols):
            y0 = top + r * (panel_px + _PAD)
            x0 = _PAD + c * (panel_px + _PAD)
            boxes[(r, c)] = (y0, y0 + panel_px, x0, x0 + panel_px)
    return GridLayout(width, height, legend_cols, legend_top, boxes)


def upsample_nearest(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an (h, w[, ...]) array to (H, W): output (i, j) takes input
    (floor(i*h/H), floor(j*w/W)), so an integer factor k gives exact k x k constant blocks."""
    h, w = image.shape[:2]
    out_h, out_w = size
    rows = (np.arange(out_h) * h) // out_h
    cols = (np.arange(out_w) * w) // out_w
    return image[rows][:, cols]


def _to_numpy(x: torch.Tensor | np.ndarray, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().float().cpu().numpy() if x.is_floating_point() else x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return x
    raise TypeError(f"qualitative_grid: {name} must be a torch.Tensor or numpy array, got {type(x).__name__}")


def _validate(lr: np.ndarray, sr: np.ndarray, pred: np.ndarray, gt: np.ndarray) -> None:
    for name, arr in (("lr", lr), ("sr", sr)):
        if arr.ndim != 4 or arr.shape[1] != 3:
            raise ValueError(f"qualitative_grid: {name} must be (B, 3, H, W) RGB in [0, 1], got shape {arr.shape}")
    for name, arr in (("pred", pred), ("gt", gt)):
        if arr.ndim != 3:
            raise ValueError(f"qualitative_grid: {name} must be (B, H, W) class ids, got shape {arr.shape}"
                             + (" (pass logits.argmax(1))" if arr.ndim == 4 else ""))
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"qualitative_grid: {name} must hold integer class ids, got dtype {arr.dtype}")
    batch = {"lr": lr.shape[0], "sr": sr.shape[0], "pred": pred.shape[0], "gt": gt.shape[0]}
    if len(set(batch.values())) != 1 or lr.shape[0] == 0:
        raise ValueError(f"qualitative_grid: batch sizes differ or are zero: {batch}")
    hr = gt.shape[1:]
    if pred.shape[1:] != hr or sr.shape[2] > hr[0] or sr.shape[3] > hr[1]:
        raise ValueError(f"qualitative_grid: sr is {sr.shape[2]}x{sr.shape[3]}, pred {pred.shape[1]}x{pred.shape[2]} "
                         f"and gt {hr[0]}x{hr[1]}; pred and gt must share the HR size, sr may be smaller "
                         "(a native-16x16 generator, sr=rrdb_native)")
    if lr.shape[2] > hr[0] or lr.shape[3] > hr[1]:
        raise ValueError(f"qualitative_grid: lr ({lr.shape[2]}x{lr.shape[3]}) is larger than the HR size "
                         f"({hr[0]}x{hr[1]}); pass the low-resolution input as lr")


def _rgb_uint8(chw: np.ndarray) -> np.ndarray:
    hwc = np.clip(np.nan_to_num(chw.transpose(1, 2, 0), nan=0.0), 0.0, 1.0)
    return np.round(hwc * 255.0).astype(np.uint8)


def _fit_panel(image: np.ndarray, panel_px: int, smooth: bool) -> np.ndarray:
    """Resize an (H, W, 3) uint8 panel to panel_px; smooth (antialiased) for photos, nearest for labels."""
    if image.shape[:2] == (panel_px, panel_px):
        return image
    if smooth:
        return np.asarray(Image.fromarray(image).resize((panel_px, panel_px), Image.Resampling.LANCZOS))
    return upsample_nearest(image, (panel_px, panel_px))


def qualitative_grid(
    lr: torch.Tensor | np.ndarray,
    sr: torch.Tensor | np.ndarray,
    pred: torch.Tensor | np.ndarray,
    gt: torch.Tensor | np.ndarray,
    path: str | os.PathLike | None = None,
    max_rows: int = 4,
    ignore_index: int = 255,
    title: str | None = None,
    panel_px: int | None = None,
) -> np.ndarray:
    """Render the qualitative figure and return it as an (H, W, 3) uint8 RGB array.

    Args:
        lr: (B, 3, h, w) ULR input in [0, 1], shown nearest-upsampled to the HR size.
        sr: (B, 3, H, W) SR output in [0, 1] (clamped).
        pred, gt: (B, H, W) integer class ids; ``ignore_index`` pixels are drawn white.
        path: if given, the PNG is written atomically there (temp file + os.replace).
        max_rows: at most this many samples (the first ones) are drawn.
        title: optional figure title.
        panel_px: on-screen size of every panel; default the HR size clamped to [128, 256].

    Columns: "16x16 input" (the actual lr size), "SR output", "prediction", "ground truth"; below them a legend of
    every class name with its palette colour (plus "ignored" when gt has ignored pixels).
    """
    lr_np, sr_np = _to_numpy(lr, "lr"), _to_numpy(sr, "sr")
    pred_np, gt_np = _to_numpy(pred, "pred"), _to_numpy(gt, "gt")
    _validate(lr_np, sr_np, pred_np, gt_np)
    if int(max_rows) < 1:
        raise ValueError(f"qualitative_grid: max_rows must be >= 1, got {max_rows}")
    hr_size = (gt_np.shape[1], gt_np.shape[2])   # the SR panel may be smaller (sr=rrdb_native): fitted below
    # Default: the HR size, kept within [128, 256] px so titles fit and big maps stay small.
    panel = int(panel_px) if panel_px is not None else min(max(max(hr_size), 128), 256)
    if panel < 16:
        raise ValueError(f"qualitative_grid: panel_px must be >= 16, got {panel}")
    rows = min(lr_np.shape[0], int(max_rows))

    gt_shown = gt_np[:rows]
    has_ignored = bool((gt_shown == ignore_index).any())
    handles = [Patch(facecolor=PALETTE[i] / 255.0, edgecolor="0.35", label=f"{i} {name}")
               for i, name in enumerate(CLASS_NAMES)]
    if has_ignored:
        handles.append(Patch(facecolor="white", edgecolor="0.35", label=f"ignored ({ignore_index})"))
    layout = grid_layout(rows, panel, title=title is not None, legend_entries=len(handles))

    # The input column names the real input size ("16x16 input" at the paper's setting).
    column_titles = (f"{lr_np.shape[2]}x{lr_np.shape[3]} input",) + COLUMN_TITLES[1:]
    title_pt = min(11.0, max(6.0, panel / 9.0))  # column titles must not run into each other
    fig = Figure(figsize=(layout.width / _DPI, layout.height / _DPI), dpi=_DPI, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    for r in range(rows):
        lr_up = upsample_nearest(_rgb_uint8(lr_np[r]), hr_size)
        panels = (
            _fit_panel(lr_up, panel, smooth=False),
            _fit_panel(_rgb_uint8(sr_np[r]), panel, smooth=True),
            _fit_panel(colorize(pred_np[r], ignore_index), panel, smooth=False),
            _fit_panel(colorize(gt_np[r], ignore_index), panel, smooth=False),
        )
        for c, image in enumerate(panels):
            y0, y1, x0, x1 = layout.boxes[(r, c)]
            # Axes rect in figure fractions, origin bottom-left.
            ax = fig.add_axes((x0 / layout.width, 1.0 - y1 / layout.height,
                               (x1 - x0) / layout.width, (y1 - y0) / layout.height))
            ax.imshow(image, interpolation="nearest", resample=False, aspect="auto")
            # A thin frame instead of no axes: white (ignored) pixels must not melt into the page.
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_edgecolor("0.6")
                spine.set_linewidth(0.6)
            if r == 0:
                ax.set_title(column_titles[c], fontsize=title_pt, pad=5)
    if title is not None:
        fig.text(0.5, 1.0 - (_TITLE / 2) / layout.height, title, ha="center", va="center",
                 fontsize=13, fontweight="bold")
    fig.legend(handles=handles, loc="upper center", ncol=layout.legend_cols, fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 1.0 - (layout.legend_top + _PAD / 2) / layout.height),
               handlelength=1.4, handleheight=1.1, columnspacing=1.0, borderaxespad=0.0)
    canvas.draw()
    rendered = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    if path is not None:
        save_image_atomic(path, rendered)
    return rendered


def save_image_atomic(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Write an (H, W, 3) or (H, W) uint8 array as an image (format from the suffix, e.g. .png), atomically."""
    array = np.asarray(array)
    if array.dtype != np.uint8 or array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] not in (3, 4)):
        raise ValueError(f"save_image_atomic: expected an (H, W), (H, W, 3) or (H, W, 4) uint8 array, "
                         f"got dtype {array.dtype} shape {array.shape}")
    target = Path(path)
    suffix = target.suffix.lower() or ".png"
    fmt = Image.registered_extensions().get(suffix)
    if fmt is None:
        raise ValueError(f"save_image_atomic: unknown image suffix {target.suffix!r} in {target} (use .png)")
    atomic_write(target, lambda handle: Image.fromarray(array).save(handle, format=fmt))
    return target
