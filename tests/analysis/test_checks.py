"""Each pure check of cpreplicate.analysis on synthetic data, and where the old rule (the published number inside
a bootstrap CI of our mean, extremes over all seeds) and the new one disagree."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cpreplicate.analysis import checks, comparisons, seeds, verdict
from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.dataio.formats import Label
from cpreplicate.analysis.stats import bootstrap_ci, proportion_ci, trailing_means


def old_mean_in_ci(published: float, values) -> bool:
    """The rule this issue replaces: reproduced iff the published value is inside the 95%
    percentile bootstrap CI of our mean over seeds."""
    lo, hi = bootstrap_ci(values, "mean")
    return lo - 1e-9 <= published <= hi + 1e-9


def test_verdict_rejects_unknown_label_and_a_verdict_that_says_not_what_it_could_detect():
    with pytest.raises(ValueError):
        verdict.Verdict("reproduced", "", "", "", detect="x")  # the old words are gone
    with pytest.raises(ValueError, match="could detect"):
        verdict.Verdict(Label.CONSISTENT, "", "", "")
    with pytest.raises(ValueError, match="not tested"):
        verdict.Verdict(Label.NOT_TESTED, "", "", "", detect="x")  # only a check without data says it
    assert verdict.Verdict(Label.CONSISTENT, "", "", "", detect="x").verdict == Label.CONSISTENT
    assert verdict.not_run("absent").label == Label.NOT_TESTED
    assert [w.value for w in verdict.VERDICTS] == ["confirmed", "consistent", "contradicted", "undetermined",
                                                   "untestable as stated"]


# --- trial_mean (single-run, 100 trials) ------------------------------------------------


def test_trial_mean_is_an_equivalence_test_within_its_stated_margin():
    """TOST: the published mean and ours agree within the margin (confirmed), differ beyond it
    (contradicted), or neither is shown; the detect text gives both edges, and the check obeys them."""
    vals = np.random.default_rng(0).normal(190.0, 12.0, size=100)
    m = float(np.mean(vals))
    margin = verdict.equivalence_margin(193.17)
    assert margin == pytest.approx((200 - 193.17) / 2)  # half the published baseline's gap to the cap

    def at(published: float, mg: float = margin) -> verdict.Verdict:
        return checks.check_trial_mean(published, vals, spread=12.0, n_published=100, margin=mg, unit="steps")

    same = at(m)
    assert same.verdict == Label.CONFIRMED and same.p is not None and same.p <= 0.05 and "TOST p = " in same.evidence
    edge = float(re.search(r"within ([\d.]+) steps of the published one", same.detect).group(1))
    beyond = float(re.search(r"a difference beyond ([\d.]+) steps contradicts", same.detect).group(1))
    assert at(m + edge - 0.02).verdict == Label.CONFIRMED
    assert at(m + edge + 0.02).verdict == Label.UNDETERMINED  # inside the margin, but not shown to be
    assert at(m + beyond - 0.02).verdict == Label.UNDETERMINED
    assert at(m + beyond + 0.02).verdict == Label.CONTRADICTED and at(m - beyond - 0.02).verdict == Label.CONTRADICTED
    # a margin below the interval's half-width: TOST cannot hold whatever our mean, and it says so
    small = at(m, 1.0)
    assert small.verdict == Label.UNDETERMINED and small.detect.startswith("no equivalence within ±1.00 steps whatever")
    # the published mean's own error bounds what any number of our trials could confirm (t(0.05, 99) x 1.2)
    assert "could confirm a margin below 1.99 steps" in same.detect
    assert [x[0] for x in same.sensitivity] == ["alpha 0.1", "alpha 0.05", "alpha 0.01"]
    wide = checks.check_trial_mean(m, vals, spread=12.0, n_published=100, margin=margin, margins=[("half", margin / 2)])
    assert wide.sensitivity[-1][0].startswith("half (±")
    assert checks.check_trial_mean(1.0, [], spread=1.0, n_published=100, margin=1.0).reproduced == "not run"
    # no published spread: one-sample tests, the same three words
    assert checks.check_trial_mean(m, vals, spread=None, n_published=100, margin=margin).verdict == Label.CONFIRMED
    assert checks.check_trial_mean(m + 20, vals, spread=None, n_published=100, margin=margin).verdict == Label.CONTRADICTED


@pytest.mark.parametrize("level, expected", [(180.0, Label.CONFIRMED), (210.0, Label.CONTRADICTED), (195.0, Label.UNDETERMINED)])
def test_below_threshold(level, expected):
    vals = np.random.default_rng(1).normal(level, 3.0, size=100)
    v = checks.check_below_threshold(195.0, vals)
    assert v.verdict == expected
    assert "the CI's half-width with 100 trials" in v.detect
    if expected == Label.UNDETERMINED:
        assert re.search(r"about \d+ trials would decide", v.detect)


def test_pass_probability_is_gyms_100_trial_rule():
    """How often a fresh 100-trial evaluation averages 195 or more: certain, impossible, and
    near the normal approximation for the physics baseline's spread."""
    assert checks.pass_probability([200.0] * 50, 195.0, 100) == 1.0
    assert checks.pass_probability([190.0] * 50, 195.0, 100) == 0.0
    vals = np.random.default_rng(2).normal(193.2, 12.6, size=1000)
    mean, se = vals.mean(), vals.std(ddof=0) / 10
    from scipy.stats import norm
    assert abs(checks.pass_probability(vals, 195.0, 100) - norm.sf((195.0 - mean) / se)) < 0.02
    v = checks.check_below_threshold(195.0, vals, window=100)
    assert re.search(r"fresh 100-trial evaluation, as Gym judges, would average 195 or more with probability 0\.\d{3}", v.evidence)
    assert "fresh" not in checks.check_below_threshold(195.0, vals).evidence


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
    # not "reproduced": with fewer than 72 seeds not even 0 of n would have been called rare
    assert v.verdict == Label.UNDETERMINED and v.detect.startswith(f"nothing with {n} seeds")
    assert f"{perfect} of {n} seeds" in v.reproduced
    many = checks.check_outcome_share([True] * (perfect * 8) + [False] * ((n - perfect) * 8), outcome="x")
    assert many.verdict == Label.CONSISTENT  # 80 or 320 seeds could have said contradicted


