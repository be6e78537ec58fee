"""The vocabulary of a verdict, defined once: labels, claim kinds, checks, thresholds, rules.

The paper reports one training run per gamma. So every claim of paper/published.yaml has a
`kind` saying what sort of statement it is (CLAIM_KINDS), and a `check` naming the rule that
decides it (CHECK_KINDS):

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
(comparisons.check_ratio).

Only single-run and population claims are tests (TESTABLE); the others get outcome labels
of their own (consistent / inconsistent / not tested) and are not counted in the tally. A
claim that is a function of others names them as `parents`.

Every threshold is a named constant below, and `RULES` states them for the report. Unsolved
runs are right-censored (their rank is known, their value is not): no verdict uses a value
standing in for them, so none changes when that value (the budget) changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from cpreplicate.formats import Label
from cpreplicate.stats import min_rank_n

# --- labels (formats.Label) ---------------------------------------------------------------
VERDICTS = (Label.REPRODUCED, Label.NOT_REPRODUCED, Label.INCONCLUSIVE)
"""The verdicts of a test (single-run and population claims)."""
OTHER_OUTCOMES = (Label.CONSISTENT, Label.INCONSISTENT, Label.NOT_TESTED)
"""What an arithmetic, hardware or external claim gets instead (not a test of the method)."""
HOLDS = (Label.REPRODUCED, Label.CONSISTENT)
"""A claim holds: reproduced (or, for a hardware claim, consistent)."""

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

CheckName = Literal["trial_mean", "below_threshold", "outcome_share", "single_run_time", "trend", "fastest",
                    "low_fails", "beats_reference", "outperforms", "ratio", "hardware", "arithmetic", "external"]
CHECK_KINDS: dict[CheckName, tuple[ClaimKind, ...]] = {
    "trial_mean": ("single-run",), "below_threshold": ("population",), "outcome_share": ("single-run",),
    "single_run_time": ("single-run",), "trend": ("population",), "fastest": ("population",),
    "low_fails": ("population",), "beats_reference": ("population",), "outperforms": ("population",),
    "ratio": ("population",),
    "hardware": ("hardware",), "arithmetic": ("arithmetic",), "external": ("external",),
}
"""Every check published.yaml may name -> the claim kinds it may decide (a single-run claim
needs a single-run test)."""
assert tuple(CHECK_KINDS) == get_args(CheckName)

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

RULES: tuple[tuple[str, str, str], ...] = (
    ("trial_mean", "two-sided alpha",
     "single-run, 100 trials each side: Welch's t-test of our trials' mean against the published mean "
     "and spread (scipy ttest_ind_from_stats); reproduced if p > alpha, else not reproduced. The published "
     "mean has a sampling error of its own, which 'inside our CI' ignores"),
    ("below_threshold", "whole CI below",
     "reproduced if the bootstrap CI of the mean lies below the threshold, not reproduced if at or "
     "above it, else inconclusive (with the number of trials that would decide at the observed mean "
     "and spread)"),
    ("outcome_share", f"share {PLAUSIBLE_SHARE:g}",
     "single-run yes/no outcome: the share of seeds with the paper's outcome and its Clopper-Pearson "
     f"interval; reproduced if the interval lies at or above {PLAUSIBLE_SHARE:g} (the paper's outcome "
     "is not rare here), not reproduced if below, else inconclusive (with the seeds that would decide "
     "at the observed share)"),
    ("single_run_time", "two-sided alpha",
     "single-run time to solve: Kaplan-Meier with unsolved runs censored at the budget gives P(T > "
     "published); the distribution-free rank p-value of the published value among our runs decides: "
     "not reproduced if p <= alpha; inconclusive if the value lies (or, for all the censored runs show, "
     f"may lie) beyond every run but there are too few runs for p <= alpha ({min_rank_n(0.05)} at alpha "
     "0.05), or if censored runs hide its rank; else reproduced"),
    ("trend", "one-sided alpha",
     "population: Page's trend test (scipy page_trend_test) on the seeds x gammas table, paired by "
     "seed, ranks within a seed (so unsolved runs need no value); reproduced if the claimed order is "
     "significant, not reproduced if the opposite order is, else inconclusive"),
    ("fastest", "one-sided alpha, Bonferroni",
     "population: for every other gamma of the range, an exact paired sign test (binomtest on the seeds "
     "where the two differ; ranks only, so no value stands in for unsolved runs); reproduced if the "
     "claimed gamma is faster than each, not reproduced if some gamma is faster than it, else inconclusive. "
     "Shown: the probability that it wins when each gamma gets one draw, as the paper had"),
    ("low_fails", "one-sided alpha, Bonferroni",
     "population: Fisher's exact test (scipy fisher_exact) of each low gamma's solved share against "
     "the moderate gamma's; reproduced if every low gamma solves less often, not reproduced if one "
     "solves more often, else inconclusive"),
    ("beats_reference", f"share {BEATS_SHARE:g}",
     "population: the share of seeds whose evaluation mean beats the reference's mean, Clopper-Pearson "
     f"interval; reproduced if above {BEATS_SHARE:g}, not reproduced if below, else inconclusive"),
    ("outperforms", "CI of the difference",
     "population: percentile bootstrap CI of the difference of means (scipy bootstrap); reproduced "
     "if above 0, not reproduced if at or below 0, else inconclusive"),
    ("ratio", "CI of the ratio against the bound",
     "two methods compared on this machine (Section 4.2): per run a time or an episode count to Gym's "
     "rule, a run that never meets it right-censored (known only to exceed its last value); the ratio "
     "numerator / denominator under a scale model, estimated by the median of all pairwise ratios with "
     "Moses' exact distribution-free interval (Mann-Whitney null distribution), each end taken at the "
     "censored runs' least favourable completion, so no number stands in for them. The claim 'ratio "
     "below the bound': reproduced if the whole interval lies below it, not reproduced if at or above "
     "it, else inconclusive. A printed ratio of two single runs (the time share) is not itself tested: "
     "it is one draw per side, taken on two machines; the report says whether it lies in the interval"),
    ("hardware", f"factor {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}",
     "hardware: the paper's time per episode against the paper-style reference loop (cpreplicate/reference.py) "
     "timed on this machine over our gamma = 1 runs' episode-length mix: consistent if it equals that "
     "loop on a machine k times slower than this one with k in the range, else inconsistent. The leaderboard "
     "DQN's minutes: against stable-baselines3's DQN time per step measured here over the leader runs, "
     "times the steps the paper's run took (our solved runs' median steps to Gym's rule; if none solved, "
     "the range the rule allows: at least 100 x 195 steps in the solving window, at most 200 per episode), "
     "consistent if k (or part of its range) lies in the range. Not a test"),
    ("arithmetic", "printed precision",
     "arithmetic: the paper's own numbers give the printed value (to its printed precision, or the "
     "printed bound holds): consistent, else inconsistent. Not a test"),
    ("external", "not re-run",
     "external: another algorithm's number, used as a reference only: not tested"),
)
"""Each check's threshold and rule, in words, for the report."""


