"""Each pure check of cpreplicate.analysis on synthetic data, and where the old rule (the published number inside
a bootstrap CI of our mean, extremes over all seeds) and the new one disagree."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cpreplicate.analysis import checks, comparisons, seeds, verdict
from cpreplicate.cartpole import MAX_STEPS
from cpreplicate.formats import Label
from cpreplicate.stats import bootstrap_ci, proportion_ci, trailing_means


def old_mean_in_ci(published: float, values) -> bool:
    """The rule this issue replaces: reproduced iff the published value is inside the 95%
    percentile bootstrap CI of our mean over seeds."""
    lo, hi = bootstrap_ci(values, "mean")
    return lo - 1e-9 <= published <= hi + 1e-9


def test_verdict_rejects_unknown_label():
    with pytest.raises(ValueError):
        verdict.Verdict("maybe", "", "", "")
    assert verdict.Verdict(Label.CONSISTENT, "", "", "").verdict == Label.CONSISTENT


# --- trial_mean (single-run, 100 trials) ------------------------------------------------


def test_trial_mean_counts_the_published_runs_own_error():
    vals = np.random.default_rng(0).normal(190.0, 12.0, size=100)
    lo, hi = bootstrap_ci(vals, "mean")
    just_out = hi + 0.5
    assert not old_mean_in_ci(just_out, vals)  # old rule: not reproduced
    v = checks.check_trial_mean(just_out, vals, spread=12.0, n_published=100)
    assert v.verdict == Label.REPRODUCED  # the published mean's own standard error is 1.2 steps
    far = checks.check_trial_mean(hi + 8.0, vals, spread=12.0, n_published=100)
    assert far.verdict == Label.NOT_REPRODUCED and "p = " in far.evidence
    assert [s[0] for s in far.sensitivity] == ["alpha 0.1", "alpha 0.05", "alpha 0.01"]
    assert checks.check_trial_mean(1.0, [], spread=1.0, n_published=100).reproduced == "not run"


@pytest.mark.parametrize("level, expected", [(180.0, Label.REPRODUCED), (210.0, Label.NOT_REPRODUCED), (195.0, Label.INCONCLUSIVE)])
def test_below_threshold(level, expected):
    vals = np.random.default_rng(1).normal(level, 3.0, size=100)
    v = checks.check_below_threshold(195.0, vals)
    assert v.verdict == expected
    if expected == Label.INCONCLUSIVE:
        assert re.search(r"About \d+ trials would decide", v.evidence)


# --- outcome_share (single-run yes/no) ------------------------------------------------------


def _evals(perfect: int, n: int) -> list[float]:
    return [float(MAX_STEPS)] * perfect + [9.4] * (n - perfect)


@pytest.mark.parametrize("perfect, n", [(7, 10), (6, 10), (28, 40)])
def test_perfect_evaluation_share_is_stable_where_the_old_rule_flips(perfect, n):
    """7 of 10 perfect: the old rule says reproduced only because the CI's upper end sits at
    the cap; 6 of 10, or the same 70% over 40 seeds, and it flips. The share does not."""
    vals = _evals(perfect, n)
    old = old_mean_in_ci(float(MAX_STEPS), vals)
    assert old == (perfect == 7 and n == 10)
    v = checks.check_outcome_share([x >= MAX_STEPS for x in vals], outcome="evaluate perfectly")
    assert v.verdict == Label.REPRODUCED
    assert f"{perfect} of {n} seeds" in v.reproduced


def test_outcome_share_rare_and_undecided():
    none = checks.check_outcome_share([False] * 80, outcome="x")
    assert none.verdict == Label.NOT_REPRODUCED
    few = checks.check_outcome_share([False] * 10, outcome="x")
    assert few.verdict == Label.INCONCLUSIVE
    n = int(re.search(r"About (\d+) seeds would decide", few.evidence).group(1))
    assert proportion_ci(0, n)[1] < verdict.PLAUSIBLE_SHARE <= proportion_ci(0, n - 1)[1]
    assert checks.check_outcome_share([None, None], outcome="x").reproduced == "not run"
    unknown = checks.check_outcome_share([True, None, True, True], outcome="x")
    assert "1 seed not counted" in unknown.evidence and "3 of 3" in unknown.reproduced


def test_never_balances_one_of_40_briefly_above():
    """1 of 40 seeds' trailing mean briefly above the level: the old rule (no seed may
    exceed it) says not reproduced; 39 of 40 with the paper's outcome is reproduced."""
    curves = {s: [10] * 500 for s in range(39)}
    curves[39] = [10] * 200 + [60] * 100 + [10] * 200
    outs = checks.never_balances_outcomes(curves, verdict.NEVER_BALANCES_MAX_MEAN)
    old = all(outs)
    assert not old
    sens = [(f"{lv:g} steps", checks.never_balances_outcomes(curves, lv)) for lv in verdict.NEVER_BALANCES_SENSITIVITY]
    v = checks.check_outcome_share(outs, outcome="never balance", sensitivity=sens)
    assert v.verdict == Label.REPRODUCED and "39 of 40" in v.reproduced
    assert [s[0] for s in v.sensitivity] == ["25 steps", "30 steps", "40 steps"]
    # a level above the blip: all 40 never exceed it
    assert v.sensitivity[-1][1].startswith("39/40") and all(checks.never_balances_outcomes(curves, 61.0))


