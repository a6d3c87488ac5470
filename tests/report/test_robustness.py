"""The robustness table: a run's own test metrics beside its evaluation under another test degradation,
the change paired by seed; degraded evaluations stay out of the zero-shot table."""

from __future__ import annotations

import json

import pytest

from ulrzoo.report.collect import collect
from ulrzoo.report.robustness import robustness_table
from ulrzoo.report.tables import build_tables
from ulrzoo.zoo.registry import load_zoo

RUN = {"pipeline": "ours", "seg": "deeplab", "scale": "quick", "data": "synthetic", "zoo": "ours",
       "is_stage": False, "overrides": ["+pipeline=ours", "+seg=deeplab"]}


def write(folder, seed, test, degrade_test=None):
    folder.mkdir(parents=True)
    results = {"run": {**RUN, "seed": seed}, "test": test}
    if degrade_test is not None:
        results["eval"] = {"data": "synthetic", "degrade_test": degrade_test,
                           "degradation": "SensorDegradation(lr_size=16, full_well=2000.0)"}
    (folder / "results.json").write_text(json.dumps(results))


def test_the_change_pairs_each_seed_with_itself(tmp_path):
    own = {0: (0.20, 0.30, 0.10), 1: (0.24, 0.34, 0.12)}
    noisy = {0: (0.15, 0.26, 0.07), 1: (0.21, 0.33, 0.08)}
    for seed in (0, 1):
        write(tmp_path / f"run{seed}", seed, dict(zip(("mIoU", "mAcc", "BF"), own[seed])))
        write(tmp_path / f"sensor{seed}", seed, dict(zip(("mIoU", "mAcc", "BF"), noisy[seed])), "sensor")
    write(tmp_path / "run9", 9, {"mIoU": 0.9, "mAcc": 0.9, "BF": 0.9})   # a seed without a degraded eval
    records = collect([tmp_path]).records
    table = robustness_table(records)
    [row] = table.rows
    assert row.label == "Ours [quick/synthetic] under sensor" and row.entry == "ours"
    change = row.cells["mIoU_change"].ours
    assert change.mean == pytest.approx(((0.15 - 0.20) + (0.21 - 0.24)) / 2) and change.n == 2
    assert change.std == pytest.approx(abs(-0.05 - -0.03) / 2 ** 0.5)    # sample std of two values
    assert row.cells["mIoU_test"].ours.mean == pytest.approx(0.18)
    assert row.cells["mIoU_own"].ours.n == 3                              # the own column is every run's
    assert row.cells["BF_change"].ours.mean == pytest.approx(((0.07 - 0.10) + (0.08 - 0.12)) / 2)
    assert "SensorDegradation" in table.notes[0]
    zero_shot = next(t for t in build_tables(records, load_zoo()) if t.name == "table6")
    assert all(r.n == 0 for r in zero_shot.rows)   # a degraded eval of the run's own data is not zero-shot


def test_no_degraded_evaluation_no_table(tmp_path):
    write(tmp_path / "run0", 0, {"mIoU": 0.2, "mAcc": 0.3, "BF": 0.1})
    assert robustness_table(collect([tmp_path]).records) is None
