"""Table 9 from navigation results.json files: the paper's success rates beside ours."""

from __future__ import annotations

import json

import pytest

from ulrzoo.metrics.stats import wilson_interval
from ulrzoo.report.nav import nav_tables
from ulrzoo.report.writers import to_markdown


def results(name, success, zoo=None):
    return {"nav": {"name": name, "zoo": zoo, "run": {"data": "simworld", "scale": "quick"} if zoo else {}},
            "summary": {"trials": 40, "success": success, "spl": success / 2, "mean_steps": 100.0,
                        "temporal_consistency": 0.9, "seconds_per_episode": {"episode": 5.0}}}


def test_table9_puts_the_papers_numbers_beside_ours(tmp_path):
    for name, s, zoo in [("ours", 0.6, "ours"), ("oracle", 0.8, None)]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(results(name, s, zoo)))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "results.json").write_text(json.dumps({"run": {}, "test": {}}))   # a training run: not a row
    [table] = nav_tables([tmp_path])
    rows = {r.label: r for r in table.rows}
    ours = rows["Ours"].cells["success"]
    assert ours.ours.mean == 0.6 and ours.paper == 0.85 and ours.diff == pytest.approx(-0.25)
    assert rows["FJL-Deep"].cells["success"].ours is None and rows["FJL-Deep"].cells["success"].paper == 0.625
    assert rows["Oracle (ground-truth segmentation)"].cells["seconds_per_episode"].ours.mean == 5.0
    assert "Table 9" in to_markdown(table)
    assert nav_tables([tmp_path / "run"]) == []
    # each row's success with its Wilson interval: Ours 24 of 40, the oracle 32 of 40
    [note] = [n for n in table.notes if n.startswith("success, 95% Wilson interval")]
    for label, wins in (("Ours", 24), ("Oracle (ground-truth segmentation)", 32)):
        low, high = wilson_interval(wins, 40)
        assert f"{label}: [{low:.2f}, {high:.2f}] over 40" in note
    assert "FJL-Deep:" not in note   # no evaluation, no interval


def test_table9_says_how_many_trials_ran_and_of_which_protocol(tmp_path):
    """Not "over 1 trials (4 targets x 2 starts x 5 repeats)" when one trial of protocol.repeats=1 ran; an
    evaluation with no trial is no row (it showed as n=1 over 0 trials)."""
    one = results("ours", 1.0, "ours")
    one["nav"]["protocol"] = {"targets": ["table"], "starts": ["room"], "repeats": 1}
    one["summary"]["trials"] = 1
    cut = results("oracle", 1.0)
    cut["nav"]["protocol"] = {"targets": ["sofa", "chair", "table", "painting"], "starts": ["corridor", "room"],
                              "repeats": 5}
    cut["summary"]["trials"] = 3
    empty = results("fjl-deep", 0.0, "fjl-deep")
    empty["summary"] = {"trials": 0, "success": None}
    for name, raw in [("ours", one), ("oracle", cut), ("empty", empty)]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(raw))
    [table] = nav_tables([tmp_path])
    over = table.caption.split("success rate over ")[1].split(". Paper:")[0].split("; ")
    assert sorted(over) == ["1 trial (1 target x 1 start x 1 repeat)", "3 of 40 trials (4 targets x 2 starts x 5 repeats)",
                            "the paper: 40 trials, 4 targets x 2 starts x 5 repeats"]
    rows = {r.label: r for r in table.rows}
    assert rows["Ours"].cells["trials"].ours.mean == 1
    assert rows["Oracle (ground-truth segmentation)"].cells["trials"].ours.mean == 3
    assert rows["FJL-Deep"].n == 0 and any("no trial ran" in n and "empty" in n for n in table.notes)
    full = results("ours", 0.5, "ours")
    full["nav"]["protocol"] = cut["nav"]["protocol"]
    (tmp_path / "ours" / "results.json").write_text(json.dumps(full))
    [table] = nav_tables([tmp_path / "ours"])
    assert "success rate over 40 trials (4 targets x 2 starts x 5 repeats). Paper:" in table.caption
    full["nav"]["protocol"] = {**cut["nav"]["protocol"], "houses": 5}
    full["summary"]["trials"] = 200
    (tmp_path / "ours" / "results.json").write_text(json.dumps(full))
    [table] = nav_tables([tmp_path / "ours"])
    assert "over 200 trials (5 houses x 4 targets x 2 starts x 5 repeats); the paper: 40 trials" in table.caption


def test_table9_tests_the_papers_pairs_on_the_same_trials(tmp_path):
    """McNemar's exact test, Ours vs each baseline, on the trials both ran (an independent count here)."""
    keys = [(h, t, "room", r) for h in (0, 1) for t in ("sofa", "chair") for r in range(5)]   # 20 trials
    ours = [True] * 16 + [False] * 4
    fjl = [True] * 6 + [False] * 14
    for name, wins in (("ours", ours), ("fjl-deep", fjl)):
        raw = results(name, sum(wins) / 20, name)
        raw["trials"] = [{"house": h, "target": t, "start": s, "seed": r, "success": w} for (h, t, s, r), w in zip(keys, wins)]
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(raw))
    [table] = nav_tables([tmp_path])
    [note] = [n for n in table.notes if n.startswith("paired tests")]
    from scipy.stats import binomtest
    p = binomtest(0, 10, 0.5).pvalue      # 10 trials won by Ours only, none by FJL only
    assert f"Ours vs FJL-Deep: 10 vs 0 trials won by one only, of 20 shared, McNemar exact p = {p:.3g}" in note
    assert "Ours succeeds more often" in note and "MMT-Seg-DF" not in note   # no evaluation, no test
    assert {c.key for c in table.columns} >= {"soft_spl", "success_1m", "final_distance_m", "mean_collisions"}