def test_never_perfect_outcomes():
    # seed 2 diverged after 10 episodes (it can learn no more); seed 3 stopped early by its rule
    curves = {0: [20] * 50, 1: [30] * 10 + [MAX_STEPS] + [30] * 39, 2: [20] * 10, 3: [20] * 10}
    assert checks.never_perfect_outcomes(curves, {2}, 50, MAX_STEPS) == [True, False, True, None]
    # a perfect episode after the horizon does not count
    assert checks.never_perfect_outcomes(curves, {2}, 10, MAX_STEPS)[1] is True


# --- single_run_time --------------------------------------------------------------------

SOLVED_T = [331.0, 420.0, 470.0, 560.0, 640.0, 811.0, 990.0, 1400.0, 1916.0]


@pytest.mark.parametrize("placeholder", [10_000.0, 20_000.0])
def test_single_run_time_does_not_hinge_on_the_budget_placeholder(placeholder):
    times = SOLVED_T + [placeholder]
    solved = [True] * 9 + [False]
    v = checks.check_single_run_time(6579.0, times, solved)
    assert v.verdict == Label.REPRODUCED  # 1 of 10 runs lasts longer: a plausible single run
    assert "P(T > 6579) = 0.10" in v.reproduced


def test_the_old_rule_flips_with_the_placeholder():
    assert not old_mean_in_ci(6579.0, SOLVED_T + [10_000.0])
    assert old_mean_in_ci(6579.0, SOLVED_T + [20_000.0])


def test_single_run_time_extremes():
    few = checks.check_single_run_time(5000.0, SOLVED_T, [True] * 9)
    assert few.verdict == Label.INCONCLUSIVE and "39 seeds would decide" in few.evidence
    many = list(np.linspace(300, 2000, 40))
    assert checks.check_single_run_time(5000.0, many, [True] * 40).verdict == Label.NOT_REPRODUCED
    assert checks.check_single_run_time(1000.0, many, [True] * 40).verdict == Label.REPRODUCED
    # censored at 300 < 5000: the rank is hidden, a larger budget would decide
    hidden = checks.check_single_run_time(5000.0, many[:20] + [300.0] * 20, [True] * 20 + [False] * 20)
    assert hidden.verdict == Label.INCONCLUSIVE and "budget above 5000" in hidden.evidence


# --- population: trend, fastest, low_fails ------------------------------------------------------


