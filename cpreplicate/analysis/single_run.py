"""The pure checks of single-run claims: one published run (or one published evaluation of
100 trials) placed among our single runs, numbers in, a Verdict out (verdict.RULES states each
rule); and the per-seed yes/no outcomes they count. Each says what it could have detected
with the data it was given (Verdict.detect). They read no files; gather.py and study.py hand
them the numbers. checks.py re-exports them beside the population checks."""

from __future__ import annotations

import math
from typing import Collection, Mapping, Sequence

import numpy as np
from scipy import stats as scipy_stats

from cpreplicate.analysis.prose import decide_text, fmt, fmt_ci, fmt_p, pct, unsolved
from cpreplicate.analysis.verdict import (
    DECIDE_LIMIT,
    PLAUSIBLE_SHARE,
    Verdict,
    alphas,
    not_run,
)
from cpreplicate.task.cartpole import GYM_WINDOW
from cpreplicate.dataio.formats import Label
from cpreplicate.dataio.rundata import max_trailing_mean
from cpreplicate.analysis.stats import (
    bootstrap_ci,
    median_ci,
    min_rank_n,
    proportion_ci,
    rank_pvalues,
    seeds_to_decide,
)

_EPS = 1e-9

# --- single-run checks ---------------------------------------------------------------------


def _welch_p(m: float, sd: float, n: int, published: float, spread: float, n_published: int,
             alternative: str = "two-sided") -> float:
    return float(scipy_stats.ttest_ind_from_stats(m, sd, n, published, spread, n_published, equal_var=False,
                                                  alternative=alternative).pvalue)


def _equivalence(m: float, sd: float, n: int, published: float, spread: float, n_published: int,
                 margin: float) -> tuple[float, float]:
    """(TOST p, non-equivalence p) of ours (m, sd, n) against the published mean within +-margin:
    TOST p = the larger of the one-sided Welch p-values against -margin and +margin (both must
    reject); non-equivalence p = twice the smaller one-sided p of |difference| > margin."""
    args = (m, sd, n)
    tost = max(_welch_p(*args, published - margin, spread, n_published, "greater"),
               _welch_p(*args, published + margin, spread, n_published, "less"))
    beyond = 2 * min(_welch_p(*args, published + margin, spread, n_published, "greater"),
                     _welch_p(*args, published - margin, spread, n_published, "less"))
    return tost, min(1.0, beyond)


def _equivalence_word(tost: float, beyond: float, alpha: float) -> Label:
    if tost <= alpha:
        return Label.CONFIRMED
    if beyond <= alpha:
        return Label.CONTRADICTED
    return Label.UNDETERMINED


