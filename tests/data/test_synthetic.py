"""The embedded synthetic dataset: determinism, geometry, class coverage and learnability."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.ensemble import ExtraTreesClassifier

from ulrzoo.data.classes import CLASS_INDEX, NUM_CLASSES
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.synthetic import SPLIT_OFFSETS, Scene, SyntheticScenes, render_layout, render_scene, sample_layout
from ulrzoo.data.synthetic.layout import SURF_FAR, SURF_LEFT, SURF_RIGHT, Layout, Placement
from ulrzoo.data.synthetic.textures import TEX_PLAIN, texture


def test_render_is_deterministic_and_index_dependent():
    a, b = render_scene(0, 5, 48), render_scene(0, 5, 48)
    for field in ("rgb", "label", "depth"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    c, d = render_scene(0, 6, 48), render_scene(1, 5, 48)
    assert not np.array_equal(a.rgb, c.rgb) and not np.array_equal(a.label, c.label)
    assert not np.array_equal(a.rgb, d.rgb)


@pytest.mark.parametrize("size", [1, 17, 64])
def test_scene_shapes_dtypes_ranges(size):
    sc = render_scene(3, 11, size)
    assert isinstance(sc, Scene)
    assert sc.rgb.shape == (size, size, 3) and sc.rgb.dtype == np.uint8
    assert sc.label.shape == (size, size) and sc.label.dtype == np.uint8
    assert sc.depth.shape == (size, size) and sc.depth.dtype == np.float32
    assert sc.label.max() < NUM_CLASSES
    assert np.isfinite(sc.depth).all() and (sc.depth > 0).all()


def test_depth_is_bounded_by_the_room():
    # z-depth of any visible point is at most the distance to the farthest room corner (< 13 m here).
    depths = np.concatenate([render_scene(0, i, 32).depth.ravel() for i in range(20)])
    assert depths.min() > 0.0 and depths.max() < np.sqrt(6.0**2 + 3.1**2 + 7.0**2)


def test_same_layout_at_every_size():
    # Pixel (i, j) of a 32px render and pixel (3i+1, 3j+1) of a 96px render look along the same ray.
    small, big = render_scene(0, 42, 32), render_scene(0, 42, 96)
    centre = big.label[1::3, 1::3]
    assert (small.label == centre).mean() > 0.995
    np.testing.assert_allclose(small.depth, big.depth[1::3, 1::3], rtol=1e-3)


def test_all_classes_occur_and_depth_is_valid_over_many_scenes():
    seen = np.zeros(NUM_CLASSES, dtype=np.int64)
    for i in range(200):
        sc = render_scene(0, i, 64)
        seen += np.bincount(sc.label.ravel(), minlength=NUM_CLASSES)
        assert np.isfinite(sc.depth).all() and sc.depth.min() > 0
    assert (seen > 0).all(), f"classes never rendered: {np.flatnonzero(seen == 0).tolist()}"
    share = seen / seen.sum()
    assert share.max() < 0.5  # no single class dominates the pixels


def test_colour_alone_does_not_separate_classes():
    # Nearest-class-mean colour classifier fitted on train scenes, scored on other scenes' pixels.
    def pixels(offset):
        scenes = [render_scene(0, offset + i, 48) for i in range(40)]
        return (np.concatenate([s.rgb.reshape(-1, 3) for s in scenes]).astype(np.float64),
                np.concatenate([s.label.ravel() for s in scenes]))

    xtr, ytr = pixels(0)
    xte, yte = pixels(SPLIT_OFFSETS["test"])
    classes = np.unique(ytr)
    means = np.stack([xtr[ytr == c].mean(0) for c in classes])
    pred = classes[((xte[:, None, :] - means[None]) ** 2).sum(-1).argmin(1)]
    assert (pred == yte).mean() < 0.7


def _cell_labels(label: np.ndarray, grid: int) -> np.ndarray:
    """Majority class of each (S/grid)^2 block (ties -> lowest id)."""
    s = label.shape[0] // grid
    blocks = label.reshape(grid, s, grid, s).transpose(0, 2, 1, 3).reshape(grid, grid, -1)
    counts = (blocks[..., None] == np.arange(NUM_CLASSES)).sum(2)
    return counts.argmax(-1)


def _cell_features(lr: np.ndarray, grid: int) -> np.ndarray:
    """Per cell: its LR neighbourhood colours, its position (one-hot row/col), the image's row means."""
    n, _, h, _ = lr.shape
    step = h // grid
    padded = np.pad(lr, ((0, 0), (0, 0), (step, step), (step, step)), mode="edge")
    row_means = lr.mean(axis=3).reshape(n, -1)
    feats = []
    for gi in range(grid):
        for gj in range(grid):
            patch = padded[:, :, gi * step:gi * step + 3 * step, gj * step:gj * step + 3 * step].reshape(n, -1)
            pos = np.zeros((n, 2 * grid))
            pos[:, gi], pos[:, grid + gj] = 1, 1
            feats.append(np.concatenate([patch, pos, row_means], 1))
    return np.stack(feats, 1).reshape(n * grid * grid, -1)