def test_trend_page():
    rng = np.random.default_rng(3)
    gammas = [0.1, 0.5, 0.9, 1.0]
    base = rng.uniform(100, 3000, size=(20, 1))
    table = base * np.array([4.0, 3.0, 2.0, 1.0])  # fewer episodes at higher gamma, every seed
    table[:, 0] = np.inf  # gamma 0.1 never solves: ranks only
    assert checks.check_trend(table, gammas, claimed="decreasing").verdict == Label.REPRODUCED
    assert checks.check_trend(table[:, ::-1], gammas, claimed="decreasing").verdict == Label.NOT_REPRODUCED
    noise = rng.permuted(np.tile([1.0, 2.0, 3.0, 4.0], (20, 1)), axis=1)
    v = checks.check_trend(noise, gammas, claimed="decreasing")
    assert v.verdict in (Label.INCONCLUSIVE, Label.NOT_REPRODUCED) and "Page's L" in v.evidence
    assert checks.check_trend(table[:, :2], gammas[:2], claimed="decreasing").reproduced == "not run"


def test_fastest_paired_beats_overlapping_intervals():
    """gamma 1 is 5 episodes faster than gamma 0.9 in every seed, with a wide spread between
    seeds: independent per-gamma intervals overlap (the old comparison), the paired test decides."""
    base = np.linspace(100, 5000, 20)
    per = {1.0: dict(enumerate(base)), 0.9: dict(enumerate(base + 5)), 0.75: dict(enumerate(base + 7))}
    b1, b9 = bootstrap_ci(list(per[1.0].values())), bootstrap_ci(list(per[0.9].values()))
    assert b1[1] > b9[0]  # overlapping: the old rule could not tell
    v = checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75])
    assert v.verdict == Label.REPRODUCED
    per[0.9] = dict(enumerate(base - 5))
    v = checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75])
    assert v.verdict == Label.NOT_REPRODUCED and "gamma 0.9 faster" in v.reproduced
    # unsolved (+inf) at gamma 1 loses to any solved value, whatever number would stand in for it
    per[1.0] = {s: np.inf for s in range(20)}
    assert checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75]).verdict == Label.NOT_REPRODUCED


def test_win_probability():
    assert checks.win_probability([1, 2], [[3, 4]]) == 1.0
    assert checks.win_probability([1, 2], [[3, 4], [0, 5]]) == pytest.approx(0.5)
    assert checks.win_probability([np.inf], [[np.inf]]) == 0.5


def test_low_fails_fisher():
    assert checks.check_low_fails({0.1: (0, 20), 0.25: (1, 20), 0.5: (18, 20)}, low=[0.25, 0.1], moderate=0.5).verdict == Label.REPRODUCED
    assert checks.check_low_fails({0.1: (20, 20), 0.5: (2, 20)}, low=[0.1], moderate=0.5).verdict == Label.NOT_REPRODUCED
    even = checks.check_low_fails({0.1: (10, 20), 0.5: (10, 20)}, low=[0.1], moderate=0.5)
    assert even.verdict == Label.INCONCLUSIVE and "No number of seeds per gamma" in even.evidence
    assert checks.check_low_fails({0.1: (0, 2)}, low=[0.1], moderate=0.5).reproduced == "not run"


def test_beats_reference_and_outperforms():
    assert checks.check_beats_reference([200.0] * 20, 193.0, label="A", reference_label="B").verdict == Label.REPRODUCED
    assert checks.check_beats_reference([150.0] * 20, 193.0, label="A", reference_label="B").verdict == Label.NOT_REPRODUCED
    mid = checks.check_beats_reference([200.0] * 8 + [9.0] * 2, 193.0, label="A", reference_label="B")
    assert mid.verdict == Label.INCONCLUSIVE and re.search(r"About \d+ seeds would decide", mid.evidence)
    rng = np.random.default_rng(2)
    high, low = rng.normal(199, 1, 100), rng.normal(185, 3, 100)
    v = checks.check_outperforms(high, low, better_label="A", worse_label="B", references=[("LQR", [200.0] * 10, "trials")])
    assert v.verdict == Label.REPRODUCED and "LQR: 200.00" in v.evidence
    assert checks.check_outperforms(low, high, better_label="A", worse_label="B").verdict == Label.NOT_REPRODUCED
    same = checks.check_outperforms(rng.normal(190, 5, 50), rng.normal(190, 5, 50), better_label="A", worse_label="B")
    assert same.verdict == Label.INCONCLUSIVE


