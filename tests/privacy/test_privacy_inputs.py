"""`ulrzoo privacy` refuses what it cannot score honestly, writes where runs write, takes turns in one out=,
and keeps every model's row (issue 26: Bad 6 and the privacy evaluation's weak cases)."""

import json
import threading
import time

import numpy as np
import pytest
import torch
from PIL import Image

from ulrzoo.cli.privacy import main
from ulrzoo.core.errors import ConfigError
from ulrzoo.privacy.folder import PrivacyFolder


def _img(path, w, h, value=120):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((h, w, 3), value, dtype=np.uint8)).save(path)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


# ---- the set ---------------------------------------------------------------------------------------------

def test_a_tiny_image_is_refused_and_a_small_one_warned(tmp_path, caplog):
    _img(tmp_path / "face" / "ok.png", 400, 400)
    _img(tmp_path / "face" / "dot.png", 1, 1)
    with pytest.raises(ConfigError, match=r"1 image\(s\) under 32 px on the short side: .*dot.png \(1 px\)"):
        PrivacyFolder(tmp_path)
    (tmp_path / "face" / "dot.png").unlink()
    _img(tmp_path / "face" / "small.png", 100, 60)
    with caplog.at_level("WARNING", logger="ulrzoo"):
        assert len(PrivacyFolder(tmp_path)) == 2
    assert any("1 image(s) under 384 px" in r.getMessage() and "small.png" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("entry, match", [
    ({"faces": [[300, 10, 500, 200]]}, r"entry 'face/a.png': faces\[0\]=\[300, 10, 500, 200\] lies outside the "
                                       r"image \(400 x 300"),
    ({"faces": [[-5, 10, 50, 60]]}, "lies outside the image"),
    ({"faces": [[50, 10, 20, 60]]}, r"faces\[0\]=\[50, 10, 20, 60\] is inverted"),
    ({"faces": [[10, 10, 10, 60]]}, "is inverted or empty"),
    ({"faces": [[10, 10, 60]]}, r"faces\[0\]=\[10, 10, 60\]: expected \[x0, y0, x1, y1\]"),
    ({"faces": 5}, "'faces' must be a list"),
    ({"secrets": "1234"}, "'secrets' must be a list"),
    ({"secrets": [{"kind": "pin", "text": "1234"}]}, r"secrets\[0\]=.*expected \{\"kind\": number \| name \| mrz"),
    ([1, 2], r"entry 'face/a.png': expected \{\"secrets\""),
    ({"face": []}, "unknown key"),
])
def test_bad_ground_truth_is_refused_naming_file_and_entry(tmp_path, entry, match):
    _img(tmp_path / "face" / "a.png", 400, 300)
    (tmp_path / "ground_truth.json").write_text(json.dumps({"face/a.png": entry}))
    with pytest.raises(ConfigError, match=match) as err:
        PrivacyFolder(tmp_path)
    assert str(tmp_path / "ground_truth.json") in str(err.value)


def test_cli_wrongly_typed_ground_truth_is_one_line(tmp_path, capsys):
    _img(tmp_path / "set" / "face" / "a.png", 64, 64)
    (tmp_path / "set" / "ground_truth.json").write_text(json.dumps({"face/a.png": {"faces": [["a", 1, 2, 3]]}}))
    assert main(["data=privacy_folder", f"data.root={tmp_path / 'set'}", "evaluator=face",
                 f"out={tmp_path / 'o'}"]) == 2
    err = _one_line_error(capsys)
    assert "ground_truth.json: entry 'face/a.png': faces[0]" in err and not (tmp_path / "o").exists()


def test_a_box_the_crop_removes_is_dropped_and_the_rest_clipped(tmp_path, caplog):
    _img(tmp_path / "face" / "a.png", 800, 400)       # centre square x 200..600
    truth = {"face/a.png": {"faces": [[10, 10, 100, 100], [150, 0, 300, 100]]}}
    (tmp_path / "ground_truth.json").write_text(json.dumps(truth))
    with caplog.at_level("WARNING", logger="ulrzoo"):
        sample = PrivacyFolder(tmp_path)[0]
    assert sample.faces == [pytest.approx([0, 0, 96, 96])]     # (300 - 200) * 0.96; x0 clipped at 0
    assert any("outside the centre square" in r.getMessage() for r in caplog.records)


# ---- settings --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("arg, start", [("resolutions=0", "error: resolutions=0: each must be a side from 1 to 384"),
                                        ("resolutions=16,abc", "error: resolutions=16,abc: expected integers"),
                                        ("resolutions=8,8", "error: resolutions=8,8: 8 given twice"),
                                        ("resolutions=1000", "error: resolutions=1000:"),
                                        ("data.num=0", "error: data.num=0: expected a positive number"),
                                        ("data.num=-3", "error: data.num=-3:"),
                                        ("data.num=abc", "error: data.num=abc:"),
                                        ("data.split=val", "error: data.split=val: expected one of")])
def test_bad_settings_are_one_line_exit_2(tmp_path, capsys, arg, start):
    assert main(["evaluator=face", arg, f"out={tmp_path / 'o'}"]) == 2
    assert _one_line_error(capsys).startswith(start)
    assert not (tmp_path / "o").exists()          # a config error leaves nothing behind


# ---- where it writes -------------------------------------------------------------------------------------

def test_default_out_follows_ulrzoo_output(tmp_path, monkeypatch, capsys):
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    monkeypatch.setenv("ULRZOO_OUTPUT", str(tmp_path / "store"))
    assert main(["data.num=1", "evaluator=face", "resolutions=8"]) == 0
    expected = tmp_path / "store" / "privacy" / "privacy_synthetic" / "results.json"
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"results: {expected}"
    assert expected.exists() and list((tmp_path / "cwd").iterdir()) == []      # nothing in the cwd
    assert main(["data.num=1", "evaluator=face", "resolutions=8", f"paths.output_dir={tmp_path / 'elsewhere'}"]) == 0
    assert (tmp_path / "elsewhere" / "privacy" / "privacy_synthetic" / "results.json").exists()


