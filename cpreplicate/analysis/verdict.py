"""The vocabulary of a verdict, defined once: labels, claim kinds, checks, thresholds, rules.

The paper reports one training run per gamma. So every claim of paper/published.yaml has a
`kind` saying what sort of statement it is (CLAIM_KINDS), and a `check` naming the rule that
decides it (CHECK_KINDS):

- single-run: one published run (its episodes, its evaluation, the gamma = 0.25 / 0.1
  outcomes). The question is "is the paper's run a plausible draw under this
  configuration?": the published value is placed among our single runs (a distribution-free
  rank p-value among the runs that learned; the fraction of seeds with the paper's yes/no
  outcome and its Clopper-Pearson interval). A published mean over trials (the baseline's) is
  instead tested for equivalence with ours within a stated margin (TOST).
- population: a statement about the method ("higher gamma learns faster"): tests across
  seeds, paired by seed across gammas, on the contrast the claim is about (an ordering among
  the gammas it concerns, not re-counting another claim's failure; the expected return, not
  the share of seeds that win).
- arithmetic: the paper's own numbers checked against each other.
- external: another algorithm's number, not re-run.
- hardware: wall time, normalised by a straightforward loop timed on this machine (the
  paper-style REINFORCE reference loop; stable-baselines3 for the leaderboard's DQN).

The Section 4.2 claims about the Gym leaderboard's leading algorithm (a DQN) are judged with
the leader stage's runs (data/leader/, cpreplicate.dataio.rundata): its episodes before solve as a
single run among our leaderboard-configuration runs, its minutes as a hardware claim, and the
two ratios (REINFORCE's share of its time, its share of REINFORCE's episodes) as statements
comparing the two methods on this machine, with a distribution-free interval of the ratio
(comparisons.check_ratio).

Every claim ends as one of five words (VERDICTS), whatever its kind:

- confirmed: a test rejects the claim's negation (population claims), or an equivalence holds
  within a stated margin (a published mean: TOST within EQUIVALENCE_FRACTION of its gap to the
  cap; arithmetic: the paper's numbers agree to their printed precision);
- consistent: the paper's outcome is typical among our runs, and the check could have called it
  atypical with these seeds (single-run claims; a hardware claim: the wall time is that of a
  straightforward loop on a machine within HARDWARE_FACTOR of this one, a range the check
  states and would have flagged outside);
- contradicted: the data reject the claim (or the paper's run is atypical among ours);
- undetermined: with these seeds the check could not have contradicted it, or neither the claim
  nor its negation is rejected. A check whose smallest attainable p-value (its floor) is above
  alpha returns undetermined whatever the data; a population verdict that neither side rejects
  says how many seeds would decide;
- untestable as stated: nothing here can test it (an external claim: another algorithm's
  number, not re-run).

Each claim is judged at its own alpha (1 - report.confidence): each is a separate statement of
the paper, and a reader asks of each whether it holds. A verdict that rests on a test carries
its p-value (`Verdict.p`); the report adds Holm's step-down adjustment over every claim with one
as a sensitivity (stats.holm), and says which decided verdicts would not survive it.

Label.NOT_TESTED is not a sixth word: it marks a claim whose data are absent. Every verdict
also states what its check could detect (`Verdict.detect`): the smallest discrepancy, or the
range of published values, it would have flagged with our seeds, and how many seeds would
decide. CHECK_WORDS lists the words each check can give; a check that can give only one
is an error (tests/analysis/test_checks.py builds data giving each). The tally counts each
word separately. A claim that is a function of others names them as `parents`.

Every threshold is a named constant below, and `RULES` states them for the report. Unsolved
runs are right-censored (their rank is known, their value is not): no verdict uses a value
standing in for them, so none changes when that value (the budget) changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.dataio.formats import Label
from cpreplicate.analysis.stats import min_rank_n

# --- labels (formats.Label) ---------------------------------------------------------------
VERDICTS = (Label.CONFIRMED, Label.CONSISTENT, Label.CONTRADICTED, Label.UNDETERMINED, Label.UNTESTABLE)
"""The five words every claim ends as (see the module's docstring)."""
LABELS = VERDICTS + (Label.NOT_TESTED,)
"""What a claim's row shows: a word, or "not tested" when its data are absent."""
HOLDS = (Label.CONFIRMED, Label.CONSISTENT)
"""A claim holds: confirmed, or consistent (and the check could have said otherwise)."""

# --- claim kinds and checks ---------------------------------------------------------------
ClaimKind = Literal["single-run", "population", "arithmetic", "external", "hardware"]
CLAIM_KINDS: dict[ClaimKind, str] = {
    "single-run": "one published run; judged by where it falls among our single runs",
    "population": "a statement about the method; judged across seeds (paired across gammas)",
    "arithmetic": "the paper's own numbers checked against each other",
    "external": "another algorithm's number, not re-run here",
    "hardware": "a wall time; normalised by a straightforward loop timed on this machine",
}
assert tuple(CLAIM_KINDS) == get_args(ClaimKind)
TESTABLE: tuple[ClaimKind, ...] = ("single-run", "population")
"""The kinds that are tests of the method across our seeds (the others are still given a word)."""

CheckName = Literal["trial_mean", "below_threshold", "outcome_share", "single_run_time", "trend", "fastest",
                    "low_fails", "beats_reference", "perfect_share", "outperforms", "ratio", "hardware", "arithmetic"]
CHECK_KINDS: dict[CheckName, tuple[ClaimKind, ...]] = {
    "trial_mean": ("single-run",), "below_threshold": ("population",), "outcome_share": ("single-run",),
    "single_run_time": ("single-run",), "trend": ("population",), "fastest": ("population",),
    "low_fails": ("population",), "beats_reference": ("population",), "perfect_share": ("population",),
    "outperforms": ("population",), "ratio": ("population",),
    "hardware": ("hardware",), "arithmetic": ("arithmetic",),
}
"""Every check published.yaml may name -> the claim kinds it may decide (a single-run claim
needs a single-run test). An external claim names no check: no check can give it anything but
`untestable as stated`, and a check that can give only one word is an error."""
assert tuple(CHECK_KINDS) == get_args(CheckName)
UNCHECKED_KINDS: tuple[ClaimKind, ...] = ("external",)
"""The kinds decided without a check: always `untestable as stated`."""

_SINGLE = (Label.CONSISTENT, Label.CONTRADICTED, Label.UNDETERMINED)
_POPULATION = (Label.CONFIRMED, Label.CONTRADICTED, Label.UNDETERMINED)
CHECK_WORDS: dict[CheckName, tuple[Label, ...]] = {
    # a published mean of one run is judged by equivalence (TOST): confirmed, not merely consistent
    "trial_mean": _POPULATION, "below_threshold": _POPULATION, "outcome_share": _SINGLE,
    "single_run_time": _SINGLE, "trend": _POPULATION, "fastest": _POPULATION, "low_fails": _POPULATION,
    "beats_reference": _POPULATION, "perfect_share": _POPULATION, "outperforms": _POPULATION, "ratio": _POPULATION,
    "hardware": (Label.CONSISTENT, Label.CONTRADICTED), "arithmetic": (Label.CONFIRMED, Label.CONTRADICTED),
}
"""The words each check can give (besides "not tested" when its data are absent). A single-run
check places the paper's run among ours (consistent, or contradicted when atypical), except
trial_mean, an equivalence test of a published mean (confirmed within its margin, contradicted
beyond it); a population check tests the claim and its negation (confirmed or contradicted);
all say undetermined when they could not have decided."""
assert tuple(CHECK_WORDS) == tuple(CHECK_KINDS) and all(len(w) >= 2 for w in CHECK_WORDS.values())

# --- thresholds -----------------------------------------------------------------------------
# A yes/no outcome seen in fewer than this share of runs makes the paper's run an implausible
# draw: contradicted if the Clopper-Pearson interval of the share lies below it, consistent if
# it lies at or above it and the check could have said contradicted (0 of n would lie below:
# n >= 72 at 95%), else undetermined.
PLAUSIBLE_SHARE = 0.05
# "Stopping near the paper's episode count": the paper's run is one draw, so a single-run outcome
# uses a band around it, not the exact episode. A ratio band, because episodes to solve spread
# multiplicatively between seeds; 1.25 tells ~6,500 from ~600 or from the budget. Used by the
# joint outcome (stop within the band and evaluate perfectly) and by the sensitivity study's score.
EPISODE_BAND = 1.25
# "gamma = 1 yields the perfect average reward", a statement about the method from one run: read
# as "a typical (median) gamma = 1 run evaluates perfectly", i.e. more than this share of seeds
# do (Clopper-Pearson interval above it). The strict reading (every run) and the expected return
# over seeds are shown beside it.
MOST_SHARE = 0.5
# The equivalence margin of a published mean (TOST, check trial_mean), fixed from the paper's own
# numbers before looking at ours: this fraction of the gap between the published mean and the
# best attainable mean (the 200-step cap). The paper uses its physics baseline as the mark that
# REINFORCE's perfect evaluation beats; a reproduction within half that gap is nearer the paper's
# baseline than a perfect controller, so it supports the comparison the paper makes with it.
# The paper's own standard error (its spread over sqrt of its 100 trials, about 1.3 steps) cannot
# serve: the 90% interval of a difference carries that error and ours (together about 1.8 steps,
# so a half-width near 3), so TOST could never hold within it whatever our data.
EQUIVALENCE_FRACTION = 0.5
EQUIVALENCE_SENSITIVITY = (0.25, 0.5, 1.0)
EQUIVALENCE_BEST = float(MAX_STEPS)  # the best attainable mean return: the task's 200-step cap


def equivalence_margin(published: float, fraction: float = EQUIVALENCE_FRACTION) -> float:
    """The TOST margin of a published mean: `fraction` of its gap to the best attainable mean."""
    return fraction * abs(EQUIVALENCE_BEST - published)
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
# The population checks decided across training seeds: each such verdict is decided again on
# the fresh seed set and on seed-bootstrap resamples (analysis/stability.py), and its claim
# states beforehand how many seeds decide it (published.yaml `decided_by`).
STABLE_CHECKS: tuple[str, ...] = ("trend", "fastest", "low_fails", "perfect_share", "beats_reference")
# Searches for "how many seeds would decide" stop here (config.MAX_SEEDS).
DECIDE_LIMIT = 10_000

RULES: tuple[tuple[str, str, str], ...] = (
    ("trial_mean", f"TOST, margin {EQUIVALENCE_FRACTION:g} x gap to the cap",
     "single-run mean of 100 trials, our 100 trials against the published mean and spread: an equivalence "
     "test (TOST: two one-sided Welch t-tests, scipy ttest_ind_from_stats) with margin M = "
     f"{EQUIVALENCE_FRACTION:g} x (cap - published mean), fixed from the paper's numbers (verdict.py says why); "
     "confirmed if both one-sided tests reject at alpha (the 1 - 2 alpha CI of the difference lies within "
     "+-M); contradicted if the difference lies beyond +-M (the 1 - alpha CI outside it); else undetermined "
     "(always with fewer than 2 trials). Could detect: equivalence if the difference is within M minus the "
     "critical t times its standard error, a difference beyond M plus that"),
    ("below_threshold", "whole CI below",
     "population: confirmed if the BCa bootstrap CI of the mean lies below the threshold, contradicted if at or "
     "above it, else undetermined (with the trials that would decide at the observed mean and spread). "
     "Could detect: a mean more than the CI's half-width from the threshold"),
    ("outcome_share", f"share {PLAUSIBLE_SHARE:g}",
     "single-run yes/no outcome (for gamma = 1, the joint outcome of one seed: it stops within a factor "
     f"{EPISODE_BAND:g} of the published episodes and then evaluates perfectly): the share of seeds with the "
     "paper's outcome and its Clopper-Pearson interval; contradicted if the interval lies below "
     f"{PLAUSIBLE_SHARE:g} (the paper's outcome is rare here); consistent if it lies at or above it and 0 of n "
     f"would have lain below (the check could have said contradicted: n >= 72 at 95%); else undetermined. "
     "Could detect: the largest count of n seeds that it would call rare, and the seeds that would decide"),
    ("single_run_time", "two-sided alpha",
     "single-run time to solve, judged conditionally: a run that never met Gym's rule within its budget is a "
     "competing outcome (it never learned; its share is stated with its Clopper-Pearson interval), not a slow "
     "solver. Among the runs that learned, the published value is placed by its percentile (exact interval) "
     "and a two-sided distribution-free rank p-value (no direction was stated before looking): contradicted "
     "if p <= alpha; undetermined if the p-value floor 2 / (m + 1) of m learned runs is above alpha (m >= "
     f"{min_rank_n(0.05)} at alpha 0.05), if no run learned, or if runs censored below the published value "
     "leave the verdict open; else consistent"),
    ("trend", "one-sided alpha, Holm over adjacent pairs",
     "population, among the gammas from the claim's `among_from` up only (below it the low-gamma failure is "
     "the separate low-gamma-fails claim, not counted twice): Page's trend test (scipy page_trend_test) on the "
     "seeds x gammas table, paired by seed, ranks within a seed (so unsolved runs need no value), and an exact "
     "paired sign test (binomtest on the seeds where they differ) for each pair of adjacent gammas, Holm over "
     "the pairs; confirmed if the claimed order is significant and no adjacent pair is significantly reversed, "
     "contradicted if the opposite order is significant or some adjacent pair is significantly reversed (the "
     "monotone form fails), else undetermined. Could detect: a mean Spearman correlation between a seed's "
     "ranks and the claimed order beyond the critical value shown (normal approximation of Page's L), and a "
     "reversal in the count of decisive seeds shown; undetermined whatever the data if the smallest "
     "attainable p is above alpha"),
    ("fastest", "one-sided alpha, Bonferroni",
     "population: for every other gamma of the range, an exact paired sign test (binomtest on the seeds "
     "where the two differ; ranks only, so no value stands in for unsolved runs); confirmed if the "
     "claimed gamma is faster than each, contradicted if some gamma is faster than it, else undetermined. "
     "Could detect: the wins of k decisive seeds each comparison needs. Shown: the probability that it wins "
     "when each gamma gets one draw, as the paper had"),
    ("low_fails", "one-sided alpha, Bonferroni",
     "population: Fisher's exact test (scipy fisher_exact) of each low gamma's solved share against "
     "the moderate gamma's; confirmed if every low gamma solves less often, contradicted if one "
     "solves more often, else undetermined. Could detect: the most solved seeds of a low gamma that still "
     "count as fewer, at the moderate gamma's observed count"),
    ("beats_reference", "BCa CI of the difference of expected returns",
     "population: the difference of expected returns, the mean over seeds of the method's evaluation means "
     "minus the reference's mean over its trials, with a BCa bootstrap interval (scipy bootstrap, both "
     "samples resampled; percentile intervals under-cover a bimodal mean over 20 to 40 seeds); confirmed if "
     "it lies above 0, contradicted if at or below 0, else undetermined. A dead policy counts at its own "
     "return, so the share of seeds that win cannot hide it. Shown, not deciding (BCa intervals): the "
     "probability of improvement (a seed's evaluation mean above the reference's mean, ties half), the IQM "
     "over seeds and its difference from the reference's mean (Agarwal et al. 2021). 'Greatly' is given no size by the paper: the check tests "
     "the direction and states the size. Could detect: a difference beyond about the CI's half-width"),
    ("perfect_share", f"share {MOST_SHARE:g}",
     "population: the share of seeds whose evaluation is perfect (every trial at the cap), Clopper-Pearson "
     f"interval; confirmed if it lies above {MOST_SHARE:g} (a typical run is perfect), contradicted if below, "
     "else undetermined. Shown beside it: the strict reading (every seed perfect) and the expected return "
     "over seeds with its BCa interval. Could detect: the counts of n seeds that decide either way"),
    ("outperforms", "CI of the difference",
     "population: BCa bootstrap CI of the difference of means (scipy bootstrap); confirmed "
     "if above 0, contradicted if at or below 0, else undetermined. Could detect: a difference beyond about "
     "the CI's half-width"),
    ("ratio", "CI of the ratio against the bound",
     "two methods compared on this machine (Section 4.2): per run a time or an episode count to Gym's "
     "rule, a run that never meets it right-censored (known only to exceed its last value); the ratio "
     "numerator / denominator under a scale model, estimated by the median of all pairwise ratios with "
     "Moses' exact distribution-free interval (Mann-Whitney null distribution), each end taken at the "
     "censored runs' least favourable completion, so no number stands in for them. The claim 'ratio "
     "below the bound': confirmed if the whole interval lies below it, contradicted if at or above "
     "it, else undetermined (always, when the runs are too few for a finite interval). Could detect: a ratio "
     "more than the interval's spread from the bound. A printed ratio of two single runs (the time share) is "
     "not itself tested: it is one draw per side, taken on two machines; the report says whether it lies in "
     "the interval"),
    ("hardware", f"factor {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}",
     "hardware, not a test across seeds: the paper's time per episode against the paper-style reference loop "
     "(cpreplicate/engine/reference.py) timed on this machine over our gamma = 1 runs' episode-length mix. k is a "
     "range, from the slowest to the fastest of the loop's repeated timings here (paper/reference_timing.json "
     "and the leader stage's reference runs): consistent if the paper's time is that loop on a machine k times "
     "slower than this one with some k of the range in the factor range, else contradicted (no straightforward "
     "loop on a plausible machine takes that long). Could detect: a published time outside the range of "
     "minutes shown. The leaderboard DQN's minutes: against stable-baselines3's DQN time per step measured here "
     "over the leader runs (from the fastest run to the slowest), times the steps the paper's run took (our "
     "solved runs' median steps to Gym's rule; if none solved, the range the rule allows: at least 100 x 195 "
     "steps in the solving window, at most 200 per episode), consistent if part of k's range lies in the range"),
    ("arithmetic", "printed precision",
     "arithmetic: the paper's own numbers give the printed value to its printed precision (an equivalence "
     "within half a unit of the last printed digit), or the printed bound holds: confirmed, else contradicted"),
    ("external", "not re-run",
     "external (no check): another algorithm's number, used as a reference only: untestable as stated"),
)
"""Each check's threshold and rule, in words, for the report."""


@dataclass(frozen=True)
class Verdict:
    verdict: Label  # one of LABELS
    reproduced: str  # our value, as text
    difference: str  # ours minus published, as text ("n/a" when meaningless)
    evidence: str  # one or two sentences saying why
    sensitivity: tuple[tuple[str, str], ...] = field(default=())  # (threshold, verdict there)
    ran: bool = True  # False: the check's data are absent (verdict "not tested")
    detect: str = ""  # what the check could detect with our seeds, and how many seeds would decide
    # the p-value of the test behind the word: against the claim's negation (confirmed), against the
    # claim (contradicted), else the smaller of the two (how near it came); None for a check with no
    # test (hardware, arithmetic, external, not tested). The report's Holm column adjusts these.
    p: float | None = None

    def __post_init__(self) -> None:
        if self.verdict not in LABELS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {', '.join(LABELS)}")
        if (self.verdict == Label.NOT_TESTED) == self.ran:
            raise ValueError("'not tested' is the verdict of a check whose data are absent, and only of it")
        # a verdict that does not say what its check could detect cannot be read: is a "consistent"
        # a finding, or a check that could not have said otherwise?
        if not self.detect.strip():
            raise ValueError("a verdict must state what its check could detect (detect)")

    @property
    def label(self) -> Label:
        """The verdict ("not tested" when the check could not run)."""
        return self.verdict


def not_run(reason: str) -> Verdict:
    """The data a check needs are absent: "not tested"."""
    return Verdict(Label.NOT_TESTED, Label.NOT_RUN.value, "n/a", reason, ran=False,
                   detect="nothing: its data are absent")


def untestable(what: str) -> Verdict:
    """A claim no data here can test (an external claim): `what` says why."""
    return Verdict(Label.UNTESTABLE, "not re-run", "n/a", what,
                   detect="nothing: no run here could disagree with it")


def alphas(confidence: float) -> list[float]:
    """The significance levels a verdict's sensitivity shows: ALPHA_SENSITIVITY and 1 - confidence."""
    a = round(1.0 - confidence, 12)
    return sorted(set(ALPHA_SENSITIVITY) | {a}, reverse=True)