def test_outcome_share_rare_and_undecided():
    none = checks.check_outcome_share([False] * 80, outcome="x")
    assert none.verdict == Label.CONTRADICTED
    assert "at most 0 of 80 seeds" in none.detect  # 1 of 80 has an upper bound of 0.068 already
    few = checks.check_outcome_share([False] * 10, outcome="x")
    assert few.verdict == Label.UNDETERMINED
    n = int(re.search(r"about (\d+) seeds would decide", few.detect).group(1))
    assert proportion_ci(0, n)[1] < verdict.PLAUSIBLE_SHARE <= proportion_ci(0, n - 1)[1]
    assert n == checks.share_floor_n(0.95) == 72
    # k = 0 is contradicted from 72 seeds on, never below
    assert checks.check_outcome_share([False] * 71, outcome="x").verdict == Label.UNDETERMINED
    assert checks.check_outcome_share([False] * 72, outcome="x").verdict == Label.CONTRADICTED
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
    assert v.verdict == Label.UNDETERMINED and "39 of 40" in v.reproduced  # 40 seeds cannot say rare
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
    # 9 runs learned: a two-sided rank p cannot fall below 2 / 10, so the check could not have said contradicted
    assert v.verdict == Label.UNDETERMINED and "9 of 10 runs learned" in v.reproduced
    assert "39 runs that learn would let it" in v.detect


def test_the_old_rule_flips_with_the_placeholder():
    assert not old_mean_in_ci(6579.0, SOLVED_T + [10_000.0])
    assert old_mean_in_ci(6579.0, SOLVED_T + [20_000.0])


def test_a_run_that_never_learned_is_a_competing_outcome_not_a_slow_solver():
    """35 runs learn (all well before 6,579), 5 never do: the Kaplan-Meier tail beyond 6,579
    is made only of the 5 that never learned, which made 6,579 look plausible. Among the runs
    that learned it lies beyond all 35 (one-sided p 1/36): with 35 the two-sided floor 2/36 is
    above 0.05 (undetermined); with 39 that learn the same placement is contradicted."""
    learned = list(np.linspace(300, 1900, 35))
    v = checks.check_single_run_time(6579.0, learned + [10_000.0] * 5, [True] * 35 + [False] * 5)
    assert v.verdict == Label.UNDETERMINED
    assert "percentile 100" in v.reproduced and "one-sided p on the side it lies 0.0278" in v.evidence
    assert "cannot fall below 0.0556" in v.detect
    more = list(np.linspace(300, 1900, 39))
    w = checks.check_single_run_time(6579.0, more + [10_000.0] * 5, [True] * 39 + [False] * 5)
    assert w.verdict == Label.CONTRADICTED
    # the never-learned runs do not count as slower: more of them change nothing
    w2 = checks.check_single_run_time(6579.0, more + [10_000.0] * 30, [True] * 39 + [False] * 30)
    assert w2.verdict == Label.CONTRADICTED


def test_single_run_time_states_the_range_of_published_values_it_flags():
    many = list(np.linspace(300, 2000, 40))
    v = checks.check_single_run_time(1000.0, many, [True] * 40)
    assert v.verdict == Label.CONSISTENT
    assert "below 300 or above 2000 episodes" in v.detect  # at most 0 of 40 beyond: p = 2/41 <= 0.05
    assert checks.check_single_run_time(2001.0, many, [True] * 40).verdict == Label.CONTRADICTED
    assert checks.check_single_run_time(299.0, many, [True] * 40).verdict == Label.CONTRADICTED
    assert checks.check_single_run_time(1999.0, many, [True] * 40).verdict == Label.CONSISTENT


def test_single_run_time_extremes():
    few = checks.check_single_run_time(5000.0, SOLVED_T, [True] * 9)
    assert few.verdict == Label.UNDETERMINED and "39 runs that learn would let it" in few.detect
    many = list(np.linspace(300, 2000, 40))
    assert checks.check_single_run_time(5000.0, many, [True] * 40).verdict == Label.CONTRADICTED
    # stopped at 300 < 5000 without learning: they might have learned before 5000, so it stays open
    hidden = checks.check_single_run_time(5000.0, many[:39] + [300.0] * 20, [True] * 39 + [False] * 20)
    assert hidden.verdict == Label.UNDETERMINED and "a budget above 5000" in hidden.evidence
    none = checks.check_single_run_time(306.0, [900.0] * 10, [False] * 10)
    assert none.verdict == Label.UNDETERMINED and "0 of 10 runs learned" in none.reproduced


# --- population: trend, fastest, low_fails ------------------------------------------------------


