"""Does each of the paper's orderings hold beyond the seed noise? A paired t-test over seeds, per data set and scale.

For a claim "A > B" (mIoU) the pairs are the runs of A and B with the same seed at the same data set and scale
(the seed fixes the data order and the initialisation of both, so the difference is paired). The test is
Student's paired t-test (scipy.stats.ttest_rel), one-sided in the claim's direction:
- holds: the mean difference is positive and p < ALPHA;
- reversed: B beats A with p < ALPHA (the one-sided test the other way);
- within seed noise: neither (with 2 pairs a t-test has 1 degree of freedom: only a large, steady gap shows);
- no pairs / one pair: not testable (a single seed says nothing about the noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats

from ulrzoo.report.collect import Record, Stat
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table
from ulrzoo.zoo.registry import ZooEntry

ALPHA = 0.05
FAMILIES = ("fjl", "mmtseg", "mmtsr", "srpp", "pp")     # the paper's Table 3 ordering, best first
BACKBONES = ("deep", "df", "sam")
# The paper's claims, as (better, worse) zoo entries: the method's parts, then the pipeline families per backbone.
CLAIMS: tuple[tuple[str, str], ...] = (
    ("ours", "fjl-deep"), ("ours", "ours-wo-sad"), ("ours", "ours-wo-afe"),
    *((f"{a}-{b}", f"{c}-{b}") for b in BACKBONES for a, c in zip(FAMILIES, FAMILIES[1:])),
)
COLUMNS = (Column("diff", "Δ mIoU (A - B)", 4, **OURS_ONLY), Column("diff_std", "std of Δ", 4, **OURS_ONLY),
           Column("pairs", "seed pairs", 0, **OURS_ONLY), Column("t", "t", 2, **OURS_ONLY),
           Column("p", "p (one-sided)", 4, **OURS_ONLY))


@dataclass(frozen=True)
class Verdict:
    """One claim at one data set and scale: the paired differences and the test's answer."""

    better: str
    worse: str
    data: str | None
    scale: str | None
    diffs: tuple[float, ...]
    t: float | None
    p: float | None      # one-sided, in the claim's direction
    verdict: str


def paired_test(a: list[float], b: list[float]) -> tuple[float | None, float | None]:
    """(t, one-sided p for mean(a - b) > 0) of Student's paired t-test; (None, None) below 2 pairs or when every
    difference is the same (zero variance: no noise to test against)."""
    if len(a) != len(b):
        raise ValueError(f"paired_test: {len(a)} and {len(b)} values; pairs need one of each")
    diffs = [x - y for x, y in zip(a, b)]
    if len(diffs) < 2 or max(diffs) == min(diffs):
        return None, None
    result = stats.ttest_rel(a, b, alternative="greater")
    return float(result.statistic), float(result.pvalue)


def judge(diffs: list[float], t: float | None, p: float | None) -> str:
    if len(diffs) < 2:
        return "not testable (fewer than 2 seeds with both methods)"
    if p is None:
        same = diffs[0]
        return ("holds (the same positive gap at every seed)" if same > 0 else
                "reversed (the same negative gap at every seed)" if same < 0 else "tie at every seed")
    if p < ALPHA:
        return "holds"
    if 1 - p < ALPHA:   # the one-sided p of the opposite claim (continuous t: the two add up to 1)
        return "reversed"
    return "within seed noise"


def verdicts(records: list[Record], metric: str = "mIoU") -> list[Verdict]:
    """Every claim of CLAIMS that has runs of both sides, per (data, scale)."""
    by_key: dict[tuple, Record] = {(r.name, r.data, r.scale): r for r in records if r.kind == "run"}
    settings = sorted({(r.data, r.scale) for r in records if r.kind == "run"}, key=str)
    out = []
    for better, worse in CLAIMS:
        for data, scale in settings:
            a, b = by_key.get((better, data, scale)), by_key.get((worse, data, scale))
            if a is None or b is None:
                continue
            va = {r.seed: r.value(metric) for r in a.runs if r.value(metric) is not None}
            vb = {r.seed: r.value(metric) for r in b.runs if r.value(metric) is not None}
            seeds = sorted(set(va) & set(vb), key=str)
            xs, ys = [va[s] for s in seeds], [vb[s] for s in seeds]
            t, p = paired_test(xs, ys)
            diffs = [x - y for x, y in zip(xs, ys)]
            out.append(Verdict(better, worse, data, scale, tuple(diffs), t, p, judge(diffs, t, p)))
    return out


def claims_table(records: list[Record], zoo: dict[str, ZooEntry]) -> Table | None:
    """The claims table, or None when no claim has runs of both of its methods."""
    found = verdicts(records)
    if not found:
        return None
    rows = []
    for v in found:
        label = f"{zoo[v.better].label if v.better in zoo else v.better} > " \
                f"{zoo[v.worse].label if v.worse in zoo else v.worse} [{v.scale}/{v.data}]: {v.verdict}"
        diff = Stat.of(list(v.diffs))
        cells = {"diff": Cell(diff, None),
                 "diff_std": Cell(Stat.of([diff.std]) if diff is not None and diff.std is not None else None, None),
                 "pairs": Cell(Stat.of([len(v.diffs)]), None),
                 "t": Cell(Stat.of([v.t]) if v.t is not None and math.isfinite(v.t) else None, None),
                 "p": Cell(Stat.of([v.p]) if v.p is not None else None, None)}
        rows.append(Row(label, None, cells, data=v.data, scale=v.scale))
    caption = ("The paper's orderings, tested on our runs: Student's paired t-test over seeds (scipy.stats.ttest_rel, "
               f"one-sided in the claim's direction, alpha = {ALPHA}), the pairs being the two methods' runs with the "
               "same seed at the same data set and scale, on the test mIoU. 'holds' / 'reversed': p < alpha one way "
               "or the other; 'within seed noise': neither. Not in the paper (it reports one run per method).")
    return Table("claims", "Which of the paper's orderings hold beyond the seed noise", COLUMNS, rows, caption)
