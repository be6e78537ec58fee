"""Each claim kind's check on small synthetic inputs."""

from __future__ import annotations

import numpy as np
import pytest

from cpreplicate import verdicts as V
from cpreplicate.verdicts import INCONCLUSIVE, NOT_REPRODUCED, REPRODUCED


def test_verdict_rejects_unknown_label():
    with pytest.raises(ValueError):
        V.Verdict("maybe", "", "", "")


# --- mean_in_ci -----------------------------------------------------------------------


def test_mean_in_ci_inside_and_outside():
    vals = np.random.default_rng(0).normal(190.0, 5.0, size=100)
    lo, hi = V.bootstrap_ci(vals, "mean")
    inside = V.check_mean_in_ci((lo + hi) / 2, vals, over="trials")
    outside = V.check_mean_in_ci(hi + 1.0, vals, over="trials")
    assert inside.verdict == REPRODUCED
    assert outside.verdict == NOT_REPRODUCED
    assert "outside" in outside.evidence and "100 trials" in outside.reproduced


def test_mean_in_ci_collapsed_interval_and_given_ci():
    assert V.check_mean_in_ci(200.0, [200.0] * 5).verdict == REPRODUCED
    assert V.check_mean_in_ci(200.0, [199.0] * 5).verdict == NOT_REPRODUCED
    # an interval computed elsewhere is used as given
    assert V.check_mean_in_ci(10.0, [1.0, 2.0], ci=(0.0, 11.0)).verdict == REPRODUCED


def test_mean_in_ci_without_data_is_not_run():
    v = V.check_mean_in_ci(1.0, [])
    assert v.verdict == INCONCLUSIVE and v.reproduced == "not run"


# --- below_threshold ------------------------------------------------------------------


@pytest.mark.parametrize(
    "level, expected",
    [(180.0, REPRODUCED), (210.0, NOT_REPRODUCED), (195.0, INCONCLUSIVE)],
)
def test_below_threshold(level, expected):
    vals = np.random.default_rng(1).normal(level, 3.0, size=100)
    assert V.check_below_threshold(195.0, vals).verdict == expected


# --- wall_time ------------------------------------------------------------------------


def test_wall_time_inside_factor_and_far():
    vals = [8.0, 9.0, 10.0, 9.5, 8.5]
    assert V.check_wall_time(9.0, vals).verdict == REPRODUCED
    assert V.check_wall_time(15.0, vals).verdict == INCONCLUSIVE  # outside CI, within factor 2
    assert V.check_wall_time(40.0, vals).verdict == NOT_REPRODUCED
    assert V.check_wall_time(1.0, []).reproduced == "not run"


# --- ratio ----------------------------------------------------------------------------


def test_ratio_lt():
    # reference / reproduced < published bound
    big = [7000.0, 6500.0, 6800.0]
    small = [100.0, 120.0, 90.0]
    kw = dict(relation="lt", form="reference/reproduced")
    assert V.check_ratio(0.05, big, 306.0, **kw).verdict == REPRODUCED
    assert V.check_ratio(0.05, small, 306.0, **kw).verdict == NOT_REPRODUCED
    v = V.check_ratio(0.05, [6000.0, 6200.0, 6100.0], 306.0, **kw, paper_value=6579)
    assert v.verdict == INCONCLUSIVE  # the share's CI straddles 5%
    assert "4.7%" in v.evidence  # the paper's own arithmetic: 306 / 6579


def test_ratio_approx():
    kw = dict(relation="approx", form="reproduced/reference")
    assert V.check_ratio(0.74, [8.8, 8.9, 8.85], 12.0, **kw).verdict == REPRODUCED
    assert V.check_ratio(0.74, [5.0, 5.2, 5.1], 12.0, **kw).verdict == INCONCLUSIVE
    assert V.check_ratio(0.74, [0.5, 0.6, 0.55], 12.0, **kw).verdict == NOT_REPRODUCED


def test_ratio_rejects_unknown_relation():
    with pytest.raises(ValueError):
        V.check_ratio(0.5, [1.0], 2.0, relation="about", form="reproduced/reference")


# --- external -------------------------------------------------------------------------


def test_external_is_inconclusive():
    v = V.check_external(306, "episodes")
    assert v.verdict == INCONCLUSIVE and v.reproduced == "not re-run"


# --- never_perfect --------------------------------------------------------------------


def test_never_perfect():
    flat = {0: [20] * 50, 1: [30] * 50}
    assert V.check_never_perfect(50, flat, cap=200).verdict == REPRODUCED
    hit = {0: [20] * 50, 1: [30] * 10 + [200] + [30] * 39}
    v = V.check_never_perfect(50, hit, cap=200)
    assert v.verdict == NOT_REPRODUCED and "episode 11" in v.reproduced
    # a perfect episode after the stated horizon does not count
    late = {0: [20] * 50 + [200]}
    assert V.check_never_perfect(50, late, cap=200).verdict == REPRODUCED
    # runs shorter than the horizon cannot show "never within N"
    assert V.check_never_perfect(100, flat, cap=200).verdict == INCONCLUSIVE
    assert V.check_never_perfect(100, {}, cap=200).reproduced == "not run"


# --- never_balances -------------------------------------------------------------------