def test_location_prior_is_beaten_from_16px_inputs_but_task_is_not_trivial():
    grid, deg = 8, Degradation(16, "bicubic")

    def split(offset, n):
        lrs, cells = [], []
        for i in range(n):
            sc = render_scene(0, offset + i, 64)
            hr = torch.from_numpy(sc.rgb).permute(2, 0, 1).float() / 255
            lrs.append(deg(hr).numpy())
            cells.append(_cell_labels(sc.label, grid))
        return np.stack(lrs), np.stack(cells)

    lr_tr, y_tr = split(0, 300)
    lr_te, y_te = split(SPLIT_OFFSETS["test"], 100)
    counts = (y_tr[..., None] == np.arange(NUM_CLASSES)).sum(0)
    prior = counts.argmax(-1)
    prior_acc = (y_te == prior).mean()

    model = ExtraTreesClassifier(n_estimators=60, min_samples_leaf=3, n_jobs=2, random_state=0)
    model.fit(_cell_features(lr_tr, grid), y_tr.reshape(-1))
    acc = (model.predict(_cell_features(lr_te, grid)).reshape(y_te.shape) == y_te).mean()
    assert prior_acc < 0.7, f"location prior alone gets {prior_acc:.3f}: the task is too easy"
    assert acc > prior_acc + 0.04, f"16px model {acc:.3f} vs location prior {prior_acc:.3f}"
    assert acc < 0.9, f"a shallow model gets {acc:.3f}: the task is too easy"


# --- the torch dataset ---------------------------------------------------------------------
def test_dataset_items():
    deg = Degradation(8, "bicubic")
    ds = SyntheticScenes("val", num=3, hr_size=32, degradation=deg, seed=0)
    assert len(ds) == 3
    item = ds[2]
    assert set(item) == {"hr", "lr", "label", "name"}
    assert item["hr"].shape == (3, 32, 32) and item["hr"].dtype == torch.float32
    assert item["lr"].shape == (3, 8, 8) and item["lr"].dtype == torch.float32
    assert item["label"].shape == (32, 32) and item["label"].dtype == torch.int64
    assert item["name"] == "synthetic-val-000002"
    assert 0 <= item["hr"].min() and item["hr"].max() <= 1
    sc = render_scene(0, SPLIT_OFFSETS["val"] + 2, 32)
    np.testing.assert_array_equal(item["hr"].permute(1, 2, 0).numpy(), sc.rgb / np.float32(255))
    np.testing.assert_array_equal(item["label"].numpy(), sc.label)
    torch.testing.assert_close(item["lr"], deg(item["hr"]), rtol=0, atol=0)
    lr255 = item["lr"].numpy() * 255
    np.testing.assert_allclose(lr255, np.round(lr255), atol=1e-4)
    assert ds[-1]["name"] == item["name"]
    with pytest.raises(IndexError):
        ds[3]


def test_dataset_cache_keeps_rendered_scenes():
    deg = Degradation(8)
    cached = SyntheticScenes("train", num=2, hr_size=16, degradation=deg)
    first = cached[1]
    assert 1 in cached._store and cached.scene(1) is cached.scene(1)
    torch.testing.assert_close(cached[1]["hr"], first["hr"], rtol=0, atol=0)
    uncached = SyntheticScenes("train", num=2, hr_size=16, degradation=deg, cache=False)
    torch.testing.assert_close(uncached[1]["hr"], first["hr"], rtol=0, atol=0)
    assert not uncached._store


def test_splits_are_disjoint():
    deg = Degradation(8)
    ranges = {}
    for split in ("train", "val", "test"):
        ds = SyntheticScenes(split, num=1000, hr_size=16, degradation=deg)
        ranges[split] = set(ds.scene_index(i) for i in range(len(ds)))
    assert not (ranges["train"] & ranges["val"]) and not (ranges["train"] & ranges["test"])
    assert not (ranges["val"] & ranges["test"])
    a = SyntheticScenes("train", 1, 24, deg)[0]
    b = SyntheticScenes("test", 1, 24, deg)[0]
    assert not torch.equal(a["hr"], b["hr"])


def test_dataset_bad_arguments():
    deg = Degradation(8)
    with pytest.raises(ValueError, match="unknown split"):
        SyntheticScenes("training", 2, 16, deg)
    with pytest.raises(ValueError, match="hr_size"):
        SyntheticScenes("train", 2, 0, deg)
    with pytest.raises(ValueError, match="non-negative"):
        render_scene(0, -1, 16)


