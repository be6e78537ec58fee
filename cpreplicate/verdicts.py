"""Verdicts fit for a one-run paper.

The paper reports one training run per gamma. So every claim of paper/published.yaml has a
`kind` saying what sort of statement it is (CLAIM_KINDS), and a `check` naming the rule that
decides it (CHECKS):

- single-run: one published run (its episodes, its evaluation, the gamma = 0.25 / 0.1
  outcomes). The question is "is the paper's run a plausible draw under this
  configuration?": the published value is placed among our single runs (a distribution-free
  rank p-value, Kaplan-Meier for censored times; the fraction of seeds with the paper's
  yes/no outcome and its Clopper-Pearson interval).
- population: a statement about the method ("higher gamma learns faster"): tests across
  seeds, paired by seed across gammas.
- arithmetic: the paper's own numbers checked against each other.
- external: another algorithm's number, not re-run.
- hardware: wall time, normalised by a straightforward loop timed on this machine (the
  paper-style REINFORCE reference loop; stable-baselines3 for the leaderboard's DQN).

The Section 4.2 claims about the Gym leaderboard's leading algorithm (a DQN) are judged with
the leader stage's runs (data/leader/, cpreplicate.leaderdata): its episodes before solve as a
single run among our leaderboard-configuration runs, its minutes as a hardware claim, and the
two ratios (REINFORCE's share of its time, its share of REINFORCE's episodes) as statements
comparing the two methods on this machine, with a distribution-free interval of the ratio
(check_ratio).

Only single-run and population claims are tests (TESTABLE); the others get outcome labels
of their own (consistent / inconsistent / not tested) and are not counted in the tally. A
claim that is a function of others names them as `parents`.

The `check_*` functions are pure (numbers in, `Verdict` out); `CHECKS` maps each check name
to the function that gathers what a claim's `subject` names from a RunData and calls it.
Every threshold is a named constant below, and `RULES` states them for the report. Unsolved
runs are right-censored (their rank is known, their value is not): no verdict uses a value
standing in for them, so none changes when that value (the budget) changes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Collection, Mapping, Sequence

import numpy as np
import yaml
from scipy import stats as st

from cpreplicate import rundata as R
from cpreplicate.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.errors import BadInput
from cpreplicate.leaderdata import LeaderRun, read_config_dir
from cpreplicate.stats import (
    bootstrap_ci,
    bootstrap_diff_ci,
    km_survival,
    median_ci,
    min_rank_n,
    proportion_ci,
    rank_pvalues,
    ratio_ci,
    seeds_to_decide,
)

# --- labels ---------------------------------------------------------------------------------
REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
INCONCLUSIVE = "inconclusive"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE)
"""The verdicts of a test (single-run and population claims)."""
CONSISTENT = "consistent"
INCONSISTENT = "inconsistent"
NOT_TESTED = "not tested"
OTHER_OUTCOMES = (CONSISTENT, INCONSISTENT, NOT_TESTED)
"""What an arithmetic, hardware or external claim gets instead (not a test of the method)."""

CLAIM_KINDS: dict[str, str] = {
    "single-run": "one published run; judged by where it falls among our single runs",
    "population": "a statement about the method; judged across seeds (paired across gammas)",
    "arithmetic": "the paper's own numbers checked against each other",
    "external": "another algorithm's number, not re-run here",
    "hardware": "a wall time; normalised by a straightforward loop timed on this machine",
}
TESTABLE = ("single-run", "population")

# --- thresholds -----------------------------------------------------------------------------
# A yes/no outcome seen in fewer than this share of runs makes the paper's run an implausible
# draw: not reproduced if the Clopper-Pearson interval of the share lies below it, reproduced
# if it lies at or above it, inconclusive if it straddles it.
PLAUSIBLE_SHARE = 0.05
# "A beats a fixed reference": more than this share of A's runs beat it (CP interval above).
BEATS_SHARE = 0.5
# "Fails to balance even for a few steps": the trailing mean over the Gym window never
# exceeds this many steps (a uniformly random policy lasts about 22 steps).
NEVER_BALANCES_MAX_MEAN = 30.0
NEVER_BALANCES_SENSITIVITY = (25.0, 30.0, 40.0)
# A run whose final policy (evaluation mean, sample mode) lasts under this many steps.
COLLAPSE_STEPS = 20.0
# The paper's time per episode is "consistent with a straightforward loop" if it equals the
# reference loop's time on this machine over the same episode-length mix times a factor k
# within this range (the paper's machine between 2x faster and 10x slower than this one).
HARDWARE_FACTOR = (0.5, 10.0)
# Significance levels shown beside each test's verdict (the verdict uses 1 - confidence).
ALPHA_SENSITIVITY = (0.10, 0.05, 0.01)
# Searches for "how many seeds would decide" stop here (config.MAX_SEEDS).
DECIDE_LIMIT = 10_000
_EPS = 1e-9

RULES: tuple[tuple[str, str, str], ...] = (
    ("trial_mean", "two-sided alpha", "single-run, 100 trials each side: Welch's t-test of our trials' mean against the published mean and spread (scipy ttest_ind_from_stats); reproduced if p > alpha, else not reproduced. The published mean has a sampling error of its own, which 'inside our CI' ignores"),
    ("below_threshold", "whole CI below", "reproduced if the bootstrap CI of the mean lies below the threshold, not reproduced if at or above it, else inconclusive (with the number of trials that would decide at the observed mean and spread)"),
    ("outcome_share", f"share {PLAUSIBLE_SHARE:g}", f"single-run yes/no outcome: the share of seeds with the paper's outcome and its Clopper-Pearson interval; reproduced if the interval lies at or above {PLAUSIBLE_SHARE:g} (the paper's outcome is not rare here), not reproduced if below, else inconclusive (with the seeds that would decide at the observed share)"),
    ("single_run_time", "two-sided alpha", f"single-run time to solve: Kaplan-Meier with unsolved runs censored at the budget gives P(T > published); the distribution-free rank p-value of the published value among our runs decides: not reproduced if p <= alpha; inconclusive if the value lies (or, for all the censored runs show, may lie) beyond every run but there are too few runs for p <= alpha ({min_rank_n(0.05)} at alpha 0.05), or if censored runs hide its rank; else reproduced"),
    ("trend", "one-sided alpha", "population: Page's trend test (scipy page_trend_test) on the seeds x gammas table, paired by seed, ranks within a seed (so unsolved runs need no value); reproduced if the claimed order is significant, not reproduced if the opposite order is, else inconclusive"),
    ("fastest", "one-sided alpha, Bonferroni", "population: for every other gamma of the range, an exact paired sign test (binomtest on the seeds where the two differ; ranks only, so no value stands in for unsolved runs); reproduced if the claimed gamma is faster than each, not reproduced if some gamma is faster than it, else inconclusive. Shown: the probability that it wins when each gamma gets one draw, as the paper had"),
    ("low_fails", "one-sided alpha, Bonferroni", "population: Fisher's exact test (scipy fisher_exact) of each low gamma's solved share against the moderate gamma's; reproduced if every low gamma solves less often, not reproduced if one solves more often, else inconclusive"),
    ("beats_reference", f"share {BEATS_SHARE:g}", f"population: the share of seeds whose evaluation mean beats the reference's mean, Clopper-Pearson interval; reproduced if above {BEATS_SHARE:g}, not reproduced if below, else inconclusive"),
    ("outperforms", "CI of the difference", "population: percentile bootstrap CI of the difference of means (scipy bootstrap); reproduced if above 0, not reproduced if at or below 0, else inconclusive"),
    ("ratio", "CI of the ratio against the bound", "two methods compared on this machine (Section 4.2): per run a time or an episode count to Gym's rule, a run that never meets it right-censored (known only to exceed its last value); the ratio numerator / denominator under a scale model, estimated by the median of all pairwise ratios with Moses' exact distribution-free interval (Mann-Whitney null distribution), each end taken at the censored runs' least favourable completion, so no number stands in for them. The claim 'ratio below the bound': reproduced if the whole interval lies below it, not reproduced if at or above it, else inconclusive. A printed ratio of two single runs (the time share) is not itself tested: it is one draw per side, taken on two machines; the report says whether it lies in the interval"),
    ("hardware", f"factor {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}", "hardware: the paper's time per episode against the paper-style reference loop (cpreplicate/reference.py) timed on this machine over our gamma = 1 runs' episode-length mix: consistent if it equals that loop on a machine k times slower than this one with k in the range, else inconsistent. The leaderboard DQN's minutes: against stable-baselines3's DQN time per step measured here over the leader runs, times the steps the paper's run took (our solved runs' median steps to Gym's rule; if none solved, the range the rule allows: at least 100 x 195 steps in the solving window, at most 200 per episode), consistent if k (or part of its range) lies in the range. Not a test"),
    ("arithmetic", "printed precision", "arithmetic: the paper's own numbers give the printed value (to its printed precision, or the printed bound holds): consistent, else inconsistent. Not a test"),
    ("external", "not re-run", "external: another algorithm's number, used as a reference only: not tested"),
)


@dataclass(frozen=True)
class Verdict:
    verdict: str  # one of VERDICTS, or OTHER_OUTCOMES for claims that are not tests
    reproduced: str  # the reproduced value, as text
    difference: str  # reproduced minus published, as text ("n/a" when meaningless)
    evidence: str  # one or two sentences saying why
    sensitivity: tuple[tuple[str, str], ...] = field(default=())  # (threshold, verdict there)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS + OTHER_OUTCOMES:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS + OTHER_OUTCOMES}")


def not_run(reason: str) -> Verdict:
    """The data a check needs are absent."""
    return Verdict(INCONCLUSIVE, "not run", "n/a", reason)


# --- helpers ------------------------------------------------------------------------------


def pct(confidence: float) -> str:
    return f"{confidence * 100:g}%"


def fmt(x: float, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}f}"


def fmt_ci(ci: Sequence[float], digits: int = 2) -> str:
    return f"[{fmt(ci[0], digits)}, {fmt(ci[1], digits)}]"


def fmt_p(p: float) -> str:
    return f"{p:.3g}" if p >= 1e-3 else f"{p:.1e}"


def _unsolved(x: float, digits: int = 1, budget: float | None = None) -> str:
    if math.isinf(x):
        return "unsolved" if budget is None else f"unsolved (> {budget:g})"
    return fmt(x, digits)


def _decide_text(n: int | None, unit: str = "seeds", now: int | None = None) -> str:
    if n is None:
        return f"no number of {unit} up to {DECIDE_LIMIT:,} would decide at the observed rate"
    return f"about {n} {unit} would decide at the observed rate" + (f" (now {now})" if now is not None else "")


def _alphas(confidence: float) -> list[float]:
    a = round(1.0 - confidence, 12)
    return sorted(set(ALPHA_SENSITIVITY) | {a}, reverse=True)


def _sens(fn: Callable[[float], Verdict], confidence: float, label: str = "alpha") -> tuple[tuple[str, str], ...]:
    return tuple((f"{label} {a:g}", fn(a).verdict) for a in _alphas(confidence))


# =========================================================================================
# Single-run checks
# =========================================================================================


def check_trial_mean(published: float, values: Sequence[float], *, spread: float | None, n_published: int,
                     alpha: float = 0.05, unit: str = "", over: str = "trials") -> Verdict:
    """The published mean of `n_published` trials (± `spread`, its standard deviation) against
    our trials: Welch's two-sample t-test from summary statistics. reproduced if p > alpha."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    arr = np.asarray(values, dtype=np.float64)
    m, sd, n = float(arr.mean()), float(arr.std(ddof=0)), arr.size
    u = f" {unit}" if unit else ""
    if spread is None or n < 2:
        p = float(st.ttest_1samp(arr, published).pvalue) if n > 1 and sd > 0 else (1.0 if abs(m - published) < _EPS else 0.0)
        how = "one-sample t-test (no published spread)"
        se = sd / math.sqrt(max(n, 1))
    else:
        p = float(st.ttest_ind_from_stats(m, float(arr.std(ddof=1)), n, published, float(spread), int(n_published),
                                          equal_var=False).pvalue)
        how = f"Welch's t-test against the published {published:g} ± {spread:g} over {n_published} trials"
        se = math.sqrt(arr.var(ddof=1) / n + float(spread) ** 2 / n_published)
    lo, hi = bootstrap_ci(arr, "mean", 1.0 - alpha)
    verdict = REPRODUCED if p > alpha else NOT_REPRODUCED
    return Verdict(
        verdict,
        f"{fmt(m)} ± {fmt(sd)}{u} ({pct(1 - alpha)} CI of the mean {fmt_ci((lo, hi))}, n = {n} {over})",
        f"{m - published:+.2f}{u} (standard error of the difference {fmt(se)})",
        f"{how}: p = {fmt_p(p)} ({'above' if p > alpha else 'at or below'} alpha {alpha:g}). The difference "
        f"{m - published:+.2f} is {abs(m - published) / se if se > 0 else 0:.2f} standard errors of the difference; "
        "both means carry sampling error, so agreement to the second decimal is luck, not precision.",
        tuple((f"alpha {a:g}", REPRODUCED if p > a else NOT_REPRODUCED) for a in _alphas(1 - alpha)),
    )