def _per(table, gammas) -> dict[float, dict[int, float]]:
    """A seeds x gammas table as gamma -> seed -> value."""
    arr = np.asarray(table, dtype=np.float64)
    return {float(g): {s: float(arr[s, j]) for s in range(arr.shape[0])} for j, g in enumerate(gammas)}


def test_trend_page_among_the_gammas_it_is_about():
    rng = np.random.default_rng(3)
    gammas = [0.1, 0.5, 0.9, 1.0]
    base = rng.uniform(100, 3000, size=(20, 1))
    table = base * np.array([4.0, 3.0, 2.0, 1.0])  # fewer episodes at higher gamma, every seed
    table[:, 0] = np.inf  # gamma 0.1 never solves: ranks only
    v = checks.check_trend(_per(table, gammas), claimed="decreasing", among_from=0.5)
    assert v.verdict == Label.CONFIRMED and "among gamma >= 0.5 (n = 20 seeds, 3 gammas)" in v.reproduced
    assert v.p == pytest.approx(float(re.search(r"one-sided p = ([\d.e-]+) for the claimed", v.evidence).group(1)), rel=0.01)
    flipped = checks.check_trend(_per(table[:, ::-1], gammas), claimed="decreasing", among_from=0.5)
    assert flipped.verdict == Label.CONTRADICTED
    noise = rng.permuted(np.tile([1.0, 2.0, 3.0, 4.0], (20, 1)), axis=1)
    v = checks.check_trend(_per(noise, gammas), claimed="decreasing", among_from=0.1)
    assert v.verdict in (Label.UNDETERMINED, Label.CONTRADICTED) and "Page's L" in v.evidence
    assert "mean Spearman" in v.detect and "by more than about 0.21" in v.detect  # 1.645 / sqrt(20 x 3)
    assert checks.check_trend(_per(table[:, :2], gammas[:2]), claimed="decreasing", among_from=0.5).reproduced == "not run"


def test_the_low_gamma_failure_is_not_counted_again():
    """gamma 0.1 and 0.25 never solve, the gammas from 0.5 up are in no order (U-shaped): over all
    gammas Page's test is significant, carried by the low gammas; among gamma >= 0.5 it is not."""
    rng = np.random.default_rng(8)
    gammas = [0.1, 0.25, 0.5, 0.75, 0.9, 1.0]
    table = np.column_stack([np.full(20, np.inf), np.full(20, np.inf), rng.permuted(np.tile([1.0, 2.0, 3.0, 4.0], (20, 1)), axis=1)])
    per = _per(table, gammas)
    every = checks.check_trend(per, claimed="decreasing", among_from=0.0)
    assert every.verdict == Label.CONFIRMED  # the old contrast: the low gammas' failure decides it
    v = checks.check_trend(per, claimed="decreasing", among_from=0.5)
    assert v.verdict == Label.UNDETERMINED
    assert "Over all 6 gammas, with those below 0.5" in v.evidence and "not used here" in v.evidence


def test_an_adjacent_reversal_contradicts_the_monotone_form():
    """Episodes fall from gamma 0.5 to 0.9 in every seed, so Page's trend is significant, but gamma 1
    is slower than 0.9 in every seed: the monotone claim is contradicted (Holm over the 3 pairs)."""
    base = np.linspace(100, 2000, 20)[:, None]
    table = base * np.array([4.0, 3.0, 1.0, 1.5])
    v = checks.check_trend(_per(table, [0.5, 0.75, 0.9, 1.0]), claimed="decreasing", among_from=0.5)
    assert v.verdict == Label.CONTRADICTED
    assert "0.9 -> 1.0: 0 seeds in the claimed direction, 20 against" in v.evidence
    assert "a reversal of adjacent gammas in at least" in v.detect
    # without the reversal it is confirmed
    table[:, 3] = base[:, 0] * 0.5
    assert checks.check_trend(_per(table, [0.5, 0.75, 0.9, 1.0]), claimed="decreasing", among_from=0.5).verdict == Label.CONFIRMED


def test_trend_of_two_gammas_is_the_sign_test_of_the_pair():
    per = {1.0: {s: 10.0 for s in range(10)}, 0.5: {s: 20.0 for s in range(10)}}
    v = checks.check_trend(per, claimed="decreasing", among_from=0.5)
    assert v.verdict == Label.CONFIRMED and v.p == pytest.approx(0.5 ** 10)
    assert "at least 9 of 10 seeds either way" in v.detect
    per[0.5] = {s: 5.0 for s in range(10)}
    assert checks.check_trend(per, claimed="decreasing", among_from=0.5).verdict == Label.CONTRADICTED
    per[0.5] = {s: 10.0 for s in range(10)}  # no seed tells them apart
    assert checks.check_trend(per, claimed="decreasing", among_from=0.5).verdict == Label.UNDETERMINED