def check_trial_mean(published: float, values: Sequence[float], *, spread: float | None, n_published: int,
                     margin: float, alpha: float = 0.05, unit: str = "", over: str = "trials",
                     margins: Sequence[tuple[str, float]] = ()) -> Verdict:
    """The published mean of `n_published` trials (± `spread`, its standard deviation) against
    our trials, by equivalence within +-`margin` (TOST of two one-sided Welch t-tests from summary
    statistics; a one-sample test when no spread is published): confirmed if TOST holds,
    contradicted if the difference lies beyond the margin, else undetermined (always with fewer
    than 2 trials: no standard error). `margins`: (label, margin) shown as the sensitivity."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    arr = np.asarray(values, dtype=np.float64)
    m, sd, n = float(arr.mean()), float(arr.std(ddof=0)), arr.size
    u = f" {unit}" if unit else ""
    if n < 2:
        return Verdict(Label.UNDETERMINED, f"{fmt(m)}{u} (n = {n} {over})", f"{m - published:+.2f}{u}",
                       f"One {over[:-1] if over.endswith('s') else over} gives no standard error, so no difference can be "
                       "told from chance.", detect=f"nothing with {n} {over}: 2 or more would decide")
    sd1 = float(arr.std(ddof=1))
    if spread is None:  # no published spread: the published mean is taken as exact (one-sample tests)
        se, df = sd1 / math.sqrt(n), float(n - 1)
        how = "one-sample t-tests (no published spread)"

        def tests(mg: float) -> tuple[float, float]:
            if se == 0:
                inside = abs(m - published) < mg
                return (0.0, 1.0) if inside else (1.0, 0.0)
            t_lo, t_hi = (m - published + mg) / se, (m - published - mg) / se
            tost = max(float(scipy_stats.t.sf(t_lo, df)), float(scipy_stats.t.cdf(t_hi, df)))
            beyond = 2 * min(float(scipy_stats.t.sf(t_hi, df)), float(scipy_stats.t.cdf(t_lo, df)))
            return tost, min(1.0, beyond)
        p_diff = float(scipy_stats.ttest_1samp(arr, published).pvalue) if sd1 > 0 else (1.0 if abs(m - published) < _EPS else 0.0)
    else:
        se = math.sqrt(arr.var(ddof=1) / n + float(spread) ** 2 / n_published)
        v1, v2 = arr.var(ddof=1) / n, float(spread) ** 2 / n_published
        df = (v1 + v2) ** 2 / (v1 ** 2 / (n - 1) + v2 ** 2 / (n_published - 1)) if se > 0 else float(n - 1)
        how = f"Welch's t-tests against the published {published:g} ± {spread:g} over {n_published} trials"

        def tests(mg: float) -> tuple[float, float]:
            return _equivalence(m, sd1, n, published, float(spread), int(n_published), mg)
        p_diff = _welch_p(m, sd1, n, published, float(spread), int(n_published))
    tost, beyond = tests(margin)
    verdict = _equivalence_word(tost, beyond, alpha)
    lo, hi = bootstrap_ci(arr, "mean", 1.0 - alpha, method="BCa")
    d = m - published
    t1, t2 = float(scipy_stats.t.isf(alpha, df)), float(scipy_stats.t.isf(alpha / 2, df))
    p = tost if verdict == Label.CONFIRMED else beyond if verdict == Label.CONTRADICTED else min(tost, beyond)
    # with our trials unlimited the difference keeps the published mean's error (n_published - 1 df)
    floor = (float(scipy_stats.t.isf(alpha, n_published - 1)) * float(spread) / math.sqrt(n_published)
             if spread is not None and n_published > 1 else 0.0)
    reach = (f"; the published mean's own standard error ({fmt(float(spread) / math.sqrt(n_published))}{u}) means no "
             f"number of our {over} could confirm a margin below {fmt(floor)}{u}" if spread is not None else "")
    if margin - t1 * se > 0:
        detect = (f"equivalence within ±{fmt(margin)}{u} if our mean is within {fmt(margin - t1 * se)}{u} of the published "
                  f"one; a difference beyond {fmt(margin + t2 * se)}{u} contradicts (with these {n} {over}){reach}")
    else:
        detect = (f"no equivalence within ±{fmt(margin)}{u} whatever our mean: the {pct(1 - 2 * alpha)} interval of the "
                  f"difference is ±{fmt(t1 * se)}{u} wide; a difference beyond {fmt(margin + t2 * se)}{u} contradicts{reach}")
    sens = [(f"alpha {a:g}", _equivalence_word(*tests(margin), a)) for a in alphas(1 - alpha)]
    sens += [(f"{label} (±{fmt(mg)})", _equivalence_word(*tests(mg), alpha)) for label, mg in margins if mg != margin]
    return Verdict(
        verdict,
        f"{fmt(m)} ± {fmt(sd)}{u} ({pct(1 - alpha)} BCa CI of the mean {fmt_ci((lo, hi))}, n = {n} {over})",
        f"{d:+.2f}{u} (standard error of the difference {fmt(se)})",
        f"Equivalence within ±{fmt(margin)}{u} by {how}: TOST p = {fmt_p(tost)} ({pct(1 - 2 * alpha)} CI of the difference "
        f"{fmt_ci((d - t1 * se, d + t1 * se))}, {'within' if tost <= alpha else 'not within'} the margin); p = "
        f"{fmt_p(beyond)} that it lies beyond the margin; the plain difference test gives p = {fmt_p(p_diff)}. Both means "
        "carry sampling error, so agreement to the second decimal is luck, not precision.",
        tuple(sens), detect=detect, p=p,
    )


def _outcome_word(k: int, n: int, conf: float) -> tuple[Label, tuple[float, float]]:
    """A single-run yes/no outcome seen in k of n seeds: contradicted if rare (CP upper bound
    below PLAUSIBLE_SHARE); consistent if not rare and 0 of n would have been (the check could
    have said otherwise); else undetermined."""
    lo, hi = proportion_ci(k, n, conf)
    if hi < PLAUSIBLE_SHARE:
        return Label.CONTRADICTED, (lo, hi)
    if proportion_ci(0, n, conf)[1] >= PLAUSIBLE_SHARE:
        return Label.UNDETERMINED, (lo, hi)  # not even 0 of n would have been called rare
    if lo >= PLAUSIBLE_SHARE:
        return Label.CONSISTENT, (lo, hi)
    return Label.UNDETERMINED, (lo, hi)


def share_floor_n(confidence: float) -> int:
    """The fewest seeds for which 0 of n has a Clopper-Pearson upper bound below PLAUSIBLE_SHARE:
    below it an outcome share cannot be called rare whatever the data."""
    n = seeds_to_decide(lambda m: proportion_ci(0, m, confidence)[1] < PLAUSIBLE_SHARE, 1, DECIDE_LIMIT)
    assert n is not None
    return n


def outcome_detect(n: int, confidence: float) -> str:
    """What an outcome share over n seeds could detect: the largest count it calls rare."""
    rare = [k for k in range(n + 1) if proportion_ci(k, n, confidence)[1] < PLAUSIBLE_SHARE]
    if not rare:
        return (f"nothing with {n} seeds: even 0 of {n} has a Clopper-Pearson upper bound of "
                f"{proportion_ci(0, n, confidence)[1]:.3f}, not below {PLAUSIBLE_SHARE:g}; {share_floor_n(confidence)} "
                f"seeds would let it call the paper's outcome rare")
    return (f"the paper's outcome as rare (contradicted) if at most {max(rare)} of {n} seeds showed it "
            f"(Clopper-Pearson upper bound below {PLAUSIBLE_SHARE:g})")


def check_outcome_share(outcomes: Sequence[bool | None], *, outcome: str, confidence: float = 0.95,
                        sensitivity: Sequence[tuple[str, Sequence[bool | None]]] = ()) -> Verdict:
    """A yes/no single-run outcome. outcomes[i]: whether seed i shows the paper's outcome
    (None: cannot tell, not counted). The share k/n and its Clopper-Pearson interval against
    PLAUSIBLE_SHARE (see _outcome_word). `sensitivity`: (label, outcomes under that reading)."""
    known = [o for o in outcomes if o is not None]
    if not known:
        return not_run("no seed's outcome can be told")
    k, n = int(sum(known)), len(known)
    verdict, (lo, hi) = _outcome_word(k, n, confidence)
    unknown = len(outcomes) - n
    where = ("below" if verdict == Label.CONTRADICTED else "at or above" if lo >= PLAUSIBLE_SHARE else "across")
    evidence = (f"{k} of {n} seeds {outcome} ({k / n:.0%}); the paper's run is a plausible draw unless this "
                f"outcome is rarer than {PLAUSIBLE_SHARE:.0%} of runs: the {pct(confidence)} Clopper-Pearson interval "
                f"{fmt_ci((lo, hi), 3)} lies {where} {PLAUSIBLE_SHARE:g}.")
    if unknown:
        evidence += f" {unknown} seed{'s' if unknown > 1 else ''} not counted (the data cannot tell)."
    detect = outcome_detect(n, confidence)
    if verdict == Label.UNDETERMINED:
        rate = k / n
        need = seeds_to_decide(lambda m: _outcome_word(int(round(rate * m)), m, confidence)[0] != Label.UNDETERMINED,
                               n, DECIDE_LIMIT)
        detect += f"; {decide_text(need, 'seeds', n)}"
    sens = []
    for label, outs in sensitivity:
        kn = [o for o in outs if o is not None]
        if kn:
            v, _ = _outcome_word(int(sum(kn)), len(kn), confidence)
            sens.append((label, f"{int(sum(kn))}/{len(kn)}: {v}"))
    # the Clopper-Pearson upper bound lies below PLAUSIBLE_SHARE exactly when this exact binomial p <= alpha
    p = min(1.0, 2.0 * float(scipy_stats.binom.cdf(k, n, PLAUSIBLE_SHARE)))
    return Verdict(verdict, f"{k} of {n} seeds {outcome} ({pct(confidence)} CI {fmt_ci((lo, hi), 3)})", "n/a",
                   evidence, tuple(sens), detect=detect, p=p)


def _rank_p(x: float, values: np.ndarray, lower: np.ndarray | None = None) -> tuple[float, float]:
    """stats.rank_pvalues of x among `values` (known exactly) and runs known only to exceed
    `lower` (learned at some unknown episode after their censoring)."""
    lo = values if lower is None else np.concatenate([values, lower])
    hi = values if lower is None else np.concatenate([values, np.full(lower.size, np.inf)])
    return rank_pvalues(x, lo, hi)


def check_single_run_time(published: float, times: Sequence[float], solved: Sequence[bool], *,
                          confidence: float = 0.95, unit: str = "episodes") -> Verdict:
    """The published time to solve of one run among ours, conditionally: times[i] is run i's
    time if solved[i], else where it was censored (not solved by then). A run that never met
    the rule is a competing outcome (it never learned), not a slow solver; the paper's run
    learned, so it is placed among our runs that learned: percentile with an exact interval
    and a two-sided rank p-value, whose floor 2 / (m + 1) decides whether the check could have
    said contradicted (see RULES)."""
    if len(times) == 0:
        return not_run("no training runs")
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(solved, dtype=bool)
    n, alpha = t.size, 1.0 - confidence
    x = np.sort(t[e])
    m = x.size
    cens = t[~e]
    unknown = cens[cens < published]  # stopped before the published value: might yet have learned before it
    never = int(cens.size - unknown.size)
    l_lo, l_hi = proportion_ci(m, n, confidence)
    learned = f"{m} of {n} runs learned (met Gym's rule; {pct(confidence)} CI {fmt_ci((l_lo, l_hi))})"
    n_need = min_rank_n(alpha)
    at_rate = int(math.ceil(n_need * n / m)) if m else None
    decide = (f"{n_need} runs that learn would let it (about {at_rate} seeds at the observed share that learns)"
              if at_rate else f"{n_need} runs that learn would let it")
    if m == 0:
        return Verdict(Label.UNDETERMINED, f"{learned}; the paper's run learned, so there is nothing to place it among",
                       "n/a", f"No run met Gym's rule within its budget ({fmt(float(cens.min()), 0)} {unit} or more); "
                       "a run that never learned is a competing outcome, not a slow solver.",
                       tuple((f"alpha {a:g}", Label.UNDETERMINED) for a in alphas(confidence)),
                       detect=f"nothing: no run learned; {decide}")
    p, _ = _rank_p(published, x)  # unknown runs never learned
    p_in, p_in_best = _rank_p(published, x, unknown) if unknown.size else (p, p)  # or all learned after censoring
    p_hi, p_lo = max(p, p_in), min(p, p_in_best)
    floor = min(1.0, 2.0 / (m + 1))
    below = int(np.sum(x < published)) + 0.5 * int(np.sum(x == published))
    q_lo, q_hi = proportion_ci(int(np.sum(x < published)), m, confidence)
    one_sided = min(int(np.sum(x >= published)) + 1, int(np.sum(x <= published)) + 1) / (m + 1)

    def word(a: float) -> tuple[Label, str]:
        if p_hi <= a:
            return Label.CONTRADICTED, f"rank p = {fmt_p(p_hi)} <= {a:g}: an atypical run among those that learned"
        if 2.0 / (m + 1) > a:
            return Label.UNDETERMINED, (f"with {m} runs that learned the two-sided rank p-value cannot fall below "
                                        f"{fmt_p(2.0 / (m + 1))}, above alpha {a:g}")
        if p_lo <= a:
            return Label.UNDETERMINED, (f"{unknown.size} runs stopped before {published:g} {unit} without learning; "
                                        f"whether they would have learned before it decides (a budget above "
                                        f"{published:g} would)")
        return Label.CONSISTENT, f"rank p = {fmt_p(p_lo)} > {a:g}: a typical run among those that learned"

    verdict, why = word(alpha)
    j = int(math.floor(alpha * (m + 1) / 2 + _EPS)) - 1  # at most j runs beyond it on its side: p <= alpha
    if j < 0:
        detect = (f"nothing: with {m} runs that learned the two-sided rank p-value cannot fall below {fmt_p(floor)} "
                  f"(above alpha {alpha:g}); {decide}")
    else:
        detect = (f"a published value below {fmt(float(x[j]), 0)} or above {fmt(float(x[m - 1 - j]), 0)} {unit} "
                  f"(at most {j} of the {m} runs that learned beyond it)")
    med = median_ci(x, confidence)
    return Verdict(
        verdict,
        (f"{learned}; among them {published:g} lies at percentile {100 * below / m:.0f} "
         f"[{100 * q_lo:.0f}, {100 * q_hi:.0f}], rank p = {fmt_p(p)}"),
        "n/a",
        (f"{never} run{'s' if never != 1 else ''} never met Gym's rule within the budget: a competing outcome "
         f"(it never learned), not a slow solver, so it is not ranked against {published:g}. The {m} that learned took "
         f"from {fmt(float(x[0]), 0)} to {fmt(float(x[-1]), 0)} {unit}, median {fmt(float(np.median(x)), 1)} with "
         f"exact {pct(confidence)} CI [{unsolved(med[0], 1)}, {unsolved(med[1], 1)}]; one-sided p on the side it lies "
         f"{fmt_p(one_sided)}. {why[:1].upper() + why[1:]}."),
        tuple((f"alpha {a:g}", word(a)[0]) for a in alphas(confidence)),
        detect=detect, p=p_hi,
    )


# per-seed yes/no outcomes the single-run checks count (from learning curves)


def never_perfect_outcomes(curves: Mapping[int, Sequence[int] | np.ndarray], diverged: Collection[int], horizon: int,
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


def never_balances_outcomes(curves: Mapping[int, Sequence[int] | np.ndarray], level: float) -> list[bool | None]:
    """Per seed: whether no full GYM_WINDOW of its episodes averages above `level` steps
    (None: fewer episodes than one window, so no such mean exists)."""
    means = [max_trailing_mean(steps, GYM_WINDOW) for _, steps in sorted(curves.items())]
    return [None if math.isnan(m) else m <= level for m in means]