def check_below_threshold(threshold: float, values: Sequence[float], *, confidence: float = 0.95,
                          over: str = "trials", unit: str = "") -> Verdict:
    """The claim "the mean does not reach `threshold`": whole bootstrap CI below ->
    reproduced; whole CI at or above -> not reproduced; straddling -> inconclusive, with
    about how many values would decide (normal approximation at the observed mean and sd)."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    arr = np.asarray(values, dtype=np.float64)
    mean = float(arr.mean())
    u = f" {unit}" if unit else ""

    def decide(conf: float) -> tuple[str, str, tuple[float, float]]:
        lo, hi = bootstrap_ci(arr, "mean", conf)
        if hi < threshold:
            return REPRODUCED, "lies entirely below", (lo, hi)
        if lo >= threshold:
            return NOT_REPRODUCED, "lies entirely at or above", (lo, hi)
        return INCONCLUSIVE, "straddles", (lo, hi)

    verdict, how, (lo, hi) = decide(confidence)
    evidence = f"The {pct(confidence)} bootstrap CI {fmt_ci((lo, hi))} of the mean over {arr.size} {over} {how} the threshold {threshold:g}."
    if verdict == INCONCLUSIVE:
        d, sd = abs(mean - threshold), float(arr.std(ddof=1)) if arr.size > 1 else 0.0
        z = st.norm.isf((1 - confidence) / 2)
        need = int(math.ceil((z * sd / d) ** 2)) if d > 0 and sd > 0 else None
        evidence += f" {_decide_text(need, over, arr.size).capitalize()}."
    return Verdict(verdict, f"{fmt(mean)}{u} ({pct(confidence)} CI {fmt_ci((lo, hi))}, n = {arr.size} {over})",
                   f"{mean - threshold:+.2f}{u}", evidence,
                   tuple((f"alpha {a:g}", decide(1 - a)[0]) for a in _alphas(confidence)))


def check_outcome_share(outcomes: Sequence[bool | None], *, outcome: str, confidence: float = 0.95,
                        sensitivity: Sequence[tuple[str, Sequence[bool | None]]] = ()) -> Verdict:
    """A yes/no single-run outcome. outcomes[i]: whether seed i shows the paper's outcome
    (None: cannot tell, not counted). The share k/n and its Clopper-Pearson interval against
    PLAUSIBLE_SHARE. `sensitivity`: (threshold label, outcomes under that threshold)."""
    known = [o for o in outcomes if o is not None]
    if not known:
        return not_run("no seed's outcome can be told")

    def decide(k: int, n: int, conf: float) -> tuple[str, tuple[float, float]]:
        lo, hi = proportion_ci(k, n, conf)
        if hi < PLAUSIBLE_SHARE:
            return NOT_REPRODUCED, (lo, hi)
        if lo >= PLAUSIBLE_SHARE:
            return REPRODUCED, (lo, hi)
        return INCONCLUSIVE, (lo, hi)

    k, n = int(sum(known)), len(known)
    verdict, (lo, hi) = decide(k, n, confidence)
    unknown = len(outcomes) - n
    evidence = (f"{k} of {n} seeds {outcome} ({k / n:.0%}); the paper's run is a plausible draw unless this "
                f"outcome is rarer than {PLAUSIBLE_SHARE:.0%} of runs: the {pct(confidence)} Clopper-Pearson interval "
                f"{fmt_ci((lo, hi), 3)} lies {'at or above' if verdict == REPRODUCED else 'below' if verdict == NOT_REPRODUCED else 'across'} "
                f"{PLAUSIBLE_SHARE:g}.")
    if unknown:
        evidence += f" {unknown} seed{'s' if unknown > 1 else ''} not counted (the data cannot tell)."
    if verdict == INCONCLUSIVE:
        rate = k / n
        need = seeds_to_decide(lambda m: decide(int(round(rate * m)), m, confidence)[0] != INCONCLUSIVE, n, DECIDE_LIMIT)
        evidence += f" {_decide_text(need, 'seeds', n).capitalize()}."
    sens = []
    for label, outs in sensitivity:
        kn = [o for o in outs if o is not None]
        if kn:
            v, _ = decide(int(sum(kn)), len(kn), confidence)
            sens.append((label, f"{int(sum(kn))}/{len(kn)}: {v}"))
    return Verdict(verdict, f"{k} of {n} seeds {outcome} ({pct(confidence)} CI {fmt_ci((lo, hi), 3)})", "n/a",
                   evidence, tuple(sens))


def check_single_run_time(published: float, times: Sequence[float], solved: Sequence[bool], *,
                          confidence: float = 0.95, unit: str = "episodes") -> Verdict:
    """The published time to solve of one run among ours: times[i] is run i's time if
    solved[i], else the time it is censored at (not solved by then). Kaplan-Meier gives
    P(T > published); the distribution-free rank p-value decides (see RULES)."""
    if len(times) == 0:
        return not_run("no training runs")
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(solved, dtype=bool)
    n = t.size
    upper = np.where(e, t, np.inf)
    p, p_best = rank_pvalues(published, t, upper)
    s, s_lo, s_hi = km_survival(t, e, published, confidence)
    beyond = bool(np.all(upper < published) or np.all(t > published))
    # censored runs known only to exceed values below `published` may all lie above it: then the
    # published value would be beyond every run, which too few runs cannot reject, and the
    # verdict hinges on values nobody saw (e.g. every run censored just short of it)
    maybe_beyond = bool(np.all(upper > published) or np.all(t < published))
    censored = t[~e]

    def decide(alpha: float) -> tuple[str, str]:
        if p <= alpha:
            return NOT_REPRODUCED, f"rank p = {fmt_p(p)} <= {alpha:g}: the published value is an implausible single run here"
        if p_best <= alpha:
            return INCONCLUSIVE, (f"censored runs (at {fmt(float(censored.min()), 0)}) hide its rank; a budget above "
                                  f"{published:g} would decide")
        if beyond:
            return INCONCLUSIVE, (f"it lies beyond every one of the {n} runs, but a rank p-value can reach {alpha:g} only "
                                  f"with {min_rank_n(alpha)} or more runs; {min_rank_n(alpha)} seeds would decide")
        if maybe_beyond:
            return INCONCLUSIVE, (f"censored runs hide its rank: it may lie beyond every one of the {n} runs, which a "
                                  f"rank p-value cannot tell from a plausible run with fewer than {min_rank_n(alpha)} runs; "
                                  f"a larger budget and {min_rank_n(alpha)} seeds would decide")
        return REPRODUCED, f"rank p = {fmt_p(p)} > {alpha:g}: a plausible single run"

    verdict, why = decide(1 - confidence)
    solved_t = t[e]
    med = median_ci(np.where(e, t, np.inf), confidence)
    return Verdict(
        verdict,
        (f"P(T > {published:g}) = {s:.2f}, {pct(confidence)} CI [{s_lo:.2f}, {s_hi:.2f}] (Kaplan-Meier, n = {n} seeds, "
         f"{int((~e).sum())} unsolved, censored); rank p = {fmt_p(p)}"),
        "n/a",
        (f"{int(e.sum())} of {n} seeds solved"
         + (f" (from {fmt(float(solved_t.min()), 0)} to {fmt(float(solved_t.max()), 0)} {unit})" if solved_t.size else "")
         + f"; median {_unsolved(float(np.median(np.where(e, t, np.inf))), 1)} "
         f"with exact {pct(confidence)} CI [{_unsolved(med[0], 1)}, {_unsolved(med[1], 1)}]. {why[:1].upper() + why[1:]}."),
        tuple((f"alpha {a:g}", decide(a)[0]) for a in _alphas(confidence)),
    )


# =========================================================================================
# Population checks
# =========================================================================================


def _scale_n(n: int, p: float, alpha: float) -> int | None:
    """About how many units a test with one-sided p at n units needs for p <= alpha, if the
    effect stays what it is (z grows with sqrt(n))."""
    z = st.norm.isf(p)
    if not np.isfinite(z) or z <= 0:
        return None
    return int(math.ceil(n * (st.norm.isf(alpha) / z) ** 2))


def check_trend(table: Sequence[Sequence[float]], gammas: Sequence[float], *, claimed: str,
                confidence: float = 0.95, label: str = "statistic") -> Verdict:
    """Page's trend test on a seeds x gammas table (rows: seeds present at every gamma).
    claimed: "increasing" or "decreasing" (the statistic against gamma). Ranks within a row,
    so +inf (unsolved) works as a value."""
    if claimed not in ("increasing", "decreasing"):
        raise ValueError(f"unknown direction {claimed!r}")
    data = np.asarray(table, dtype=np.float64)
    g = np.asarray(gammas, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] < 3 or data.shape[0] < 2:
        return not_run("the trend needs at least 3 gammas and 2 seeds present at all of them")
    order = np.argsort(g) if claimed == "increasing" else np.argsort(-g)  # values expected to increase
    ranked = st.rankdata(data, axis=1)  # +inf (unsolved) ties above every solved value
    fwd = st.page_trend_test(ranked[:, order], ranked=True)
    rev = st.page_trend_test(ranked[:, order[::-1]], ranked=True)
    n = data.shape[0]

    def decide(alpha: float) -> str:
        if fwd.pvalue <= alpha:
            return REPRODUCED
        if rev.pvalue <= alpha:
            return NOT_REPRODUCED
        return INCONCLUSIVE

    alpha = 1 - confidence
    verdict = decide(alpha)
    ev = (f"Page's L = {fwd.statistic:g} over {n} seeds x {data.shape[1]} gammas, one-sided p = {fmt_p(fwd.pvalue)} for "
          f"the claimed order ({label} {claimed} in gamma), {fmt_p(rev.pvalue)} for the opposite.")
    if verdict == INCONCLUSIVE:
        ev += f" {_decide_text(_scale_n(n, min(fwd.pvalue, rev.pvalue), alpha), 'seeds', n).capitalize()}."
    return Verdict(verdict, f"Page p = {fmt_p(fwd.pvalue)} (n = {n} seeds, {data.shape[1]} gammas)", "n/a", ev,
                   tuple((f"alpha {a:g}", decide(a)) for a in _alphas(confidence)))


def win_probability(best: Sequence[float], others: Sequence[Sequence[float]]) -> float:
    """P(one draw of `best` is lower than one independent draw of every other sample), from
    the empirical distributions; a tie counts half. +inf works (ranks only)."""
    b = np.asarray(best, dtype=np.float64)
    prob = np.ones(b.size)
    for o in others:
        arr = np.asarray(o, dtype=np.float64)[None, :]
        prob *= np.mean(arr > b[:, None], axis=1) + 0.5 * np.mean(arr == b[:, None], axis=1)
    return float(prob.mean())


def check_fastest(per_gamma: Mapping[float, Mapping[int, float]], *, best_gamma: float, among: Sequence[float],
                  confidence: float = 0.95, label: str = "episodes to solve") -> Verdict:
    """`best_gamma` learns fastest among the gammas `among`: per seed (+inf = unsolved),
    exact paired sign tests against each other gamma, Bonferroni over them."""
    if best_gamma not in per_gamma or not per_gamma[best_gamma]:
        return not_run(f"gamma {best_gamma!r} not run")
    others = [float(g) for g in among if float(g) != best_gamma and per_gamma.get(float(g))]
    if not others:
        return not_run("no other gamma of the range was run")
    best = per_gamma[best_gamma]
    m = len(others)
    rows = []
    for g in others:
        common = sorted(set(best) & set(per_gamma[g]))
        d = [(best[s], per_gamma[g][s]) for s in common]
        wins = sum(a < b for a, b in d)
        losses = sum(a > b for a, b in d)
        k = wins + losses
        pg = st.binomtest(wins, k, 0.5, alternative="greater").pvalue if k else 1.0
        pl = st.binomtest(wins, k, 0.5, alternative="less").pvalue if k else 1.0
        rows.append((g, wins, losses, len(common), float(pg), float(pl)))

    def decide(alpha: float) -> tuple[str, str]:
        beaten = [r for r in rows if r[5] * m <= alpha]
        if beaten:
            return NOT_REPRODUCED, "gamma " + ", ".join(repr(r[0]) for r in beaten) + f" faster than gamma {best_gamma!r}"
        if all(r[4] * m <= alpha for r in rows):
            return REPRODUCED, f"gamma {best_gamma!r} faster than each"
        return INCONCLUSIVE, "no ordering significant"

    alpha = 1 - confidence
    verdict, short = decide(alpha)
    win = win_probability(list(best.values()), [list(per_gamma[g].values()) for g in others])
    listing = "; ".join(f"vs gamma {g!r}: {w} wins, {lo} losses of {n} seeds (p = {fmt_p(pg)} faster, {fmt_p(pl)} slower)"
                        for g, w, lo, n, pg, pl in rows)
    ev = (f"Paired sign tests on {label} (Bonferroni over {m} gammas, alpha {alpha:g}): {listing}. With one draw per "
          f"gamma, as the paper had, gamma {best_gamma!r} is fastest with probability {win:.2f} "
          f"(chance: {1 / (m + 1):.2f}).")
    if verdict == INCONCLUSIVE:
        needs = []
        for g, w, lo, n, pg, pl in rows:
            if w + lo == 0:
                needs.append(None)
                continue
            rate, dec = w / (w + lo), (w + lo) / n
            def ok(N: int, rate=rate, dec=dec) -> bool:
                kk = int(round(N * dec))
                ww = int(round(rate * kk))
                if kk == 0:
                    return False
                pgr = st.binomtest(ww, kk, 0.5, alternative="greater").pvalue
                pls = st.binomtest(ww, kk, 0.5, alternative="less").pvalue
                return min(pgr, pls) * m <= alpha
            needs.append(seeds_to_decide(ok, n, DECIDE_LIMIT))
        # decided once one other gamma is significantly faster (not reproduced), or once best_gamma
        # is significantly faster than every other (reproduced)
        toward_not = [x for x, r in zip(needs, rows) if r[1] < r[2] and x is not None]
        toward_rep = [x for x, r in zip(needs, rows) if r[4] * m > alpha]
        rep = None if any(r[1] <= r[2] for r in rows) or any(x is None for x in toward_rep) else max(toward_rep, default=None)
        cands = [x for x in (min(toward_not, default=None), rep) if x is not None]
        need = min(cands) if cands else None
        ev += f" {_decide_text(need, 'seeds', rows[0][3]).capitalize()}."
    return Verdict(verdict, f"{short}; P(gamma {best_gamma!r} fastest with one draw each) = {win:.2f}", "n/a", ev,
                   tuple((f"alpha {a:g}", decide(a)[0]) for a in _alphas(confidence)))


def check_low_fails(solved: Mapping[float, tuple[int, int]], *, low: Sequence[float], moderate: float,
                    confidence: float = 0.95) -> Verdict:
    """Each low gamma solves less often than the moderate gamma: Fisher's exact test of the
    solved shares ((k, n) per gamma), one-sided, Bonferroni over the low gammas."""
    if moderate not in solved:
        return not_run(f"gamma {moderate!r} not run")
    lows = [float(g) for g in low if float(g) in solved]
    if not lows:
        return not_run("no low gamma was run")
    km_, nm = solved[moderate]
    m = len(lows)
    rows = []
    for g in lows:
        k, n = solved[g]
        table = [[k, n - k], [km_, nm - km_]]
        pl = float(st.fisher_exact(table, alternative="less").pvalue)
        pg = float(st.fisher_exact(table, alternative="greater").pvalue)
        rows.append((g, k, n, pl, pg))

    def decide(alpha: float) -> str:
        if any(r[4] * m <= alpha for r in rows):
            return NOT_REPRODUCED
        if all(r[3] * m <= alpha for r in rows):
            return REPRODUCED
        return INCONCLUSIVE

    alpha = 1 - confidence
    verdict = decide(alpha)
    ci_m = proportion_ci(km_, nm, confidence)
    listing = "; ".join(f"gamma {g!r}: {k}/{n} solved {fmt_ci(proportion_ci(k, n, confidence), 2)}, p = {fmt_p(pl)}"
                        for g, k, n, pl, _ in rows)
    ev = (f"Fisher's exact test (one-sided, Bonferroni over {m}) against gamma {moderate!r}: {km_}/{nm} solved "
          f"{fmt_ci(ci_m, 2)}. {listing}.")
    if verdict == INCONCLUSIVE:
        def ok(N: int) -> bool:
            kk = int(round(km_ / nm * N))
            res = []
            for g, k, n, _, _ in rows:
                kl = int(round(k / n * N))
                t = [[kl, N - kl], [kk, N - kk]]
                res.append(min(st.fisher_exact(t, alternative="less").pvalue,
                               st.fisher_exact(t, alternative="greater").pvalue) * m <= alpha)
            return all(res)
        ev += f" {_decide_text(seeds_to_decide(ok, nm, 2000), 'seeds per gamma', nm).capitalize()}."
    return Verdict(verdict, "; ".join(f"gamma {g!r}: {k}/{n}" for g, k, n, _, _ in rows) + f" vs gamma {moderate!r}: {km_}/{nm} solved",
                   "n/a", ev, tuple((f"alpha {a:g}", decide(a)) for a in _alphas(confidence)))


def check_beats_reference(values: Sequence[float], reference: float, *, label: str, reference_label: str,
                          confidence: float = 0.95, over: str = "seeds") -> Verdict:
    """Most of `values` (per-seed scores) beat a fixed `reference` score: the share above it
    and its Clopper-Pearson interval against BEATS_SHARE."""
    if len(values) == 0:
        return not_run(f"no data for {label}")
    arr = np.asarray(values, dtype=np.float64)
    k, n = int(np.sum(arr > reference)), arr.size

    def decide(kk: int, nn: int, conf: float) -> tuple[str, tuple[float, float]]:
        lo, hi = proportion_ci(kk, nn, conf)
        if lo > BEATS_SHARE:
            return REPRODUCED, (lo, hi)
        if hi < BEATS_SHARE:
            return NOT_REPRODUCED, (lo, hi)
        return INCONCLUSIVE, (lo, hi)

    verdict, (lo, hi) = decide(k, n, confidence)
    mlo, mhi = bootstrap_ci(arr, "mean", confidence)
    ev = (f"{k} of {n} {over} of {label} beat {reference_label}'s mean {fmt(reference)}: share {k / n:.0%}, "
          f"{pct(confidence)} Clopper-Pearson {fmt_ci((lo, hi), 3)} against {BEATS_SHARE:g}. Mean over {over} "
          f"{fmt(float(arr.mean()))} {fmt_ci((mlo, mhi))}, median {fmt(float(np.median(arr)))}.")
    if verdict == INCONCLUSIVE:
        rate = k / n
        need = seeds_to_decide(lambda N: decide(int(round(rate * N)), N, confidence)[0] != INCONCLUSIVE, n, DECIDE_LIMIT)
        ev += f" {_decide_text(need, over, n).capitalize()}."
    return Verdict(verdict, f"{k} of {n} {over} above {fmt(reference)}", f"{float(arr.mean()) - reference:+.2f} (means)", ev,
                   tuple((f"alpha {a:g}", decide(k, n, 1 - a)[0]) for a in _alphas(confidence)))


def check_outperforms(better: Sequence[float], worse: Sequence[float], *, better_label: str, worse_label: str,
                      confidence: float = 0.95, better_over: str = "trials", worse_over: str = "trials",
                      references: Sequence[tuple[str, Sequence[float] | None, str]] = ()) -> Verdict:
    """`better` has the higher mean: percentile bootstrap CI of the difference of means."""
    if len(better) == 0 or len(worse) == 0:
        return not_run(f"no data for {better_label if len(better) == 0 else worse_label}")
    b, w = np.asarray(better, dtype=np.float64), np.asarray(worse, dtype=np.float64)
    diff = float(b.mean() - w.mean())

    def decide(conf: float) -> tuple[str, tuple[float, float]]:
        lo, hi = bootstrap_diff_ci(b, w, conf)
        if lo > 0:
            return REPRODUCED, (lo, hi)
        if hi <= 0:
            return NOT_REPRODUCED, (lo, hi)
        return INCONCLUSIVE, (lo, hi)

    verdict, (lo, hi) = decide(confidence)
    ev = (f"Difference of means {better_label} - {worse_label}: {diff:+.2f}, {pct(confidence)} bootstrap CI "
          f"{fmt_ci((lo, hi))} (n = {b.size} {better_over} and {w.size} {worse_over}).")
    if verdict == INCONCLUSIVE and abs(diff) > 0:
        need = int(math.ceil(max(b.size, w.size) * ((hi - lo) / 2 / abs(diff)) ** 2))
        ev += f" About {need} {worse_over} each would decide at the observed difference."
    refs = []
    for label, values, over in references:
        if values is None or len(values) == 0:
            refs.append(f"{label}: not run")
        else:
            refs.append(f"{label}: {fmt(float(np.mean(values)))} {fmt_ci(bootstrap_ci(values, 'mean', confidence))} "
                        f"(n = {len(values)} {over})")
    if refs:
        ev += " For reference: " + "; ".join(refs) + "."
    return Verdict(verdict, f"{fmt(float(b.mean()))} vs {fmt(float(w.mean()))}", f"{diff:+.2f}", ev,
                   tuple((f"alpha {a:g}", decide(1 - a)[0]) for a in _alphas(confidence)))


# =========================================================================================
# Arithmetic, hardware, external
# =========================================================================================


def check_arithmetic(printed: float, computed: float, *, relation: str, digits: int, what: str) -> Verdict:
    """The paper's own numbers: `computed` rounds to `printed` at `digits` decimals
    (relation "approx"), or is below it ("lt")."""
    if relation == "approx":
        ok = round(computed, digits) == round(printed, digits)
        text = f"{what} = {computed:.4g}, which {'rounds' if ok else 'does not round'} to the printed {printed:g}"
    elif relation == "lt":
        ok = computed < printed
        text = f"{what} = {computed:.4g}, {'below' if ok else 'not below'} the printed bound {printed:g}"
    else:
        raise ValueError(f"unknown arithmetic relation {relation!r}")
    return Verdict(CONSISTENT if ok else INCONSISTENT, f"{computed:.4g} (the paper's own numbers)", "n/a", text + ".")


def check_hardware(published_minutes: float, published_episodes: float, steps_per_episode: Sequence[float],
                   reference_seconds_per_step: float | None, *, engine_seconds_per_episode: float | None = None,
                   where: str = "", measured: str = "") -> Verdict:
    """The paper's time per episode against the reference loop on this machine over our
    episode-length mix (the median over seeds of each run's mean steps per episode)."""
    if reference_seconds_per_step is None:
        return Verdict(INCONCLUSIVE, "not run", "n/a", f"No reference-loop timing: {where} missing "
                       "(python benchmarks/reference_timing.py writes it).")
    if len(steps_per_episode) == 0:
        return not_run("no gamma = 1 learning curves for the episode-length mix")
    mix = float(np.median(steps_per_episode))
    paper = published_minutes * 60.0 / published_episodes
    ours = reference_seconds_per_step * mix
    k = paper / ours
    ok = HARDWARE_FACTOR[0] <= k <= HARDWARE_FACTOR[1]
    ev = (f"The paper: {published_minutes:g} min / {published_episodes:g} episodes = {paper * 1000:.1f} ms per episode. "
          f"The paper-style loop (cpreplicate/reference.py) here{' (' + measured + ')' if measured else ''}: "
          f"{reference_seconds_per_step * 1e3:.3f} ms per step x "
          f"{mix:.1f} steps per episode (median over our gamma = 1 runs) = {ours * 1000:.1f} ms per episode. So the "
          f"paper's time is that loop on a machine k = {k:.2f} times slower than this one; "
          f"{'consistent' if ok else 'inconsistent'} with a straightforward loop (k in {HARDWARE_FACTOR[0]:g} to "
          f"{HARDWARE_FACTOR[1]:g}).")
    if engine_seconds_per_episode is not None:
        ev += f" This project's batched engine took {engine_seconds_per_episode * 1000:.2f} ms per learner-episode."
    return Verdict(CONSISTENT if ok else INCONSISTENT, f"k = {k:.2f} (reference loop, this machine)", "n/a", ev)


def check_external(published: float, unit: str = "") -> Verdict:
    """A number about another algorithm (the Gym leaderboard entry); not re-run."""
    return Verdict(NOT_TESTED, "not re-run", "n/a",
                   f"An external leaderboard number ({published:g}{' ' + unit if unit else ''}); this project does not "
                   "re-run that algorithm and uses the number only as a reference of the arithmetic claims.")


# =========================================================================================
# Section 4.2: REINFORCE against the Gym leaderboard's DQN, both run on this machine
# =========================================================================================


@dataclass(frozen=True)
class Censored:
    """Per run, what is known of a time or count to Gym's rule: solved runs lower = upper,
    a run that never met the rule lower = where it stopped, upper = +inf."""

    label: str  # "leaderboard DQN", "REINFORCE (gamma = 1)"
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    budget: str = ""  # "50,000 steps": what a censored run used up
    unit: str = "episodes"

    @property
    def n(self) -> int:
        return len(self.lower)

    @property
    def solved(self) -> int:
        return sum(not math.isinf(u) for u in self.upper)

    def solved_text(self) -> str:
        """'3 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps': said plainly,
        since a configuration that never solves is a result, not a footnote."""
        within = f" within {self.budget}" if self.budget else ""
        return f"{self.solved} of {self.n} {self.label} runs meet Gym's rule{within}"

    def median_text(self, confidence: float, digits: int = 1) -> str:
        """The median with its exact order-statistic interval (censored runs rank last)."""
        if not self.n:
            return "no runs"
        vals = np.sort(np.asarray(self.upper))
        med = vals[(vals.size - 1) // 2] / 2 + vals[vals.size // 2] / 2
        lo, hi = median_ci(vals, confidence)
        ci = "too few runs for its CI" if lo == -math.inf else f"{pct(confidence)} CI [{_unsolved(lo, digits)}, {_unsolved(hi, digits)}]"
        return f"median {_unsolved(float(med), digits)} {self.unit if not math.isinf(med) else ''}".rstrip() + f", {ci}"


def check_ratio(num: Censored, den: Censored, *, bound: float, published: float | None, confidence: float = 0.95,
                what: str = "ratio", sensitivity: Sequence[tuple[str, Censored, Censored]] = ()) -> Verdict:
    """The claim "num / den is below `bound`" (REINFORCE takes less time than the leader:
    bound 1; the leader takes under 5% of REINFORCE's episodes: bound 0.05), from independent
    runs of both, censored runs without a stand-in value (stats.ratio_ci). `published` is the
    paper's printed ratio of its two single runs, placed against the interval only (None when
    the paper prints the bound itself, "less than 5%").
    `sensitivity`: (label, num, den) alternatives (another configuration), decided alike."""
    if num.n == 0 or den.n == 0:
        return not_run(f"no runs of {num.label if num.n == 0 else den.label}")

    def decide(n_: Censored, d_: Censored, conf: float) -> tuple[str, dict[str, float]]:
        r = ratio_ci(n_.lower, n_.upper, d_.lower, d_.upper, conf)
        if r["hi"] < bound:
            return REPRODUCED, r
        if r["lo"] >= bound:
            return NOT_REPRODUCED, r
        return INCONCLUSIVE, r

    verdict, r = decide(num, den, confidence)
    est = (fmt(r["est_lo"], 3) if r["est_lo"] == r["est_hi"]
           else f"between {fmt(r['est_lo'], 3)} and {fmt(r['est_hi'], 3)} (censored runs)")
    where = ("too few runs for an interval at this confidence" if r["coverage"] >= 1.0 and r["hi"] == math.inf
             and r["lo"] == 0.0 else f"exact coverage {r['coverage']:.3f}")
    ci = fmt_ci((r["lo"], r["hi"]), 3)
    inside = published is not None and r["lo"] <= published <= r["hi"]
    how = {REPRODUCED: "lies entirely below", NOT_REPRODUCED: "lies entirely at or above", INCONCLUSIVE: "straddles"}[verdict]
    ev = (f"{num.solved_text()} ({num.median_text(confidence)}); {den.solved_text()} ({den.median_text(confidence)}). "
          f"{what[:1].upper() + what[1:]}: median of the {num.n * den.n} pairwise ratios {est}; Moses' "
          f"{pct(confidence)} interval {ci} ({where}) {how} {bound:g}.")
    if published is not None:
        ev += (f" The paper's printed {published:g} (one run per side) lies {'inside' if inside else 'outside'} "
               "the interval.")
    censored = num.solved < num.n or den.solved < den.n
    if verdict == INCONCLUSIVE and censored:
        ev += (" Censored runs leave the interval open at the least favourable end; a larger budget "
               f"({num.budget or 'numerator'}, {den.budget or 'denominator'}) would narrow it.")
    sens = [(f"alpha {a:g}", decide(num, den, 1 - a)[0]) for a in _alphas(confidence)]
    for label, n_, d_ in sensitivity:
        if n_.n and d_.n:
            v2, r2 = decide(n_, d_, confidence)
            sens.append((label, v2))
            changed = "; ".join(x.solved_text() for x, main in ((n_, num), (d_, den)) if x != main)
            ev += f" With {label}: {changed}; interval {fmt_ci((r2['lo'], r2['hi']), 3)}, {v2}."
        else:
            sens.append((label, "not run"))
    return Verdict(verdict, f"median pairwise ratio {est}; {pct(confidence)} CI {ci} ({num.n} x {den.n} runs)", "n/a", ev,
                   tuple(sens))


def check_leader_hardware(published_minutes: float, published_episodes: float, seconds_per_step: float | None,
                          solved_steps: Sequence[float], *, label: str, n_runs: int, solved_text: str = "") -> Verdict:
    """The leaderboard entry's minutes against stable-baselines3's time per step on this
    machine: k = the paper's time / (our time per step x the steps of its run). Its steps are
    unknown; they are taken as our solved runs' median steps to Gym's rule, or, with no solved
    run, bounded by the rule itself: a run solved after `published_episodes` episodes before
    solve played at least GYM_WINDOW x SOLVE_THRESHOLD steps in its solving window plus one
    per earlier episode, and at most MAX_STEPS per episode."""
    if seconds_per_step is None:
        return not_run(f"no {label} timing.json")
    paper = published_minutes * 60.0
    lo_steps = GYM_WINDOW * SOLVE_THRESHOLD + published_episodes
    hi_steps = (published_episodes + GYM_WINDOW) * MAX_STEPS
    k_lo, k_hi = paper / (seconds_per_step * hi_steps), paper / (seconds_per_step * lo_steps)
    ev = (f"{label} here: {seconds_per_step * 1e3:.3f} ms per environment step (training time over steps, all "
          f"{n_runs} runs). The paper's run took between {lo_steps:,.0f} and {hi_steps:,.0f} steps (Gym's rule after "
          f"{published_episodes:g} episodes before solve), so its {published_minutes:g} min is {label} on a machine "
          f"k = {k_lo:.2f} to {k_hi:.2f} times slower than this one.")
    if solved_steps:
        steps = float(np.median(solved_steps))
        k = paper / (seconds_per_step * steps)
        ok = HARDWARE_FACTOR[0] <= k <= HARDWARE_FACTOR[1]
        ev += (f" With our solved runs' median {steps:,.0f} steps to Gym's rule ({len(solved_steps)} of {n_runs} runs): "
               f"k = {k:.2f}, {'consistent' if ok else 'inconsistent'} with a straightforward implementation "
               f"(k in {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}).")
        return Verdict(CONSISTENT if ok else INCONSISTENT, f"k = {k:.2f} ({label}, this machine)", "n/a", ev)
    ok = k_lo <= HARDWARE_FACTOR[1] and k_hi >= HARDWARE_FACTOR[0]
    ev += (f" {solved_text or 'No run met Gym rule'}, so only the range decides: it "
           f"{'overlaps' if ok else 'misses'} k = {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}.")
    return Verdict(CONSISTENT if ok else INCONSISTENT, f"k = {k_lo:.2f} to {k_hi:.2f} ({label}, this machine)", "n/a", ev)


# =========================================================================================
# Gathering: what a claim's subject names, from a RunData
# =========================================================================================


@dataclass(frozen=True)
class Claim:
    """One claim of published.yaml with everything its check needs."""

    claim: Mapping[str, Any]
    published: Mapping[str, Any]  # the whole published.yaml (claims refer to each other)
    run: R.RunData
    confidence: float
    reference_timing: Mapping[str, Any] | None = None  # paper/reference_timing.json, read by the report
    reference_timing_path: str = ""


def _div(gamma: float, seeds: Sequence[int]) -> tuple[tuple[float, tuple[int, ...]], ...]:
    return ((float(gamma), tuple(seeds)),) if seeds else ()


def diverged_note(diverged: Sequence[tuple[float, Sequence[int]]]) -> str:
    """A sentence naming the diverged seeds among a verdict's values, or ""."""
    groups = [(g, sorted(set(s))) for g, s in sorted(diverged, reverse=True) if s]
    if not groups:
        return ""
    n = sum(len(s) for _, s in groups)
    listing = "; ".join(f"gamma {g!r}: seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}" for g, s in groups)
    return (f" The values include {n} diverged seed{'s' if n > 1 else ''} (parameters became non-finite in "
            f"training; counted as not solved, evaluated with the last finite parameters): {listing}.")


def _with(v: Verdict, diverged: Sequence[tuple[float, Sequence[int]]]) -> Verdict:
    if v.reproduced == "not run":
        return v
    note = diverged_note(diverged)
    return replace(v, evidence=v.evidence + note) if note else v


def _baseline_returns(run: R.RunData, controller: str) -> tuple[list[float] | None, str]:
    d = run.baseline_dir(controller)
    b = run.baseline(controller)
    if b is None or b.returns is None:
        return None, f"{d / 'returns.csv'} missing"
    return [float(x) for x in b.returns], str(d / "returns.csv")


def _eval_means(run: R.RunData, gamma: float, mode: str) -> tuple[list[float] | None, str]:
    vals = R.eval_seed_means(run.evaluation(gamma), mode)
    return (vals or None), f"{run.eval_path(gamma)} missing or without mode {mode!r}"


def _by_id(c: Claim) -> dict[str, Mapping[str, Any]]:
    return {x["id"]: x for x in c.published["claims"]}


def _alpha(c: Claim) -> float:
    return 1.0 - c.confidence


def _chk_trial_mean(c: Claim) -> Verdict:
    subj = c.claim["subject"]
    vals, where = _baseline_returns(c.run, subj["controller"])
    if vals is None:
        return not_run(where)
    return check_trial_mean(float(c.claim["value"]), vals, spread=c.claim.get("spread"),
                            n_published=int(c.claim.get("trials", len(vals))), alpha=_alpha(c),
                            unit=c.claim.get("unit", ""))


def _chk_below_threshold(c: Claim) -> Verdict:
    vals, where = _baseline_returns(c.run, c.claim["subject"]["controller"])
    if vals is None:
        return not_run(where)
    return check_below_threshold(float(c.claim["threshold"]), vals, confidence=c.confidence,
                                 unit=c.claim.get("unit", ""))


def perfect_eval_outcomes(run: R.RunData, gamma: float, mode: str) -> dict[str, list[bool]]:
    """Per seed, under each reading of "200.0 ± 0.0": every trial at the cap; mean at least
    one step short of it; Gym's solved threshold."""
    per = R.eval_per_seed(run.evaluation(gamma), mode)
    return {
        f"all trials at {MAX_STEPS}": [v.perfect_fraction >= 1.0 for v in per.values()],
        f"mean >= {MAX_STEPS - 1}": [v.mean >= MAX_STEPS - 1 for v in per.values()],
        f"mean >= {SOLVE_THRESHOLD:g}": [v.mean >= SOLVE_THRESHOLD for v in per.values()],
    }


def never_perfect_outcomes(curves: Mapping[int, Sequence[int]], diverged: Collection[int], horizon: int,
                           level: float) -> list[bool | None]:
    """Per seed (sorted): True if no episode of at least `level` steps among its first
    `horizon`; None if it stopped earlier without one for a reason other than divergence
    (`diverged`: the seeds whose parameters went non-finite), so the data cannot tell."""
    out: list[bool | None] = []
    for s, steps in sorted(curves.items()):
        arr = np.asarray(steps)[:horizon]
        if np.any(arr >= level):
            out.append(False)
        elif len(steps) >= horizon or s in diverged:
            out.append(True)
        else:
            out.append(None)
    return out


def never_balances_outcomes(curves: Mapping[int, Sequence[int]], level: float) -> list[bool]:
    return [R.max_trailing_mean(steps, GYM_WINDOW) <= level for _, steps in sorted(curves.items())]


def _chk_outcome_share(c: Claim) -> Verdict:
    subj, outcome = c.claim["subject"], c.claim["outcome"]
    g = float(subj["gamma"])
    div = _div(g, R.diverged_seeds(c.run.summary(g)))
    if outcome == "perfect_eval":
        mode = subj.get("mode", "sample")
        if not R.eval_per_seed(c.run.evaluation(g), mode):
            return not_run(f"{c.run.eval_path(g)} missing or without mode {mode!r}")
        sens = perfect_eval_outcomes(c.run, g, mode)
        first = next(iter(sens))
        v = check_outcome_share(sens[first], outcome=f"evaluate perfectly ({first}, {mode} mode)",
                                confidence=c.confidence, sensitivity=list(sens.items()))
        return _with(v, div)
    curves = c.run.curves(g)
    if not curves:
        return not_run(f"{c.run.train_dir(g) / 'curves.csv'} missing")
    summary = c.run.summary(g)
    if outcome == "never_perfect":
        horizon = int(c.claim["value"])
        levels = (float(MAX_STEPS), SOLVE_THRESHOLD, 150.0)
        sens = [(f"perfect = {lv:g} steps", never_perfect_outcomes(curves, set(R.diverged_seeds(summary)), horizon, lv))
                for lv in levels]
        v = check_outcome_share(sens[0][1], outcome=f"never play a {MAX_STEPS}-step episode within {horizon:,} episodes",
                                confidence=c.confidence, sensitivity=sens)
        return _with(v, div)
    if outcome == "never_balances":
        sens = [(f"{lv:g} steps", never_balances_outcomes(curves, lv)) for lv in NEVER_BALANCES_SENSITIVITY]
        v = check_outcome_share(never_balances_outcomes(curves, NEVER_BALANCES_MAX_MEAN),
                                outcome=f"never exceed a trailing {GYM_WINDOW}-episode mean of {NEVER_BALANCES_MAX_MEAN:g} steps",
                                confidence=c.confidence, sensitivity=sens)
        return _with(v, div)
    raise BadInput(f"published.yaml: claim {c.claim['id']}: unknown outcome {outcome!r}; allowed: perfect_eval, "
                   "never_perfect, never_balances")


def _chk_single_run_time(c: Claim) -> Verdict:
    if c.claim["subject"].get("source") == "leader":
        return _chk_leader_single_run(c)
    g = float(c.claim["subject"]["gamma"])
    summary = c.run.summary(g)
    if summary is None:
        return not_run(f"{c.run.train_dir(g) / 'summary.json'} missing")
    tt = R.time_to_solve(summary)
    v = check_single_run_time(float(c.claim["value"]), [t for t, _ in tt.values()], [e for _, e in tt.values()],
                              confidence=c.confidence, unit=c.claim.get("unit", "episodes"))
    return _with(v, _div(g, R.diverged_seeds(summary)))


def _paired_table(per: Mapping[float, Mapping[int, float]], gammas: Sequence[float]) -> tuple[list[list[float]], list[int]]:
    common = sorted(set.intersection(*(set(per[g]) for g in gammas))) if gammas else []
    return [[per[g][s] for g in gammas] for s in common], common


def _per_gamma_metric(c: Claim, metric: str) -> tuple[dict[float, dict[int, float]], list]:
    per: dict[float, dict[int, float]] = {}
    diverged: list = []
    for g in c.run.gammas():
        if metric == "episodes_to_solve":
            summary = c.run.summary(g)
            if summary is None:
                continue
            per[g] = R.solve_episodes(summary)
            diverged += _div(g, R.diverged_seeds(summary))
        elif metric == "eval_mean":
            mode = (c.claim.get("subject") or {}).get("mode", "sample")
            ev = c.run.evaluation(g)
            vals = R.eval_per_seed(ev, mode)
            if vals:
                per[g] = {s: v.mean for s, v in vals.items()}
                diverged += _div(g, R.eval_diverged(ev))
        else:
            raise BadInput(f"published.yaml: claim {c.claim['id']}: unknown metric {metric!r}; allowed: "
                           "episodes_to_solve, eval_mean")
    return per, diverged


def _medians_text(per: Mapping[float, Mapping[int, float]], confidence: float, digits: int = 1) -> str:
    parts = []
    for g in sorted(per, reverse=True):
        vals = list(per[g].values())
        lo, hi = median_ci(vals, confidence)
        parts.append(f"gamma {g!r}: {_unsolved(float(np.median(vals)), digits)} [{_unsolved(lo, digits)}, {_unsolved(hi, digits)}]")
    return "; ".join(parts)


def _chk_trend(c: Claim) -> Verdict:
    metric = c.claim["metric"]
    per, diverged = _per_gamma_metric(c, metric)
    gammas = sorted(per)
    table, seeds = _paired_table(per, gammas)
    label = "episodes to solve" if metric == "episodes_to_solve" else "evaluation mean"
    v = check_trend(table, gammas, claimed=c.claim["direction"], confidence=c.confidence, label=label)
    if v.reproduced == "not run":
        return v
    extra = ""
    sub = [g for g in gammas if g >= float(c.claim.get("also_from", 2.0))]
    if len(sub) >= 3:
        t2, _ = _paired_table(per, sub)
        v2 = check_trend(t2, sub, claimed=c.claim["direction"], confidence=c.confidence, label=label)
        extra = f" Among gamma >= {float(c.claim['also_from']):g} only: {v2.reproduced}, {v2.verdict}."
    ev = (v.evidence + extra + f" Medians with exact (order-statistic) {pct(c.confidence)} CIs: "
          + _medians_text(per, c.confidence) + ".")
    return _with(replace(v, evidence=ev), diverged)


def _chk_fastest(c: Claim) -> Verdict:
    per, diverged = _per_gamma_metric(c, "episodes_to_solve")
    lo = float(c.claim["among_from"])
    among = [g for g in per if g >= lo]
    v = check_fastest(per, best_gamma=float(c.claim["best_gamma"]), among=among, confidence=c.confidence)
    return _with(v, diverged)


def _chk_low_fails(c: Claim) -> Verdict:
    solved: dict[float, tuple[int, int]] = {}
    diverged: list = []
    for g in c.run.gammas():
        summary = c.run.summary(g)
        if summary is None:
            continue
        sm = R.solved_map(summary)
        solved[g] = (sum(v is not None for v in sm.values()), len(sm))
        diverged += _div(g, R.diverged_seeds(summary))
    v = check_low_fails(solved, low=[float(x) for x in c.claim["low"]], moderate=float(c.claim["moderate"]),
                        confidence=c.confidence)
    return _with(v, diverged)


def _chk_beats_reference(c: Claim) -> Verdict:
    b, w = c.claim["better"], c.claim["worse"]
    vals, where = _eval_means(c.run, float(b["gamma"]), b.get("mode", "sample"))
    if vals is None:
        return not_run(where)
    ref, rwhere = _baseline_returns(c.run, w["controller"])
    if ref is None:
        return not_run(rwhere)
    v = check_beats_reference(vals, float(np.mean(ref)), label=b.get("label", "better"),
                              reference_label=w.get("label", "reference"), confidence=c.confidence)
    return _with(v, _div(float(b["gamma"]), R.eval_diverged(c.run.evaluation(float(b["gamma"])))))


def _gather_scores(run: R.RunData, subj: Mapping[str, Any]) -> tuple[list[float] | None, str]:
    if subj.get("source") == "baseline":
        vals, where = _baseline_returns(run, subj["controller"])
        return vals, "trials" if vals is not None else where
    vals, where = _eval_means(run, float(subj["gamma"]), subj.get("mode", "sample"))
    return vals, "seeds" if vals is not None else where


def _chk_outperforms(c: Claim) -> Verdict:
    b, bo = _gather_scores(c.run, c.claim["better"])
    w, wo = _gather_scores(c.run, c.claim["worse"])
    if b is None or w is None:
        return not_run(bo if b is None else wo)
    refs = []
    for r in c.claim.get("references", []):
        vals, over = _gather_scores(c.run, r)
        refs.append((r.get("label", r.get("controller", "reference")), vals, over))
    return check_outperforms(b, w, better_label=c.claim["better"].get("label", "better"),
                             worse_label=c.claim["worse"].get("label", "worse"), confidence=c.confidence,
                             better_over=bo, worse_over=wo, references=refs)


def _chk_hardware(c: Claim) -> Verdict:
    if c.claim["subject"].get("source") == "leader":
        return _chk_leader_hardware(c)
    g = float(c.claim["subject"]["gamma"])
    by_id = _by_id(c)
    episodes = float(by_id[c.claim["episodes_from"]]["value"])
    curves = c.run.curves(g) or {}
    mix = [float(np.mean(s)) for s in curves.values() if len(s)]
    timing, summary = c.run.timing(g), c.run.summary(g)
    engine = None
    if timing is not None and summary is not None:
        total = sum(v.episodes for v in R.seeds_of(summary).values())
        engine = timing.wall_seconds / total if total else None
    ref = c.reference_timing
    return check_hardware(float(c.claim["value"]), episodes, mix,
                          None if ref is None else float(ref["seconds_per_step"]),
                          engine_seconds_per_episode=engine, where=c.reference_timing_path or "the reference timing",
                          measured="" if ref is None else ", ".join(str(ref[k]) for k in ("sample", "machine") if k in ref))


def _chk_arithmetic(c: Claim) -> Verdict:
    by_id = _by_id(c)
    num, den = (float(by_id[i]["value"]) for i in c.claim["of"])
    a, b = c.claim["of"]
    return check_arithmetic(float(c.claim["value"]), num / den, relation=c.claim["relation"],
                            digits=int(c.claim.get("digits", 2)), what=f"{a} / {b} = {num:g} / {den:g}")


def _chk_external(c: Claim) -> Verdict:
    return check_external(float(c.claim["value"]), c.claim.get("unit", ""))


# --- Section 4.2: the leader stage's runs ----------------------------------------------------

LEADER_LABELS = {"leaderboard": "leaderboard DQN", "zoo": "zoo DQN", "ppo": "PPO",
                 "reference": "paper-style REINFORCE loop"}
MEASURES = ("episodes", "trained_episodes", "seconds")
"""What a Section 4.2 subject counts until Gym's rule: episodes before solve (Gym's own
measure, the leaderboard entry's), episodes trained (those plus the 100 of the solving window),
or training wall seconds (the leader stage's timing.json; per run, each alone in a process)."""


def leader_run(run: R.RunData, config: str) -> LeaderRun | None:
    """data/leader/<config>/, validated across its files (cached); None if absent."""
    d = run.leader_dir(config)
    return run.cached(("leader", config), lambda: read_config_dir(d) if d.is_dir() else None)


def _bounds(seeds: Mapping[int, Any], measure: str, seconds: Mapping[int, float] | None, label: str,
            budget: str) -> Censored:
    """Per seed what is known of `measure` at Gym's rule. A run that stopped without meeting
    the rule after n episodes had not met it by then: its episodes before solve exceed n - 100
    (the rule needs a full window), its episodes trained exceed n, its seconds exceed its own."""
    lower, upper = [], []
    for s, v in sorted(seeds.items()):
        solved = R.is_solved(v)
        if measure == "episodes":
            x = float(v.solved_gym) if solved else float(max(0, v.episodes - GYM_WINDOW + 1))
        elif measure == "trained_episodes":
            x = float(v.solved_gym + GYM_WINDOW) if solved else float(v.episodes + 1)
        elif measure == "seconds":
            if seconds is None:
                raise BadInput(f"{label}: wall seconds per run are not recorded (measure 'seconds')")
            x = float(seconds[s])
        else:
            raise BadInput(f"published.yaml: unknown measure {measure!r}; allowed: {', '.join(MEASURES)}")
        lower.append(x)
        upper.append(x if solved else math.inf)
    return Censored(label, tuple(lower), tuple(upper), budget, "s" if measure == "seconds" else "episodes")


def gather_censored(run: R.RunData, subj: Mapping[str, Any], measure: str | None = None) -> tuple[Censored | None, str]:
    """A Section 4.2 subject: {source: leader, config} or {source: train, gamma}, with its
    measure. (None, why) when its data are absent."""
    measure = measure or subj.get("measure", "episodes")
    if subj.get("source") == "leader":
        cfg = subj["config"]
        lr = leader_run(run, cfg)
        if lr is None:
            return None, f"{run.leader_dir(cfg)} missing (cpreplicate leader writes it)"
        secs = None
        if lr.timing is not None:
            secs = {int(k): v.train_seconds for k, v in lr.timing.per_seed.items()}
        elif measure == "seconds":
            return None, f"{run.leader_dir(cfg) / 'timing.json'} missing"
        return _bounds(R.seeds_of(lr.summary), measure, secs, subj.get("label", LEADER_LABELS.get(cfg, cfg)),
                       f"{lr.summary.budget:,} {lr.summary.budget_unit}"), str(run.leader_dir(cfg))
    if subj.get("source") == "train":
        g = float(subj["gamma"])
        summary = run.summary(g)
        if summary is None:
            return None, f"{run.train_dir(g) / 'summary.json'} missing"
        if measure == "seconds":
            raise BadInput("published.yaml: the engine trains a gamma's seeds together; no per-run seconds "
                           "(use the leader stage's reference loop)")
        return _bounds(R.seeds_of(summary), measure, None, subj.get("label", f"REINFORCE (gamma = {g!r})"),
                       f"{R.budget(summary):,.0f} episodes"), str(run.train_dir(g))
    raise BadInput(f"published.yaml: unknown source {subj.get('source')!r} for a Section 4.2 check; allowed: leader, train")


def _chk_leader_single_run(c: Claim) -> Verdict:
    """leaderboard-episodes: the published episodes before solve among our runs of the
    configuration, as check_single_run_time; each `sensitivity` configuration decided alike."""
    subj = c.claim["subject"]

    def one(cfg: str) -> tuple[Verdict | None, Censored | None, str]:
        cen, where = gather_censored(c.run, {**subj, "config": cfg}, "episodes")
        if cen is None:
            return None, None, where
        v = check_single_run_time(float(c.claim["value"]), cen.lower, [not math.isinf(u) for u in cen.upper],
                                  confidence=c.confidence, unit=c.claim.get("unit", "episodes"))
        return v, cen, where

    v, cen, where = one(subj["config"])
    if v is None:
        return not_run(where)
    ev = (f"{cen.solved_text()}. " + v.evidence + f" A run that never met the rule is censored at its last episode "
          f"minus {GYM_WINDOW - 1} (it had not solved by then); no number stands in for it.")
    sens = list(v.sensitivity)
    for cfg in subj.get("sensitivity", []):
        v2, cen2, where2 = one(cfg)
        if v2 is None:
            sens.append((f"{cfg} config", "not run"))
            continue
        sens.append((f"{cfg} config", v2.verdict))
        ev += f" Sensitivity, {cen2.label}: {cen2.solved_text()}; {v2.reproduced}; {v2.verdict}."
    return replace(v, evidence=ev, sensitivity=tuple(sens))


def _chk_leader_hardware(c: Claim) -> Verdict:
    cfg = c.claim["subject"]["config"]
    lr = leader_run(c.run, cfg)
    if lr is None:
        return not_run(f"{c.run.leader_dir(cfg)} missing (cpreplicate leader writes it)")
    if lr.timing is None:
        return not_run(f"{c.run.leader_dir(cfg) / 'timing.json'} missing")
    seeds = R.seeds_of(lr.summary)
    steps = sum(v.env_steps for v in seeds.values())
    seconds = sum(t.train_seconds for t in lr.timing.per_seed.values())
    cen, _ = gather_censored(c.run, c.claim["subject"], "episodes")
    label = LEADER_LABELS.get(cfg, cfg)
    episodes = float(_by_id(c)[c.claim["episodes_from"]]["value"])
    return check_leader_hardware(float(c.claim["value"]), episodes, seconds / steps if steps else None,
                                 [float(v.env_steps) for v in seeds.values() if R.is_solved(v)],
                                 label=f"stable-baselines3's {label}" if lr.summary.algorithm != "reinforce" else label,
                                 n_runs=len(seeds), solved_text=cen.solved_text() if cen else "")


def _chk_ratio(c: Claim) -> Verdict:
    num, nwhere = gather_censored(c.run, c.claim["numerator"])
    den, dwhere = gather_censored(c.run, c.claim["denominator"])
    if num is None or den is None:
        return not_run(nwhere if num is None else dwhere)
    alts = []
    for alt in c.claim.get("sensitivity", []):
        n_alt = gather_censored(c.run, {**c.claim["numerator"], **alt.get("numerator", {})})[0]
        d_alt = gather_censored(c.run, {**c.claim["denominator"], **alt.get("denominator", {})})[0]
        alts.append((alt["label"], n_alt or Censored(alt["label"], (), ()), d_alt or Censored(alt["label"], (), ())))
    bound, value = float(c.claim["bound"]), float(c.claim["value"])
    v = check_ratio(num, den, bound=bound, published=None if value == bound else value,
                    confidence=c.confidence, what=c.claim.get("ratio", "ratio"), sensitivity=alts)
    sides = (c.claim["numerator"], c.claim["denominator"])
    if v.reproduced != "not run" and all(x.get("measure") == "seconds" for x in sides):
        loads: list[str] = []  # one entry per distinct stage run (usually both sides ran in one)
        for x in sides:
            lr = leader_run(c.run, x["config"])
            if lr is not None and lr.timing is not None:
                text = f"{', '.join(f'{a:g}' for a in lr.timing.load_average)} with {lr.timing.workers} workers"
                loads += [text] if text not in loads else []
        v = replace(v, evidence=v.evidence + " Both sides ran on this machine, each run alone in a worker process of the "
                    "leader stage, so the ratio needs no hardware normalisation (load average when the stage started: "
                    + "; ".join(loads) + ").")
    return v


CHECKS: dict[str, Callable[[Claim], Verdict]] = {
    "trial_mean": _chk_trial_mean,
    "below_threshold": _chk_below_threshold,
    "outcome_share": _chk_outcome_share,
    "single_run_time": _chk_single_run_time,
    "trend": _chk_trend,
    "fastest": _chk_fastest,
    "low_fails": _chk_low_fails,
    "beats_reference": _chk_beats_reference,
    "outperforms": _chk_outperforms,
    "ratio": _chk_ratio,
    "hardware": _chk_hardware,
    "arithmetic": _chk_arithmetic,
    "external": _chk_external,
}
"""Every check published.yaml may name -> the function that gathers its data and decides."""

# which claim kinds a check may decide (a single-run claim needs a single-run test)
CHECK_KINDS: dict[str, tuple[str, ...]] = {
    "trial_mean": ("single-run",), "below_threshold": ("population",), "outcome_share": ("single-run",),
    "single_run_time": ("single-run",), "trend": ("population",), "fastest": ("population",),
    "low_fails": ("population",), "beats_reference": ("population",), "outperforms": ("population",),
    "ratio": ("population",),
    "hardware": ("hardware",), "arithmetic": ("arithmetic",), "external": ("external",),
}


def check_claim(claim: Mapping[str, Any], ids: Sequence[str] = ()) -> Callable[[Claim], Verdict]:
    """The check of a claim, after its kind, check and parents are validated (BadInput
    naming the claim and the allowed values)."""
    cid = claim.get("id", "?")
    kind, check = claim.get("kind"), claim.get("check")
    if kind not in CLAIM_KINDS:
        raise BadInput(f"published.yaml: claim {cid}: unknown kind {kind!r}; allowed: {', '.join(CLAIM_KINDS)}")
    fn = CHECKS.get(check) if isinstance(check, str) else None
    if fn is None:
        raise BadInput(f"published.yaml: claim {cid}: unknown check {check!r}; allowed: {', '.join(CHECKS)}")
    if kind not in CHECK_KINDS[check]:
        raise BadInput(f"published.yaml: claim {cid}: check {check!r} cannot decide a {kind} claim; it decides "
                       f"{', '.join(CHECK_KINDS[check])} claims")
    for p in claim.get("parents", []):
        if ids and p not in ids:
            raise BadInput(f"published.yaml: claim {cid}: parent {p!r} is not a claim")
    return fn


def decide(claim: Mapping[str, Any], published: Mapping[str, Any], run: R.RunData, confidence: float,
           reference_timing: Mapping[str, Any] | None = None, reference_timing_path: str = "") -> Verdict:
    """Gather the reproduced data a claim's subject names and apply its check."""
    ids = [c["id"] for c in published["claims"]]
    return check_claim(claim, ids)(Claim(claim, published, run, confidence, reference_timing, reference_timing_path))


# =========================================================================================
# Per-gamma tables the report shows beside the verdicts
# =========================================================================================


@dataclass(frozen=True)
class SeedRow:
    seed: int
    episodes: int
    solved_gym: int | None
    first_perfect: int | None
    max_trailing: float
    final_sample: float | None
    final_greedy: float | None
    stopped: str
    fate: str  # learned / collapsed / never learned / not evaluated


def seed_fate(final: float | None, max_trailing: float) -> str:
    """collapsed: the final policy lasts under COLLAPSE_STEPS steps although the trailing
    Gym-window mean once exceeded NEVER_BALANCES_MAX_MEAN; never learned: under it and never
    above; learned otherwise."""
    if final is None:
        return "not evaluated"
    if final < COLLAPSE_STEPS:
        return "collapsed" if max_trailing > NEVER_BALANCES_MAX_MEAN else "never learned"
    return "learned"


def seed_rows(run: R.RunData, gamma: float) -> list[SeedRow]:
    summary = run.summary(gamma)
    if summary is None:
        return []
    curves = run.curves(gamma) or {}
    ev = run.evaluation(gamma)
    sample, greedy = R.eval_per_seed(ev, "sample"), R.eval_per_seed(ev, "greedy")
    rows = []
    for s, v in R.seeds_of(summary).items():
        mt = R.max_trailing_mean(curves[s]) if s in curves else math.nan
        fs = sample[s].mean if s in sample else None
        fg = greedy[s].mean if s in greedy else None
        rows.append(SeedRow(s, v.episodes, v.solved_gym if R.is_solved(v) else None, v.first_perfect, mt, fs, fg,
                            v.stopped, seed_fate(fs, mt)))
    return rows


def fate_shares(rows: Sequence[SeedRow], confidence: float) -> dict[str, tuple[int, int, tuple[float, float]]]:
    """fate -> (k, n, Clopper-Pearson CI) over the evaluated seeds."""
    known = [r for r in rows if r.fate != "not evaluated"]
    n = len(known)
    out = {}
    for fate in ("collapsed", "never learned"):
        k = sum(r.fate == fate for r in known)
        out[fate] = (k, n, proportion_ci(k, n, confidence) if n else (math.nan, math.nan))
    return out



# =========================================================================================
# Inputs: the published claims and the reference-loop timing
# =========================================================================================


def load_published(path: Path | str) -> dict:
    """published.yaml, with every claim's required keys, a known kind and check
    (verdicts.CLAIM_KINDS, verdicts.CHECKS) and parents that are claims."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: published numbers file not found")
    try:
        pub = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BadInput(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(pub, dict) or not isinstance(pub.get("claims"), list):
        raise BadInput(f"{path}: expected a mapping with a 'claims' list")
    ids = [c.get("id") for c in pub["claims"] if isinstance(c, dict)]
    for i, c in enumerate(pub["claims"]):
        if not isinstance(c, dict):
            raise BadInput(f"{path}: claims[{i}] is not a mapping")
        for key in ("id", "section", "quote", "kind", "check"):
            if key not in c:
                raise BadInput(f"{path}: claims[{i}] lacks '{key}'")
        try:
            check_claim(c, ids)
        except BadInput as exc:
            raise BadInput(f"{path}: {str(exc).removeprefix('published.yaml: ')}") from None
    return pub


def load_reference_timing(path: Path | str | None) -> dict | None:
    """paper/reference_timing.json (written by benchmarks/reference_timing.py): the
    paper-style loop's time per step on the machine that measured it. None if absent."""
    if path is None or not Path(path).is_file():
        return None
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except ValueError as exc:
        raise BadInput(f"{path}: not valid JSON ({exc.__class__.__name__})") from exc
    sps = raw.get("seconds_per_step") if isinstance(raw, dict) else None
    if isinstance(sps, bool) or not isinstance(sps, (int, float)) or not 0 < sps < float("inf"):
        raise BadInput(f"{path}: expected a mapping with a positive number 'seconds_per_step'")
    return raw
