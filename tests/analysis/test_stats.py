"""cpreplicate.analysis.stats: exact intervals, censoring, rank p-values, deterministic bootstrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as st

from cpreplicate.analysis import stats as S


@pytest.mark.slow
def test_median_ci_is_exact_and_covers():
    # n = 10: [x_(2), x_(9)], coverage 1 - 2 * P(B <= 1) for B ~ Bin(10, 1/2)
    lo, hi, cover = S.quantile_ci(np.arange(10.0) * 3, 0.5, 0.95)
    assert (lo, hi) == (3.0, 24.0)
    assert cover == pytest.approx(1 - 2 * st.binom.cdf(1, 10, 0.5)) and cover >= 0.95
    # too few values for a bounded 95% interval
    assert S.quantile_ci([1.0, 2.0, 3.0, 4.0, 5.0])[:2] == (-math.inf, math.inf)
    # simulated coverage of the true median is at least nominal (the percentile bootstrap's is not)
    rng = np.random.default_rng(0)
    x = rng.exponential(size=(4000, 10))
    true = math.log(2)
    hits = [lo <= true <= hi for lo, hi in (S.median_ci(r) for r in x)]
    assert np.mean(hits) >= 0.95


def test_median_ci_ranks_infinite_values():
    lo, hi = S.median_ci([1, 2, 3, 4, 5, 6, 7, np.inf, np.inf, np.inf])
    assert lo == 2 and hi == np.inf


def test_proportion_ci_is_clopper_pearson():
    lo, hi = S.proportion_ci(7, 10)
    assert lo == pytest.approx(st.beta.ppf(0.025, 7, 4)) and hi == pytest.approx(st.beta.ppf(0.975, 8, 3))
    assert S.proportion_ci(0, 72)[1] < 0.05 < S.proportion_ci(0, 71)[1]


def test_km_survival_uncensored_is_the_empirical_tail_and_censoring_matters():
    t = [1.0, 2.0, 3.0, 4.0]
    assert S.km_survival(t, [True] * 4, 2.5)[0] == pytest.approx(0.5)
    s, lo, hi = S.km_survival([1.0, 2.0, 10.0, 10.0], [True, True, False, False], 5.0)
    assert s == pytest.approx(0.5) and lo < s < hi
    # the censoring time of unsolved runs beyond the point asked does not matter
    assert S.km_survival([1.0, 2.0, 20.0, 20.0], [True, True, False, False], 5.0) == (s, lo, hi)


def test_km_survival_without_an_event_gives_the_exact_bound():
    """No event: the log-log interval is undefined and read [1, 1]; n of n surviving has the exact
    Clopper-Pearson interval [(alpha/2)^(1/n), 1]: [0.69, 1] for 10 of 10."""
    s, lo, hi = S.km_survival([50_000.0] * 10, [False] * 10, 306.0)
    assert (s, hi) == (1.0, 1.0) and lo == pytest.approx(0.025 ** 0.1) and f"{lo:.2f}" == "0.69"
    # events only after the point asked: the runs still observed there are the n
    s, lo, hi = S.km_survival([400.0, 500.0, 600.0, 100.0], [True, True, False, False], 300.0)
    assert s == 1.0 and lo == pytest.approx(S.proportion_ci(3, 3)[0])
    assert S.km_survival([5.0, 6.0], [False, False], 10.0) == (1.0, 0.0, 1.0)  # none observed at 10: nothing known


def test_holm_against_a_hand_example():
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 -> 0.06 (non-decreasing)
    assert S.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert S.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0]) and S.holm([]) == []
    assert S.holm([0.2]) == [0.2]


def test_ci_pvalue_inverts_an_interval():
    def normal_ci(conf: float) -> tuple[float, float]:
        z = st.norm.isf((1 - conf) / 2)
        return 1.0 - z, 1.0 + z  # estimate 1, standard error 1

    assert S.ci_pvalue(normal_ci, 0.0) == pytest.approx(2 * st.norm.sf(1.0), rel=2e-3)
    assert S.ci_pvalue(normal_ci, 1.0) == 1.0
    assert S.ci_pvalue(normal_ci, 100.0) == 1e-4  # beyond what the floor resolves


def test_improvement_probability():
    est, lo, hi = S.improvement_probability([200.0] * 30 + [9.0] * 10, [190.0, 196.0] * 50)
    assert est == pytest.approx(0.75) and lo < 0.75 < hi
    assert S.improvement_probability([193.0] * 4, [193.0] * 4) == (0.5, 0.5, 0.5)  # ties count half


def test_rank_pvalues():
    vals = np.arange(1.0, 40.0)  # 39 runs
    p, best = S.rank_pvalues(100.0, vals, vals)  # beyond all 39
    assert p == pytest.approx(2 / 40) and best == p
    assert S.rank_pvalues(20.0, vals, vals)[0] == 1.0
    # a run censored below x may be on either side: p counts it on x's side, p_best does not
    lo, hi = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, np.inf])
    p, best = S.rank_pvalues(5.0, lo, hi)
    assert p > best
    assert S.min_rank_n(0.05) == 39 and S.min_rank_n(0.01) == 199


def test_seeds_to_decide_finds_the_first_n():
    assert S.seeds_to_decide(lambda n: n >= 73, 10) == 73
    assert S.seeds_to_decide(lambda n: n >= 5, 10) == 10
    assert S.seeds_to_decide(lambda n: False, 10, limit=100) is None


def test_bootstrap_ci_deterministic_and_degenerate():
    x = np.random.default_rng(1).normal(size=30)
    assert S.bootstrap_ci(x) == S.bootstrap_ci(x)
    lo, hi = S.bootstrap_ci(x)
    assert lo < x.mean() < hi
    assert S.bootstrap_ci([200.0] * 10) == (200.0, 200.0)
    lo, hi = S.bootstrap_diff_ci(x + 5, x)
    assert lo < 5 < hi
    assert S.iqm([1, 2, 3, 4, 100, 5, 6, 7]) == pytest.approx(st.trim_mean([1, 2, 3, 4, 100, 5, 6, 7], 0.25))


@pytest.mark.parametrize("n, m", [(3, 10), (5, 7), (1, 4)])
def test_mann_whitney_null_cdf_is_scipys_exact_distribution(n, m):
    cdf = S.mann_whitney_null_cdf(n, m)
    assert cdf.size == n * m + 1 and cdf[-1] == pytest.approx(1.0)
    x, y = np.arange(n, dtype=float), np.arange(m, dtype=float) + n  # U = 0 for x against y
    for u in range(min(4, n * m)):
        xs = x.copy()
        xs[-1] += u + 0.5 if u else 0.0  # the largest x now beats u of the y
        want = st.mannwhitneyu(xs, y, alternative="less", method="exact").pvalue
        assert cdf[u] == pytest.approx(want)


def test_ratio_ci_covers_a_scale_model_and_censoring_only_widens_it():
    rng = np.random.default_rng(7)
    covered, reps = 0, 300
    for _ in range(reps):
        den = rng.lognormal(0.0, 0.5, 7)
        num = 0.5 * rng.lognormal(0.0, 0.5, 5)
        r = S.ratio_ci(num, num, den, den)
        covered += r["lo"] <= 0.5 <= r["hi"]
        assert r["coverage"] >= 0.95
    assert covered / reps >= 0.92  # exact >= 0.95 in theory; 300 draws leave some slack
    den = np.linspace(80, 120, 10)
    num = np.linspace(40, 60, 10)
    full = S.ratio_ci(num, num, den, den)
    assert full["lo"] < 0.5 < full["hi"] < 1 and full["est_lo"] == full["est_hi"]
    # two denominators censored at 90 (they ran longer than 90): the upper end may only grow
    up = den.copy()
    up[-2:] = np.inf
    lo_ = den.copy()
    lo_[-2:] = 90.0
    cens = S.ratio_ci(num, num, lo_, up)
    assert cens["lo"] <= full["lo"] and cens["hi"] >= full["hi"] and cens["est_lo"] <= cens["est_hi"]
    tiny = S.ratio_ci([1.0], [1.0], [2.0], [2.0])
    assert (tiny["lo"], tiny["hi"]) == (0.0, math.inf)  # one run per side: no 95% interval exists


# --- IQM and probability of improvement (Agarwal et al. 2021) ------------------------------


def test_iqm_ci_of_a_known_array():
    # 1..8: the middle half is 3, 4, 5, 6
    q, lo, hi = S.iqm_ci(np.arange(1.0, 9.0))
    assert q == pytest.approx(4.5) and q == pytest.approx(st.trim_mean(np.arange(1.0, 9.0), 0.25))
    assert 1.0 <= lo < q < hi <= 8.0
    assert S.iqm_ci([7.0] * 5) == (7.0, 7.0, 7.0)
    # the IQM ignores a dead quarter, the mean does not
    x = [200.0] * 15 + [9.0] * 5
    assert S.iqm_ci(x)[0] == 200.0 and np.mean(x) < 200.0
    # deterministic: a fixed resampling seed
    assert S.iqm_ci(np.arange(20.0)) == S.iqm_ci(np.arange(20.0))


def test_probability_of_improvement_is_mann_whitney_u_over_nm():
    assert S.probability_of_improvement([3.0, 4.0, 5.0], [0.0, 1.0, 2.0]) == (1.0, 1.0, 1.0)  # disjoint
    assert S.probability_of_improvement([0.0, 1.0, 2.0], [3.0, 4.0, 5.0])[0] == 0.0
    assert S.probability_of_improvement([1.0, 3.0], [2.0])[0] == 0.5
    assert S.probability_of_improvement([2.0, 2.0], [2.0, 1.0])[0] == 0.75  # a tie counts half
    rng = np.random.default_rng(1)
    x, y = rng.normal(1.0, 1.0, 20), rng.normal(0.0, 1.0, 30)
    p, lo, hi = S.probability_of_improvement(x, y)
    assert p == pytest.approx(st.mannwhitneyu(x, y).statistic / (20 * 30))
    assert p == pytest.approx(np.mean(x[:, None] > y[None, :]))
    assert lo < p < hi and 0.5 < p
    assert S.probability_of_improvement(y, x)[0] == pytest.approx(1.0 - p)
    with pytest.raises(ValueError):
        S.probability_of_improvement([], [1.0])


def test_stratified_iqm_keeps_each_groups_count():
    # pooled, 10 zeros and 10 ones: IQM 0.5. Resampling within each group keeps 10 of each, so the
    # interval is the point; a bootstrap of the pooled runs would move the count and the IQM.
    assert S.stratified_iqm_ci([[0.0] * 10, [1.0] * 10]) == (0.5, 0.5, 0.5)
    pooled = [0.0] * 10 + [1.0] * 10
    lo, hi = S.bootstrap_ci(pooled, "iqm")
    assert lo < 0.5 < hi
    rng = np.random.default_rng(2)
    groups = [rng.normal(g, 1.0, 20) for g in range(4)]
    q, lo, hi = S.stratified_iqm_ci(groups)
    assert q == pytest.approx(st.trim_mean(np.concatenate(groups), 0.25)) and lo < q < hi


def test_iqm_diff_ci_against_a_mean_or_an_iqm():
    x, y = [200.0] * 16 + [9.0] * 4, [190.0, 195.0, 200.0, 200.0]
    d, lo, hi = S.iqm_diff_ci(x, y, y_statistic="mean")
    assert d == pytest.approx(200.0 - 196.25) and lo <= d <= hi
    assert S.iqm_diff_ci(x, y)[0] == pytest.approx(200.0 - st.trim_mean(y, 0.25))
    assert S.iqm_diff_ci([5.0] * 3, [2.0] * 3) == (3.0, 3.0, 3.0)


def test_improvement_probability_over_a_reference_mean_uses_bca():
    rng = np.random.default_rng(3)
    x, ref = [200.0] * 30 + [9.0] * 10, list(rng.normal(193.0, 12.0, 100))
    p, lo, hi = S.improvement_probability(x, ref)
    assert p == 0.75 and lo < p < hi
    # only x's dead share moves it here (every perfect seed beats every resampled reference mean)
    assert S.improvement_probability(x, [150.0, 160.0]) == S.improvement_probability(x, ref)
    assert S.improvement_probability([200.0] * 5, [150.0, 160.0]) == (1.0, 1.0, 1.0)


@pytest.mark.slow
def test_bca_covers_a_bimodal_mean_of_20_seeds_where_the_percentile_interval_does_not():
    """Why the verdicts' mean intervals are BCa: 20 seeds, 30% of them dead (9.4 steps), the rest
    near the 200 cap. Over 1000 such samples the 95% percentile interval covers the true mean
    less often than nominal; BCa about nominally. (With 10% dead, a sample of 20 often has no dead
    seed at all, and neither interval can cover: more seeds are the only cure there.)"""
    rng = np.random.default_rng(1)
    p, n, reps = 0.3, 20, 1000
    true = p * 9.4 + (1 - p) * 199.0
    hits = {"percentile": 0, "BCa": 0}
    for r in range(reps):
        dead = rng.random(n) < p
        x = np.where(dead, rng.normal(9.4, 0.3, n), np.minimum(200.0, rng.normal(199.0, 2.0, n)))
        for method in hits:
            lo, hi = S.bootstrap_ci(x, "mean", resamples=2000, seed=r, method=method)
            hits[method] += lo <= true <= hi
    assert hits["BCa"] / reps >= 0.945 and hits["percentile"] / reps < 0.945
    assert hits["BCa"] > hits["percentile"]
