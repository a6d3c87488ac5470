"""Does each of the paper's orderings hold beyond the seed noise? A paired t-test over seeds, per data set and scale.

For a claim "A > B" (mIoU) the pairs are the runs of A and B with the same seed at the same data set and scale
(the seed fixes the data order and the initialisation of both, so the difference is paired). The test is
Student's paired t-test (scipy.stats.ttest_rel), one-sided in the claim's direction:
- holds: the mean difference is positive and p < ALPHA;
- reversed: B beats A with p < ALPHA (the one-sided test the other way);
- equivalent within ±1 point: neither, and the equivalence test (TOST: two one-sided t-tests against
  -MARGIN and +MARGIN) puts the difference inside ±MARGIN with p < ALPHA -- "no effect" as a measured statement;
- undecided: none of these (too few seeds for the spread; ``seeds_needed`` says how many would do);
- no pairs / one pair: not testable (a single seed says nothing about the noise).

The same tests run on evaluations (`ulrzoo eval ckpt=RUN ...` folders) of the same runs, per evaluation data set:
a larger test split of the same data (`data.splits.test=670`) takes the test set's sampling noise out of the
seed spread without training anything again.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from scipy import stats

from ulrzoo.report.collect import Record, Stat
from ulrzoo.report.tables import OURS_ONLY, Cell, Column, Row, Table
from ulrzoo.zoo.registry import ZooEntry, load_zoo

ALPHA = 0.05
MARGIN = 0.01          # one mIoU point: the smallest difference worth a claim, and the equivalence bound
POWER = 0.80           # the power the seed count is chosen for (``seeds_needed``)
MAX_SEEDS = 10         # the most seeds a claim gets at the quick scale (sweeps/sweep/claims.yaml)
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
PAPER_CLAIMS = tuple((a, b, "mIoU") for a, b in CLAIMS)
COLUMNS = (Column("diff", "Δ (A - B)", 4, **OURS_ONLY), Column("diff_std", "std of Δ", 4, **OURS_ONLY),
           Column("pairs", "seed pairs", 0, **OURS_ONLY), Column("t", "t", 2, **OURS_ONLY),
           Column("p", "p (one-sided)", 4, **OURS_ONLY), Column("p_tost", "p TOST (±1 pt)", 4, **OURS_ONLY),
           Column("seeds_needed", "seeds for 80% power", 0, **OURS_ONLY))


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
    p_tost: float | None = None       # the equivalence test's p at ±MARGIN
    seeds_needed: int | None = None   # seed pairs for POWER at a MARGIN difference, given this spread
    kind: str = "run"                 # "in_domain" / "eval": on `ulrzoo eval` folders of the runs, not their test
    images: int | None = None         # test images of each pair (the evaluations': their split size)


def tost(diffs: list[float], margin: float = MARGIN) -> float | None:
    """The p-value of the paired equivalence test (Schuirmann's two one-sided tests) that the mean difference lies
    inside (-margin, +margin): the larger of the one-sided t-tests mean > -margin and mean < +margin. None below 2
    pairs or with zero variance. scipy has no TOST, and statsmodels' (ttost_paired) is not a dependency for this."""
    if len(diffs) < 2 or max(diffs) == min(diffs):
        return None
    above = stats.ttest_1samp(diffs, -margin, alternative="greater").pvalue
    below = stats.ttest_1samp(diffs, margin, alternative="less").pvalue
    return float(max(above, below))


def power(n: int, sd: float, effect: float = MARGIN, alpha: float = ALPHA) -> float:
    """The power of the one-sided paired t-test with n pairs to detect a true mean difference ``effect`` when the
    differences have standard deviation ``sd``: P(t > t_(1-alpha, n-1)) under the noncentral t with
    noncentrality effect / sd * sqrt(n)."""
    if n < 2:
        return 0.0
    df = n - 1
    critical = stats.t.ppf(1 - alpha, df)
    return float(stats.nct.sf(critical, df, effect / sd * math.sqrt(n)))


def seeds_needed(sd: float, effect: float = MARGIN, target: float = POWER, alpha: float = ALPHA,
                 limit: int = 1000) -> int | None:
    """The fewest seed pairs whose paired one-sided t-test reaches ``target`` power for ``effect`` at spread ``sd``
    (None: more than ``limit``; a zero spread needs the minimum, 2)."""
    if sd <= 0:
        return 2
    return next((n for n in range(2, limit + 1) if power(n, sd, effect, alpha) >= target), None)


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


def judge(diffs: list[float], t: float | None, p: float | None, p_tost: float | None = None) -> str:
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
    if p_tost is not None and p_tost < ALPHA:
        return f"equivalent within ±{MARGIN * 100:g} point"
    return "undecided"


def verdicts(records: list[Record],
             claims: tuple[tuple[str, str, str], ...] = PAPER_CLAIMS,
             kind: str = "run") -> list[Verdict]:
    """Every claim (better, worse, metric) that has runs of both sides, per (data, scale); the paper's by default.
    ``kind="in_domain"`` / ``"eval"``: on the runs' evaluations instead (on their own data set, e.g. a larger test
    split / on another), per evaluation data set and scale."""
    by_key: dict[tuple, Record] = {(r.name, r.data, r.scale): r for r in records if r.kind == kind}
    settings = sorted({(r.data, r.scale) for r in records if r.kind == kind}, key=str)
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
            p_tost = tost(diffs)
            needed = seeds_needed(statistics.stdev(diffs)) if len(diffs) >= 2 else None
            sizes = {r.test.get("images") for r in (*a.runs, *b.runs) if r.seed in seeds}
            out.append(Verdict(better, worse, metric, data, scale, tuple(diffs), t, p, judge(diffs, t, p, p_tost),
                               p_tost, needed, kind, sizes.pop() if len(sizes) == 1 else None))
    return out


def claim_text(v: Verdict, zoo: dict[str, ZooEntry]) -> str:
    """'Ours > FJL Deep [quick/synthetic]': the claim with the zoo's labels and the setting it was tested at (and
    its metric, where that is not mIoU: '... (BF)')."""
    def label(name: str) -> str:
        return zoo[name].label if name in zoo else name
    metric = "" if v.metric == "mIoU" else f" ({v.metric})"
    where = f"{v.scale}/{v.data}" + ("" if v.kind == "run" else
                                     f", eval on {v.images or 'mixed numbers of'} test images")
    return f"{label(v.better)} > {label(v.worse)} [{where}]{metric}"


def _cell(value: float | None) -> Cell:
    """One number of ours (no paper value), or an empty cell."""
    return Cell(Stat.of([value]) if value is not None else None, None)


def claims_table(records: list[Record], zoo: dict[str, ZooEntry]) -> Table | None:
    """The claims table, or None when no claim has runs of both of its methods."""
    found = [v for kind in ("run", "in_domain", "eval") for claims in (PAPER_CLAIMS, EXTENSIONS)
             for v in verdicts(records, claims, kind)]
    if not found:
        return None
    rows = []
    for v in found:
        label = f"{claim_text(v, zoo)}: {v.verdict}"
        diff = Stat.of(list(v.diffs))
        t = v.t if v.t is not None and math.isfinite(v.t) else None
        cells = {"diff": Cell(diff, None), "diff_std": _cell(diff.std if diff is not None else None),
                 "pairs": _cell(len(v.diffs)), "t": _cell(t), "p": _cell(v.p), "p_tost": _cell(v.p_tost),
                 "seeds_needed": _cell(v.seeds_needed)}
        rows.append(Row(label, None, cells, data=v.data, scale=v.scale))
    caption = ("The paper's orderings, tested on our runs: Student's paired t-test over seeds (scipy.stats.ttest_rel, "
               f"one-sided in the claim's direction, alpha = {ALPHA}), the pairs being the two methods' runs with the "
               "same seed at the same data set and scale, on the test mIoU (or the metric in brackets). 'holds' / "
               "'reversed': p < alpha one way or the other; 'equivalent within ±1 point': neither, and the "
               f"equivalence test (TOST, two one-sided t-tests at ±{MARGIN}) has p < alpha; 'undecided': none of "
               f"these. 'seeds for 80% power': the seed pairs a one-sided paired t-test needs to detect a {MARGIN} "
               f"difference with {POWER:.0%} power at this claim's std of Δ (noncentral t). Rows '[..., eval on N test "
               "images]' test the same runs' evaluations (`ulrzoo eval`) on a test split of N images. Not in the paper (it "
               "reports one run per method); the boundary term's rows test ulrzoo's own hypothesis.")
    return Table("claims", "Which of the paper's orderings hold beyond the seed noise", COLUMNS, rows, caption)
