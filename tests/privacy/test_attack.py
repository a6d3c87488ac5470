"""The attack trains a few steps and writes a checkpoint that load_checkpoint reads back, which the
evaluation then scores as an "attack" row."""

import json

import pytest
import torch

from ulrzoo.cli.attack import main
from ulrzoo.core.errors import reset_warn_once
from ulrzoo.inference.checkpoint import load_checkpoint


def test_attack_outputs_384_trains_and_writes_a_loadable_checkpoint(tmp_path, capsys):
    out = tmp_path / "att"
    assert main(["train", "data=privacy_synthetic", "lr_size=8", "steps=2", "num=4", "batch=2", f"out={out}"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"results: {out / 'results.json'}"
    loaded = load_checkpoint(out)
    assert loaded.seg is None and loaded.lr_size == 8 and loaded.hr_size == 384
    assert type(loaded.sr).__name__ == "ShuffleSR"
    saved = torch.load(out / "weights.pt", weights_only=True)["sr"]
    for k, v in loaded.sr.state_dict().items():
        assert torch.equal(v, saved[k]), k
    sr = loaded.model.super_resolve(torch.rand(1, 3, 8, 8))
    assert sr.shape == (1, 3, 384, 384)   # the paper's output size, from the 8x8 frame itself
    res = json.loads((out / "results.json").read_text())["attack"]
    assert res["steps"] == 2 and res["arch"] == "shuffle" and res["crop"] == 144 and res["sr_in"] == 8
    assert res["face_share"] == 0.5 and res["face_weight"] == 2.0
    assert res["loss_weights"] == {"l1": 0.2, "region": 1.0, "edge": 1.0, "percep": 0.0}
    assert set(res["history"][0]) == {"step", "loss", "l1", "region", "edge"}   # no perceptual term: no VGG here

    from ulrzoo.cli.privacy import main as evaluate_main
    ev = tmp_path / "ev"
    assert evaluate_main(["data.num=4", "evaluator=face", "resolutions=8", f"attack={out}", f"out={ev}"]) == 0
    block = json.loads((ev / "results.json").read_text())["privacy"]
    rows = block["rows"]
    assert [r["key"] for r in rows] == ["raw8", "attack8[att]"]
    assert rows[1]["output_size"] == 384 and rows[1]["regions"]["n"] == rows[0]["regions"]["n"] > 0
    assert [(c["a"], c["b"]) for c in block["comparisons"]] == [("raw8", "attack8[att]")] * 2   # face, offline
    # Privacy by construction: the evaluation writes only under its output folder.
    assert sorted(p.name for p in ev.iterdir()) == ["privacy_examples.npz", "results.json"]


def test_the_paper_arch_still_trains_at_small_sizes(tmp_path, capsys):
    out = tmp_path / "rrdb"
    assert main(["train", "arch=rrdb", "lr_size=8", "steps=1", "num=2", "hr=64", "sr_in=16", "crop=32",
                 f"out={out}"]) == 0
    loaded = load_checkpoint(out)
    assert type(loaded.sr).__name__ == "RRDBNet" and loaded.hr_size == 64
    assert loaded.model.super_resolve(torch.rand(1, 3, 8, 8)).shape == (1, 3, 64, 64)


def test_a_perceptual_term_without_the_pretrained_vgg_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ULRZOO_WEIGHTS", str(tmp_path / "no-weights"))
    reset_warn_once()
    out = tmp_path / "att"
    with pytest.warns(UserWarning):   # the quick scale's usual warning, then the refusal
        assert main(["train", "lr_size=8", "steps=1", "num=2", "percep=0.05", f"out={out}"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "a random VGG is no loss" in err[0] and "percep=0.05" in err[0], err
    assert not out.exists()


def test_bad_usage():
    assert main(["fit"]) == 2
    assert main(["train", "data=privacy_folder"]) == 2


@pytest.mark.parametrize("args, says", [
    (["lr_size=abc"], "lr_size=abc: expected an integer >= 1"),
    (["lr_size=1.5"], "lr_size=1.5: expected an integer >= 1"),   # was read as 1
    (["batch=0"], "batch=0: expected an integer >= 1"),           # was a NonFiniteLossError: "Lower the learning rate"
    (["steps=0"], "steps=0: expected an integer >= 1"),           # was an untrained attacker, exit 0
    (["num=-3"], "num=-3: expected an integer >= 1"),
    (["lr=abc"], "lr=abc: expected a number > 0"),
    (["l1=0", "region=0", "edge=0"], "l1=0 region=0 edge=0 percep=0: the attacker needs a loss term"),
    (["arch=rrdb", "hr=100", "sr_in=32"], "hr=100 sr_in=32: hr must be sr_in times a power of two"),
    (["hr=100"], "hr=100 lr_size=16: arch=shuffle needs hr = lr_size x a product of 2s and 3s"),
    (["arch=unet"], "arch=unet: expected one of shuffle, rrdb"),
    (["face_share=1.5"], "face_share=1.5: expected a share between 0 and 1"),
    (["near_region=-0.1"], "near_region=-0.1: expected a share between 0 and 1"),
    (["face_weight=-1"], "face_weight=-1: expected a number >= 0"),
])
def test_bad_settings_are_one_line_exit_2_before_anything_runs(tmp_path, capsys, args, says):
    out = tmp_path / "att"
    assert main(["train", *args, f"out={out}"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith(f"error: {says}"), err
    assert not out.exists()


def test_a_read_only_out_is_refused_before_training(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")   # a folder below a file cannot be made (root ignores permission bits)
    assert main(["train", "steps=1", f"out={blocker / 'att'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: out={blocker / 'att'}: {blocker} is not a folder"), err


def test_the_default_out_follows_ulrzoo_output_and_paths_output_dir(tmp_path, monkeypatch, capsys):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("ULRZOO_WEIGHTS", str(tmp_path / "no-weights"))
    monkeypatch.setenv("ULRZOO_OUTPUT", str(tmp_path / "env-out"))
    tiny = ["train", "lr_size=8", "steps=1", "num=2", "batch=1"]
    assert main(tiny) == 0
    assert (tmp_path / "env-out" / "privacy" / "attack-lr8-quick" / "weights.pt").is_file()
    assert main([*tiny, f"paths.output_dir={tmp_path / 'set'}"]) == 0
    assert (tmp_path / "set" / "privacy" / "attack-lr8-quick" / "results.json").is_file()
    assert list(cwd.iterdir()) == []   # nothing in the working directory
    capsys.readouterr()
    assert main(["train", "--help"]) == 0
    shown = capsys.readouterr().out
    assert "outputs/privacy/attack-lr16-quick" in shown and "paths.output_dir=" in shown
