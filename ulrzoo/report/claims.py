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
from ulrzoo.zoo.registry import ZooEntry, load_zoo

ALPHA = 0.05
FAMILIES = ("fjl", "mmtseg", "mmtsr", "srpp", "pp")     # the paper's Table 3 ordering, best first

def _zoo_backbones() -> tuple[str, ...]:
    """The backbones of the zoo's Table 3 grid (the entries' suffixes: deep, df, sam), read from baselines/zoo.yaml:
    every backbone with an entry in each family (a new backbone's claims follow from its zoo entries alone)."""
    names = set(load_zoo())
    suffixes = {n.split("-", 1)[1] for n in names if n.startswith(f"{FAMILIES[0]}-") and n.count("-") == 1}
    return tuple(sorted(s for s in suffixes if all(f"{f}-{s}" in names for f in FAMILIES)))


BACKBONES = _zoo_backbones()
# The paper's claims, as (better, worse) zoo entries: the method's parts, then the pipeline families per backbone.
CLAIMS: tuple[tuple[str, str], ...] = (
    ("ours", "fjl-deep"), ("ours", "ours-wo-sad"), ("ours", "ours-wo-afe"),
    *((f"{a}-{b}", f"{c}-{b}") for b in BACKBONES for a, c in zip(FAMILIES, FAMILIES[1:])),
)
# ulrzoo's own hypotheses (not the paper's), as (better, worse, metric): the boundary term, which the paper's
# discussion names as the fix for its weak BF, should raise BF without costing mIoU.
EXTENSIONS: tuple[tuple[str, str, str], ...] = (
    ("ours-boundary", "ours", "BF"), ("ours-boundary", "ours", "mIoU"),
    ("ours-boundary-df", "ours-df", "BF"), ("ours-boundary-df", "ours-df", "mIoU"),
)
COLUMNS = (Column("diff", "Δ (A - B)", 4, **OURS_ONLY), Column("diff_std", "std of Δ", 4, **OURS_ONLY),
           Column("pairs", "seed pairs", 0, **OURS_ONLY), Column("t", "t", 2, **OURS_ONLY),
           Column("p", "p (one-sided)", 4, **OURS_ONLY))


@dataclass(frozen=True)
class Verdict:
    """One claim at one data set and scale: the paired differences and the test's answer."""

    better: str
    worse: str
    metric: str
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


def verdicts(records: list[Record],
             claims: tuple[tuple[str, str, str], ...] = tuple((a, b, "mIoU") for a, b in CLAIMS)) -> list[Verdict]:
    """Every claim (better, worse, metric) that has runs of both sides, per (data, scale); the paper's by default."""
    by_key: dict[tuple, Record] = {(r.name, r.data, r.scale): r for r in records if r.kind == "run"}
    settings = sorted({(r.data, r.scale) for r in records if r.kind == "run"}, key=str)
    out = []
    for better, worse, metric in claims:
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
            out.append(Verdict(better, worse, metric, data, scale, tuple(diffs), t, p, judge(diffs, t, p)))
    return out


def claim_text(v: Verdict, zoo: dict[str, ZooEntry]) -> str:
    """'Ours > FJL Deep [quick/synthetic]': the claim with the zoo's labels and the setting it was tested at (and
    its metric, where that is not mIoU: '... (BF)')."""
    def label(name: str) -> str:
        return zoo[name].label if name in zoo else name
    metric = "" if v.metric == "mIoU" else f" ({v.metric})"
    return f"{label(v.better)} > {label(v.worse)} [{v.scale}/{v.data}]{metric}"


def claims_table(records: list[Record], zoo: dict[str, ZooEntry]) -> Table | None:
    """The claims table, or None when no claim has runs of both of its methods."""
    found = verdicts(records) + verdicts(records, EXTENSIONS)
    if not found:
        return None
    rows = []
    for v in found:
        label = f"{claim_text(v, zoo)}: {v.verdict}"
        diff = Stat.of(list(v.diffs))
        cells = {"diff": Cell(diff, None),
                 "diff_std": Cell(Stat.of([diff.std]) if diff is not None and diff.std is not None else None, None),
                 "pairs": Cell(Stat.of([len(v.diffs)]), None),
                 "t": Cell(Stat.of([v.t]) if v.t is not None and math.isfinite(v.t) else None, None),
                 "p": Cell(Stat.of([v.p]) if v.p is not None else None, None)}
        rows.append(Row(label, None, cells, data=v.data, scale=v.scale))
    caption = ("The paper's orderings, tested on our runs: Student's paired t-test over seeds (scipy.stats.ttest_rel, "
               f"one-sided in the claim's direction, alpha = {ALPHA}), the pairs being the two methods' runs with the "
               "same seed at the same data set and scale, on the test mIoU (or the metric in brackets). 'holds' / "
               "'reversed': p < alpha one way or the other; 'within seed noise': neither. Not in the paper (it "
               "reports one run per method); the boundary term's rows test ulrzoo's own hypothesis.")
    return Table("claims", "Which of the paper's orderings hold beyond the seed noise", COLUMNS, rows, caption)
