"""The attack trains a few steps and writes a checkpoint that load_checkpoint reads back, which the
evaluation then scores as an "attack" row."""

import json

import pytest
import torch

from ulrzoo.cli.attack import main
from ulrzoo.core.errors import reset_warn_once
from ulrzoo.inference.checkpoint import load_checkpoint


def test_attack_trains_and_writes_a_loadable_checkpoint(tmp_path, capsys, monkeypatch):
    out = tmp_path / "att"
    monkeypatch.setenv("ULRZOO_WEIGHTS", str(tmp_path / "no-weights"))
    reset_warn_once()
    with pytest.warns(UserWarning, match=r"(?s)RANDOM weights.*vgg11 \(afe.weights\)") as warned:
        assert main(["train", "data=privacy_synthetic", "lr_size=8", "steps=2", "num=4", "hr=64", "sr_in=16",
                     "crop=32", f"out={out}"]) == 0
    assert not any("alexnet" in str(w.message) for w in warned)   # only the parts the attacker builds
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"results: {out / 'results.json'}"
    loaded = load_checkpoint(out)
    assert loaded.seg is None and loaded.lr_size == 8 and loaded.hr_size == 64
    saved = torch.load(out / "weights.pt", weights_only=True)["sr"]
    for k, v in loaded.sr.state_dict().items():
        assert torch.equal(v, saved[k]), k
    sr = loaded.model.super_resolve(torch.rand(1, 3, 8, 8))
    assert sr.shape == (1, 3, 64, 64)
    res = json.loads((out / "results.json").read_text())["attack"]
    assert res["steps"] == 2 and res["loss_weights"] == {"l1": 1.0, "percep": 0.05}

    from ulrzoo.cli.privacy import main as evaluate_main
    ev = tmp_path / "ev"
    assert evaluate_main(["data.num=4", "evaluator=face", "resolutions=8", f"attack={out}", f"out={ev}"]) == 0
    rows = json.loads((ev / "results.json").read_text())["privacy"]["rows"]
    assert [r["key"] for r in rows] == ["raw8", "attack8[att]"]
    # Privacy by construction: the evaluation writes only under its output folder.
    assert sorted(p.name for p in ev.iterdir()) == ["privacy_examples.npz", "results.json"]


def test_bad_usage():
    assert main(["fit"]) == 2
    assert main(["train", "data=privacy_folder"]) == 2
