"""The significance test of the paper's orderings: the textbook paired t-test, the verdicts, and the table."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest
from scipy import stats

from ulrzoo.report.claims import CLAIMS, MARGIN, claims_table, judge, paired_test, power, seeds_needed, tost, verdicts
from ulrzoo.report.collect import collect
from ulrzoo.report.readme import zoo_readme
from ulrzoo.zoo.registry import load_zoo

# Student's sleep data (Cushny & Peebles 1905; R's `sleep`): extra hours of sleep under two drugs, 10 patients.
# The textbook answer, R's t.test(extra ~ group, data = sleep, paired = TRUE): t = -4.0621, df = 9,
# p-value = 0.002833 (two-sided), so 0.0014165 one-sided for drug 2 > drug 1.
DRUG1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
DRUG2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


def test_paired_t_test_gives_the_textbook_answer():
    t, p = paired_test(DRUG2, DRUG1)
    assert t == pytest.approx(4.0621, abs=5e-5)
    assert p == pytest.approx(0.002833 / 2, abs=5e-7)
    t_rev, p_rev = paired_test(DRUG1, DRUG2)
    assert t_rev == pytest.approx(-4.0621, abs=5e-5) and p_rev == pytest.approx(1 - 0.002833 / 2, abs=5e-7)
    assert judge([1.0] * 10, t, p) == "holds" and judge([-1.0] * 10, t_rev, p_rev) == "reversed"


def test_verdicts_without_noise_or_pairs():
    assert paired_test([1, 2], [0, 1]) == (None, None)                     # the same gap at both seeds
    assert judge([1.0, 1.0], None, None).startswith("holds")
    assert judge([0.1], None, None).startswith("not testable")
    assert judge([0.1, -0.1, 0.05], 0.3, 0.4) == "undecided"
    assert judge([0.001, -0.002, 0.0], 0.3, 0.4, p_tost=0.01) == "equivalent within ±1 point"
    assert judge([0.001, -0.002, 0.0], 0.3, 0.4, p_tost=0.2) == "undecided"
    assert judge([0.05] * 3, 1.0, 0.01, p_tost=0.01) == "holds"     # a significant gap wins over equivalence
    with pytest.raises(ValueError, match="pairs"):
        paired_test([1, 2, 3], [1, 2])


def test_claims_list_the_papers_orderings():
    assert CLAIMS[:3] == (("ours", "fjl-deep"), ("ours", "ours-wo-sad"), ("ours", "ours-wo-afe"))
    assert ("fjl-deep", "mmtseg-deep") in CLAIMS and ("srpp-sam", "pp-sam") in CLAIMS
    zoo = load_zoo()
    assert all(a in zoo and b in zoo for a, b in CLAIMS)


def fake(folder, zoo, pipeline, seed, miou, **test):
    folder.mkdir(parents=True)
    run = {"pipeline": pipeline, "seg": "deeplab", "scale": "quick", "seed": seed, "data": "synthetic", "zoo": zoo,
           "is_stage": False, "overrides": [f"+pipeline={pipeline}", "+seg=deeplab"]}
    (folder / "results.json").write_text(json.dumps({"run": run, "test": {"mIoU": miou, "mAcc": 0.3, **test}}))


OURS, FJL, WO_SAD = [0.20, 0.22, 0.21], [0.15, 0.16, 0.17], [0.19, 0.23, 0.20]   # test mIoU at seeds 0, 1, 2


def three_seeds(tmp_path):
    """Ours, FJL Deep and Ours w/o SAD at seeds 0-2: Ours beats FJL at every seed, w/o SAD only at some."""
    for seed in range(3):
        fake(tmp_path / f"ours{seed}", "ours", "ours", seed, OURS[seed])
        fake(tmp_path / f"fjl{seed}", "fjl-deep", "fjl", seed, FJL[seed])
        fake(tmp_path / f"sad{seed}", "ours-wo-sad", "ours", seed, WO_SAD[seed])


def test_claims_from_runs_pair_by_seed(tmp_path):
    three_seeds(tmp_path)
    fake(tmp_path / "fjl9", "fjl-deep", "fjl", 9, 0.9)      # a seed only one side has: not a pair
    records = collect([tmp_path]).records
    found = {(v.better, v.worse): v for v in verdicts(records)}
    v = found["ours", "fjl-deep"]
    assert len(v.diffs) == 3 and v.verdict == "holds"
    assert v.p == pytest.approx(paired_test(OURS, FJL)[1])
    assert found["ours", "ours-wo-sad"].verdict == "undecided"
    assert v.seeds_needed == seeds_needed(statistics.stdev(v.diffs)) and v.p_tost == tost(list(v.diffs))
    table = claims_table(records, load_zoo())
    labels = [r.label for r in table.rows]
    assert "Ours > FJL Deep [quick/synthetic]: holds" in labels
    assert table.rows[0].cells["pairs"].ours.mean == 3
    assert claims_table([], load_zoo()) is None


def test_the_zoo_readme_says_which_orderings_reproduce(tmp_path):
    three_seeds(tmp_path)
    text = zoo_readme(collect([tmp_path]).records, load_zoo(), "ulrzoo report X", "R")
    section = text.split("## Which of the paper's orderings reproduce here")[1].split("## Reproduce")[0]
    holds, rest = section.split("Do not reproduce")
    p = paired_test(OURS, FJL)[1]
    # the gap: mean and sample std of [0.05, 0.06, 0.04]
    assert f"- Ours > FJL Deep [quick/synthetic]: **holds** (Δ mIoU +0.0500 ± 0.0100 over 3 seed pairs, p = {p:.4f})" \
        in holds
    assert "(1 of 2 tested)" in holds and "Ours w/o SAD" not in holds
    assert "- Ours > Ours w/o SAD [quick/synthetic]: **undecided**" in rest
    assert f"TOST p = {tost([a - b for a, b in zip(OURS, WO_SAD)]):.4f})" in rest
    assert "Not testable yet" not in text
    fake(tmp_path / "wo_afe0", "ours-wo-afe", "ours", 0, 0.1)   # one seed: listed apart, not counted as tested
    untested = zoo_readme(collect([tmp_path]).records, load_zoo(), "cmd", "R").split("Not testable yet")[1]
    assert "- Ours > Ours w/o AFE [quick/synthetic]: **not testable" in untested
    assert "## Which of the paper" not in zoo_readme([], load_zoo(), "cmd", "R")   # no runs: no section


def test_the_boundary_term_is_tested_on_bf_and_miou_but_is_no_paper_ordering(tmp_path):
    bf_ours, bf_boundary = [0.10, 0.12, 0.11], [0.14, 0.15, 0.16]
    for seed in range(3):
        fake(tmp_path / f"ours{seed}", "ours", "ours", seed, 0.20, BF=bf_ours[seed])
        fake(tmp_path / f"bnd{seed}", "ours-boundary", "ours", seed, 0.20 + 0.01 * (seed - 1), BF=bf_boundary[seed])
    records = collect([tmp_path]).records
    rows = {r.label: r for r in claims_table(records, load_zoo()).rows}
    bf = rows["Ours + boundary term (ulrzoo) > Ours [quick/synthetic] (BF): holds"]
    assert bf.cells["p"].ours.mean == pytest.approx(paired_test(bf_boundary, bf_ours)[1])
    assert bf.cells["diff"].ours.mean == pytest.approx(0.04)
    assert "Ours + boundary term (ulrzoo) > Ours [quick/synthetic]: undecided" in rows
    assert all(v.metric == "mIoU" and v.better != "ours-boundary" for v in verdicts(records))  # the paper's only


def test_tost_against_the_two_one_sided_t_statistics_by_hand():
    diffs = [0.002, -0.001, 0.004, 0.000, 0.003, -0.002, 0.001, 0.002]
    n, mean, sd = len(diffs), sum(diffs) / len(diffs), statistics.stdev(diffs)
    se = sd / math.sqrt(n)
    p_lower = stats.t.sf((mean + MARGIN) / se, n - 1)    # H0: mean <= -margin
    p_upper = stats.t.cdf((mean - MARGIN) / se, n - 1)   # H0: mean >= +margin
    assert tost(diffs) == pytest.approx(max(p_lower, p_upper), rel=1e-9)
    assert tost(diffs) < 0.05 and judge(diffs, *paired_test([d + 1 for d in diffs], [1.0] * n),
                                        tost(diffs)) == "equivalent within ±1 point"
    wide = [0.03, -0.02, 0.01]          # the interval reaches past ±1 point: not equivalent
    assert tost(wide) > 0.05
    assert tost([0.01]) is None and tost([0.003, 0.003]) is None


def test_power_and_the_seed_count_against_gpower_and_a_simulation():
    # G*Power's paired one-tailed t-test, dz = 0.5, alpha .05, power .80: total sample size 27 (actual power .8118)
    assert seeds_needed(2.0, effect=1.0) == 27
    assert power(27, 2.0, effect=1.0) == pytest.approx(0.8118, abs=5e-4)
    # the spread of Ours - FJL Deep over the first 3 seeds (.0101): 8 pairs; a simulation of the test agrees
    sd, n = 0.0101, seeds_needed(0.0101)
    assert n == 8 and power(n - 1, sd) < 0.8 <= power(n, sd)
    rng = np.random.default_rng(0)
    d = rng.normal(MARGIN, sd, size=(40000, n))
    t = d.mean(1) / (d.std(1, ddof=1) / math.sqrt(n))
    assert (t > stats.t.ppf(0.95, n - 1)).mean() == pytest.approx(power(n, sd), abs=0.01)
    assert seeds_needed(0.0) == 2 and seeds_needed(1.0, limit=50) is None


def test_claims_on_evaluations_of_the_runs_are_tested_apart(tmp_path):
    """The runs' evaluations on a larger test split (`ulrzoo eval ... data.splits.test=670`) give their own rows,
    paired by seed as the runs are; the runs' own rows stay as they were."""
    three_seeds(tmp_path)
    bigger = {"ours": [0.30, 0.31, 0.32], "fjl-deep": [0.28, 0.30, 0.30]}
    for name, values in bigger.items():
        for seed, miou in enumerate(values):
            folder = tmp_path / "eval" / f"{name}{seed}"
            fake(folder, name, name.split("-")[0], seed, miou, images=670)
            results = json.loads((folder / "results.json").read_text())
            (folder / "results.json").write_text(json.dumps({**results, "eval": {"data": "synthetic"}}))
    records = collect([tmp_path]).records
    runs = {(v.better, v.worse): v for v in verdicts(records)}
    evals = {(v.better, v.worse): v for v in verdicts(records, kind="in_domain")}
    assert verdicts(records, kind="eval") == []  # on the runs' own data set: not zero-shot
    assert set(evals) == {("ours", "fjl-deep")} and evals["ours", "fjl-deep"].images == 670
    assert evals["ours", "fjl-deep"].diffs == pytest.approx((0.02, 0.01, 0.02))
    assert evals["ours", "fjl-deep"].p == pytest.approx(paired_test(bigger["ours"], bigger["fjl-deep"])[1])
    assert runs["ours", "fjl-deep"].diffs == pytest.approx((0.05, 0.06, 0.04))
    labels = [r.label for r in claims_table(records, load_zoo()).rows]
    assert "Ours > FJL Deep [quick/synthetic, eval on 670 test images]: holds" in labels
    assert "Ours > FJL Deep [quick/synthetic]: holds" in labels