def test_dataset_is_deterministic_across_constructions_with_depth():
    deg = Degradation(8, "bicubic")
    a = SyntheticScenes("test", num=4, hr_size=32, degradation=deg, seed=2, with_depth=True)
    b = SyntheticScenes("test", num=4, hr_size=32, degradation=deg, seed=2, with_depth=True, cache=False)
    for i in (3, 0, 2):  # out of order: an item does not depend on what was rendered before it
        x, y = a[i], b[i]
        assert set(x) == {"hr", "lr", "label", "name", "depth_hr", "depth_lr"}
        for key in ("hr", "lr", "label", "depth_hr", "depth_lr"):
            torch.testing.assert_close(x[key], y[key], rtol=0, atol=0)
        assert x["depth_hr"].shape == (1, 32, 32) and x["depth_lr"].shape == (1, 8, 8)
        # depth_hr is metres / depth_range on a 16-bit grid: within half a level of the rendered depth
        metres = render_scene(2, SPLIT_OFFSETS["test"] + i, 32).depth
        np.testing.assert_allclose(x["depth_hr"][0].numpy() * 10.0, metres, rtol=0, atol=10.0 / 65535 / 2 + 1e-6)
        assert 0 <= int(x["label"].min()) and int(x["label"].max()) <= 13


# --- geometry and rendering against hand computations ---------------------------------------
def _flat_material(rgb255):
    """A plain, unlit-looking material: with ambient 1 and no other light its pixels are exactly rgb255."""
    base = np.array(rgb255, float) / 255
    return dict(base=base, col2=base, col3=base, tex=TEX_PLAIN, amp=0.0, freq=1.0, phase=0.0, emissive=False,
                origin=np.zeros(3), scale=np.ones(3))


def _axis_camera_room(W=4.0, H=3.0, D=6.0, z_cam=1.0, fov_deg=60.0):
    """A room with the camera at the centre of the W x H cross-section, looking straight down +z, flat light."""
    L = Layout(room=np.array([W, H, D]), cam_pos=np.array([W / 2, H / 2, z_cam]), cam_axes=np.eye(3),
               tan_half_fov=float(np.tan(np.radians(fov_deg) / 2)), surface_mat=np.array([0, 0, 0, 0, 1, 2]))
    L.mats = [_flat_material((200, 190, 180)), _flat_material((90, 60, 30)), _flat_material((240, 240, 240))]
    L.light_pos, L.light_dir = np.array([W / 2, H - 0.2, D / 2]), np.array([0.0, 1.0, 0.0])
    L.lighting = (1.0, 0.0, 1.0, 0.0)                 # ambient only
    L.field_waves = np.zeros((0, 5))
    L.camera_fx = (1.0, np.ones(3), 0.0, 0.0)         # no exposure change, white balance, noise or vignette
    return L


def _closed_form_room(L, S):
    """Per pixel: z-depth and class of the first room plane along the ray, from the ray's slopes."""
    W, H, D = L.room
    c = ((np.arange(S) + 0.5) / S * 2 - 1) * L.tan_half_fov
    u, v = np.broadcast_to(c[None, :], (S, S)), np.broadcast_to(-c[:, None], (S, S))  # x and y per unit z
    with np.errstate(divide="ignore"):
        t_far, t_side, t_flat = np.full((S, S), D - L.cam_pos[2]), (W / 2) / np.abs(u), (H / 2) / np.abs(v)
    depth = np.minimum(np.minimum(t_far, t_side), t_flat)
    label = np.full((S, S), CLASS_INDEX["wall"])
    label[(t_flat < np.minimum(t_far, t_side)) & (v < 0)] = CLASS_INDEX["floor"]
    label[(t_flat < np.minimum(t_far, t_side)) & (v > 0)] = CLASS_INDEX["ceiling"]
    return depth, label


def test_empty_room_depth_labels_and_colours_match_the_closed_form():
    L, S = _axis_camera_room(), 40
    sc = render_layout(L, S, np.random.default_rng(0))
    depth, label = _closed_form_room(L, S)
    np.testing.assert_allclose(sc.depth, depth, rtol=1e-5)
    np.testing.assert_array_equal(sc.label, label)
    colour = {CLASS_INDEX["wall"]: (200, 190, 180), CLASS_INDEX["floor"]: (90, 60, 30),
              CLASS_INDEX["ceiling"]: (240, 240, 240)}
    for cls, rgb in colour.items():
        assert (sc.label == cls).any()
        np.testing.assert_array_equal(sc.rgb[sc.label == cls], np.broadcast_to(rgb, ((sc.label == cls).sum(), 3)))