# --- arithmetic, hardware, external -------------------------------------------------------------


def test_arithmetic():
    assert checks.check_arithmetic(0.74, 8.86 / 12, relation="approx", digits=2, what="a/b").verdict == Label.CONSISTENT
    assert checks.check_arithmetic(0.70, 8.86 / 12, relation="approx", digits=2, what="a/b").verdict == Label.INCONSISTENT
    assert checks.check_arithmetic(0.05, 306 / 6579, relation="lt", digits=2, what="a/b").verdict == Label.CONSISTENT
    assert checks.check_arithmetic(0.04, 306 / 6579, relation="lt", digits=2, what="a/b").verdict == Label.INCONSISTENT


def test_hardware_factor():
    # paper: 8.86 min / 6579 episodes = 80.8 ms per episode; here 100 steps x 0.1 ms = 10 ms
    v = comparisons.check_hardware(8.86, 6579, [90.0, 100.0, 120.0], 1e-4)
    k = 8.86 * 60 / 6579 / (100.0 * 1e-4)
    assert v.verdict == Label.CONSISTENT and f"k = {k:.2f}" in v.reproduced
    assert comparisons.check_hardware(8.86, 6579, [100.0], 1e-6).verdict == Label.INCONSISTENT  # k = 808
    assert comparisons.check_hardware(8.86, 6579, [100.0], None).reproduced == "not run"
    assert checks.check_external(306, "episodes").verdict == Label.NOT_TESTED


def test_trailing_means_partial_window():
    np.testing.assert_allclose(trailing_means([2, 4, 6, 8], 2), [2, 3, 5, 7])


def test_seed_fate():
    assert seeds.seed_fate(9.4, 150.0) == "collapsed"
    assert seeds.seed_fate(9.4, 20.0) == "never learned"
    assert seeds.seed_fate(200.0, 199.0) == "learned"
    assert seeds.seed_fate(None, 10.0) == "not evaluated"


# --- Section 4.2: the leader stage's runs ----------------------------------------------------------


def _cen(label: str, solved: list[float], censored_at: list[float] = (), budget: str = "50,000 steps") -> comparisons.Censored:
    return comparisons.Censored(label, tuple(solved) + tuple(censored_at), tuple(solved) + (np.inf,) * len(censored_at), budget)


def test_ratio_decides_the_direction_and_places_the_printed_share():
    reinforce = _cen("REINFORCE", list(np.linspace(40, 60, 10)), budget="3,000 episodes")
    dqn = _cen("leaderboard DQN", list(np.linspace(80, 120, 10)))
    v = comparisons.check_ratio(reinforce, dqn, bound=1.0, published=0.74)
    assert v.verdict == Label.REPRODUCED and "lies entirely below 1" in v.evidence
    assert "printed 0.74 (one run per side) lies outside the interval" in v.evidence  # the ratio here is about 0.5
    assert comparisons.check_ratio(dqn, reinforce, bound=1.0, published=0.74).verdict == Label.NOT_REPRODUCED
    # the same ratio is judged whatever the printed share: only the direction decides
    assert comparisons.check_ratio(reinforce, dqn, bound=1.0, published=0.5).verdict == Label.REPRODUCED
    assert "lies inside" in comparisons.check_ratio(reinforce, dqn, bound=1.0, published=0.5).evidence


