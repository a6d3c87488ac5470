"""ulrzoo.metrics.stats against hand computations: the Wilson formula, the binomial sum behind McNemar's exact test,
the two one-sided t statistics of TOST, and a simulation of the paired t-test's power."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import pytest
from scipy import stats as sps

from ulrzoo.metrics.stats import mcnemar_exact, paired_t_power, pairs_needed, tost_paired, wilson_interval


def _wilson_by_hand(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return centre - half, centre + half


@pytest.mark.parametrize("k,n", [(5, 10), (0, 43), (43, 43), (12, 43), (1, 40), (39, 40)])
def test_wilson_is_the_score_interval(k, n):
    low, high = wilson_interval(k, n)
    want = _wilson_by_hand(k, n)
    assert low == pytest.approx(want[0], abs=1e-9) and high == pytest.approx(want[1], abs=1e-9)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_known_value_and_width():
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    low, high = wilson_interval(21, 43)            # the "about +-0.13" for n = 43 near 0.5
    assert 0.12 < (high - low) / 2 < 0.15
    assert wilson_interval(5, 10, 0.99)[0] < wilson_interval(5, 10, 0.95)[0]


@pytest.mark.parametrize("k,n", [(-1, 5), (6, 5), (0, 0)])
def test_wilson_refuses_impossible_counts(k, n):
    with pytest.raises(ValueError, match="a rate needs"):
        wilson_interval(k, n)


def test_mcnemar_is_the_two_sided_binomial_sum_over_discordant_items():
    # 1 item only A gets, 6 only B gets, 10 both, 3 neither
    a = [True] * 1 + [False] * 6 + [True] * 10 + [False] * 3
    b = [False] * 1 + [True] * 6 + [True] * 10 + [False] * 3
    result = mcnemar_exact(a, b)
    assert (result.only_a, result.only_b, result.discordant) == (1, 6, 7)
    by_hand = 2 * sum(math.comb(7, i) for i in range(0, 2)) / 2 ** 7      # 16 / 128
    assert result.p_value == pytest.approx(by_hand) == pytest.approx(0.125)
    assert mcnemar_exact(b, a).p_value == pytest.approx(by_hand)          # symmetric


def test_mcnemar_edges():
    assert mcnemar_exact([True, False], [True, False]).p_value == 1.0     # no discordant item
    assert mcnemar_exact([True] * 3, [False] * 3).p_value == pytest.approx(2 / 8)
    with pytest.raises(ValueError, match="one length"):
        mcnemar_exact([True, False], [True])


def test_tost_is_the_larger_of_two_one_sided_t_tests():
    a = np.array([0.310, 0.305, 0.322, 0.298, 0.315])
    b = np.array([0.300, 0.310, 0.320, 0.294, 0.311])
    margin = 0.02
    d = a - b
    se = d.std(ddof=1) / math.sqrt(d.size)
    p_above = 1 - sps.t.cdf((d.mean() + margin) / se, d.size - 1)
    p_below = sps.t.cdf((d.mean() - margin) / se, d.size - 1)
    result = tost_paired(a, b, margin)
    assert result.mean_difference == pytest.approx(d.mean())
    assert result.p_value == pytest.approx(max(p_above, p_below))
    assert result.equivalent(0.05)                       # a .003 mean difference, well inside +-.02
    assert not tost_paired(a, b, 0.001).equivalent(0.05)  # ... but not inside +-.001
    with pytest.raises(ValueError, match="margin"):
        tost_paired(a, b, 0)


def test_power_matches_a_simulation_and_the_table_value():
    assert paired_t_power(1.0, 1.0, 10) == pytest.approx(0.8031, abs=5e-4)   # Cohen's d = 1, n = 10
    rng = np.random.default_rng(0)
    n, trials, effect, sd = 6, 40_000, 0.01, 0.008
    d = rng.normal(effect, sd, (trials, n))
    t = d.mean(1) / (d.std(1, ddof=1) / math.sqrt(n))
    simulated = np.mean(np.abs(t) > sps.t.ppf(0.975, n - 1))
    assert paired_t_power(effect, sd, n) == pytest.approx(simulated, abs=0.01)


def test_pairs_needed_is_the_first_n_reaching_the_power():
    n = pairs_needed(1.0, 1.0, 0.8)
    assert n == 10 and paired_t_power(1.0, 1.0, n - 1) < 0.8 <= paired_t_power(1.0, 1.0, n)
    assert pairs_needed(0.003, 0.006, 0.8) > pairs_needed(0.006, 0.006, 0.8)
    with pytest.raises(ValueError, match="more than"):
        pairs_needed(1e-6, 1.0, 0.8, most=50)