def test_box_decal_and_label_hole_in_front_of_the_camera():
    L, S = _axis_camera_room(), 40
    L.mats.append(_flat_material((10, 20, 30)))
    # a table-coloured box 2.5 m ahead covering the middle of the view; a painting on the far wall above it
    L.box_lo, L.box_hi = [np.array([1.5, 1.0, 3.5])], [np.array([2.5, 2.0, 4.0])]
    L.box_label, L.box_mat = [CLASS_INDEX["table"]], [3]
    L.decals = [(SURF_FAR, 1.0, 3.0, 2.3, 2.9, CLASS_INDEX["painting"], 3)]
    sc = render_layout(L, S, np.random.default_rng(0))
    # box face at z=3.5 spans x in [1.5, 2.5]: slopes |u|, |v| < 0.5 / 2.5 = 0.2 around the centre
    c = ((np.arange(S) + 0.5) / S * 2 - 1) * L.tan_half_fov
    inside = (np.abs(c)[None, :] < 0.2) & (np.abs(c)[:, None] < 0.2)
    assert inside.sum() > 20
    np.testing.assert_array_equal(sc.label[inside], CLASS_INDEX["table"])
    np.testing.assert_allclose(sc.depth[inside], 2.5, rtol=1e-5)
    np.testing.assert_array_equal(sc.rgb[inside], np.broadcast_to((10, 20, 30), (inside.sum(), 3)))
    # the decal: far wall (5 m ahead) between y = 2.3 and 2.9 -> v = (y - 1.5) / 5 in (0.16, 0.28), and |u| < 0.2;
    # the box (top edge y = 2 at 2.5 m: v = 0.2) hides its lower part
    on_decal = (np.abs(c)[None, :] < 0.2) & ((-c)[:, None] > 0.21) & ((-c)[:, None] < 0.27)
    assert on_decal.sum() > 5
    np.testing.assert_array_equal(sc.label[on_decal], CLASS_INDEX["painting"])
    np.testing.assert_allclose(sc.depth[on_decal], 5.0, rtol=1e-5)
    # a label hole over the image centre blanks the label, not the image or depth
    L.holes = [(0.5, 0.5, 0.1, 0.1)]
    holed = render_layout(L, S, np.random.default_rng(0))
    assert (holed.label[18:22, 18:22] == CLASS_INDEX["background"]).all()
    np.testing.assert_array_equal(holed.rgb, sc.rgb)
    np.testing.assert_array_equal(holed.depth, sc.depth)


def test_furniture_stays_inside_the_room_and_off_the_camera():
    for i in range(150):
        L = sample_layout(0, i)
        assert len(L.box_lo) == len(L.box_hi) == len(L.box_label) == len(L.box_mat)
        if not L.box_lo:
            continue
        lo, hi = np.array(L.box_lo), np.array(L.box_hi)
        assert (lo <= hi).all()
        # book stacks on tables / dressers are at least 0.15 x 0.2 m and may stick out of their surface's
        # rect by up to 0.12 m (into a wall, where nothing sees them); everything else stays inside
        slack = np.where(np.array(L.box_label) == CLASS_INDEX["books"], 0.121, 1e-6)[:, None]
        assert (lo >= -slack).all() and (hi <= L.room + slack).all(), f"scene {i}: a box leaves the room"
        cam_inside = ((lo < L.cam_pos) & (L.cam_pos < hi)).all(axis=1)
        assert not cam_inside.any(), f"scene {i}: the camera is inside a box"
        assert set(L.box_label) <= set(range(NUM_CLASSES))
        assert max(L.box_mat) < len(L.mats) and max(m for *_, m in L.decals or [(0,)]) < len(L.mats)


@pytest.mark.parametrize("wall", [SURF_FAR, SURF_LEFT, SURF_RIGHT])
def test_wall_frame_maps_the_object_onto_its_claimed_floor_rect(wall):
    room, cam = np.array([5.0, 2.8, 6.0]), np.array([2.5, 1.4, 1.0])
    place = Placement(np.random.default_rng(7), room, cam)
    frame, rect = place.wall_frame(1.2, 0.5, wall=wall)
    corners = frame.to_world([[0.0, 0.0], [1.2, 0.5]])  # local back-left-bottom and front-right corners
    np.testing.assert_allclose([corners[:, 0].min(), corners[:, 1].min(), corners[:, 0].max(), corners[:, 1].max()],
                               rect)
    back = frame.to_world([[0.6, 0.0]])[0]  # the middle of the object's back touches the wall
    assert {SURF_FAR: np.isclose(back[1], 6.0), SURF_LEFT: np.isclose(back[0], 0.0),
            SURF_RIGHT: np.isclose(back[0], 5.0)}[wall]
    assert place.footprints == [rect]
    assert not place.free(rect)  # claimed: the same spot is no longer free


def test_unknown_texture_id_is_a_clear_error():
    m = dict(_flat_material((1, 2, 3)), tex=99)
    with pytest.raises(ValueError, match="unknown texture id 99"):
        texture(m, np.zeros(3), np.zeros(3))