def test_an_unwritable_out_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    (tmp_path / "file").write_text("x")
    started = time.perf_counter()
    assert main(["evaluator=face", f"out={tmp_path / 'file' / 'sub'}"]) == 2     # under a file
    assert "cannot write there" in _one_line_error(capsys) and time.perf_counter() - started < 5
    ro = tmp_path / "ro"
    ro.mkdir()
    import ulrzoo.config.validation as validation
    real = validation.os.access
    # a read-only folder (as root, chmod alone does not stop writes, so os.access says what a user would see)
    monkeypatch.setattr(validation.os, "access", lambda p, mode: False if str(p) == str(ro) else real(p, mode))
    assert main(["evaluator=face", f"out={ro}"]) == 2
    err = _one_line_error(capsys)
    assert err.startswith(f"error: out={ro}: cannot write there (permission denied)")
    assert list(ro.iterdir()) == []


def test_two_evaluations_into_one_out_take_turns(tmp_path, caplog):
    from ulrzoo.core.io import folder_lock

    out = tmp_path / "o"
    out.mkdir()
    done = {}

    def second():
        done["rc"] = main(["data.num=1", "evaluator=face", "resolutions=8", f"out={out}"])

    with caplog.at_level("INFO", logger="ulrzoo"):
        with folder_lock(out, "evaluation") as waited:     # a first evaluation holds the folder
            assert waited is False
            t = threading.Thread(target=second)
            t.start()
            time.sleep(1.0)
            assert t.is_alive() and not (out / "results.json").exists()      # it waits; it does not write
        t.join(60)
    assert done["rc"] == 0 and (out / "results.json").exists()
    assert any("another evaluation is writing into" in r.getMessage() for r in caplog.records)
    assert sorted(p.name for p in out.iterdir()) == ["privacy_examples.npz", "results.json"]   # no lock file left


# ---- Bad 6: two models that share a folder name ------------------------------------------------------------

def _sr_model(folder, lr_size=8):
    """An untrained SR-only model file (the attacker's format), made in a second without training."""
    from ulrzoo.config.compose import compose
    from ulrzoo.core.io import atomic_torch_save
    from ulrzoo.inference.model_file import run_weights_file
    from ulrzoo.inference.parts import build_sr_part

    overrides = ["+pipeline=sr_pretrain", "+seg=deeplab", "scale=quick", f"degrade.lr_size={lr_size}",
                 "scale.hr=64", "scale.sr_in=8", "seed=0"]
    cfg = compose(overrides)
    torch.manual_seed(len(str(folder)))
    sr, _ = build_sr_part(cfg)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_torch_save(folder / "weights.pt", run_weights_file({"sr": sr.state_dict()}, cfg, overrides))
    return folder


def test_models_sharing_a_folder_name_keep_their_own_rows(tmp_path, capsys):
    a = _sr_model(tmp_path / "runs" / "quick-seed0" / "tag")
    b = _sr_model(tmp_path / "runs" / "quick-seed1" / "tag")
    c = _sr_model(tmp_path / "other")
    out = tmp_path / "ev"
    assert main(["data.num=1", "evaluator=face", "resolutions=8", f"ckpt={a}", f"ckpt={b / 'weights.pt'}",
                 f"attack={c}", f"out={out}"]) == 0
    printed = capsys.readouterr().out
    block = json.loads((out / "results.json").read_text())["privacy"]
    keys = [r["key"] for r in block["rows"]]
    assert keys == ["raw8", "sr8[quick-seed0/tag]", "sr8[quick-seed1/tag]", "attack8[other]"]
    assert [r["model_dir"] for r in block["rows"][1:3]] == [str(a.resolve()), str(b.resolve())]
    assert set(block["images"]) == set(keys) and all(len(v) == 1 for v in block["images"].values())
    for key in keys:      # the printed table has every row
        assert any(line.split()[:1] == [key] for line in printed.splitlines()), key
    with np.load(out / "privacy_examples.npz") as ex:
        assert {k.split("/", 1)[1] for k in ex.files} == {"full", *keys}
    # the report's Table 7 shows both models
    from ulrzoo.report.collect import PrivacyResult
    from ulrzoo.report.privacy import table7
    t = table7([PrivacyResult(out, block)])
    face = [row for row in t.rows if row.label.startswith("face presence")]
    assert [row.label.split(") (", 1)[1] for row in face] == ["quick-seed0/tag) (64 px output)",
                                                              "quick-seed1/tag) (64 px output)"]
    assert [row.runs for row in face] == [(str(a),), (str(b / "weights.pt"),)]
    assert face[0].cells["r8"].ours.mean == block["rows"][1]["p_non"]["face"]["all"]["p_non"]


def test_the_same_model_twice_is_refused(tmp_path, capsys):
    a = _sr_model(tmp_path / "m")
    assert main(["evaluator=face", f"ckpt={a}", f"ckpt={a / 'weights.pt'}", f"out={tmp_path / 'o'}"]) == 2
    assert "name the same model" in _one_line_error(capsys)


def test_an_evaluator_setting_of_the_wrong_type_is_one_line(tmp_path, capsys):
    assert main(["evaluator=ocr", "evaluator.ocr.text_score=abc", f"out={tmp_path / 'o'}"]) == 2
    err = _one_line_error(capsys)
    assert err.startswith("error: evaluator=ocr: its settings do not fit") and "evaluator.ocr.text_score=abc" in err
