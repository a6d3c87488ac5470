"""data=folder: pairing, crop/resize, label spaces, splits, config and every refusal, on tiny PIL-written folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from PIL import Image

from ulrzoo.config.validation import compose
from ulrzoo.data.degrade import Degradation
from ulrzoo.data.folder import FolderDataError, FolderScenes, folder_datamodule, pair_files, split_names

# reference.md section 3, typed in again here so the test does not read the tables it checks.
PUBLISHED_NYU40_TO_13 = [0, 12, 5, 6, 1, 4, 9, 10, 12, 13, 6, 8, 6, 13, 10, 6, 13, 6, 7, 7, 5,
                         7, 3, 2, 6, 11, 7, 7, 7, 7, 7, 7, 6, 7, 7, 7, 7, 7, 7, 6, 7]
PUBLISHED = {
    "paper14": list(range(14)),
    "nyu13": list(range(14)),
    "nyu40": PUBLISHED_NYU40_TO_13,
    "sun37": PUBLISHED_NYU40_TO_13[:38],
}
HR = 32
DEG = Degradation(lr_size=8)


def rgb(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def ids(h: int, w: int, high: int = 14, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed + 100).integers(0, high, (h, w), dtype=np.uint8)


def make_folder(root: Path, items: dict[str, tuple[np.ndarray, np.ndarray]], ext: str = ".png",
                suffix: str = "") -> tuple[Path, Path]:
    """Write images/<name><ext> and labels/<name><suffix>.png; returns the two folders."""
    images, labels = root / "images", root / "labels"
    images.mkdir(parents=True, exist_ok=True)
    labels.mkdir(parents=True, exist_ok=True)
    for name, (image, label) in items.items():
        Image.fromarray(image).save(images / f"{name}{ext}")
        Image.fromarray(label).save(labels / f"{name}{suffix}.png")
    return images, labels


def as_uint8(hr: torch.Tensor) -> np.ndarray:
    return torch.round(hr * 255).to(torch.uint8).permute(1, 2, 0).numpy()


# --- crop, resize, degradation -------------------------------------------------------------
def test_centre_crop_is_pixel_exact(tmp_path):
    image, label = rgb(41, 50), ids(41, 50)
    images, labels = make_folder(tmp_path, {"room": (image, label)})
    ds = FolderScenes(images, labels, hr_size=HR, degradation=DEG)
    item = ds[0]
    top, left = (41 - HR) // 2, (50 - HR) // 2
    assert len(ds) == 1 and item["name"] == "room"
    assert item["hr"].shape == (3, HR, HR) and item["hr"].dtype == torch.float32
    np.testing.assert_array_equal(as_uint8(item["hr"]), image[top:top + HR, left:left + HR])
    assert item["label"].dtype == torch.int64
    np.testing.assert_array_equal(item["label"].numpy(), label[top:top + HR, left:left + HR])


def test_jpeg_crop_matches_an_independent_decode(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(36, 40), ids(36, 40))}, ext=".jpg")
    decoded = np.asarray(Image.open(images / "a.jpg").convert("RGB"))
    item = FolderScenes(images, labels, hr_size=HR, degradation=DEG)[0]
    np.testing.assert_array_equal(as_uint8(item["hr"]), decoded[2:2 + HR, 4:4 + HR])


def test_resize_uses_pil_bicubic_and_nearest(tmp_path):
    image, label = rgb(20, 27), ids(20, 27)
    images, labels = make_folder(tmp_path, {"small": (image, label)})
    item = FolderScenes(images, labels, hr_size=HR, degradation=DEG, resize=True)[0]
    want_rgb = np.asarray(Image.fromarray(image).resize((HR, HR), Image.BICUBIC))
    want_label = np.asarray(Image.fromarray(label).resize((HR, HR), Image.NEAREST))
    np.testing.assert_array_equal(as_uint8(item["hr"]), want_rgb)
    np.testing.assert_array_equal(item["label"].numpy(), want_label)


@pytest.mark.parametrize("method", ["bicubic", "area"])
def test_lr_is_the_degradation_of_hr(tmp_path, method):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32))})
    degradation = Degradation(lr_size=8, method=method)
    item = FolderScenes(images, labels, hr_size=HR, degradation=degradation)[0]
    assert item["lr"].shape == (3, 8, 8)
    torch.testing.assert_close(item["lr"], degradation(item["hr"]), rtol=0, atol=0)


# --- label spaces ------------------------------------------------------------------------
@pytest.mark.parametrize("label_map", sorted(PUBLISHED))
def test_label_map_equals_the_published_table(tmp_path, label_map):
    table = PUBLISHED[label_map]
    label = ids(36, 36, high=len(table), seed=3)
    crop = label[2:2 + HR, 2:2 + HR]   # a view: the centre crop of the 36x36 map
    crop[np.unravel_index(np.arange(len(table)), crop.shape)] = np.arange(len(table))  # every source value occurs
    images, labels = make_folder(tmp_path, {"a": (rgb(36, 36), label)})
    got = FolderScenes(images, labels, hr_size=HR, degradation=DEG, label_map=label_map)[0]["label"].numpy()
    want = np.array([[table[v] for v in row] for row in crop])   # per-pixel lookup
    np.testing.assert_array_equal(got, want)


def test_explicit_table_with_ignore(tmp_path):
    label = ids(32, 32, high=3)
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), label)})
    got = FolderScenes(images, labels, HR, DEG, label_map=[12, 255, 5])[0]["label"].numpy()
    np.testing.assert_array_equal(got, np.choose(label, [12, 255, 5]))


def test_sixteen_bit_and_palette_labels(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32)), "b": (rgb(32, 32, 1), ids(32, 32))})
    wide, pal = ids(32, 32, high=41, seed=5).astype(np.uint16), ids(32, 32, high=41, seed=6)
    Image.fromarray(wide).save(labels / "a.png")                     # 16-bit grey
    p = Image.fromarray(pal, mode="L").convert("P")
    p.putpalette([c for i in range(256) for c in ((i * 7) % 256, i, 255 - i)])
    p.save(labels / "b.png")                                         # palette: indices are the ids
    assert Image.open(labels / "b.png").mode == "P"
    ds = FolderScenes(images, labels, HR, DEG, label_map="nyu40")
    table = np.array(PUBLISHED_NYU40_TO_13)
    np.testing.assert_array_equal(ds[0]["label"].numpy(), table[wide])
    np.testing.assert_array_equal(ds[1]["label"].numpy(), table[pal])


def test_label_suffix_pairs_and_names_are_image_stems(tmp_path):
    images, labels = make_folder(tmp_path, {"b": (rgb(32, 32), ids(32, 32)), "a": (rgb(32, 32, 1), ids(32, 32))},
                                 ext=".jpeg", suffix="_label")
    pairs = pair_files(images, labels)
    assert [(p.name, p.image.name, p.label.name) for p in pairs] == [("a", "a.jpeg", "a_label.png"),
                                                                     ("b", "b.jpeg", "b_label.png")]
    assert [FolderScenes(images, labels, HR, DEG)[i]["name"] for i in range(2)] == ["a", "b"]


# --- splits --------------------------------------------------------------------------------
def test_seeded_fractions_are_deterministic_disjoint_and_complete(tmp_path):
    names = [f"img{i:02d}" for i in range(20)]
    fr = {"train": 0.8, "val": 0.1, "test": 0.1}
    first, again = split_names(names, fr, seed=3), split_names(list(reversed(names)), fr, seed=3)
    assert first == again
    assert [len(first[s]) for s in ("train", "val", "test")] == [16, 2, 2]
    assert sorted(sum(first.values(), [])) == names   # disjoint and complete
    assert split_names(names, fr, seed=4) != first
    assert split_names(names, None) == {"test": names}

    images, labels = make_folder(tmp_path, {n: (rgb(32, 32, i), ids(32, 32, seed=i)) for i, n in enumerate(names[:10])})
    fr = {"train": 0.6, "val": 0.2, "test": 0.2}
    datasets = {s: FolderScenes(images, labels, HR, DEG, split=s, fractions=fr, split_seed=7)
                for s in ("train", "val", "test")}
    got = {s: [ds[i]["name"] for i in range(len(ds))] for s, ds in datasets.items()}
    assert got == split_names(names[:10], fr, seed=7)
    assert [len(v) for v in got.values()] == [6, 2, 2]


def test_num_takes_the_first_items(tmp_path):
    images, labels = make_folder(tmp_path, {n: (rgb(32, 32, i), ids(32, 32)) for i, n in enumerate("cab")})
    ds = FolderScenes(images, labels, HR, DEG, num=2)
    assert [ds[i]["name"] for i in range(len(ds))] == ["a", "b"]
    with pytest.raises(ValueError, match="num=4"):
        FolderScenes(images, labels, HR, DEG, num=4)


# --- config ---------------------------------------------------------------------------------
def test_composes_and_yields_test_batches(tmp_path):
    items = {f"f{i}": (rgb(40, 36, i), ids(40, 36, high=41, seed=i)) for i in range(3)}
    images, labels = make_folder(tmp_path, items)
    cfg = compose(["+pipeline=pp", "+seg=deeplab", "data=folder", f"data.images={images}",
                   f"data.labels={labels}", "scale.hr=32", "data.label_map=nyu40", "scale.batch_size=2"])
    dm = instantiate(cfg.data)
    dm.setup("test")
    assert dm.splits == {"test": None} and dm.name == "folder"
    batches = list(dm.test_dataloader())
    assert [b["hr"].shape[0] for b in batches] == [2, 1]
    batch = batches[0]
    assert batch["hr"].shape == (2, 3, 32, 32) and batch["lr"].shape == (2, 3, 16, 16)
    assert batch["label"].shape == (2, 32, 32) and batch["label"].dtype == torch.int64
    assert batch["name"] == ["f0", "f1"]
    table = np.array(PUBLISHED_NYU40_TO_13)
    np.testing.assert_array_equal(batch["label"][1].numpy(), table[items["f1"][1][4:36, 2:34]])


def test_datamodule_with_fractions_has_three_splits(tmp_path):
    images, labels = make_folder(tmp_path, {f"f{i}": (rgb(32, 32, i), ids(32, 32)) for i in range(10)})
    fr = {"train": .8, "val": .1, "test": .1}
    dm = folder_datamodule(images, labels, "paper14", HR, DEG, batch_size=4, fractions=fr)
    dm.setup(None)
    assert {s: len(d) for s, d in dm.datasets.items()} == {"train": 8, "val": 1, "test": 1}
    with pytest.raises(ValueError, match="sum to 1"):
        folder_datamodule(images, labels, "paper14", HR, DEG, batch_size=4, fractions={"train": .8, "test": .1})


# --- refusals ---------------------------------------------------------------------------------
def test_unpaired_files_are_listed_with_counts(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32)), "b": (rgb(32, 32), ids(32, 32))})
    (labels / "b.png").rename(labels / "zeta.png")
    Image.fromarray(rgb(32, 32)).save(images / "c.jpg")
    (labels / "y.jpg").write_bytes(b"x")
    with pytest.raises(FolderDataError) as err:
        FolderScenes(images, labels, HR, DEG)
    msg = str(err.value)
    assert "2 image(s) without a label: b.png, c.jpg" in msg
    assert "1 label(s) without an image: zeta.png" in msg
    assert "y.jpg" in msg   # the hint about non-PNG labels


def test_values_outside_the_map_list_files_and_values(tmp_path):
    bad1, bad2 = ids(32, 32), ids(32, 32)
    bad1[3, 3], bad2[0, 0], bad2[5, 5] = 14, 20, 38
    images, labels = make_folder(tmp_path, {"ok": (rgb(32, 32), ids(32, 32)), "p": (rgb(32, 32), bad1),
                                            "q": (rgb(32, 32), bad2)})
    with pytest.raises(FolderDataError, match=r"2 label\(s\) hold values outside label_map paper14") as err:
        FolderScenes(images, labels, HR, DEG)
    assert "p.png [14]" in str(err.value) and "q.png [20, 38]" in str(err.value)
    assert len(FolderScenes(images, labels, HR, DEG, label_map="nyu40")) == 3   # 38 < 41: valid NYU-40


def test_image_smaller_than_the_crop(tmp_path):
    images, labels = make_folder(tmp_path, {"big": (rgb(32, 32), ids(32, 32)), "tiny": (rgb(20, 40), ids(20, 40))})
    with pytest.raises(FolderDataError, match=r"tiny\.png \(40x20\)") as err:
        FolderScenes(images, labels, HR, DEG)
    assert "resize=true" in str(err.value) and "big" not in str(err.value)


def test_unreadable_files_are_named(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32)), "b": (rgb(32, 32), ids(32, 32))})
    (images / "a.png").write_bytes(b"not a png")
    (labels / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with pytest.raises(FolderDataError) as err:
        FolderScenes(images, labels, HR, DEG)
    assert str(images / "a.png") in str(err.value) and str(labels / "b.png") in str(err.value)


def test_label_size_differs_from_image(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(40, 40), ids(40, 36))})
    with pytest.raises(FolderDataError, match=r"label \S*labels/a\.png is 36x40 but image \S*images/a\.png is 40x40"):
        FolderScenes(images, labels, HR, DEG)


def test_colour_label_is_refused(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32))})
    Image.fromarray(rgb(32, 32, 9)).save(labels / "a.png")
    with pytest.raises(FolderDataError, match=r"a\.png: label PNG has mode RGB"):
        FolderScenes(images, labels, HR, DEG)


def test_native_lr_images_are_refused_with_the_predict_hint(tmp_path):
    images, labels = make_folder(tmp_path, {"frame": (rgb(8, 8), ids(8, 8))})
    with pytest.raises(FolderDataError, match="frame.png") as err:
        FolderScenes(images, labels, HR, DEG)
    assert "native 8x8" in str(err.value) and "labels at HR size" in str(err.value)
    assert "ulrzoo predict" in str(err.value)


def test_empty_and_missing_folders(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    (tmp_path / "images" / "notes.txt").write_text("x")
    with pytest.raises(FolderDataError, match=r"no images .* in .*images"):
        FolderScenes(tmp_path / "images", tmp_path / "labels", HR, DEG)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        FolderScenes(tmp_path / "nowhere", tmp_path / "labels", HR, DEG)
    with pytest.raises(FolderDataError, match="same folder"):
        FolderScenes(tmp_path / "images", tmp_path / "images", HR, DEG)


def test_ambiguous_names(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32))})
    Image.fromarray(rgb(32, 32)).save(images / "a.jpg")
    with pytest.raises(FolderDataError, match=r"a \(a\.jpg, a\.png\)"):
        pair_files(images, labels)
    (images / "a.jpg").unlink()
    Image.fromarray(ids(32, 32)).save(labels / "a_seg.png")
    with pytest.raises(FolderDataError, match=r"a \(a\.png, a_seg\.png\)"):
        pair_files(images, labels)


def test_depth_and_bad_splits_are_refused(tmp_path):
    images, labels = make_folder(tmp_path, {"a": (rgb(32, 32), ids(32, 32))})
    with pytest.raises(ValueError, match="carries no depth"):
        folder_datamodule(images, labels, "paper14", HR, DEG, batch_size=1, depth=True)
    with pytest.raises(ValueError, match="every file of the folder is in 'test'"):
        FolderScenes(images, labels, HR, DEG, split="train")
    with pytest.raises(ValueError, match="unknown label_map"):
        FolderScenes(images, labels, HR, DEG, label_map="coco")
    with pytest.raises(ValueError, match="unknown split names"):
        split_names(["a"], {"train": 0.5, "holdout": 0.5})