def test_fastest_paired_beats_overlapping_intervals():
    """gamma 1 is 5 episodes faster than gamma 0.9 in every seed, with a wide spread between
    seeds: independent per-gamma intervals overlap (the old comparison), the paired test decides."""
    base = np.linspace(100, 5000, 20)
    per = {1.0: dict(enumerate(base)), 0.9: dict(enumerate(base + 5)), 0.75: dict(enumerate(base + 7))}
    b1, b9 = bootstrap_ci(list(per[1.0].values())), bootstrap_ci(list(per[0.9].values()))
    assert b1[1] > b9[0]  # overlapping: the old rule could not tell
    v = checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75])
    assert v.verdict == Label.CONFIRMED
    assert "at least: 15 of the 20 seeds" in v.detect  # Bonferroni over 2: P(X >= 15) = 0.021, P(X >= 14) = 0.058
    from scipy.stats import binom
    assert 2 * binom.sf(14, 20, 0.5) <= 0.05 < 2 * binom.sf(13, 20, 0.5)
    per[0.9] = dict(enumerate(base - 5))
    v = checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75])
    assert v.verdict == Label.CONTRADICTED and "gamma 0.9 faster" in v.reproduced
    # unsolved (+inf) at gamma 1 loses to any solved value, whatever number would stand in for it
    per[1.0] = {s: np.inf for s in range(20)}
    assert checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75]).verdict == Label.CONTRADICTED


def test_win_probability():
    assert checks.win_probability([1, 2], [[3, 4]]) == 1.0
    assert checks.win_probability([1, 2], [[3, 4], [0, 5]]) == pytest.approx(0.5)
    assert checks.win_probability([np.inf], [[np.inf]]) == 0.5


def test_low_fails_fisher():
    assert checks.check_low_fails({0.1: (0, 20), 0.25: (1, 20), 0.5: (18, 20)}, low=[0.25, 0.1], moderate=0.5).verdict == Label.CONFIRMED
    assert checks.check_low_fails({0.1: (20, 20), 0.5: (2, 20)}, low=[0.1], moderate=0.5).verdict == Label.CONTRADICTED
    even = checks.check_low_fails({0.1: (10, 20), 0.5: (10, 20)}, low=[0.1], moderate=0.5)
    assert even.verdict == Label.UNDETERMINED and "no number of seeds per gamma" in even.detect
    # the largest count still called "fewer" is itself confirmed, one more is not
    k = int(re.search(r"gamma 0.1 solving at most (\d+) of 20", even.detect).group(1))
    assert checks.check_low_fails({0.1: (k, 20), 0.5: (10, 20)}, low=[0.1], moderate=0.5).verdict == Label.CONFIRMED
    assert checks.check_low_fails({0.1: (k + 1, 20), 0.5: (10, 20)}, low=[0.1], moderate=0.5).verdict == Label.UNDETERMINED
    assert checks.check_low_fails({0.1: (0, 2)}, low=[0.1], moderate=0.5).reproduced == "not run"


_BASELINE = list(np.clip(np.random.default_rng(4).normal(193.2, 12.6, 100), 0, MAX_STEPS))


def test_beats_reference_judges_the_expected_return_not_the_share_of_seeds():
    """32 perfect policies and 8 dead ones (9.4 steps) against a 193-step baseline: 32 of 40 seeds
    beat it (the old share rule: confirmed), but the expected return over seeds is below it."""
    vals = [200.0] * 32 + [9.4] * 8
    assert proportion_ci(32, 40)[0] > 0.5  # the old rule's confirmation
    v = checks.check_beats_reference(vals, _BASELINE, label="A", reference_label="B")
    assert v.verdict == Label.CONTRADICTED and "BCa bootstrap CI" in v.evidence
    assert "probability of improvement (a seed's evaluation mean above B's mean" in v.evidence and " 0.80 [" in v.evidence
    assert "IQM over seeds 200.00" in v.evidence and "8 of 40 seeds score below" in v.evidence
    # the IQM drops the dead fifth: it beats B's mean by 200 - mean(B); but a resample with more
    # than a quarter dead drags it down, so its BCa interval reaches below 0
    iqm_diff = r"([+-]\d+\.\d+) \[([+-]?\d+\.\d+), ([+-]?\d+\.\d+)\] from B's mean \(IQM difference\)"
    m = re.search(iqm_diff, v.evidence)
    assert m is not None and float(m.group(1)) == pytest.approx(200.0 - float(np.mean(_BASELINE)), abs=0.006)
    assert float(m.group(2)) < 0 < float(m.group(1)) <= float(m.group(3))
    assert v.p is not None and v.p <= 0.05
    good = checks.check_beats_reference([200.0] * 20, _BASELINE, label="A", reference_label="B")
    assert good.verdict == Label.CONFIRMED and good.p <= 0.05
    m = re.search(iqm_diff, good.evidence)  # every seed perfect: only B's mean varies, the interval is above 0
    assert m is not None and 0 < float(m.group(2)) < float(m.group(1)) < float(m.group(3))
    mid = checks.check_beats_reference([200.0] * 37 + [9.4] * 3, _BASELINE, label="A", reference_label="B")
    assert mid.verdict == Label.UNDETERMINED and re.search(r"about \d+ seeds would decide", mid.detect)
    assert mid.p > 0.05
    assert checks.check_beats_reference([], _BASELINE, label="A", reference_label="B").reproduced == "not run"


def test_bca_interval_is_not_the_percentile_one_for_a_bimodal_mean():
    from cpreplicate.analysis.stats import bootstrap_diff_ci
    vals = [200.0] * 32 + [9.4] * 8
    assert bootstrap_diff_ci(vals, _BASELINE, method="BCa") != bootstrap_diff_ci(vals, _BASELINE)