@dataclass(frozen=True)
class Verdict:
    verdict: Label  # one of VERDICTS, or OTHER_OUTCOMES for claims that are not tests
    reproduced: str  # the reproduced value, as text
    difference: str  # reproduced minus published, as text ("n/a" when meaningless)
    evidence: str  # one or two sentences saying why
    sensitivity: tuple[tuple[str, str], ...] = field(default=())  # (threshold, verdict there)
    ran: bool = True  # False: the check's data are absent (see `label`)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS + OTHER_OUTCOMES:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS + OTHER_OUTCOMES}")

    @property
    def label(self) -> Label:
        """The verdict, or Label.NOT_RUN when the check could not run (the report counts such
        a claim as inconclusive and shows `reproduced` "not run")."""
        return self.verdict if self.ran else Label.NOT_RUN


def not_run(reason: str) -> Verdict:
    """The data a check needs are absent."""
    return Verdict(Label.INCONCLUSIVE, Label.NOT_RUN.value, "n/a", reason, ran=False)


def alphas(confidence: float) -> list[float]:
    """The significance levels a verdict's sensitivity shows: ALPHA_SENSITIVITY and 1 - confidence."""
    a = round(1.0 - confidence, 12)
    return sorted(set(ALPHA_SENSITIVITY) | {a}, reverse=True)
