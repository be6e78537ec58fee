"""The pure checks of single-run and population claims, and of arithmetic and external ones:
numbers in, a Verdict out (verdict.RULES states each rule). They read no files; gather.py and
study.py hand them the numbers."""

from __future__ import annotations

import math
from typing import Collection, Mapping, Sequence

import numpy as np
from scipy import stats as scipy_stats

from cpreplicate.analysis.prose import decide_text, fmt, fmt_ci, fmt_p, pct, unsolved
from cpreplicate.analysis.verdict import (
    BEATS_SHARE,
    DECIDE_LIMIT,
    PLAUSIBLE_SHARE,
    Verdict,
    alphas,
    not_run,
)
from cpreplicate.cartpole import GYM_WINDOW
from cpreplicate.formats import Label
from cpreplicate.rundata import max_trailing_mean
from cpreplicate.stats import (
    bootstrap_ci,
    bootstrap_diff_ci,
    km_survival,
    median_ci,
    min_rank_n,
    proportion_ci,
    rank_pvalues,
    seeds_to_decide,
)

_EPS = 1e-9

# --- single-run checks ---------------------------------------------------------------------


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
        p = float(scipy_stats.ttest_1samp(arr, published).pvalue) if n > 1 and sd > 0 else (1.0 if abs(m - published) < _EPS else 0.0)
        how = "one-sample t-test (no published spread)"
        se = sd / math.sqrt(max(n, 1))
    else:
        p = float(scipy_stats.ttest_ind_from_stats(m, float(arr.std(ddof=1)), n, published, float(spread), int(n_published),
                                          equal_var=False).pvalue)
        how = f"Welch's t-test against the published {published:g} ± {spread:g} over {n_published} trials"
        se = math.sqrt(arr.var(ddof=1) / n + float(spread) ** 2 / n_published)
    lo, hi = bootstrap_ci(arr, "mean", 1.0 - alpha)
    verdict = Label.REPRODUCED if p > alpha else Label.NOT_REPRODUCED
    return Verdict(
        verdict,
        f"{fmt(m)} ± {fmt(sd)}{u} ({pct(1 - alpha)} CI of the mean {fmt_ci((lo, hi))}, n = {n} {over})",
        f"{m - published:+.2f}{u} (standard error of the difference {fmt(se)})",
        f"{how}: p = {fmt_p(p)} ({'above' if p > alpha else 'at or below'} alpha {alpha:g}). The difference "
        f"{m - published:+.2f} is {abs(m - published) / se if se > 0 else 0:.2f} standard errors of the difference; "
        "both means carry sampling error, so agreement to the second decimal is luck, not precision.",
        tuple((f"alpha {a:g}", Label.REPRODUCED if p > a else Label.NOT_REPRODUCED) for a in alphas(1 - alpha)),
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
            return Label.REPRODUCED, "lies entirely below", (lo, hi)
        if lo >= threshold:
            return Label.NOT_REPRODUCED, "lies entirely at or above", (lo, hi)
        return Label.INCONCLUSIVE, "straddles", (lo, hi)

    verdict, how, (lo, hi) = decide(confidence)
    evidence = f"The {pct(confidence)} bootstrap CI {fmt_ci((lo, hi))} of the mean over {arr.size} {over} {how} the threshold {threshold:g}."
    if verdict == Label.INCONCLUSIVE:
        d, sd = abs(mean - threshold), float(arr.std(ddof=1)) if arr.size > 1 else 0.0
        z = scipy_stats.norm.isf((1 - confidence) / 2)
        need = int(math.ceil((z * sd / d) ** 2)) if d > 0 and sd > 0 else None
        evidence += f" {decide_text(need, over, arr.size).capitalize()}."
    return Verdict(verdict, f"{fmt(mean)}{u} ({pct(confidence)} CI {fmt_ci((lo, hi))}, n = {arr.size} {over})",
                   f"{mean - threshold:+.2f}{u}", evidence,
                   tuple((f"alpha {a:g}", decide(1 - a)[0]) for a in alphas(confidence)))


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
            return Label.NOT_REPRODUCED, (lo, hi)
        if lo >= PLAUSIBLE_SHARE:
            return Label.REPRODUCED, (lo, hi)
        return Label.INCONCLUSIVE, (lo, hi)

    k, n = int(sum(known)), len(known)
    verdict, (lo, hi) = decide(k, n, confidence)
    unknown = len(outcomes) - n
    evidence = (f"{k} of {n} seeds {outcome} ({k / n:.0%}); the paper's run is a plausible draw unless this "
                f"outcome is rarer than {PLAUSIBLE_SHARE:.0%} of runs: the {pct(confidence)} Clopper-Pearson interval "
                f"{fmt_ci((lo, hi), 3)} lies {'at or above' if verdict == Label.REPRODUCED else 'below' if verdict == Label.NOT_REPRODUCED else 'across'} "
                f"{PLAUSIBLE_SHARE:g}.")
    if unknown:
        evidence += f" {unknown} seed{'s' if unknown > 1 else ''} not counted (the data cannot tell)."
    if verdict == Label.INCONCLUSIVE:
        rate = k / n
        need = seeds_to_decide(lambda m: decide(int(round(rate * m)), m, confidence)[0] != Label.INCONCLUSIVE, n, DECIDE_LIMIT)
        evidence += f" {decide_text(need, 'seeds', n).capitalize()}."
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
            return Label.NOT_REPRODUCED, f"rank p = {fmt_p(p)} <= {alpha:g}: the published value is an implausible single run here"
        if p_best <= alpha:
            return Label.INCONCLUSIVE, (f"censored runs (at {fmt(float(censored.min()), 0)}) hide its rank; a budget above "
                                  f"{published:g} would decide")
        if beyond:
            return Label.INCONCLUSIVE, (f"it lies beyond every one of the {n} runs, but a rank p-value can reach {alpha:g} only "
                                  f"with {min_rank_n(alpha)} or more runs; {min_rank_n(alpha)} seeds would decide")
        if maybe_beyond:
            return Label.INCONCLUSIVE, (f"censored runs hide its rank: it may lie beyond every one of the {n} runs, which a "
                                  f"rank p-value cannot tell from a plausible run with fewer than {min_rank_n(alpha)} runs; "
                                  f"a larger budget and {min_rank_n(alpha)} seeds would decide")
        return Label.REPRODUCED, f"rank p = {fmt_p(p)} > {alpha:g}: a plausible single run"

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
         + f"; median {unsolved(float(np.median(np.where(e, t, np.inf))), 1)} "
         f"with exact {pct(confidence)} CI [{unsolved(med[0], 1)}, {unsolved(med[1], 1)}]. {why[:1].upper() + why[1:]}."),
        tuple((f"alpha {a:g}", decide(a)[0]) for a in alphas(confidence)),
    )