def test_perfect_share_reads_the_claim_as_a_typical_run_and_shows_the_strict_reading():
    def frac(k: int, n: int) -> list[tuple[float, float]]:
        return [(1.0, 200.0)] * k + [(0.0, 9.4)] * (n - k)

    v = checks.check_perfect_share(frac(30, 40), cap=200.0, label="A")
    assert v.verdict == Label.CONFIRMED and "30 of 40 seeds perfect" in v.reproduced
    sens = dict(v.sensitivity)
    assert sens["strict: every seed perfect"] == Label.CONTRADICTED  # 10 imperfect seeds refute "every run"
    assert sens["expected return over seeds at the cap"] == Label.CONTRADICTED
    assert checks.check_perfect_share(frac(5, 40), cap=200.0, label="A").verdict == Label.CONTRADICTED
    mid = checks.check_perfect_share(frac(22, 40), cap=200.0, label="A")
    assert mid.verdict == Label.UNDETERMINED and "at least 27 perfect confirms, at most 13 contradicts" in mid.detect
    assert proportion_ci(27, 40)[0] > 0.5 >= proportion_ci(26, 40)[0] and proportion_ci(13, 40)[1] < 0.5 <= proportion_ci(14, 40)[1]
    assert checks.check_perfect_share([], cap=200.0, label="A").reproduced == "not run"


def test_outperforms():
    rng = np.random.default_rng(2)
    high, low = rng.normal(199, 1, 100), rng.normal(185, 3, 100)
    v = checks.check_outperforms(high, low, better_label="A", worse_label="B", references=[("LQR", [200.0] * 10, "trials")])
    assert v.verdict == Label.CONFIRMED and "LQR: 200.00" in v.evidence and v.p <= 0.05
    assert checks.check_outperforms(low, high, better_label="A", worse_label="B").verdict == Label.CONTRADICTED
    same = checks.check_outperforms(rng.normal(190, 5, 50), rng.normal(190, 5, 50), better_label="A", worse_label="B")
    assert same.verdict == Label.UNDETERMINED and "a difference of means beyond about ±" in same.detect and same.p > 0.05


# --- arithmetic, hardware, external -------------------------------------------------------------


def test_arithmetic():
    assert checks.check_arithmetic(0.74, 8.86 / 12, relation="approx", digits=2, what="a/b").verdict == Label.CONFIRMED
    assert checks.check_arithmetic(0.70, 8.86 / 12, relation="approx", digits=2, what="a/b").verdict == Label.CONTRADICTED
    assert checks.check_arithmetic(0.05, 306 / 6579, relation="lt", digits=2, what="a/b").verdict == Label.CONFIRMED
    assert checks.check_arithmetic(0.04, 306 / 6579, relation="lt", digits=2, what="a/b").verdict == Label.CONTRADICTED


def test_hardware_factor():
    # paper: 8.86 min / 6579 episodes = 80.8 ms per episode; here 100 steps x 0.1 ms = 10 ms
    v = comparisons.check_hardware(8.86, 6579, [90.0, 100.0, 120.0], 1e-4)
    k = 8.86 * 60 / 6579 / (100.0 * 1e-4)
    assert v.verdict == Label.CONSISTENT and f"k = {k:.2f}" in v.reproduced
    # the range of published minutes it would flag: 0.5 to 10 times this machine's 10 ms x 6579 episodes
    assert "outside 0.55 to 10.97 minutes" in comparisons.check_hardware(8.86, 6579, [100.0], 1e-4).detect
    assert comparisons.check_hardware(11.0, 6579, [100.0], 1e-4).verdict == Label.CONTRADICTED
    assert comparisons.check_hardware(8.86, 6579, [100.0], 1e-6).verdict == Label.CONTRADICTED  # k = 808
    missing = comparisons.check_hardware(8.86, 6579, [100.0], None)
    assert missing.reproduced == "not run" and missing.label == Label.NOT_TESTED


def test_hardware_factor_is_a_range_over_repeated_timings():
    """Repeated timings of the reference loop make k a range, from the slowest timing to the
    fastest; consistent while the range overlaps 0.5 to 10, and the flagged minutes widen."""
    paper = 8.86 * 60 / 6579  # seconds per episode
    v = comparisons.check_hardware(8.86, 6579, [100.0], 1e-4, repeats=[("seed 0", 2e-4), ("seed 1", 1.5e-4)])
    k_fast, k_slow = paper / (100 * 1e-4), paper / (100 * 2e-4)
    assert v.verdict == Label.CONSISTENT and f"k = {k_slow:.2f} to {k_fast:.2f}" in v.reproduced
    assert "3 timings" in v.reproduced and "seed 1: 0.150 ms" in v.evidence
    assert f"outside {0.5 * 1e-2 * 6579 / 60:.2f} to {10 * 2e-2 * 6579 / 60:.2f} minutes" in v.detect
    # a point without repeats, as before
    assert "to" not in comparisons.check_hardware(8.86, 6579, [100.0], 1e-4).reproduced.split("(")[0]
    # k = 80.8 at 1e-5 s per step; a slower repeat brings the range into 0.5 to 10
    assert comparisons.check_hardware(8.86, 6579, [100.0], 1e-5).verdict == Label.CONTRADICTED
    assert comparisons.check_hardware(8.86, 6579, [100.0], 1e-5, repeats=[("slow", 1e-4)]).verdict == Label.CONSISTENT
    # every timing far too fast: still contradicted
    assert comparisons.check_hardware(8.86, 6579, [100.0], 1e-6, repeats=[("x", 2e-6)]).verdict == Label.CONTRADICTED


