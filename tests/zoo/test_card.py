"""``ulrzoo zoo card``: Hugging Face model cards, parsed back with ``huggingface_hub.ModelCard``.

A run's card is made from hand-written run folders in the layout a sweep writes (three seeds side by side, each
with results.json, config.yaml and weights.pt) and a privacy evaluation whose SR rows name the run; the committed
cards are checked against the committed report's tables they were made from."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml
from huggingface_hub import ModelCard

from ulrzoo.cli.zoo import main as zoo_main
from ulrzoo.zoo.card import from_report, render
from ulrzoo.zoo.registry import load_zoo

from helpers.paths import REPO

SEEDS = {0: 0.30, 1: 0.32, 2: 0.28}
CONFIG = {"pipeline": {"name": "ours", "alpha": 0.3, "weights": {"l2": 0.5, "fea": 0.01, "adv": 0.01}},
          "seg": {"name": "deeplab"}, "sr": {"_target_": "ulrzoo.models.sr.RRDBNet"},
          "scale": {"name": "quick", "hr": 64, "lr": 0.001, "batch_size": 8}, "degrade": {"lr_size": 16,
          "method": "bicubic"}, "num_classes": 14, "data": {"name": "synthetic", "splits": {"train": 900, "val": 67,
                                                                                              "test": 67}}}


def fake_run(folder: Path, seed: int, miou: float) -> Path:
    folder.mkdir(parents=True)
    results = {"run": {"pipeline": "ours", "seg": "deeplab", "scale": "quick", "seed": seed, "data": "synthetic",
                       "zoo": "ours", "overrides": ["+pipeline=ours", "+seg=deeplab", f"seed={seed}"]},
               "test": {"mIoU": miou, "mAcc": miou + 0.1, "lpips": None}, "efficiency": {"seconds_per_image": 0.01},
               "checkpoints": {"weights": str(folder / "weights.pt")}}
    (folder / "results.json").write_text(json.dumps(results))
    (folder / "config.yaml").write_text(yaml.safe_dump({**CONFIG, "seed": seed}))
    (folder / "weights.pt").write_bytes(b"not read by the card")
    return folder


@pytest.fixture
def runs(tmp_path):
    sweep = tmp_path / "sweeps" / "table3" / "2026-12-21"
    folders = {seed: fake_run(sweep / f"ours-quick-seed{seed}", seed, m) for seed, m in SEEDS.items()}
    fake_run(sweep / "fjl-quick-seed0", 0, 0.9).joinpath("results.json").write_text(json.dumps(
        {"run": {"pipeline": "fjl", "seg": "deeplab", "scale": "quick", "seed": 0, "data": "synthetic",
                 "overrides": ["+pipeline=fjl", "+seg=deeplab"]}, "test": {"mIoU": 0.9}}))   # another method
    privacy = tmp_path / "privacy"
    privacy.mkdir()
    row = {"source": "sr", "resolution": 16, "model_dir": str(folders[1]),
           "p_non": {"offline": {"all": {"p_non": 0.97}}, "ocr": {"all": {"p_non": 1.0}}}}
    (privacy / "results.json").write_text(json.dumps({"privacy": {"rows": [row]}}))
    return folders, privacy


def test_run_card_round_trips_through_model_card(runs, capsys):
    folders, privacy = runs
    assert zoo_main(["card", str(folders[1]), f"privacy={privacy}"]) == 0
    path = folders[1] / "README.md"
    assert capsys.readouterr().out.strip() == str(path)   # beside weights.pt
    card = ModelCard.load(path)
    data = card.data
    assert data.library_name == "ulrzoo" and data.license == "apache-2.0" and data.datasets == ["synthetic"]
    assert {"pipeline-ours", "backbone-deeplab", "ultra-low-resolution"} <= set(data.tags)
    assert data.metrics == ["mIoU", "mAcc"]
    results = {r.metric_type: r.metric_value for r in data.eval_results}
    mean = sum(SEEDS.values()) / 3
    assert results["mIoU"] == pytest.approx(mean, abs=1e-6) and results["mAcc"] == pytest.approx(mean + 0.1, abs=1e-6)
    text = card.text
    # every test metric, per seed of the group (the fjl run beside it is not in it; a null metric is left out)
    assert "| metric | mean ± std | n | seed 0 | seed 1 | seed 2 |" in text
    assert f"| mIoU | {mean:.4f} ± 0.0200 | 3 | 0.3000 | 0.3200 | 0.2800 |" in text
    assert "| lpips |" not in text and "0.9000" not in text
    assert "`+pipeline=ours +seg=deeplab`" in text and "ulrzoo zoo run ours" in text   # the zoo entry
    assert "| alpha | `0.3` |" in text and "| input (ULR) size | `16` |" in text   # key settings
    assert "train 900, val 67, test 67" in text   # data and split
    assert "16x16 pixels" in text and "Must not be used to identify" in text   # what it sees, what not for
    assert "| offline | 16 | P_non 0.9700 |" in text and "| ocr | 16 | P_non 1.0000 |" in text   # its privacy rows
    assert "ulrzoo predict ckpt=weights.pt" in text and "ulrzoo export ckpt=weights.pt format=onnx" in text


def test_a_run_without_the_others_has_no_seed_columns_and_no_privacy_rows(tmp_path, runs):
    folders, _ = runs
    alone = fake_run(tmp_path / "alone" / "quick-seed5", 5, 0.5)
    from ulrzoo.zoo.card import from_run

    text = render(from_run(alone))
    assert "| mIoU | 0.5000 | 1 | seed 5 |" not in text and "| mIoU | 0.5000 | 1 | 0.5000 |" in text
    assert "No privacy evaluation names this run" in text


def test_not_a_run_is_one_line_and_exit_2(tmp_path, capsys):
    assert zoo_main(["card", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no results.json" in err[0] and str(tmp_path) in err[0]
    assert not (tmp_path / "README.md").exists()


def test_a_run_folder_whose_path_holds_an_equals_sign_is_the_run(tmp_path, capsys):
    # run folders are named by their overrides (outputs/runs/ours-deeplab/quick-seed0/data.splits.test=2,...)
    folder = tmp_path / "quick-seed0" / "data.splits.test=2,seed=1"
    folder.mkdir(parents=True)
    assert zoo_main(["card", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "no results.json" in err and str(folder) in err and "unknown argument" not in err


SEEDS_REPORT = REPO / "baselines" / "quick-synthetic" / "seeds"


def table_value(entry: str, metric: str) -> float:
    for table in ("table3", "ours"):   # the paper's rows, then ulrzoo's own entries
        with (SEEDS_REPORT / "tables" / f"{table}.csv").open() as f:
            for r in csv.DictReader(f):
                if r["entry"] == entry and r["metric"] == metric:
                    return float(r["ours_mean"])
    raise KeyError(entry)


def test_committed_cards_parse_and_match_the_committed_tables():
    zoo_table = (REPO / "baselines" / "README.md").read_text()
    cards = sorted((SEEDS_REPORT / "cards").glob("*/README.md"))
    assert len(cards) == 24
    for path in cards:
        name = path.parent.name
        card = ModelCard.load(path)
        results = {r.metric_type: r.metric_value for r in card.data.eval_results}
        assert results["mIoU"] == pytest.approx(table_value(name, "mIoU"), abs=1e-6), name
        assert f"| [`{name}`](quick-synthetic/seeds/cards/{name}/README.md) |" in zoo_table   # linked from the zoo
    ours = (SEEDS_REPORT / "cards" / "ours" / "README.md").read_text()
    assert "| Table 8 (P-non, offline readers) | 16 | P_non 0.9923 |" in ours


def test_committed_card_is_what_the_generator_writes_now():
    # the committed files are this code's output (no hand edits): one entry, rendered again
    zoo = load_zoo()
    committed = (SEEDS_REPORT / "cards" / "pp-deep" / "README.md").read_text()
    settings_block = committed.split("## Settings")[1].split("## Data")[0]
    fresh = render(from_report(SEEDS_REPORT, "pp-deep", zoo, None, None))
    assert fresh.split("## Test metrics")[1].split("## What")[0] == committed.split("## Test metrics")[1].split("## What")[0]
    assert "| pipeline | `pp` |" in settings_block
