"""data=privacy_folder: layout, sidecar ground truth through the crop, and one clear error per bad input."""

import json

import numpy as np
import pytest
from PIL import Image

from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy.folder import PrivacyFolder


def _img(path, w, h, value=120):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((h, w, 3), value, dtype=np.uint8)).save(path)


def test_layout_truth_and_labels(tmp_path):
    _img(tmp_path / "face" / "a.png", 800, 400)      # landscape: centre square x 200..600, scale 384/400
    _img(tmp_path / "debit_card" / "b.jpg", 384, 384)
    _img(tmp_path / "my_category" / "c.png", 500, 500)
    lab = np.zeros((400, 800), dtype=np.uint8)
    lab[:, 400:] = 5
    (tmp_path / "labels" / "face").mkdir(parents=True)
    Image.fromarray(lab).save(tmp_path / "labels" / "face" / "a.png")
    truth = {"face/a.png": {"faces": [[300, 100, 500, 300]]},
             "debit_card/b.jpg": {"secrets": [{"kind": "number", "text": "1234 5678"}]}}
    (tmp_path / "ground_truth.json").write_text(json.dumps(truth))
    ds = PrivacyFolder(tmp_path)
    assert ds.categories == ("debit_card", "face", "my_category") and len(ds) == 3
    card, face, other = ds[0], ds[1], ds[2]
    assert card.secrets == [{"kind": "number", "text": "1234 5678"}] and card.faces == []
    # (300 - 200) * 0.96 = 96, (100 - 0) * 0.96 = 96, (500 - 200) * 0.96 = 288, 300 * 0.96 = 288.
    assert face.faces == [pytest.approx([96, 96, 288, 288])]
    assert face.rgb.shape == (384, 384, 3) and face.label.shape == (384, 384)
    assert (face.label[:, :190] == 0).all() and (face.label[:, 194:] == 5).all()   # the split at x=400 -> 192
    assert other.secrets is None and other.faces is None and not other.has_truth      # fallback rules


def test_no_category_subfolders(tmp_path):
    _img(tmp_path / "flat.png", 64, 64)
    with pytest.raises(ConfigError, match="no category subfolder with images.*DIR/<category>/<image>"):
        PrivacyFolder(tmp_path)
    with pytest.raises(ConfigError, match="not a folder"):
        PrivacyFolder(tmp_path / "missing")


def test_unreadable_images_named(tmp_path):
    _img(tmp_path / "face" / "ok.png", 64, 64)
    (tmp_path / "face" / "broken.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ConfigError, match=r"1 unreadable image\(s\): .*broken.jpg"):
        PrivacyFolder(tmp_path)


def test_cli_bad_folder_is_one_clear_error(tmp_path, capsys):
    from ulrzoo.cli.privacy import main
    assert main(["data=privacy_folder", f"data.root={tmp_path}", f"out={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: data.root=") and err.count("\n") == 1
    assert main(["evaluator=ocr,telepathy"]) == 2
    assert "choose from ocr, face, face_id, vlm" in capsys.readouterr().err
