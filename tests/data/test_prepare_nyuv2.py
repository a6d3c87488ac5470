"""NYUv2 preparation from a fake nyu_depth_v2_labeled.mat (v7.3, as h5py sees MATLAB's arrays)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

from ulrzoo.data.labels import LabelValueError
from ulrzoo.data.preparation import PrepareError, prepare
from ulrzoo.data.sources import SourceError

from helpers.sunrgbd_sources import CROP, NYU40_TO_13_REF, cached, crop

N, H, W = 10, 36, 44


def write_labeled(path: Path, seed: int = 0, labels40: np.ndarray | None = None) -> dict:
    """A labeled .mat as MATLAB v7.3 stores HxWx3xN / HxWxN arrays: h5py reads (N,3,W,H) / (N,W,H)."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (N, H, W, 3), dtype=np.uint8)
    raw = rng.integers(0, 895, (N, H, W)).astype(np.uint16)    # indices into the 894 names
    depth = rng.uniform(0.5, 9.5, (N, H, W)).astype(np.float32)
    with h5py.File(path, "w") as f:
        f["images"] = rgb.transpose(0, 3, 2, 1)
        f["labels"] = raw.transpose(0, 2, 1)
        f["depths"] = depth.transpose(0, 2, 1)
        if labels40 is not None:
            f["labels40"] = labels40.transpose(0, 2, 1)
    return {"rgb": rgb, "raw": raw, "depth": depth}


def random_labels40(seed: int = 1, top: int = 41) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, top, (N, H, W)).astype(np.uint8)


def write_splits(path: Path, train: list[int], test: list[int]) -> None:
    scipy.io.savemat(path, {"trainNdxs": np.array(train, dtype=np.float64)[:, None],
                            "testNdxs": np.array(test, dtype=np.float64)[:, None]})


def check_frames(out: Path, data: dict, labels40: np.ndarray) -> dict:
    got = cached(out)
    assert len(got) == N
    table = np.array(NYU40_TO_13_REF)
    for i in range(N):
        g = got[f"nyu{i + 1:04d}"]
        assert np.array_equal(g["rgb"], crop(data["rgb"][i]))
        assert np.array_equal(g["label"], table[crop(labels40[i])])
        assert np.array_equal(g["depth"], np.rint(crop(data["depth"][i]).astype(np.float64) * 1000).astype(np.uint16))
    return got


def test_labels40_file_v5_hwn_with_split_file(tmp_path):
    mat, l40, splits = tmp_path / "nyu_depth_v2_labeled.mat", tmp_path / "labels40.mat", tmp_path / "splits.mat"
    data = write_labeled(mat)
    labels40 = random_labels40()
    scipy.io.savemat(l40, {"labels40": labels40.transpose(1, 2, 0)})   # MATLAB HxWxN through scipy
    write_splits(splits, train=[1, 2, 3, 5, 6, 8, 9], test=[4, 7, 10])
    manifest = prepare("nyuv2", mat, tmp_path / "cache", size=CROP, labels40=l40, split_file=splits, val_size=2)
    got = check_frames(tmp_path / "cache", data, labels40)
    assert sorted(n for n, g in got.items() if g["split"] == "test") == ["nyu0004", "nyu0007", "nyu0010"]
    val = {n for n, g in got.items() if g["split"] == "val"}
    assert len(val) == 2 and val <= {f"nyu{i:04d}" for i in (1, 2, 3, 5, 6, 8, 9)}
    assert manifest["counts"] == {"train": 5, "val": 2, "test": 3}
    assert manifest["split"]["mode"] == "official" and manifest["source"]["label_space"] == "nyu40"
    assert set(manifest["source"]["checksums"]["files"]) == {"nyu_depth_v2_labeled.mat", "labels40.mat", "splits.mat"}


def test_labels40_file_v73_nwh_and_inside_the_labeled_mat(tmp_path):
    mat, l40 = tmp_path / "labeled.mat", tmp_path / "labels40_h5.mat"
    data = write_labeled(mat)
    labels40 = random_labels40(seed=3)
    with h5py.File(l40, "w") as f:
        f["labels40"] = labels40.transpose(0, 2, 1)   # h5py's view of a MATLAB HxWxN array
    prepare("nyuv2", mat, tmp_path / "a", size=CROP, labels40=l40)
    check_frames(tmp_path / "a", data, labels40)

    inside = tmp_path / "with40.mat"
    data = write_labeled(inside, seed=4, labels40=labels40)
    prepare("nyuv2", inside, tmp_path / "b", size=CROP)
    check_frames(tmp_path / "b", data, labels40)