# per-seed yes/no outcomes the single-run checks count (from learning curves)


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


def never_balances_outcomes(curves: Mapping[int, Sequence[int]], level: float) -> list[bool | None]:
    """Per seed: whether no full GYM_WINDOW of its episodes averages above `level` steps
    (None: fewer episodes than one window, so no such mean exists)."""
    means = [max_trailing_mean(steps, GYM_WINDOW) for _, steps in sorted(curves.items())]
    return [None if math.isnan(m) else m <= level for m in means]


# --- population checks ---------------------------------------------------------------------


def _scale_n(n: int, p: float, alpha: float) -> int | None:
    """About how many units a test with one-sided p at n units needs for p <= alpha, if the
    effect stays what it is (z grows with sqrt(n))."""
    z = scipy_stats.norm.isf(p)
    if not np.isfinite(z) or z <= 0:
        return None
    return int(math.ceil(n * (scipy_stats.norm.isf(alpha) / z) ** 2))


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
    ranked = scipy_stats.rankdata(data, axis=1)  # +inf (unsolved) ties above every solved value
    fwd = scipy_stats.page_trend_test(ranked[:, order], ranked=True)
    rev = scipy_stats.page_trend_test(ranked[:, order[::-1]], ranked=True)
    n = data.shape[0]

    def decide(alpha: float) -> str:
        if fwd.pvalue <= alpha:
            return Label.REPRODUCED
        if rev.pvalue <= alpha:
            return Label.NOT_REPRODUCED
        return Label.INCONCLUSIVE

    alpha = 1 - confidence
    verdict = decide(alpha)
    ev = (f"Page's L = {fwd.statistic:g} over {n} seeds x {data.shape[1]} gammas, one-sided p = {fmt_p(fwd.pvalue)} for "
          f"the claimed order ({label} {claimed} in gamma), {fmt_p(rev.pvalue)} for the opposite.")
    if verdict == Label.INCONCLUSIVE:
        ev += f" {decide_text(_scale_n(n, min(fwd.pvalue, rev.pvalue), alpha), 'seeds', n).capitalize()}."
    return Verdict(verdict, f"Page p = {fmt_p(fwd.pvalue)} (n = {n} seeds, {data.shape[1]} gammas)", "n/a", ev,
                   tuple((f"alpha {a:g}", decide(a)) for a in alphas(confidence)))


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
        pg = scipy_stats.binomtest(wins, k, 0.5, alternative="greater").pvalue if k else 1.0
        pl = scipy_stats.binomtest(wins, k, 0.5, alternative="less").pvalue if k else 1.0
        rows.append((g, wins, losses, len(common), float(pg), float(pl)))

    def decide(alpha: float) -> tuple[str, str]:
        beaten = [r for r in rows if r[5] * m <= alpha]
        if beaten:
            return Label.NOT_REPRODUCED, "gamma " + ", ".join(repr(r[0]) for r in beaten) + f" faster than gamma {best_gamma!r}"
        if all(r[4] * m <= alpha for r in rows):
            return Label.REPRODUCED, f"gamma {best_gamma!r} faster than each"
        return Label.INCONCLUSIVE, "no ordering significant"

    alpha = 1 - confidence
    verdict, short = decide(alpha)
    win = win_probability(list(best.values()), [list(per_gamma[g].values()) for g in others])
    listing = "; ".join(f"vs gamma {g!r}: {w} wins, {lo} losses of {n} seeds (p = {fmt_p(pg)} faster, {fmt_p(pl)} slower)"
                        for g, w, lo, n, pg, pl in rows)
    ev = (f"Paired sign tests on {label} (Bonferroni over {m} gammas, alpha {alpha:g}): {listing}. With one draw per "
          f"gamma, as the paper had, gamma {best_gamma!r} is fastest with probability {win:.2f} "
          f"(chance: {1 / (m + 1):.2f}).")
    if verdict == Label.INCONCLUSIVE:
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
                pgr = scipy_stats.binomtest(ww, kk, 0.5, alternative="greater").pvalue
                pls = scipy_stats.binomtest(ww, kk, 0.5, alternative="less").pvalue
                return min(pgr, pls) * m <= alpha
            needs.append(seeds_to_decide(ok, n, DECIDE_LIMIT))
        # decided once one other gamma is significantly faster (not reproduced), or once best_gamma
        # is significantly faster than every other (reproduced)
        toward_not = [x for x, r in zip(needs, rows) if r[1] < r[2] and x is not None]
        toward_rep = [x for x, r in zip(needs, rows) if r[4] * m > alpha]
        rep = None if any(r[1] <= r[2] for r in rows) or any(x is None for x in toward_rep) else max(toward_rep, default=None)
        cands = [x for x in (min(toward_not, default=None), rep) if x is not None]
        need = min(cands) if cands else None
        ev += f" {decide_text(need, 'seeds', rows[0][3]).capitalize()}."
    return Verdict(verdict, f"{short}; P(gamma {best_gamma!r} fastest with one draw each) = {win:.2f}", "n/a", ev,
                   tuple((f"alpha {a:g}", decide(a)[0]) for a in alphas(confidence)))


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

    def decide(alpha: float) -> str:
        if any(r[4] * m <= alpha for r in rows):
            return Label.NOT_REPRODUCED
        if all(r[3] * m <= alpha for r in rows):
            return Label.REPRODUCED
        return Label.INCONCLUSIVE

    alpha = 1 - confidence
    verdict = decide(alpha)
    ci_m = proportion_ci(km_, nm, confidence)
    listing = "; ".join(f"gamma {g!r}: {k}/{n} solved {fmt_ci(proportion_ci(k, n, confidence), 2)}, p = {fmt_p(pl)}"
                        for g, k, n, pl, _ in rows)
    ev = (f"Fisher's exact test (one-sided, Bonferroni over {m}) against gamma {moderate!r}: {km_}/{nm} solved "
          f"{fmt_ci(ci_m, 2)}. {listing}.")
    if verdict == Label.INCONCLUSIVE:
        def ok(N: int) -> bool:
            kk = int(round(km_ / nm * N))
            res = []
            for g, k, n, _, _ in rows:
                kl = int(round(k / n * N))
                t = [[kl, N - kl], [kk, N - kk]]
                res.append(min(scipy_stats.fisher_exact(t, alternative="less").pvalue,
                               scipy_stats.fisher_exact(t, alternative="greater").pvalue) * m <= alpha)
            return all(res)
        ev += f" {decide_text(seeds_to_decide(ok, nm, 2000), 'seeds per gamma', nm).capitalize()}."
    return Verdict(verdict, "; ".join(f"gamma {g!r}: {k}/{n}" for g, k, n, _, _ in rows) + f" vs gamma {moderate!r}: {km_}/{nm} solved",
                   "n/a", ev, tuple((f"alpha {a:g}", decide(a)) for a in alphas(confidence)))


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
            return Label.REPRODUCED, (lo, hi)
        if hi < BEATS_SHARE:
            return Label.NOT_REPRODUCED, (lo, hi)
        return Label.INCONCLUSIVE, (lo, hi)

    verdict, (lo, hi) = decide(k, n, confidence)
    mlo, mhi = bootstrap_ci(arr, "mean", confidence)
    ev = (f"{k} of {n} {over} of {label} beat {reference_label}'s mean {fmt(reference)}: share {k / n:.0%}, "
          f"{pct(confidence)} Clopper-Pearson {fmt_ci((lo, hi), 3)} against {BEATS_SHARE:g}. Mean over {over} "
          f"{fmt(float(arr.mean()))} {fmt_ci((mlo, mhi))}, median {fmt(float(np.median(arr)))}.")
    if verdict == Label.INCONCLUSIVE:
        rate = k / n
        need = seeds_to_decide(lambda N: decide(int(round(rate * N)), N, confidence)[0] != Label.INCONCLUSIVE, n, DECIDE_LIMIT)
        ev += f" {decide_text(need, over, n).capitalize()}."
    return Verdict(verdict, f"{k} of {n} {over} above {fmt(reference)}", f"{float(arr.mean()) - reference:+.2f} (means)", ev,
                   tuple((f"alpha {a:g}", decide(k, n, 1 - a)[0]) for a in alphas(confidence)))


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
            return Label.REPRODUCED, (lo, hi)
        if hi <= 0:
            return Label.NOT_REPRODUCED, (lo, hi)
        return Label.INCONCLUSIVE, (lo, hi)

    verdict, (lo, hi) = decide(confidence)
    ev = (f"Difference of means {better_label} - {worse_label}: {diff:+.2f}, {pct(confidence)} bootstrap CI "
          f"{fmt_ci((lo, hi))} (n = {b.size} {better_over} and {w.size} {worse_over}).")
    if verdict == Label.INCONCLUSIVE and abs(diff) > 0:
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
                   tuple((f"alpha {a:g}", decide(1 - a)[0]) for a in alphas(confidence)))


# --- arithmetic, external (not tests; hardware: comparisons.py) -------------------------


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
    return Verdict(Label.CONSISTENT if ok else Label.INCONSISTENT, f"{computed:.4g} (the paper's own numbers)", "n/a", text + ".")


def check_external(published: float, unit: str = "") -> Verdict:
    """A number about another algorithm (the Gym leaderboard entry); not re-run."""
    return Verdict(Label.NOT_TESTED, "not re-run", "n/a",
                   f"An external leaderboard number ({published:g}{' ' + unit if unit else ''}); this project does not "
                   "re-run that algorithm and uses the number only as a reference of the arithmetic claims.")