def test_leader_hardware_range_carries_the_spread_between_runs():
    point = comparisons.check_leader_hardware(12, 306, 1e-3, [], label="DQN", n_runs=10)
    spread = comparisons.check_leader_hardware(12, 306, 1e-3, [], label="DQN", n_runs=10, per_run=[0.8e-3, 1.25e-3])
    lo_steps, hi_steps = 100 * 195 + 306, (306 + 100) * 200
    assert f"k = {720 / (1.25e-3 * hi_steps):.2f} to {720 / (0.8e-3 * lo_steps):.2f}" in spread.reproduced
    assert "per run 0.800 to 1.250 ms" in spread.evidence and point.reproduced != spread.reproduced
    solved = comparisons.check_leader_hardware(12, 306, 1e-3, [30_000.0], label="DQN", n_runs=10, per_run=[0.5e-3, 5e-3])
    assert solved.verdict == Label.CONSISTENT and "k = 4.80 to 48.00" in solved.reproduced  # k = 24 at the pooled time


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
    assert v.verdict == Label.CONFIRMED and "lies entirely below 1" in v.evidence
    assert "printed 0.74 (one run per side) lies outside the interval" in v.evidence  # the ratio here is about 0.5
    assert comparisons.check_ratio(dqn, reinforce, bound=1.0, published=0.74).verdict == Label.CONTRADICTED
    # the same ratio is judged whatever the printed share: only the direction decides
    assert comparisons.check_ratio(reinforce, dqn, bound=1.0, published=0.5).verdict == Label.CONFIRMED
    assert "lies inside" in comparisons.check_ratio(reinforce, dqn, bound=1.0, published=0.5).evidence


def test_ratio_with_a_leader_that_never_solves_says_so_and_uses_the_censoring():
    reinforce = _cen("REINFORCE", list(np.linspace(40, 60, 10)), budget="3,000 episodes")
    early = _cen("leaderboard DQN", [], [30.0] * 10)  # stopped at its budget after 30 s: could be anything above
    v = comparisons.check_ratio(reinforce, early, bound=1.0, published=0.74)
    assert v.verdict == Label.UNDETERMINED
    assert "0 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps" in v.evidence
    assert "a larger budget" in v.evidence
    late = _cen("leaderboard DQN", [], [200.0] * 10)  # unsolved after 200 s: already 3x REINFORCE's time
    assert comparisons.check_ratio(reinforce, late, bound=1.0, published=0.74).verdict == Label.CONFIRMED


def test_episode_share_not_reproduced_when_even_censored_leaders_exceed_it():
    reinforce = _cen("REINFORCE (gamma = 1.0)", list(np.linspace(400, 1400, 40)), [9901.0] * 5, "10,000 episodes")
    never = _cen("leaderboard DQN", [], [4900.0] * 10)
    v = comparisons.check_ratio(never, reinforce, bound=0.05, published=None)
    assert v.verdict == Label.CONTRADICTED and "printed" not in v.evidence
    assert "unbounded above" in v.detect and "could only be contradicted" in v.detect
    fast = _cen("leaderboard DQN", [20.0, 22.0, 25.0, 30.0, 18.0, 21.0, 24.0, 27.0, 19.0, 23.0])
    assert comparisons.check_ratio(fast, reinforce, bound=0.05, published=None).verdict == Label.CONFIRMED
    mid = _cen("leaderboard DQN", [30.0, 50.0, 60.0])  # about 5% of a median of 900
    assert comparisons.check_ratio(mid, reinforce, bound=0.05, published=None).verdict == Label.UNDETERMINED
    one = comparisons.check_ratio(_cen("a", [1.0]), _cen("b", [2.0]), bound=1.0, published=0.74)
    assert one.verdict == Label.UNDETERMINED and "too few runs" in one.evidence and one.detect.startswith("nothing")


def test_leader_hardware_bounds_the_paper_runs_steps():
    # 12 min over 19,806 to 81,200 steps; at 1 ms per step here, k = 8.87 to 36.4: overlaps 0.5 to 10
    v = comparisons.check_leader_hardware(12, 306, 1e-3, [], label="DQN", n_runs=10, solved_text="0 of 10 runs meet Gym's rule")
    assert v.verdict == Label.CONSISTENT and "k = 8.87 to 36.35" in v.reproduced and "0 of 10" in v.evidence
    assert comparisons.check_leader_hardware(12, 306, 1e-4, [], label="DQN", n_runs=10).verdict == Label.CONTRADICTED
    assert comparisons.check_leader_hardware(12, 306, 1e-3, [30_000.0], label="DQN", n_runs=10).verdict == Label.CONTRADICTED  # k = 24
    assert comparisons.check_leader_hardware(12, 306, 1e-2, [30_000.0], label="DQN", n_runs=10).verdict == Label.CONSISTENT  # k = 2.4
    assert comparisons.check_leader_hardware(12, 306, None, [], label="DQN", n_runs=10).reproduced == "not run"


# --- trailing means over full windows only ----------------------------------------------------
def test_the_highest_trailing_mean_counts_full_windows_only():
    """The random initial policy's first, longer episodes are no balancing: with a partial
    window at the start, 5 episodes of 40 steps then 200 of 10 read as a mean of 40."""
    from cpreplicate.dataio.rundata import max_trailing_mean

    curve = [40] * 5 + [10] * 200
    assert max_trailing_mean(curve) == (5 * 40 + 95 * 10) / 100
    assert math.isnan(max_trailing_mean([200] * 99))  # no full window yet
    assert max_trailing_mean([200] * 100) == 200.0
    assert max_trailing_mean(list(range(300)), horizon=150) == sum(range(50, 150)) / 100