def test_never_balances():
    low = {0: [10] * 300, 1: [12] * 300}
    assert V.check_never_balances(low, window=100).verdict == REPRODUCED
    learns = {0: [10] * 300, 1: [10] * 150 + [150] * 150}
    v = V.check_never_balances(learns, window=100)
    assert v.verdict == NOT_REPRODUCED and "seed 1" in v.reproduced
    # a single long episode does not lift a 100-episode mean above the level
    blip = {0: [10] * 99 + [200] + [10] * 100}
    assert V.check_never_balances(blip, window=100).verdict == REPRODUCED


def test_trailing_means_partial_window():
    np.testing.assert_allclose(V.trailing_means([2, 4, 6, 8], 2), [2, 3, 5, 7])


# --- monotone -------------------------------------------------------------------------


def _eps(med: float) -> list[float]:
    return [med - 10, med, med + 10]


def test_monotone_decreasing_reproduced():
    per = {1.0: _eps(100), 0.9: _eps(200), 0.5: _eps(400), 0.1: [1000.0] * 3}
    v = V.check_monotone(per, direction="decreasing", best_gamma=1.0, lower_is_better=True, censor=1000.0)
    assert v.verdict == REPRODUCED
    assert "unsolved" in v.evidence


def test_monotone_wrong_direction_not_reproduced():
    per = {1.0: _eps(400), 0.9: _eps(200), 0.5: _eps(100)}
    v = V.check_monotone(per, direction="decreasing", best_gamma=1.0, lower_is_better=True)
    assert v.verdict == NOT_REPRODUCED


def test_monotone_best_gamma_tied_within_ci():
    # gamma 0.9 is best by median but gamma 1's CI overlaps it: still reproduced
    per = {1.0: [90.0, 110.0, 130.0], 0.9: [80.0, 100.0, 120.0], 0.5: _eps(300), 0.25: _eps(500), 0.1: _eps(700)}
    v = V.check_monotone(per, direction="decreasing", best_gamma=1.0, lower_is_better=True)
    assert v.verdict == REPRODUCED and "tied within CI" in v.reproduced
    # clearly beaten: not reproduced, however strong the trend
    per[0.9] = [10.0, 11.0, 12.0]
    v = V.check_monotone(per, direction="decreasing", best_gamma=1.0, lower_is_better=True)
    assert v.verdict == NOT_REPRODUCED


def test_monotone_weak_trend_inconclusive_and_too_few_gammas():
    # rho = -0.77: between the two thresholds, gamma 1 best
    per = {1.0: _eps(100), 0.9: _eps(300), 0.75: _eps(200), 0.5: _eps(500), 0.25: _eps(600), 0.1: _eps(400)}
    rho = V.spearman(sorted(per), [np.median(per[g]) for g in sorted(per)])
    assert -V.MONOTONE_RHO_REPRODUCED < rho <= -V.MONOTONE_RHO_CONTRADICTED
    v = V.check_monotone(per, direction="decreasing", best_gamma=1.0, lower_is_better=True)
    assert v.verdict == INCONCLUSIVE
    few = {1.0: _eps(100), 0.5: _eps(200)}
    assert V.check_monotone(few, direction="decreasing", best_gamma=1.0, lower_is_better=True).reproduced == "not run"


def test_monotone_increasing_reward():
    per = {1.0: [200.0] * 3, 0.5: [150.0, 160.0, 170.0], 0.1: [10.0, 11.0, 12.0]}
    v = V.check_monotone(per, direction="increasing", best_gamma=1.0, lower_is_better=False, statistic="mean")
    assert v.verdict == REPRODUCED
    const = {1.0: [200.0] * 3, 0.5: [200.0] * 3, 0.1: [200.0] * 3}
    v = V.check_monotone(const, direction="increasing", best_gamma=1.0, lower_is_better=False, statistic="mean")
    assert v.verdict == INCONCLUSIVE


def test_spearman_ties_and_infinity():
    assert V.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert V.spearman([1, 2, 3], [np.inf, np.inf, 5]) == pytest.approx(-np.sqrt(3) / 2)
    assert np.isnan(V.spearman([1, 2, 3], [4, 4, 4]))


# --- outperforms ----------------------------------------------------------------------


def test_outperforms():
    rng = np.random.default_rng(2)
    high, low = rng.normal(199, 1, 100), rng.normal(185, 3, 100)
    v = V.check_outperforms(high, low, better_label="A", worse_label="B",
                            references=[("LQR", [200.0] * 10, "trials"), ("none", None, "trials")])
    assert v.verdict == REPRODUCED and "LQR: 200.00" in v.evidence and "none: not run" in v.evidence
    assert V.check_outperforms(low, high, better_label="A", worse_label="B").verdict == NOT_REPRODUCED
    # equal performance is not outperformance
    assert V.check_outperforms([200.0] * 3, [200.0] * 100, better_label="A", worse_label="B").verdict == NOT_REPRODUCED
    assert V.check_outperforms(rng.normal(190, 5, 10), rng.normal(190, 5, 10), better_label="A",
                               worse_label="B").verdict == INCONCLUSIVE
    assert V.check_outperforms([], low, better_label="A", worse_label="B").reproduced == "not run"