def test_class_mapping_40_maps_the_894_raw_classes(tmp_path):
    mat, mapping = tmp_path / "labeled.mat", tmp_path / "classMapping40.mat"
    data = write_labeled(mat)
    map_class = np.random.default_rng(9).integers(1, 41, 894)
    scipy.io.savemat(mapping, {"mapClass": map_class[None, :].astype(np.float64), "className": np.array(["wall"], dtype=object)})
    prepare("nyuv2", mat, tmp_path / "cache", size=CROP, labels40=mapping)
    raw = data["raw"]
    expected40 = np.where(raw == 0, 0, map_class[np.maximum(raw, 1) - 1])   # raw 0 = unlabeled
    check_frames(tmp_path / "cache", data, expected40)


def test_random_split_without_split_file_has_the_standard_share(tmp_path):
    mat, l40 = tmp_path / "labeled.mat", tmp_path / "labels40.mat"
    write_labeled(mat, labels40=None)
    scipy.io.savemat(l40, {"labels40": random_labels40().transpose(1, 2, 0)})
    m1 = prepare("nyuv2", mat, tmp_path / "a", size=CROP, labels40=l40, seed=3)
    prepare("nyuv2", mat, tmp_path / "b", size=CROP, labels40=l40, seed=3)  # same seed: b must split like a
    n_train = round(N * 795 / 1449)
    n_val = round(N * 668 / 10335)
    assert m1["counts"] == {"train": n_train - n_val, "val": n_val, "test": N - n_train}
    a, b = cached(tmp_path / "a"), cached(tmp_path / "b")
    assert {n: g["split"] for n, g in a.items()} == {n: g["split"] for n, g in b.items()}
    assert m1["split"]["seed"] == 3 and "random" in m1["split"]["rule"]


# ----------------------------------------------------------------------------------------
# Bad input
# ----------------------------------------------------------------------------------------
def test_missing_40_class_labels_says_what_is_needed(tmp_path):
    mat = tmp_path / "nyu_depth_v2_labeled.mat"
    write_labeled(mat)
    with pytest.raises(SourceError, match=r"nyu_depth_v2_labeled\.mat.*894.*labels40\.mat.*labels40="):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP)


def test_label_value_outside_40_classes(tmp_path):
    labels40 = random_labels40()
    labels40[6, 3, 3] = 41
    mat = tmp_path / "labeled.mat"
    write_labeled(mat, labels40=labels40)
    with pytest.raises(LabelValueError, match=r"labeled\.mat frame 7.*\[41\]"):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP)
    assert not (tmp_path / "cache").exists()


def test_labels40_frame_count_mismatch(tmp_path):
    mat, l40 = tmp_path / "labeled.mat", tmp_path / "labels40.mat"
    write_labeled(mat)
    scipy.io.savemat(l40, {"labels40": random_labels40()[:-1].transpose(1, 2, 0)})
    with pytest.raises(SourceError, match=r"labels40\.mat.*count mismatch"):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP, labels40=l40)


def test_split_file_out_of_range(tmp_path):
    mat, splits = tmp_path / "labeled.mat", tmp_path / "splits.mat"
    write_labeled(mat, labels40=random_labels40())
    write_splits(splits, train=[1, 2, 3, 4, 5, 6], test=[7, 8, 11])   # 1-based: 11 > N
    with pytest.raises(SourceError, match=r"splits\.mat.*testNdxs.*11"):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP, split_file=splits)


def test_corrupt_labeled_mat_and_crop_too_large(tmp_path):
    mat = tmp_path / "nyu_depth_v2_labeled.mat"
    write_labeled(mat, labels40=random_labels40())
    message = r"10 frames are smaller than the 40x40 crop.*nyu_depth_v2_labeled\.mat frame 1 \(36x44\)"
    with pytest.raises(PrepareError, match=message):
        prepare("nyuv2", mat, tmp_path / "cache", size=40)
    data = mat.read_bytes()
    mat.write_bytes(data[:2000])
    with pytest.raises(SourceError, match=r"nyu_depth_v2_labeled\.mat"):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP)
    mat.write_bytes(b"MATLAB 5.0 MAT-file garbage" * 10)
    with pytest.raises(SourceError, match=r"cannot read .*nyu_depth_v2_labeled\.mat"):
        prepare("nyuv2", mat, tmp_path / "cache", size=CROP)
