"""The statistics that decide a claim: intervals on rates, paired tests of two methods on the same trials, and how
many seeds a difference needs. Privacy (a P-non per reader), navigation (a success rate per model) and the seed
studies (does Ours beat FJL?) all ask the same few questions, so they share these.

Built on scipy.stats (``binomtest``, the t and noncentral t distributions); what scipy does not name directly (the
McNemar test on paired outcomes, TOST, the paired-t sample size) is composed here from those parts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a rate ``successes / trials`` (e.g. a P-non over 43 faces, a success rate over
    40 navigation trials). Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n."""
    _check_counts(successes, trials)
    ci = stats.binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class McNemar:
    """McNemar's exact test of two methods scored on the same items: only the discordant items count."""

    only_a: int        # items method A got right and B wrong
    only_b: int        # items B got right and A wrong
    p_value: float     # two-sided, exact (binomial on the discordant items, p = 1/2)

    @property
    def discordant(self) -> int:
        return self.only_a + self.only_b


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> McNemar:
    """Paired outcomes ``a[i]``, ``b[i]`` of two methods on item i (a success, a leak, ...) -> McNemar's exact test.
    With no discordant item the two cannot be told apart: p = 1."""
    x, y = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"paired outcomes need two 1-D sequences of one length, got shapes {x.shape} and {y.shape}")
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    n = only_a + only_b
    p = 1.0 if n == 0 else float(stats.binomtest(min(only_a, only_b), n, 0.5).pvalue)
    return McNemar(only_a, only_b, min(p, 1.0))


@dataclass(frozen=True)
class TOST:
    """Two one-sided t-tests of paired differences against an equivalence margin (-margin, +margin)."""

    mean_difference: float
    margin: float
    p_value: float     # the larger one-sided p: equivalence is shown when it is below alpha

    def equivalent(self, alpha: float = 0.05) -> bool:
        return self.p_value < alpha


def tost_paired(a: Sequence[float], b: Sequence[float], margin: float) -> TOST:
    """Is ``mean(a - b)`` within ``margin`` of zero? Paired values (e.g. the mIoU of two methods at the same seeds).
    ``margin`` is in the values' units (mIoU points of 0.01 are 0.01)."""
    d = _paired_differences(a, b)
    if margin <= 0:
        raise ValueError(f"margin={margin}: an equivalence margin must be positive")
    above = stats.ttest_1samp(d, -margin, alternative="greater").pvalue    # H0: mean <= -margin
    below = stats.ttest_1samp(d, margin, alternative="less").pvalue        # H0: mean >= +margin
    return TOST(float(d.mean()), float(margin), float(max(above, below)))


def paired_t_power(effect: float, sd: float, n: int, alpha: float = 0.05) -> float:
    """The power of a two-sided paired t-test with ``n`` pairs to detect a true mean difference ``effect`` when the
    differences have standard deviation ``sd`` (noncentral t)."""
    if n < 2:
        raise ValueError(f"n={n}: a paired t-test needs at least 2 pairs")
    if sd <= 0:
        raise ValueError(f"sd={sd}: the differences' standard deviation must be positive")
    df = n - 1
    critical = stats.t.ppf(1 - alpha / 2, df)
    shift = effect / (sd / math.sqrt(n))
    return float(stats.nct.sf(critical, df, shift) + stats.nct.cdf(-critical, df, shift))


def pairs_needed(effect: float, sd: float, power: float = 0.8, alpha: float = 0.05, most: int = 10_000) -> int:
    """The fewest pairs (seeds) for a two-sided paired t-test to reach ``power`` at ``effect``; raises when even
    ``most`` would not (the effect is too small for its noise)."""
    for n in range(2, most + 1):
        if paired_t_power(effect, sd, n, alpha) >= power:
            return n
    raise ValueError(f"effect={effect} with sd={sd}: more than {most} pairs for power {power}")


def _paired_differences(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"paired values need two 1-D sequences of one length >= 2, got shapes {x.shape} and {y.shape}")
    return x - y


def _check_counts(successes: int, trials: int) -> None:
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"{successes} of {trials}: a rate needs 0 <= successes <= trials and trials >= 1")
