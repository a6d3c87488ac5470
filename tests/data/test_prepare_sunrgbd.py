"""SUN RGB-D preparation: the three layouts, splits, manifest, bad input and interrupted writes.

The fake sources are built in each real layout (scipy v5 .mat files, h5py v7.3 files with
real object references, JPEG/PNG images, bit-rotated uint16 depth) in tests/helpers/sunrgbd_sources.py,
which tests/data/test_prepared.py and test_prepare_nyuv2.py share.
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from ulrzoo.data import cache as cache_mod
from ulrzoo.data.cache import CacheError, open_split, read_manifest
from ulrzoo.data.labels import LabelValueError
from ulrzoo.data.preparation import PrepareError, prepare
from ulrzoo.data.sources import SourceError

from helpers.paths import REPO
from helpers.sunrgbd_sources import (
    CROP,
    NYU40_TO_13_REF,
    SIZES,
    cached,
    crop,
    write_2dseg,
    write_dformer,
    write_official,
    write_png,
    write_pngset,
)


# ----------------------------------------------------------------------------------------
# The three layouts
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("v73", [False, True], ids=["meta-v5", "meta-v73"])
def test_official_layout_crops_maps_and_splits(tmp_path, v73):
    src, out = tmp_path / "src", tmp_path / "cache"
    frames = write_official(src, v73=v73)
    manifest = prepare("sunrgbd", src, out, size=CROP, split="official", seed=0, val_size=1)
    got = cached(out)
    assert set(got) == {f["name"] for f in frames}
    for f in frames:
        g = got[f["name"]]
        assert np.array_equal(g["rgb"], crop(f["rgb"]))
        assert np.array_equal(g["label"], np.array(NYU40_TO_13_REF)[crop(f["label"])])
        assert np.array_equal(g["depth"], crop(f["mm"]))   # depth_bfx, toolbox bit rotation undone, in mm
    # official split: the first 2 frames (toolbox order) are test; one train frame carved out as val
    names = [f["name"] for f in frames]
    assert sorted(n for n, g in got.items() if g["split"] == "test") == names[:2]
    assert sorted(n for n, g in got.items() if g["split"] in ("train", "val")) == names[2:]
    assert manifest["counts"] == {"train": 3, "val": 1, "test": 2}
    assert manifest["source"]["layout"] == "official" and manifest["source"]["label_space"] == "sun37"
    assert manifest["has_depth"] and manifest["crop_size"] == CROP and manifest["split"]["seed"] == 0
    # checksums: sha256 of the .mat files, and of the sorted (path, size) listing of the images
    import hashlib
    meta = src / "SUNRGBDtoolbox" / "Metadata" / "SUNRGBDMeta.mat"
    assert manifest["source"]["checksums"]["files"]["SUNRGBDtoolbox/Metadata/SUNRGBDMeta.mat"] == \
        hashlib.sha256(meta.read_bytes()).hexdigest()
    assert "path" in manifest["source"]["checksums"]["image_tree_method"]
    on_disk = json.loads((out / "manifest.json").read_text())
    for split in ("train", "val", "test"):
        labels = np.array(open_split(out, split).label)
        assert on_disk["class_histogram"][split] == np.bincount(labels.ravel(), minlength=14).tolist()


def test_dformer_layout_reads_both_list_styles_and_depth_mm(tmp_path):
    src, out = tmp_path / "src", tmp_path / "cache"
    frames = write_dformer(src)
    manifest = prepare("sunrgbd", src, out, size=CROP, split="official", val_size=1)
    got = cached(out)
    for f in frames:
        g = got[f["name"]]
        assert np.array_equal(g["rgb"], crop(f["rgb"]))      # PNG: exact
        assert np.array_equal(g["label"], np.array(NYU40_TO_13_REF)[crop(f["label"])])
        assert np.array_equal(g["depth"], crop(f["mm"]))
    assert {n for n, g in got.items() if g["split"] == "test"} == {"00000", "00001"}   # test.txt: bare stems
    assert manifest["counts"] == {"train": 3, "val": 1, "test": 2}   # train.txt: RGB/... paths
    assert manifest["source"]["layout"] == "dformer"


def test_dformer_8bit_depth_has_no_metric_scale_and_is_skipped(tmp_path):
    src = tmp_path / "src"
    write_dformer(src, depth=False)
    for k in range(len(SIZES)):
        write_png(src / "Depth" / f"{k:05d}.png", np.full(SIZES[k], 128, np.uint8))
    with pytest.warns(UserWarning, match="8-bit depth"):
        manifest = prepare("sunrgbd", src, tmp_path / "cache", size=CROP)
    assert not manifest["has_depth"] and not (tmp_path / "cache" / "train" / "depth.npy").exists()


@pytest.mark.parametrize("kind,space", [("13", "nyu13"), ("37", "sun37")])
def test_pngset_layout_13_and_37_class_labels(tmp_path, kind, space):
    src, out = tmp_path / "src", tmp_path / "cache"
    frames = write_pngset(src, kind=kind)
    manifest = prepare("sunrgbd", src, out, size=CROP, split="paper")
    got = cached(out)
    table = np.arange(14) if kind == "13" else np.array(NYU40_TO_13_REF)
    for f in frames:
        assert np.array_equal(got[f["name"]]["rgb"], crop(f["rgb"]))
        assert np.array_equal(got[f["name"]]["label"], table[crop(f["label"])])
        assert got[f["name"]]["depth"] is None
    assert manifest["source"]["label_space"] == space and not manifest["has_depth"]
    with pytest.raises(PrepareError, match="has none; use split=paper"):
        prepare("sunrgbd", src, tmp_path / "other", size=CROP, split="official")


# ----------------------------------------------------------------------------------------
# Splits
# ----------------------------------------------------------------------------------------
def test_paper_split_sizes_are_proportional_seeded_and_disjoint(tmp_path):
    src = tmp_path / "src"
    write_dformer(src, sizes=[(34, 34)] * 40, depth=False)
    runs = {}
    for seed, name in ((0, "a"), (0, "b"), (5, "c")):
        m = prepare("sunrgbd", src, tmp_path / name, size=CROP, split="paper", seed=seed)
        n_val, n_test = round(40 * 668 / 10335), round(40 * 667 / 10335)   # 3, 3
        assert m["counts"] == {"train": 40 - n_val - n_test, "val": n_val, "test": n_test}
        runs[name] = {s: open_split(tmp_path / name, s).names for s in ("train", "val", "test")}
        all_names = [n for s in runs[name].values() for n in s]
        assert sorted(all_names) == sorted(set(all_names)) and len(all_names) == 40   # disjoint, complete
    assert runs["a"] == runs["b"]                     # same seed, same split
    assert runs["a"]["val"] + runs["a"]["test"] != runs["c"]["val"] + runs["c"]["test"]


def test_full_size_paper_split_is_9000_668_667():
    from ulrzoo.data.preparation import assign_splits

    splits, info = assign_splits(10335, "paper", seed=0)
    assert info["sizes"] == {"train": 9000, "val": 668, "test": 667}
    assert len(set().union(*map(set, splits.values()))) == 10335
    official = {"train": list(range(5050, 10335)), "test": list(range(5050))}
    splits, info = assign_splits(10335, "official", seed=0, official=official)
    assert info["sizes"] == {"train": 5285 - 668, "val": 668, "test": 5050}
    assert set(splits["val"]) <= set(official["train"]) and not set(splits["val"]) & set(splits["train"])


# ----------------------------------------------------------------------------------------
# CLI and the existing-output rules
# ----------------------------------------------------------------------------------------
def test_cli_writes_refuses_existing_and_forces(tmp_path):
    src, out = tmp_path / "src", tmp_path / "cache"
    write_dformer(src)
    cmd = [sys.executable, "-m", "ulrzoo", "prepare", "sunrgbd", f"src={src}", f"out={out}", f"size={CROP}",
           "split=official", "val_size=1"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    assert read_manifest(out)["counts"] == {"train": 3, "val": 1, "test": 2}
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2 and "force=true" in r.stderr
    first = read_manifest(out)["created"]
    prepare("sunrgbd", src, out, size=CROP, split="paper", force=True)
    assert read_manifest(out)["split"]["mode"] == "paper" and read_manifest(out)["created"] >= first
    assert not list(tmp_path.glob("cache.*"))   # no partial or old folder left behind


def test_cli_takes_the_old_flags_for_one_release_with_a_warning(tmp_path, capsys):
    from ulrzoo.cli.prepare import main

    src, new, old = tmp_path / "src", tmp_path / "new", tmp_path / "old"
    write_dformer(src)
    assert main(["sunrgbd", f"src={src}", f"out={new}", f"size={CROP}", "split=official", "val_size=1", "seed=3",
                 "depth=false"]) == 0
    assert main(["dataset=sunrgbd", f"src={src}", f"out={new}", f"size={CROP}", "split=paper", "force=true"]) == 0
    capsys.readouterr()
    assert main(["sunrgbd", "--src", str(src), f"--out={old}", "--size", str(CROP), "--split", "official",
                 "--val-size", "1", "--seed", "3", "--no-depth"]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert warned == [f"warning: --src is deprecated; use src={src}", f"warning: --out is deprecated; use out={old}",
                      f"warning: --size is deprecated; use size={CROP}",
                      "warning: --split is deprecated; use split=official",
                      "warning: --val-size is deprecated; use val_size=1", "warning: --seed is deprecated; use seed=3",
                      "warning: --no-depth is deprecated; use depth=false"]
    assert read_manifest(old)["counts"] == {"train": 3, "val": 1, "test": 2}
    assert read_manifest(old)["split"]["seed"] == 3 and read_manifest(old)["has_depth"] is False
    assert main(["sunrgbd", "--src", str(src), "--out", str(old), "--size", str(CROP), "--force"]) == 0
    assert "warning: --force is deprecated; use force=true" in capsys.readouterr().err
    assert read_manifest(old)["split"]["mode"] == "paper"


def test_out_that_is_not_a_cache_is_never_replaced(tmp_path):
    src, out = tmp_path / "src", tmp_path / "mine"
    write_dformer(src)
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    with pytest.raises(CacheError, match="not a prepared cache"):
        prepare("sunrgbd", src, out, size=CROP, force=True)
    assert (out / "precious.txt").read_text() == "keep"


# ----------------------------------------------------------------------------------------
# Bad input: each error names the offending files
# ----------------------------------------------------------------------------------------
def test_missing_image_listed_in_meta(tmp_path):
    src = tmp_path / "src"
    write_official(src)
    gone = src / "SUNRGBD/kv1/NYUdata/NYU0003/image/NYU0003.jpg"
    gone.unlink()
    with pytest.raises(SourceError, match="NYU0003.jpg"):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP)


def test_split_entry_not_in_meta(tmp_path):
    src = tmp_path / "src"
    write_official(src)
    split = src / "SUNRGBDtoolbox/traintestSUNRGBD/allsplit.mat"
    scipy.io.savemat(split, {"alltest": np.array(["/n/fs/sun3d/data/SUNRGBD/kv1/NYUdata/NYU9999/"], dtype=object),
                             "alltrain": np.array(["/n/fs/sun3d/data/SUNRGBD/kv1/NYUdata/NYU0001/"], dtype=object)})
    with pytest.raises(SourceError, match="NYU9999"):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP, split="official")


def test_label_value_outside_37_classes(tmp_path):
    src = tmp_path / "src"
    frames = write_official(src)
    labels = [f["label"] for f in frames]
    labels[4] = labels[4].copy()
    labels[4][20, 20] = 38
    write_2dseg(src / "SUNRGBDtoolbox/Metadata/SUNRGBD2Dseg.mat", labels)
    with pytest.raises(LabelValueError, match=r"NYU0005\.jpg.*\[38\]"):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP, split="paper")
    assert not (tmp_path / "cache").exists() and not list(tmp_path.glob("cache.partial-*"))


def test_images_smaller_than_the_crop_are_all_listed(tmp_path):
    src = tmp_path / "src"
    write_dformer(src, sizes=[(40, 40), (30, 50), (40, 40), (50, 31), (40, 40), (40, 40)])
    with pytest.raises(PrepareError) as err:
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP)
    assert "00001.png" in str(err.value) and "00003.png" in str(err.value) and "2 frames" in str(err.value)
    assert not (tmp_path / "cache").exists()


def test_image_label_count_mismatch(tmp_path):
    src = tmp_path / "src"
    write_dformer(src)
    write_png(src / "RGB" / "extra.png", np.zeros((40, 40, 3), np.uint8))
    with pytest.raises(SourceError, match=r"count mismatch.*extra\.png"):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP)


def test_meta_and_2dseg_count_mismatch(tmp_path):
    src = tmp_path / "src"
    frames = write_official(src)
    write_2dseg(src / "SUNRGBDtoolbox/Metadata/SUNRGBD2Dseg.mat", [f["label"] for f in frames[:-1]])
    with pytest.raises(SourceError, match=r"SUNRGBDMeta\.mat lists 6 frames.*SUNRGBD2Dseg\.mat holds 5"):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP)


@pytest.mark.parametrize("name", ["Metadata/SUNRGBDMeta.mat", "Metadata/SUNRGBD2Dseg.mat", "traintestSUNRGBD/allsplit.mat"])
def test_corrupt_mat_files(tmp_path, name):
    src = tmp_path / "src"
    write_official(src)
    path = src / "SUNRGBDtoolbox" / name
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])   # truncated download
    with pytest.raises(SourceError, match=Path(name).name.replace(".", r"\.")):
        prepare("sunrgbd", src, tmp_path / "cache", size=CROP, split="official")


# ----------------------------------------------------------------------------------------
# Interrupted writes
# ----------------------------------------------------------------------------------------
def test_interrupted_prepare_leaves_no_output_and_rerun_succeeds(tmp_path, monkeypatch):
    src, out = tmp_path / "src", tmp_path / "cache"
    write_dformer(src)
    real_replace = os.replace

    def killed(a, b):   # the process dies between writing everything and the final rename
        if Path(b) == out:
            raise KeyboardInterrupt("killed")
        return real_replace(a, b)

    monkeypatch.setattr(cache_mod.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        prepare("sunrgbd", src, out, size=CROP)
    assert not out.exists()
    monkeypatch.setattr(cache_mod.os, "replace", real_replace)
    assert prepare("sunrgbd", src, out, size=CROP)["counts"]["train"] > 0
    assert not list(tmp_path.glob("cache.partial-*"))


def test_stale_partial_is_removed_but_a_live_one_is_respected(tmp_path):
    src, out = tmp_path / "src", tmp_path / "cache"
    write_dformer(src)
    stale = tmp_path / "cache.partial-4242"   # left by a killed run: its lock is free
    (stale / "train").mkdir(parents=True)
    (stale / ".writing.lock").touch()
    (stale / "train" / "rgb.npy").write_bytes(b"half")
    live = tmp_path / "other.partial-77"
    live.mkdir()
    fd = os.open(live / ".writing.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)   # a concurrent writer of "other"
    try:
        with pytest.raises(CacheError, match="another prepare"):
            prepare("sunrgbd", src, tmp_path / "other", size=CROP)
        assert live.exists()
    finally:
        os.close(fd)
    prepare("sunrgbd", src, out, size=CROP)
    assert not stale.exists() and read_manifest(out)["counts"]["train"] > 0


def test_force_keeps_the_old_cache_when_the_new_prepare_fails(tmp_path):
    src, out = tmp_path / "src", tmp_path / "cache"
    write_dformer(src)
    before = prepare("sunrgbd", src, out, size=CROP)
    bad = np.zeros(SIZES[3], np.uint8)
    bad[20, 20] = 99
    write_png(src / "labels" / "00003.png", bad)
    with pytest.raises(LabelValueError, match=r"00003\.png.*\[99\]"):
        prepare("sunrgbd", src, out, size=CROP, force=True)
    assert read_manifest(out) == before and len(cached(out)) == len(SIZES)
    assert not list(tmp_path.glob("cache.*"))
