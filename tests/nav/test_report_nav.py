"""Table 9 from navigation results.json files: the paper's success rates beside ours."""

from __future__ import annotations

import json

import pytest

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
