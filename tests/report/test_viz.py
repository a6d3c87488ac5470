"""The qualitative grid: shape, PNG on disk, exact palette colours in the panels, blocky 16x16 input."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.core.viz import grid_layout, qualitative_grid, save_image_atomic, upsample_nearest
from ulrzoo.data.classes import CLASS_NAMES, PALETTE

HR = 64


def _inputs(b: int = 2, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    lr = torch.rand(b, 3, 16, 16, generator=g)
    sr = torch.rand(b, 3, HR, HR, generator=g) * 1.4 - 0.2  # out of [0, 1] on purpose: must be clamped
    pred = torch.zeros(b, HR, HR, dtype=torch.long)
    pred[:, :, : HR // 2] = 4   # chair on the left half
    pred[:, :, HR // 2:] = 9    # sofa on the right half
    gt = torch.full((b, HR, HR), 12, dtype=torch.long)  # wall everywhere
    return lr, sr, pred, gt


def _panel(image: np.ndarray, rows: int, panel_px: int, row: int, col: int, title: bool = False,
           entries: int = len(CLASS_NAMES)) -> np.ndarray:
    y0, y1, x0, x1 = grid_layout(rows, panel_px, title=title, legend_entries=entries).boxes[(row, col)]
    return image[y0 + 2:y1 - 2, x0 + 2:x1 - 2]  # inset: the 1 px frame is not the image


def test_shape_dtype_and_layout_size():
    lr, sr, pred, gt = _inputs(3)
    image = qualitative_grid(lr, sr, pred, gt, max_rows=2, panel_px=64)
    layout = grid_layout(2, 64)
    assert image.dtype == np.uint8 and image.shape == (layout.height, layout.width, 3)
    more = qualitative_grid(lr, sr, pred, gt, max_rows=3, panel_px=64)
    assert more.shape[0] == grid_layout(3, 64).height > image.shape[0]


def test_png_written_atomically_and_identical(tmp_path):
    lr, sr, pred, gt = _inputs()
    path = tmp_path / "sub" / "grid.png"
    image = qualitative_grid(lr, sr, pred, gt, path=path, title="epoch 3")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (image.shape[1], image.shape[0])
        np.testing.assert_array_equal(np.asarray(im.convert("RGB")), image)
    assert os.listdir(path.parent) == ["grid.png"]  # no temp file left behind


def test_prediction_and_gt_panels_show_palette_colours():
    lr, sr, pred, gt = _inputs()
    image = qualitative_grid(lr, sr, pred, gt, panel_px=64)
    for row in range(2):
        p = _panel(image, 2, 64, row, 2)
        h, w = p.shape[:2]
        np.testing.assert_array_equal(p[h // 2, w // 4], PALETTE[4])
        np.testing.assert_array_equal(p[h // 2, 3 * w // 4], PALETTE[9])
        colours = {tuple(c) for c in p.reshape(-1, 3)}
        assert colours == {tuple(PALETTE[4]), tuple(PALETTE[9])}
        g = _panel(image, 2, 64, row, 3)
        assert {tuple(c) for c in g.reshape(-1, 3)} == {tuple(PALETTE[12])}


def test_lr_panel_is_nearest_upsampled_blocks():
    lr, sr, pred, gt = _inputs()
    image = qualitative_grid(lr, sr, pred, gt, panel_px=64)  # 16 -> 64: 4x4 blocks
    y0, y1, x0, x1 = grid_layout(2, 64).boxes[(1, 0)]
    panel = image[y0:y1, x0:x1].astype(int)
    expected = np.round(lr[1].permute(1, 2, 0).numpy() * 255).astype(int)
    expected = np.repeat(np.repeat(expected, 4, axis=0), 4, axis=1)
    inner = (slice(2, -2), slice(2, -2))  # the frame covers the outermost pixel
    np.testing.assert_array_equal(panel[inner], expected[inner])
    blocks = panel[4:60, 4:60].reshape(14, 4, 14, 4, 3)
    assert (blocks == blocks[:, :1, :, :1]).all()  # constant 4x4 blocks


def test_sr_panel_is_clamped():
    lr, sr, pred, gt = _inputs()
    sr[:] = 2.0  # far above 1: must show as white, not wrap around
    image = qualitative_grid(lr, sr, pred, gt, panel_px=64)
    assert (_panel(image, 2, 64, 0, 1) == 255).all()


def test_ignored_gt_pixels_are_white_and_in_legend():
    lr, sr, pred, gt = _inputs()
    gt[:, : HR // 2] = 255
    image = qualitative_grid(lr, sr, pred, gt, panel_px=64)
    layout = grid_layout(2, 64, legend_entries=len(CLASS_NAMES) + 1)
    assert image.shape[:2] == (layout.height, layout.width)
    g = _panel(image, 2, 64, 0, 3, entries=len(CLASS_NAMES) + 1)
    np.testing.assert_array_equal(g[5, g.shape[1] // 2], [255, 255, 255])
    np.testing.assert_array_equal(g[-5, g.shape[1] // 2], PALETTE[12])


def test_legend_contains_every_class_colour():
    lr, sr, pred, gt = _inputs()
    image = qualitative_grid(lr, sr, pred, gt, panel_px=64)
    legend = image[grid_layout(2, 64).legend_top:]
    colours = {tuple(c) for c in legend.reshape(-1, 3)}
    for i, colour in enumerate(PALETTE):
        assert tuple(colour) in colours, f"legend lacks the colour of class {i} {CLASS_NAMES[i]}"


def test_upsample_nearest_blocks():
    small = np.arange(6).reshape(2, 3)
    big = upsample_nearest(small, (4, 6))
    np.testing.assert_array_equal(big, np.repeat(np.repeat(small, 2, 0), 2, 1))


def test_bad_shapes_raise():
    lr, sr, pred, gt = _inputs()
    with pytest.raises(ValueError, match="lr"):
        qualitative_grid(lr[:, :1], sr, pred, gt)
    with pytest.raises(ValueError, match="argmax"):
        qualitative_grid(lr, sr, torch.zeros(2, 14, HR, HR), gt)
    with pytest.raises(ValueError, match="HR size"):
        qualitative_grid(lr, sr, pred[:, :32], gt)
    with pytest.raises(ValueError, match="batch"):
        qualitative_grid(lr[:1], sr, pred, gt)
    with pytest.raises(ValueError, match="integer"):
        qualitative_grid(lr, sr, pred.float(), gt)
    with pytest.raises(TypeError):
        qualitative_grid([1, 2], sr, pred, gt)


def test_save_image_atomic_roundtrip_and_errors(tmp_path):
    array = np.random.default_rng(0).integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    out = save_image_atomic(tmp_path / "x.png", array)
    with Image.open(out) as im:
        np.testing.assert_array_equal(np.asarray(im), array)
    with pytest.raises(ValueError, match="uint8"):
        save_image_atomic(tmp_path / "y.png", array.astype(np.float32))
    with pytest.raises(ValueError, match="suffix"):
        save_image_atomic(tmp_path / "y.notanimage", array)
    assert sorted(os.listdir(tmp_path)) == ["x.png"]
