"""The pure checks of population and arithmetic claims (the single-run checks are in
single_run.py, re-exported here): numbers in, a Verdict out (verdict.RULES states each
rule). Each says what it could have detected with the data it was given (Verdict.detect):
the smallest discrepancy, or the range of published values, it would have flagged, and how
many seeds would decide. They read no files; gather.py and study.py hand them the numbers."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from scipy import stats as scipy_stats

from cpreplicate.analysis.prose import decide_text, fmt, fmt_ci, fmt_p, pct

# the single-run checks (single_run.py), re-exported: gather.py and study.py import every check from here
from cpreplicate.analysis.single_run import check_outcome_share as check_outcome_share
from cpreplicate.analysis.single_run import check_single_run_time as check_single_run_time
from cpreplicate.analysis.single_run import check_trial_mean as check_trial_mean
from cpreplicate.analysis.single_run import never_balances_outcomes as never_balances_outcomes
from cpreplicate.analysis.single_run import never_perfect_outcomes as never_perfect_outcomes
from cpreplicate.analysis.single_run import outcome_detect as outcome_detect
from cpreplicate.analysis.single_run import share_floor_n as share_floor_n
from cpreplicate.analysis.verdict import (
    DECIDE_LIMIT,
    MOST_SHARE,
    Verdict,
    alphas,
    not_run,
)
from cpreplicate.dataio.formats import Label
from cpreplicate.task.cartpole import SOLVE_THRESHOLD
from cpreplicate.analysis.stats import (
    bootstrap_ci,
    bootstrap_diff_ci,
    ci_pvalue,
    holm,
    improvement_probability,
    iqm_ci,
    iqm_diff_ci,
    proportion_ci,
    seeds_to_decide,
    Values,
)

# --- population checks ---------------------------------------------------------------------


def _scale_n(n: int, p: float, alpha: float) -> int | None:
    """About how many units a test with one-sided p at n units needs for p <= alpha, if the
    effect stays what it is (z grows with sqrt(n))."""
    z = scipy_stats.norm.isf(p)
    if not np.isfinite(z) or z <= 0:
        return None
    return int(math.ceil(n * (scipy_stats.norm.isf(alpha) / z) ** 2))


def _alpha_words(decide, confidence: float) -> tuple[tuple[str, str], ...]:
    return tuple((f"alpha {a:g}", decide(a)) for a in alphas(confidence))


def pass_probability(values: Values, threshold: float, window: int, resamples: int = 20_000) -> float:
    """The probability that a fresh evaluation of `window` trials averages at least
    `threshold` (Gym's rule: 195 over 100 trials), estimated by drawing `window`-trial
    evaluations from the observed trials. Deterministic: the generator has a fixed seed."""
    arr = np.asarray(values, dtype=np.float64)
    draws = np.random.default_rng(0).choice(arr, size=(resamples, window), replace=True)
    return float(np.mean(draws.mean(axis=1) >= threshold))


def check_below_threshold(threshold: float, values: Values, *, confidence: float = 0.95,
                          over: str = "trials", unit: str = "", window: int | None = None) -> Verdict:
    """The claim "the mean does not reach `threshold`": whole BCa bootstrap CI below ->
    confirmed; whole CI at or above -> contradicted; straddling -> undetermined, with
    about how many values would decide (normal approximation at the observed mean and sd).
    With `window` (Gym's 100 trials), the evidence adds how often a fresh `window`-trial
    evaluation would pass, the way Gym judges a controller."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    arr = np.asarray(values, dtype=np.float64)
    mean = float(arr.mean())
    u = f" {unit}" if unit else ""

    def decide(conf: float) -> tuple[Label, str, tuple[float, float]]:
        lo, hi = bootstrap_ci(arr, "mean", conf, method="BCa")
        if hi < threshold:
            return Label.CONFIRMED, "lies entirely below", (lo, hi)
        if lo >= threshold:
            return Label.CONTRADICTED, "lies entirely at or above", (lo, hi)
        return Label.UNDETERMINED, "straddles", (lo, hi)

    verdict, how, (lo, hi) = decide(confidence)
    evidence = f"The {pct(confidence)} BCa bootstrap CI {fmt_ci((lo, hi))} of the mean over {arr.size} {over} {how} the threshold {threshold:g}."
    if window is not None:
        evidence += (f" A fresh {window}-trial evaluation, as Gym judges, would average {threshold:g} or more with "
                     f"probability {pass_probability(arr, threshold, window):.3f} (drawn from these {arr.size} {over}).")
    half = (hi - lo) / 2
    detect = (f"a mean more than about {fmt(half)}{u} from {threshold:g} (the CI's half-width with {arr.size} {over}): "
              f"below {fmt(threshold - half)} confirms, above {fmt(threshold + half)} contradicts")
    if verdict == Label.UNDETERMINED:
        d, sd = abs(mean - threshold), float(arr.std(ddof=1)) if arr.size > 1 else 0.0
        z = scipy_stats.norm.isf((1 - confidence) / 2)
        need = int(math.ceil((z * sd / d) ** 2)) if d > 0 and sd > 0 else None
        detect += f"; {decide_text(need, over, arr.size)}"
    p = ci_pvalue(lambda c: bootstrap_ci(arr, "mean", c, method="BCa"), threshold)  # the alpha at which the CI leaves it
    return Verdict(verdict, f"{fmt(mean)}{u} ({pct(confidence)} CI {fmt_ci((lo, hi))}, n = {arr.size} {over})",
                   f"{mean - threshold:+.2f}{u}", evidence, _alpha_words(lambda a: decide(1 - a)[0], confidence),
                   detect=detect, p=p)


def page_floor(n: int, k: int) -> float:
    """Page's test's smallest one-sided p-value with n seeds x k gammas: every seed in the claimed order."""
    return float(scipy_stats.page_trend_test(np.tile(np.arange(1.0, k + 1), (n, 1)), ranked=True).pvalue)


def _mean_spearman(L: float, n: int, k: int) -> float:
    """Page's L as the mean Spearman correlation between a seed's ranks and the claimed order
    (L = sum over seeds of sum_j j r_j, so rho = 12 L / (n k (k^2 - 1)) - 3 (k + 1) / (k - 1))."""
    return 12.0 * L / (n * k * (k * k - 1)) - 3.0 * (k + 1) / (k - 1)


@dataclass(frozen=True)
class _Test:
    """A test's statistic and one-sided p-value (the shape of scipy's results)."""

    statistic: float
    pvalue: float


def _paired(per_gamma: Mapping[float, Mapping[int, float]], gammas: Sequence[float]) -> np.ndarray:
    """The seeds x gammas table of the seeds present at every gamma of `gammas` (in that order)."""
    common = sorted(set.intersection(*(set(per_gamma[g]) for g in gammas))) if gammas else []
    return np.asarray([[per_gamma[g][s] for g in gammas] for s in common], dtype=np.float64).reshape(len(common), len(gammas))


def _page(data: np.ndarray, gammas: np.ndarray, claimed: str) -> tuple[Any, Any]:
    """Page's test of the claimed order and of the opposite one on a seeds x gammas table."""
    order = np.argsort(gammas) if claimed == "increasing" else np.argsort(-gammas)  # values expected to increase
    ranked = scipy_stats.rankdata(data, axis=1)  # +inf (unsolved) ties above every solved value
    return (scipy_stats.page_trend_test(ranked[:, order], ranked=True),
            scipy_stats.page_trend_test(ranked[:, order[::-1]], ranked=True))


def check_trend(per_gamma: Mapping[float, Mapping[int, float]], *, claimed: str, among_from: float,
                confidence: float = 0.95, label: str = "statistic") -> Verdict:
    """The statistic is monotone in gamma (claimed: "increasing" or "decreasing") among the gammas
    from `among_from` up, per seed (+inf: unsolved; ranks only, so no value stands in for it),
    paired by seed: Page's trend test, and an exact sign test for each adjacent pair of gammas
    (Holm over the pairs) that finds a reversal. Gammas below `among_from` are left out (their
    failure is another claim's); Page's test over every gamma is shown, not used."""
    if claimed not in ("increasing", "decreasing"):
        raise ValueError(f"unknown direction {claimed!r}")
    gammas = sorted(float(g) for g in per_gamma if float(g) >= among_from and per_gamma[g])
    data = _paired(per_gamma, gammas) if gammas else np.zeros((0, 0))
    if len(gammas) < 2 or data.shape[0] < 2:
        return not_run(f"the trend needs at least 2 gammas from {among_from:g} up and 2 seeds present at all of them")
    g = np.asarray(gammas)
    n, k = data.shape
    alpha = 1 - confidence
    if k >= 3:
        fwd, rev = _page(data, g, claimed)
        floor = page_floor(n, k)
        test = "Page's L"
    else:  # two gammas: Page's test is undefined; the order of one pair is its exact sign test
        up = int(np.sum(data[:, 1] > data[:, 0])) if claimed == "increasing" else int(np.sum(data[:, 1] < data[:, 0]))
        down = int(np.sum(data[:, 1] != data[:, 0])) - up
        def sign_p(x: int) -> float:
            return float(scipy_stats.binomtest(x, up + down, 0.5, alternative="greater").pvalue) if up + down else 1.0
        fwd, rev = _Test(float(up), sign_p(up)), _Test(float(up), sign_p(down))
        floor = 0.5 ** n
        test = "the sign test's count"
    # adjacent pairs, lower gamma first: "better" is the claimed direction at the higher gamma
    pairs = []
    for i in range(k - 1):
        lo_v, hi_v = data[:, i], data[:, i + 1]
        up = int(np.sum(hi_v > lo_v)) if claimed == "increasing" else int(np.sum(hi_v < lo_v))
        down = int(np.sum(hi_v < lo_v)) if claimed == "increasing" else int(np.sum(hi_v > lo_v))
        p_rev = float(scipy_stats.binomtest(down, up + down, 0.5, alternative="greater").pvalue) if up + down else 1.0
        pairs.append((gammas[i], gammas[i + 1], up, down, p_rev))
    m = len(pairs)
    rev_holm = holm([r[4] for r in pairs])

    def decide(a: float) -> Label:
        if rev.pvalue <= a or min(rev_holm) <= a:
            return Label.CONTRADICTED
        if fwd.pvalue <= a:
            return Label.CONFIRMED
        return Label.UNDETERMINED

    verdict = decide(alpha)
    p_contra = min(float(rev.pvalue), min(rev_holm))
    p = {Label.CONFIRMED: float(fwd.pvalue), Label.CONTRADICTED: p_contra}.get(verdict, min(float(fwd.pvalue), p_contra))
    order = (f"mean Spearman correlation with the claimed order {_mean_spearman(float(fwd.statistic), n, k):+.2f}"
             if k >= 3 else f"{int(fwd.statistic)} of {n} seeds in the claimed order")
    listing = "; ".join(f"{a!r} -> {b!r}: {u} seeds in the claimed direction, {d} against (Holm p of a reversal "
                        f"{fmt_p(h)})" for (a, b, u, d, _), h in zip(pairs, rev_holm))
    ev = (f"Among gamma >= {among_from:g} ({k} gammas, {n} seeds; lower gammas are left out, their failure is a "
          f"separate claim): {test} = {fwd.statistic:g} ({order}), "
          f"one-sided p = {fmt_p(fwd.pvalue)} for the claimed order ({label} {claimed} in gamma), {fmt_p(rev.pvalue)} for "
          f"the opposite. Adjacent gammas, exact paired sign tests: {listing}.")
    every = sorted(float(x) for x in per_gamma if per_gamma[x])
    if len(every) > k:
        full = _paired(per_gamma, every)
        if full.shape[0] >= 2:
            fall, _ = _page(full, np.asarray(every), claimed)
            ev += (f" Over all {len(every)} gammas, with those below {among_from:g} whose failure another claim judges, "
                   f"Page's p would be {fmt_p(fall.pvalue)}: not used here.")
    if floor > alpha:
        detect = f"nothing: with {n} seeds x {k} gammas the trend's p cannot fall below {fmt_p(floor)}"
    elif k >= 3:
        # the normal approximation of Page's L: the mean Spearman correlation has sd 1 / sqrt(n (k - 1))
        r = float(scipy_stats.norm.isf(alpha)) / math.sqrt(n * (k - 1))
        detect = (f"an order whose seeds' ranks correlate with it (mean Spearman) by more than about {r:.2f} either "
                  f"way, with {n} seeds x {k} gammas")
    else:
        detect = f"an order shown by at least {sign_wins_needed(n, 1, alpha)} of {n} seeds either way (exact sign test)"
    need = [sign_wins_needed(u + d, m, alpha) for _, _, u, d, _ in pairs]  # Holm's first step is Bonferroni's
    shown = [f"{x} of {u + d} ({a!r} -> {b!r})" for (a, b, u, d, _), x in zip(pairs, need) if x is not None]
    detect += ("; a reversal of adjacent gammas in at least " + ", ".join(shown) + " decisive seeds" if shown
               else f"; no adjacent reversal: each pair has too few decisive seeds for alpha {alpha:g} / {m}")
    if verdict == Label.UNDETERMINED:
        detect += f"; {decide_text(_scale_n(n, min(fwd.pvalue, rev.pvalue), alpha), 'seeds', n)}"
    return Verdict(verdict, f"{'Page' if k >= 3 else 'sign test'} p = {fmt_p(fwd.pvalue)} among gamma >= {among_from:g} "
                   f"(n = {n} seeds, {k} gammas)",
                   "n/a", ev, _alpha_words(decide, confidence), detect=detect, p=p)


def win_probability(best: Sequence[float], others: Sequence[Sequence[float]]) -> float:
    """P(one draw of `best` is lower than one independent draw of every other sample), from
    the empirical distributions; a tie counts half. +inf works (ranks only)."""
    b = np.asarray(best, dtype=np.float64)
    prob = np.ones(b.size)
    for o in others:
        arr = np.asarray(o, dtype=np.float64)[None, :]
        prob *= np.mean(arr > b[:, None], axis=1) + 0.5 * np.mean(arr == b[:, None], axis=1)
    return float(prob.mean())


def sign_wins_needed(k: int, m: int, alpha: float) -> int | None:
    """The fewest wins of k decisive seeds that an exact one-sided sign test calls significant
    after Bonferroni over m comparisons (None: not even k of k)."""
    for w in range(k + 1):
        if scipy_stats.binom.sf(w - 1, k, 0.5) * m <= alpha:
            return w
    return None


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
        pg = scipy_stats.binomtest(wins, k, 0.5, alternative="greater").pvalue if k else 1.0
        pl = scipy_stats.binomtest(wins, k, 0.5, alternative="less").pvalue if k else 1.0
        rows.append((g, wins, losses, len(common), float(pg), float(pl)))

    def decide(alpha: float) -> tuple[Label, str]:
        beaten = [r for r in rows if r[5] * m <= alpha]
        if beaten:
            return Label.CONTRADICTED, "gamma " + ", ".join(repr(r[0]) for r in beaten) + f" faster than gamma {best_gamma!r}"
        if all(r[4] * m <= alpha for r in rows):
            return Label.CONFIRMED, f"gamma {best_gamma!r} faster than each"
        return Label.UNDETERMINED, "no ordering significant"

    alpha = 1 - confidence
    verdict, short = decide(alpha)
    win = win_probability(list(best.values()), [list(per_gamma[g].values()) for g in others])
    listing = "; ".join(f"vs gamma {g!r}: {w} wins, {lo} losses of {n} seeds (p = {fmt_p(pg)} faster, {fmt_p(pl)} slower)"
                        for g, w, lo, n, pg, pl in rows)
    ev = (f"Paired sign tests on {label} (Bonferroni over {m} gammas, alpha {alpha:g}): {listing}. With one draw per "
          f"gamma, as the paper had, gamma {best_gamma!r} is fastest with probability {win:.2f} "
          f"(chance: {1 / (m + 1):.2f}).")
    needs_w = [(g, sign_wins_needed(w + lo, m, alpha), w + lo) for g, w, lo, _, _, _ in rows]
    if all(x is None for _, x, _ in needs_w):
        detect = (f"nothing: with these seeds no comparison can reach alpha {alpha:g} after Bonferroni over {m} "
                  f"(each needs at least {math.ceil(math.log2(m / alpha))} decisive seeds)")
    else:
        detect = ("a gamma faster or slower than gamma " + repr(best_gamma) + " in at least: "
                  + "; ".join(f"{x} of the {kk} seeds where it differs from gamma {g!r}" if x is not None
                              else f"(no count of {kk} seeds vs gamma {g!r})" for g, x, kk in needs_w)
                  + f" (exact sign tests, Bonferroni over {m})")
    if verdict == Label.UNDETERMINED:
        needs: list[int | None] = []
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
                pgr = scipy_stats.binomtest(ww, kk, 0.5, alternative="greater").pvalue
                pls = scipy_stats.binomtest(ww, kk, 0.5, alternative="less").pvalue
                return min(pgr, pls) * m <= alpha
            needs.append(seeds_to_decide(ok, n, DECIDE_LIMIT))
        # decided once one other gamma is significantly faster (contradicted), or once best_gamma
        # is significantly faster than every other (confirmed)
        toward_not = [x for x, r in zip(needs, rows) if r[1] < r[2] and x is not None]
        toward_rep = [x for x, r in zip(needs, rows) if r[4] * m > alpha]
        rep = None if any(r[1] <= r[2] for r in rows) or any(x is None for x in toward_rep) else max((x for x in toward_rep if x is not None), default=None)
        cands = [x for x in (min(toward_not, default=None), rep) if x is not None]
        need = min(cands) if cands else None
        detect += f"; {decide_text(need, 'seeds', rows[0][3])}"
    p_conf = min(1.0, max(r[4] for r in rows) * m)  # confirmed needs every comparison (Bonferroni)
    p_contra = min(1.0, min(r[5] for r in rows) * m)  # contradicted needs one
    p = {Label.CONFIRMED: p_conf, Label.CONTRADICTED: p_contra}.get(verdict, min(p_conf, p_contra))
    return Verdict(verdict, f"{short}; P(gamma {best_gamma!r} fastest with one draw each) = {win:.2f}", "n/a", ev,
                   _alpha_words(lambda a: decide(a)[0], confidence), detect=detect, p=p)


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
        pl = float(scipy_stats.fisher_exact(table, alternative="less").pvalue)
        pg = float(scipy_stats.fisher_exact(table, alternative="greater").pvalue)
        rows.append((g, k, n, pl, pg))

    def decide(alpha: float) -> Label:
        if any(r[4] * m <= alpha for r in rows):
            return Label.CONTRADICTED
        if all(r[3] * m <= alpha for r in rows):
            return Label.CONFIRMED
        return Label.UNDETERMINED

    alpha = 1 - confidence
    verdict = decide(alpha)
    ci_m = proportion_ci(km_, nm, confidence)
    listing = "; ".join(f"gamma {g!r}: {k}/{n} solved {fmt_ci(proportion_ci(k, n, confidence), 2)}, p = {fmt_p(pl)}"
                        for g, k, n, pl, _ in rows)
    ev = (f"Fisher's exact test (one-sided, Bonferroni over {m}) against gamma {moderate!r}: {km_}/{nm} solved "
          f"{fmt_ci(ci_m, 2)}. {listing}.")

    def fisher(k: int, n: int, side: str) -> float:
        return float(scipy_stats.fisher_exact([[k, n - k], [km_, nm - km_]], alternative=side).pvalue) * m

    parts = []
    for g, k, n, _, _ in rows:
        fewer = [x for x in range(n + 1) if fisher(x, n, "less") <= alpha]
        more = [x for x in range(n + 1) if fisher(x, n, "greater") <= alpha]
        parts.append(f"gamma {g!r} " + (f"solving at most {max(fewer)} of {n}" if fewer else f"(no count of {n} is fewer)")
                     + (f" or at least {min(more)}" if more else ""))
    detect = (f"against gamma {moderate!r}'s {km_}/{nm}: " + "; ".join(parts)
              + f" (Fisher, Bonferroni over {m}; fewer confirms, more contradicts)")
    if verdict == Label.UNDETERMINED:
        def ok(N: int) -> bool:
            kk = int(round(km_ / nm * N))
            res = []
            for g, k, n, _, _ in rows:
                kl = int(round(k / n * N))
                t = [[kl, N - kl], [kk, N - kk]]
                res.append(min(scipy_stats.fisher_exact(t, alternative="less").pvalue,
                               scipy_stats.fisher_exact(t, alternative="greater").pvalue) * m <= alpha)
            return all(res)
        detect += f"; {decide_text(seeds_to_decide(ok, nm, 2000), 'seeds per gamma', nm)}"
    p_conf = min(1.0, max(r[3] for r in rows) * m)
    p_contra = min(1.0, min(r[4] for r in rows) * m)
    p = {Label.CONFIRMED: p_conf, Label.CONTRADICTED: p_contra}.get(verdict, min(p_conf, p_contra))
    return Verdict(verdict, "; ".join(f"gamma {g!r}: {k}/{n}" for g, k, n, _, _ in rows) + f" vs gamma {moderate!r}: {km_}/{nm} solved",
                   "n/a", ev, _alpha_words(decide, confidence), detect=detect, p=p)


def _share_word(k: int, n: int, conf: float, share: float) -> tuple[Label, tuple[float, float]]:
    """k of n against `share`: confirmed if the Clopper-Pearson interval lies above it, contradicted if below."""
    lo, hi = proportion_ci(k, n, conf)
    if lo > share:
        return Label.CONFIRMED, (lo, hi)
    if hi < share:
        return Label.CONTRADICTED, (lo, hi)
    return Label.UNDETERMINED, (lo, hi)


def _diff_word(lo: float, hi: float) -> Label:
    return Label.CONFIRMED if lo > 0 else Label.CONTRADICTED if hi <= 0 else Label.UNDETERMINED


def beats_reference_word(values: Values, reference: Values, confidence: float = 0.95) -> Label:
    """check_beats_reference's word alone: the BCa interval of mean(values) - mean(reference)."""
    arr, ref = np.asarray(values, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    return _diff_word(*bootstrap_diff_ci(arr, ref, confidence, method="BCa"))


def perfect_share_word(fractions: Values, confidence: float = 0.95) -> Label:
    """check_perfect_share's word alone: the share of seeds whose every trial is at the cap
    (fractions: per seed the share of its trials at the cap) against MOST_SHARE."""
    frac = np.asarray(fractions, dtype=np.float64)
    return _share_word(int(np.sum(frac >= 1.0)), frac.size, confidence, MOST_SHARE)[0]


def check_beats_reference(values: Values, reference: Values, *, label: str, reference_label: str,
                          confidence: float = 0.95, over: str = "seeds", reference_over: str = "trials") -> Verdict:
    """`values` (per-seed evaluation means) beat a fixed reference known by its trials (`reference`):
    the difference of expected returns mean(values) - mean(reference) with a BCa bootstrap interval,
    both samples resampled; confirmed above 0, contradicted at or below 0. The probability of
    improvement and the IQM over seeds are shown beside it (see verdict.RULES)."""
    if len(values) == 0 or len(reference) == 0:
        return not_run(f"no data for {label if len(values) == 0 else reference_label}")
    arr, ref = np.asarray(values, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    diff, rmean = float(arr.mean() - ref.mean()), float(ref.mean())

    def ci(conf: float) -> tuple[float, float]:
        return bootstrap_diff_ci(arr, ref, conf, method="BCa")

    lo, hi = ci(confidence)
    verdict = beats_reference_word(arr, ref, confidence)  # the interval (lo, hi)'s word
    poi, poi_lo, poi_hi = improvement_probability(arr, ref, confidence)
    q, q_lo, q_hi = iqm_ci(arr, confidence)
    dq, dq_lo, dq_hi = iqm_diff_ci(arr, ref, confidence, y_statistic="mean")
    dead = int(np.sum(arr < rmean))
    ev = (f"Difference of expected returns, {label} (mean over {arr.size} {over} of the evaluation means, "
          f"{fmt(float(arr.mean()))}) - {reference_label} (mean over {ref.size} {reference_over}, {fmt(rmean)}): "
          f"{diff:+.2f}, {pct(confidence)} BCa bootstrap CI {fmt_ci((lo, hi))}. Beside it, not deciding (BCa intervals, both "
          f"samples resampled): probability of improvement (a seed's evaluation mean above {reference_label}'s mean, "
          f"ties half) {poi:.2f} {fmt_ci((poi_lo, poi_hi))}; IQM over {over} {fmt(q)} {fmt_ci((q_lo, q_hi))}, "
          f"{dq:+.2f} {fmt_ci((dq_lo, dq_hi))} from {reference_label}'s mean (IQM difference); median "
          f"{fmt(float(np.median(arr)))}. {dead} of {arr.size} {over} score below "
          f"{reference_label}'s mean (lowest {fmt(float(arr.min()))}): the mean counts them at their own return, so a share "
          "of seeds that win, or the IQM, which drops the worst quarter, can say 'beats' where the expected return does not.")
    half = (hi - lo) / 2
    detect = f"a difference of expected returns beyond about ±{fmt(half)} (the BCa CI's half-width with these {arr.size} {over})"
    if verdict == Label.UNDETERMINED and abs(diff) > 0:
        need = int(math.ceil(arr.size * (half / abs(diff)) ** 2))
        detect += f"; about {need} {over} would decide at the observed difference"
    p = ci_pvalue(ci, 0.0)
    return Verdict(verdict, f"{diff:+.2f} {fmt_ci((lo, hi))} (expected returns {fmt(float(arr.mean()))} vs {fmt(rmean)})",
                   f"{diff:+.2f} (means)", ev, _alpha_words(lambda a: _diff_word(*ci(1 - a)), confidence),
                   detect=detect, p=p)


def check_perfect_share(per_seed: Sequence[tuple[float, float]], *, cap: float, label: str, confidence: float = 0.95,
                        over: str = "seeds") -> Verdict:
    """"A typical run evaluates perfectly": per seed (share of trials at the cap, evaluation mean);
    the share of seeds with every trial at the cap against MOST_SHARE, Clopper-Pearson. Beside it
    the strict reading (every seed) and the expected return over seeds (BCa interval)."""
    if len(per_seed) == 0:
        return not_run(f"no evaluations for {label}")
    frac = np.asarray([f for f, _ in per_seed], dtype=np.float64)
    means = np.asarray([mm for _, mm in per_seed], dtype=np.float64)
    k, n = int(np.sum(frac >= 1.0)), frac.size
    _, (lo, hi) = _share_word(k, n, confidence, MOST_SHARE)
    verdict = perfect_share_word(frac, confidence)
    e_lo, e_hi = bootstrap_ci(means, "mean", confidence, method="BCa")
    ev = (f"{k} of {n} {over} of {label} evaluate perfectly (every trial at {cap:g}): share {k / n:.0%}, {pct(confidence)} "
          f"Clopper-Pearson {fmt_ci((lo, hi), 3)} against {MOST_SHARE:g} (a typical run perfect). Read strictly (every run "
          f"perfect), {n - k} imperfect {over} {'contradict it' if k < n else 'do not occur'}; read as the expected return "
          f"over {over}, {fmt(float(means.mean()))} {fmt_ci((e_lo, e_hi))} (BCa) is {'below' if e_hi < cap else 'not below'} "
          f"{cap:g}.")
    yes = [x for x in range(n + 1) if _share_word(x, n, confidence, MOST_SHARE)[0] == Label.CONFIRMED]
    no = [x for x in range(n + 1) if _share_word(x, n, confidence, MOST_SHARE)[0] == Label.CONTRADICTED]
    detect = (f"with {n} {over}: " + (f"at least {min(yes)} perfect confirms" if yes else "no count confirms")
              + (f", at most {max(no)} contradicts" if no else ", no count contradicts"))
    if verdict == Label.UNDETERMINED:
        rate = k / n
        need = seeds_to_decide(lambda N: _share_word(int(round(rate * N)), N, confidence, MOST_SHARE)[0] != Label.UNDETERMINED,
                               n, DECIDE_LIMIT)
        detect += f"; {decide_text(need, over, n)}"
    # the interval leaves MOST_SHARE exactly when this exact binomial p <= alpha
    p_conf = min(1.0, 2.0 * float(scipy_stats.binom.sf(k - 1, n, MOST_SHARE)))
    p_contra = min(1.0, 2.0 * float(scipy_stats.binom.cdf(k, n, MOST_SHARE)))
    p = {Label.CONFIRMED: p_conf, Label.CONTRADICTED: p_contra}.get(verdict, min(p_conf, p_contra))
    # no finite sample shows that every run is perfect, but one imperfect run refutes it
    sens = [("strict: every seed perfect", Label.UNDETERMINED if k == n else Label.CONTRADICTED),
            ("expected return over seeds at the cap", Label.CONTRADICTED if e_hi < cap else Label.UNDETERMINED)]
    sens += [(f"mean >= {lv:g} as perfect", _share_word(int(np.sum(means >= lv)), n, confidence, MOST_SHARE)[0])
             for lv in (cap - 1, SOLVE_THRESHOLD)]
    return Verdict(verdict, f"{k} of {n} {over} perfect ({pct(confidence)} CI {fmt_ci((lo, hi), 3)})", "n/a", ev,
                   _alpha_words(lambda a: _share_word(k, n, 1 - a, MOST_SHARE)[0], confidence) + tuple(sens),
                   detect=detect, p=p)


def check_outperforms(better: Values, worse: Values, *, better_label: str, worse_label: str,
                      confidence: float = 0.95, better_over: str = "trials", worse_over: str = "trials",
                      references: Sequence[tuple[str, Sequence[float] | None, str]] = ()) -> Verdict:
    """`better` has the higher mean: BCa bootstrap CI of the difference of means (both samples
    resampled; the percentile interval where BCa is undefined)."""
    if len(better) == 0 or len(worse) == 0:
        return not_run(f"no data for {better_label if len(better) == 0 else worse_label}")
    b, w = np.asarray(better, dtype=np.float64), np.asarray(worse, dtype=np.float64)
    diff = float(b.mean() - w.mean())

    def decide(conf: float) -> tuple[Label, tuple[float, float]]:
        lo, hi = bootstrap_diff_ci(b, w, conf, method="BCa")
        if lo > 0:
            return Label.CONFIRMED, (lo, hi)
        if hi <= 0:
            return Label.CONTRADICTED, (lo, hi)
        return Label.UNDETERMINED, (lo, hi)

    verdict, (lo, hi) = decide(confidence)
    ev = (f"Difference of means {better_label} - {worse_label}: {diff:+.2f}, {pct(confidence)} BCa bootstrap CI "
          f"{fmt_ci((lo, hi))} (n = {b.size} {better_over} and {w.size} {worse_over}).")
    half = (hi - lo) / 2
    over = better_over if better_over == worse_over else f"{better_over} and {worse_over}"
    detect = f"a difference of means beyond about ±{fmt(half)} (the CI's half-width with these {b.size} + {w.size} {over})"
    if verdict == Label.UNDETERMINED and abs(diff) > 0:
        need = int(math.ceil(max(b.size, w.size) * (half / abs(diff)) ** 2))
        detect += f"; about {need} {worse_over} each would decide at the observed difference"
    refs = []
    for label, values, over in references:
        if values is None or len(values) == 0:
            refs.append(f"{label}: not run")
        else:
            refs.append(f"{label}: {fmt(float(np.mean(values)))} {fmt_ci(bootstrap_ci(values, 'mean', confidence, method='BCa'))} "
                        f"(n = {len(values)} {over})")
    if refs:
        ev += " For reference: " + "; ".join(refs) + "."
    p = ci_pvalue(lambda c: bootstrap_diff_ci(b, w, c, method="BCa"), 0.0)
    return Verdict(verdict, f"{fmt(float(b.mean()))} vs {fmt(float(w.mean()))}", f"{diff:+.2f}", ev,
                   _alpha_words(lambda a: decide(1 - a)[0], confidence), detect=detect, p=p)


# --- arithmetic (hardware: comparisons.py; external claims have no check) ---------------


def check_arithmetic(printed: float, computed: float, *, relation: str, digits: int, what: str) -> Verdict:
    """The paper's own numbers: `computed` rounds to `printed` at `digits` decimals
    (relation "approx": an equivalence within the printed precision), or is below it ("lt")."""
    if relation == "approx":
        ok = round(computed, digits) == round(printed, digits)
        text = f"{what} = {computed:.4g}, which {'rounds' if ok else 'does not round'} to the printed {printed:g}"
        detect = f"a computed value that does not round to {printed:g} at {digits} decimals"
    elif relation == "lt":
        ok = computed < printed
        text = f"{what} = {computed:.4g}, {'below' if ok else 'not below'} the printed bound {printed:g}"
        detect = f"a computed value at or above {printed:g}"
    else:
        raise ValueError(f"unknown arithmetic relation {relation!r}")
    return Verdict(Label.CONFIRMED if ok else Label.CONTRADICTED, f"{computed:.4g} (the paper's own numbers)", "n/a",
                   text + ".", detect=detect)