def test_never_balances_is_judged_on_full_windows_and_unknown_without_one():
    curves = {0: [40] * 5 + [10] * 200, 1: [10] * 50 + [45] * 100, 2: [60] * 30}
    assert checks.never_balances_outcomes(curves, 30.0) == [True, False, None]


# --- every check can give each of its words, and more than one ------------------------------------

_SPREAD = list(np.random.default_rng(5).normal(190.0, 12.0, size=100))
_LEARNED = list(np.linspace(300, 2000, 40))
_ORDERED = np.tile([4.0, 3.0, 2.0, 1.0], (20, 1)) * np.linspace(100, 500, 20)[:, None]  # decreasing in gamma
_G = [0.1, 0.5, 0.9, 1.0]
_BASE = np.linspace(100, 5000, 20)
_REINFORCE = _cen("REINFORCE", list(np.linspace(40, 60, 10)), budget="3,000 episodes")
_DQN = _cen("leaderboard DQN", list(np.linspace(80, 120, 10)))


def _fastest(delta: float) -> verdict.Verdict:
    per = {1.0: dict(enumerate(_BASE)), 0.9: dict(enumerate(_BASE + delta)), 0.75: dict(enumerate(_BASE + abs(delta) + 2))}
    return checks.check_fastest(per, best_gamma=1.0, among=[1.0, 0.9, 0.75])


# check -> (the word it must give, data that give it); each row is data a reader can check by hand
WORD_CASES: dict[str, list[tuple[Label, object]]] = {
    "trial_mean": [
        (Label.CONFIRMED, lambda: checks.check_trial_mean(float(np.mean(_SPREAD)), _SPREAD, spread=12.0, n_published=100,
                                                          margin=5.0)),
        (Label.CONTRADICTED, lambda: checks.check_trial_mean(float(np.mean(_SPREAD)) + 20, _SPREAD, spread=12.0,
                                                             n_published=100, margin=5.0)),
        (Label.UNDETERMINED, lambda: checks.check_trial_mean(190.0, [190.0], spread=12.0, n_published=100, margin=5.0)),
        # 100 trials each side: the 90% interval of the difference is about ±2.8, wider than a margin of 1
        (Label.UNDETERMINED, lambda: checks.check_trial_mean(float(np.mean(_SPREAD)), _SPREAD, spread=12.0, n_published=100,
                                                             margin=1.0)),
    ],
    "below_threshold": [
        (Label.CONFIRMED, lambda: checks.check_below_threshold(195.0, [180.0, 181.0, 179.0] * 30)),
        (Label.CONTRADICTED, lambda: checks.check_below_threshold(195.0, [210.0, 211.0, 209.0] * 30)),
        (Label.UNDETERMINED, lambda: checks.check_below_threshold(195.0, [185.0, 205.0] * 30)),
    ],
    "outcome_share": [
        (Label.CONSISTENT, lambda: checks.check_outcome_share([True] * 60 + [False] * 20, outcome="x")),
        (Label.CONTRADICTED, lambda: checks.check_outcome_share([False] * 80, outcome="x")),
        (Label.UNDETERMINED, lambda: checks.check_outcome_share([True] * 20, outcome="x")),  # 20 seeds: floor
    ],
    "single_run_time": [
        (Label.CONSISTENT, lambda: checks.check_single_run_time(1000.0, _LEARNED, [True] * 40)),
        (Label.CONTRADICTED, lambda: checks.check_single_run_time(6579.0, _LEARNED, [True] * 40)),
        (Label.UNDETERMINED, lambda: checks.check_single_run_time(6579.0, _LEARNED[:35], [True] * 35)),
    ],
    "trend": [
        (Label.CONFIRMED, lambda: checks.check_trend(_per(_ORDERED, _G), claimed="decreasing", among_from=0.1)),
        (Label.CONTRADICTED, lambda: checks.check_trend(_per(_ORDERED[:, ::-1], _G), claimed="decreasing", among_from=0.1)),
        # perfectly ordered, but 2 seeds x 3 gammas cannot give p below 1/36: the floor decides
        (Label.UNDETERMINED, lambda: checks.check_trend(_per(_ORDERED[:2, 1:], _G[1:]), claimed="decreasing", among_from=0.5,
                                                        confidence=0.99)),
        # ordered from 0.5 up except an adjacent reversal (1.0 slower than 0.9 in every seed)
        (Label.CONTRADICTED, lambda: checks.check_trend(_per(_ORDERED * np.array([1.0, 1.0, 1.0, 3.0]), _G),
                                                        claimed="decreasing", among_from=0.5)),
    ],
    "fastest": [
        (Label.CONFIRMED, lambda: _fastest(5.0)),
        (Label.CONTRADICTED, lambda: _fastest(-5.0)),
        (Label.UNDETERMINED, lambda: _fastest(0.0)),  # no seed where gamma 1 and 0.9 differ
    ],
    "low_fails": [
        (Label.CONFIRMED, lambda: checks.check_low_fails({0.1: (0, 20), 0.5: (18, 20)}, low=[0.1], moderate=0.5)),
        (Label.CONTRADICTED, lambda: checks.check_low_fails({0.1: (20, 20), 0.5: (2, 20)}, low=[0.1], moderate=0.5)),
        (Label.UNDETERMINED, lambda: checks.check_low_fails({0.1: (10, 20), 0.5: (10, 20)}, low=[0.1], moderate=0.5)),
    ],
    "beats_reference": [
        (Label.CONFIRMED, lambda: checks.check_beats_reference([200.0] * 20, _BASELINE, label="A", reference_label="B")),
        (Label.CONTRADICTED, lambda: checks.check_beats_reference([150.0] * 20, _BASELINE, label="A", reference_label="B")),
        # 32 of 40 seeds beat the baseline, 8 are dead: the expected return is below it
        (Label.CONTRADICTED, lambda: checks.check_beats_reference([200.0] * 32 + [9.4] * 8, _BASELINE, label="A",
                                                                  reference_label="B")),
        (Label.UNDETERMINED, lambda: checks.check_beats_reference([200.0] * 37 + [9.4] * 3, _BASELINE, label="A",
                                                                  reference_label="B")),
    ],
    "perfect_share": [
        (Label.CONFIRMED, lambda: checks.check_perfect_share([(1.0, 200.0)] * 30 + [(0.0, 9.4)] * 10, cap=200.0, label="A")),
        (Label.CONTRADICTED, lambda: checks.check_perfect_share([(1.0, 200.0)] * 5 + [(0.9, 199.0)] * 35, cap=200.0,
                                                                label="A")),
        (Label.UNDETERMINED, lambda: checks.check_perfect_share([(1.0, 200.0)] * 22 + [(0.0, 9.4)] * 18, cap=200.0,
                                                                label="A")),
    ],
    "outperforms": [
        (Label.CONFIRMED, lambda: checks.check_outperforms([199.0, 200.0] * 50, [185.0, 186.0] * 50, better_label="A",
                                                           worse_label="B")),
        (Label.CONTRADICTED, lambda: checks.check_outperforms([185.0, 186.0] * 50, [199.0, 200.0] * 50, better_label="A",
                                                              worse_label="B")),
        (Label.UNDETERMINED, lambda: checks.check_outperforms([180.0, 200.0] * 50, [180.0, 200.0] * 50, better_label="A",
                                                              worse_label="B")),
    ],
    "ratio": [
        (Label.CONFIRMED, lambda: comparisons.check_ratio(_REINFORCE, _DQN, bound=1.0, published=0.74)),
        (Label.CONTRADICTED, lambda: comparisons.check_ratio(_DQN, _REINFORCE, bound=1.0, published=0.74)),
        (Label.UNDETERMINED, lambda: comparisons.check_ratio(_REINFORCE, _REINFORCE, bound=1.0, published=0.74)),
    ],
    "hardware": [
        (Label.CONSISTENT, lambda: comparisons.check_hardware(8.86, 6579, [100.0], 1e-4)),
        (Label.CONTRADICTED, lambda: comparisons.check_hardware(8.86, 6579, [100.0], 1e-6)),
    ],
    "arithmetic": [
        (Label.CONFIRMED, lambda: checks.check_arithmetic(0.74, 8.86 / 12, relation="approx", digits=2, what="a/b")),
        (Label.CONTRADICTED, lambda: checks.check_arithmetic(0.70, 8.86 / 12, relation="approx", digits=2, what="a/b")),
    ],
}