def test_ratio_with_a_leader_that_never_solves_says_so_and_uses_the_censoring():
    reinforce = _cen("REINFORCE", list(np.linspace(40, 60, 10)), budget="3,000 episodes")
    early = _cen("leaderboard DQN", [], [30.0] * 10)  # stopped at its budget after 30 s: could be anything above
    v = comparisons.check_ratio(reinforce, early, bound=1.0, published=0.74)
    assert v.verdict == Label.INCONCLUSIVE
    assert "0 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps" in v.evidence
    assert "a larger budget" in v.evidence
    late = _cen("leaderboard DQN", [], [200.0] * 10)  # unsolved after 200 s: already 3x REINFORCE's time
    assert comparisons.check_ratio(reinforce, late, bound=1.0, published=0.74).verdict == Label.REPRODUCED


def test_episode_share_not_reproduced_when_even_censored_leaders_exceed_it():
    reinforce = _cen("REINFORCE (gamma = 1.0)", list(np.linspace(400, 1400, 40)), [9901.0] * 5, "10,000 episodes")
    never = _cen("leaderboard DQN", [], [4900.0] * 10)
    v = comparisons.check_ratio(never, reinforce, bound=0.05, published=None)
    assert v.verdict == Label.NOT_REPRODUCED and "printed" not in v.evidence
    fast = _cen("leaderboard DQN", [20.0, 22.0, 25.0, 30.0, 18.0, 21.0, 24.0, 27.0, 19.0, 23.0])
    assert comparisons.check_ratio(fast, reinforce, bound=0.05, published=None).verdict == Label.REPRODUCED
    mid = _cen("leaderboard DQN", [30.0, 50.0, 60.0])  # about 5% of a median of 900
    assert comparisons.check_ratio(mid, reinforce, bound=0.05, published=None).verdict == Label.INCONCLUSIVE
    one = comparisons.check_ratio(_cen("a", [1.0]), _cen("b", [2.0]), bound=1.0, published=0.74)
    assert one.verdict == Label.INCONCLUSIVE and "too few runs" in one.evidence


def test_leader_hardware_bounds_the_paper_runs_steps():
    # 12 min over 19,806 to 81,200 steps; at 1 ms per step here, k = 8.87 to 36.4: overlaps 0.5 to 10
    v = comparisons.check_leader_hardware(12, 306, 1e-3, [], label="DQN", n_runs=10, solved_text="0 of 10 runs meet Gym's rule")
    assert v.verdict == Label.CONSISTENT and "k = 8.87 to 36.35" in v.reproduced and "0 of 10" in v.evidence
    assert comparisons.check_leader_hardware(12, 306, 1e-4, [], label="DQN", n_runs=10).verdict == Label.INCONSISTENT
    assert comparisons.check_leader_hardware(12, 306, 1e-3, [30_000.0], label="DQN", n_runs=10).verdict == Label.INCONSISTENT  # k = 24
    assert comparisons.check_leader_hardware(12, 306, 1e-2, [30_000.0], label="DQN", n_runs=10).verdict == Label.CONSISTENT  # k = 2.4
    assert comparisons.check_leader_hardware(12, 306, None, [], label="DQN", n_runs=10).reproduced == "not run"


# --- trailing means over full windows only ----------------------------------------------------
def test_the_highest_trailing_mean_counts_full_windows_only():
    """The random initial policy's first, longer episodes are no balancing: with a partial
    window at the start, 5 episodes of 40 steps then 200 of 10 read as a mean of 40."""
    from cpreplicate.rundata import max_trailing_mean

    curve = [40] * 5 + [10] * 200
    assert max_trailing_mean(curve) == (5 * 40 + 95 * 10) / 100
    assert math.isnan(max_trailing_mean([200] * 99))  # no full window yet
    assert max_trailing_mean([200] * 100) == 200.0
    assert max_trailing_mean(list(range(300)), horizon=150) == sum(range(50, 150)) / 100


def test_never_balances_is_judged_on_full_windows_and_unknown_without_one():
    curves = {0: [40] * 5 + [10] * 200, 1: [10] * 50 + [45] * 100, 2: [60] * 30}
    assert checks.never_balances_outcomes(curves, 30.0) == [True, False, None]