@pytest.mark.parametrize("check, word, make", [(c, w, m) for c, rows in WORD_CASES.items() for w, m in rows],
                         ids=lambda x: x if isinstance(x, str) else None)
def test_each_check_gives_each_of_its_words(check, word, make):
    v = make()
    assert v.verdict == word, (check, v.verdict, v.evidence, v.detect)
    assert v.detect and v.detect != "nothing: its data are absent"
    # a word decided by a test carries that test's p-value, at or below alpha (the Holm column adjusts it)
    if word in (Label.CONFIRMED, Label.CONTRADICTED) and check not in ("hardware", "arithmetic"):
        assert v.p is not None and v.p <= 0.05 * 1.002, (check, v.p)


def test_every_check_has_data_for_every_word_it_can_give_and_gives_more_than_one():
    """A check that could give only one word would be no check: every check published.yaml may
    name has cases above for each word of verdict.CHECK_WORDS, and at least two of them."""
    assert set(WORD_CASES) == set(verdict.CHECK_KINDS)
    for check, rows in WORD_CASES.items():
        words = {w for w, _ in rows}
        assert words == set(verdict.CHECK_WORDS[check]), check
        assert len(words) >= 2, check
    # every word of the vocabulary is some check's (untestable as stated: the claims without a check)
    given = {w for ws in verdict.CHECK_WORDS.values() for w in ws}
    assert given | {Label.UNTESTABLE} == set(verdict.VERDICTS)


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_a_check_whose_floor_is_above_alpha_never_says_consistent_or_confirmed():
    """With 2 seeds x 3 gammas Page's smallest p is 1/36: at alpha 0.01 even a perfect order is
    undetermined; with 20 seeds an outcome share's best case (20 of 20) is undetermined too."""
    assert checks.page_floor(2, 3) == pytest.approx(1 / 36)
    v = checks.check_trend(_per(_ORDERED[:2, 1:], _G[1:]), claimed="decreasing", among_from=0.5, confidence=0.99)
    assert v.detect.startswith("nothing: with 2 seeds x 3 gammas")
    assert checks.check_trend(_per(_ORDERED[:2, 1:], _G[1:]), claimed="decreasing", among_from=0.5,
                              confidence=0.95).verdict == Label.CONFIRMED
    for k in range(21):
        assert checks.check_outcome_share([True] * k + [False] * (20 - k), outcome="x").verdict == Label.UNDETERMINED
