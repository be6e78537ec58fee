"""Summary statistics shared by the baseline, evaluation and report stages.

Everything here is deterministic (fixed resampling seeds) and built on scipy.stats; the
helpers only adapt its results to the report's needs: exact order-statistic intervals for
medians, Clopper-Pearson intervals for yes/no outcomes, Kaplan-Meier for right-censored
times, and how many samples a test would need to decide.
"""

from __future__ import annotations

import math
import warnings
from typing import Callable, Sequence

import numpy as np
from scipy import stats as st

from cpreplicate.task.cartpole import MAX_STEPS

# a sample of numbers: a list, or a numpy array as the readers return them
Values = Sequence[float] | np.ndarray

BOOTSTRAP_SEED = 20190501  # fixed so every file that holds a CI is deterministic
BOOTSTRAP_RESAMPLES = 10_000


def describe(values: Sequence[float] | np.ndarray) -> dict[str, float]:
    """mean, population std (ddof=0, as the paper's ± appears to be), min and max."""
    arr = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(arr.mean()),
        "std": float(arr.std(ddof=0)),
        "min": float(arr.min()),
        "max": float(arr.max()),
    }



def per_seed_stats(returns: list[int]) -> dict:
    """One seed's evaluation returns: `describe`, the share of perfect (MAX_STEPS) episodes,
    and the returns themselves."""
    arr = np.asarray(returns)
    return {**describe(arr), "perfect_fraction": float(np.mean(arr >= MAX_STEPS)), "returns": [int(r) for r in returns]}

def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (scipy's trim_mean(x, 0.25), as rliable's
    aggregate_iqm)."""
    return float(st.trim_mean(np.asarray(values, dtype=np.float64), 0.25))


def _iqm_axis(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return st.trim_mean(x, 0.25, axis=axis)


def bootstrap_ci(
    values: Values,
    statistic: str = "mean",
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    method: str = "percentile",
) -> tuple[float, float]:
    """Bootstrap confidence interval of the mean, median or IQM of `values` (scipy.stats.bootstrap,
    method "percentile", or "BCa" where percentile intervals under-cover: a bimodal mean over 20
    to 40 seeds; where BCa is undefined, the percentile interval).

    Deterministic: the resampling generator has a fixed seed. With one value, or values all
    equal, the interval collapses to that value (nothing to resample). For a median prefer
    `median_ci` (exact, distribution-free): a percentile bootstrap of the median of 10
    values covers about 89%, not 95%."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    funcs = {"mean": np.mean, "median": np.median, "iqm": _iqm_axis}
    if statistic not in funcs:
        raise ValueError(f"unknown statistic {statistic!r}; allowed: mean, median, iqm")
    if arr.size == 1 or np.all(arr == arr[0]):
        return float(arr[0]), float(arr[0])
    with warnings.catch_warnings():  # BCa warns where it is undefined; the fallback below handles it
        warnings.simplefilter("ignore")
        res = st.bootstrap((arr,), funcs[statistic], n_resamples=resamples, method=method,
                           confidence_level=confidence, vectorized=True, rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if method != "percentile" and not (math.isfinite(lo) and math.isfinite(hi)):
        return bootstrap_ci(values, statistic, confidence, resamples, seed)
    return lo, hi


def bootstrap_diff_ci(
    a: Values,
    b: Values,
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    method: str = "percentile",
) -> tuple[float, float]:
    """Bootstrap CI of mean(a) - mean(b), two independent samples, both resampled (scipy.stats.bootstrap;
    method "percentile" or "BCa"). BCa corrects the bias and skew that make percentile intervals of a
    bimodal mean over 20 to 40 seeds under-cover; where its acceleration is undefined (a degenerate
    resample distribution) scipy returns NaN and the percentile interval is used."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if np.all(x == x[0]) and np.all(y == y[0]):
        d = float(x[0] - y[0])
        return d, d

    def stat(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(u, axis=axis) - np.mean(v, axis=axis)

    with warnings.catch_warnings():  # BCa warns where it is undefined; the fallback below handles it
        warnings.simplefilter("ignore")
        res = st.bootstrap((x, y), stat, n_resamples=resamples, method=method, confidence_level=confidence,
                           vectorized=True, rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if method != "percentile" and not (math.isfinite(lo) and math.isfinite(hi)):
        return bootstrap_diff_ci(a, b, confidence, resamples, seed, "percentile")
    return lo, hi


def _bootstrap_interval(samples: Sequence[np.ndarray], statistic: Callable[..., np.ndarray], confidence: float,
                        resamples: int, seed: int, method: str = "BCa") -> tuple[float, float]:
    """scipy.stats.bootstrap's interval of `statistic` (vectorized, axis=-1) over independent
    `samples`, each resampled within itself (with several samples, a stratified bootstrap).
    BCa by default; where BCa is undefined (a degenerate resample distribution, or a jackknife
    without spread: scipy returns NaN) the percentile interval of the same resamples. A sample
    of one value has nothing to resample: it is held fixed (scipy needs two or more)."""
    samples = [np.asarray(x, dtype=np.float64) for x in samples]
    free = [i for i, x in enumerate(samples) if x.size > 1]
    if not free:
        v = float(statistic(*samples, axis=-1))
        return v, v

    def stat(*drawn: np.ndarray, axis: int = -1) -> np.ndarray:  # the free samples drawn, the fixed ones kept
        full = list(samples)
        for i, x in zip(free, drawn):
            full[i] = x
        batch = np.broadcast_shapes(*(x.shape[:-1] for x in drawn))
        return statistic(*(np.broadcast_to(x, batch + x.shape[-1:]) for x in full), axis=-1)

    def interval(how: str) -> tuple[float, float]:
        with warnings.catch_warnings():  # BCa warns where it is undefined; the fallback below handles it
            warnings.simplefilter("ignore")
            res = st.bootstrap(tuple(samples[i] for i in free), stat, n_resamples=resamples, method=how,
                               confidence_level=confidence, vectorized=True, rng=np.random.default_rng(seed))
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    lo, hi = interval(method)
    if method != "percentile" and not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = interval("percentile")
    return lo, hi


def improvement_probability(x: Values, reference: Values, confidence: float = 0.95,
                            resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                            method: str = "BCa") -> tuple[float, float, float]:
    """The probability of improvement (Agarwal et al. 2021) of runs `x` over a reference known by
    its trials: P(a run's score > the reference's mean), a tie counting half, with a bootstrap
    interval resampling both the runs and the reference's trials (its mean has its own error);
    BCa (percentile where BCa is undefined, e.g. every resample the same). The reference is one
    fixed controller, so its one "run" is its mean over trials (between two sets of runs use
    `probability_of_improvement`). Returns (estimate, lo, hi)."""
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(reference, dtype=np.float64)

    def stat(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        m = np.mean(v, axis=axis)[..., None]
        return np.mean((u > m) + 0.5 * (u == m), axis=axis)

    est = float(stat(xa, ya))
    if np.all(xa == xa[0]) and np.all(ya == ya[0]):
        return est, est, est
    lo, hi = _bootstrap_interval((xa, ya), stat, confidence, resamples, seed, method)
    return est, lo, hi


def iqm_ci(scores: Values, confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
           seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """The interquartile mean of per-run scores (scipy.stats.trim_mean(x, 0.25), as rliable's
    aggregate_iqm) with its BCa bootstrap interval (scipy.stats.bootstrap; the percentile one
    where BCa is undefined). Returns (iqm, lo, hi); one value, or all equal: (v, v, v)."""
    arr = np.asarray(scores, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("iqm_ci needs at least one value")
    q = iqm(arr)
    if np.all(arr == arr[0]):
        return q, q, q
    lo, hi = _bootstrap_interval((arr,), _iqm_axis, confidence, resamples, seed)
    return q, lo, hi


def stratified_iqm_ci(groups: Sequence[Sequence[float]], confidence: float = 0.95,
                      resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """The IQM over the runs of several groups pooled (rliable's aggregate IQM across tasks;
    here across gammas, scores in the same units), with a stratified BCa bootstrap interval:
    each group's runs are resampled within the group, so every resample keeps each group's
    count (Agarwal et al. 2021). Returns (iqm, lo, hi)."""
    arrs = [np.asarray(g, dtype=np.float64) for g in groups if len(g)]
    if not arrs:
        raise ValueError("stratified_iqm_ci needs at least one value")
    pooled = np.concatenate(arrs)
    q = iqm(pooled)
    if np.all(pooled == pooled[0]):
        return q, q, q

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        b = np.broadcast_shapes(*(s.shape[:-1] for s in samples))
        return _iqm_axis(np.concatenate([np.broadcast_to(s, b + s.shape[-1:]) for s in samples], axis=-1))

    lo, hi = _bootstrap_interval(arrs, stat, confidence, resamples, seed)
    return q, lo, hi


def _poi_axis(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Mann-Whitney U of u against v over n m, along the last axis: P(X > Y) + P(X = Y) / 2."""
    n, m = u.shape[axis], v.shape[axis]
    return st.mannwhitneyu(u, v, axis=axis, method="asymptotic").statistic / (n * m)


def probability_of_improvement(x: Values, y: Values, confidence: float = 0.95,
                               resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """P(X > Y) for a run X of `x` and a run Y of `y`, a tie counting half (Agarwal et al. 2021's
    probability of improvement): the Mann-Whitney U statistic of x over n m
    (scipy.stats.mannwhitneyu), with a BCa bootstrap interval resampling both sets of runs
    independently (the percentile one where BCa is undefined: samples that never overlap give
    [1, 1], as any bootstrap does). Returns (p, lo, hi)."""
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xa.size == 0 or ya.size == 0:
        raise ValueError("probability_of_improvement needs at least one value on each side")
    p = float(_poi_axis(xa, ya))
    if np.all(xa == xa[0]) and np.all(ya == ya[0]):
        return p, p, p
    lo, hi = _bootstrap_interval((xa, ya), _poi_axis, confidence, resamples, seed)
    return p, lo, hi


def iqm_diff_ci(x: Values, y: Values, confidence: float = 0.95,
                resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                y_statistic: str = "iqm") -> tuple[float, float, float]:
    """IQM(x) - IQM(y) (y_statistic "mean": IQM(x) - mean(y), for a reference whose one run is its
    mean over trials) with a BCa bootstrap interval, both samples resampled. Returns (d, lo, hi)."""
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if y_statistic not in ("iqm", "mean"):
        raise ValueError(f"unknown y_statistic {y_statistic!r}; allowed: iqm, mean")
    other = _iqm_axis if y_statistic == "iqm" else np.mean

    def stat(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return _iqm_axis(u, axis=axis) - other(v, axis=axis)

    d = float(stat(xa, ya))
    if np.all(xa == xa[0]) and np.all(ya == ya[0]):
        return d, d, d
    lo, hi = _bootstrap_interval((xa, ya), stat, confidence, resamples, seed)
    return d, lo, hi


def ci_pvalue(interval: Callable[[float], tuple[float, float]], null: float, floor: float = 1e-4) -> float:
    """The two-sided p-value an interval method implies for `null`: the smallest alpha at which the
    (1 - alpha) interval `interval(confidence)` excludes it (intervals nested in the confidence, as a
    bootstrap with a fixed seed gives). Bisection to 1e-3 relative; `floor`: the p reported when even
    the (1 - floor) interval excludes it (a bootstrap of BOOTSTRAP_RESAMPLES resamples resolves no smaller)."""
    def excludes(alpha: float) -> bool:
        lo, hi = interval(1.0 - alpha)
        return lo > null or hi < null

    if not excludes(1.0 - 1e-9):  # not excluded even by a near-empty interval
        return 1.0
    if excludes(floor):
        return floor
    lo, hi = floor, 1.0 - 1e-9  # excludes(hi) is True, excludes(lo) is False
    while hi - lo > 1e-3 * hi:
        mid = math.sqrt(lo * hi)
        if excludes(mid):
            hi = mid
        else:
            lo = mid
    return hi


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's (1979) step-down adjusted p-values, in the order given: the i-th smallest p times
    (m - i + 1), made non-decreasing, capped at 1. statsmodels (multipletests, method "holm") is not a
    dependency and scipy has no Holm (its false_discovery_control is Benjamini-Hochberg); this is the
    textbook formula, tested against a hand example."""
    p = np.asarray(pvalues, dtype=np.float64)
    m = p.size
    if m == 0:
        return []
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate(p[order] * (m - np.arange(m))))
    out = np.empty(m)
    out[order] = adj
    return [float(v) for v in out]


# --- distribution-free intervals -----------------------------------------------------------


def quantile_ci(values: Sequence[float] | np.ndarray, q: float = 0.5, confidence: float = 0.95) -> tuple[float, float, float]:
    """Exact distribution-free CI of the q-quantile from order statistics: [x_(r), x_(s)]
    with r, s chosen from Binomial(n, q) quantiles so that the coverage is at least
    `confidence`. Returns (lo, hi, coverage); an end beyond the sample is -inf / +inf.
    Values may be +inf (a right-censored run: only its rank matters)."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    n = x.size
    if n == 0:
        raise ValueError("quantile_ci needs at least one value")
    alpha = (1.0 - confidence) / 2.0
    # largest r with P(B <= r - 1) <= alpha: x_(r) is below the quantile with prob >= 1 - alpha
    r = int(st.binom.ppf(alpha, n, q))  # smallest k with cdf(k) >= alpha
    if st.binom.cdf(r, n, q) > alpha:
        r -= 1
    r += 1  # 1-based order statistic
    s = int(st.binom.ppf(1.0 - alpha, n, q)) + 1  # smallest k with cdf(k - 1) >= 1 - alpha
    lo = float(x[r - 1]) if r >= 1 else -math.inf
    hi = float(x[s - 1]) if s <= n else math.inf
    cover = float(st.binom.cdf(min(s, n + 1) - 1, n, q) - (st.binom.cdf(r - 1, n, q) if r >= 1 else 0.0))
    return lo, hi, cover


def median_ci(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """Exact order-statistic CI of the median (see `quantile_ci`)."""
    lo, hi, _ = quantile_ci(values, 0.5, confidence)
    return lo, hi


def proportion_ci(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson (exact) interval of a proportion k / n (scipy.stats.binomtest)."""
    ci = st.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


def km_survival(times: Sequence[float] | np.ndarray, events: Sequence[bool] | np.ndarray, at: float,
                confidence: float = 0.95) -> tuple[float, float, float]:
    """Kaplan-Meier estimate of P(T > at) with its pointwise CI (scipy.stats.ecdf on
    CensoredData; "log-log" interval). `events[i]` False: run i is right-censored at times[i]
    (it had not happened by then). Returns (S, lo, hi).

    With no event up to `at` the estimate is 1 and the log-log interval is undefined (it would
    read [1, 1], a certainty ten runs cannot give): the interval is then the exact Clopper-Pearson
    one for the n of n runs still under observation at `at` surviving it, [(alpha/2)^(1/n), 1]
    ([0.69, 1] for 10 of 10); with none under observation nothing is known: [0, 1]."""
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(events, dtype=bool)
    if not np.any(e & (t <= at)):  # no event up to `at`: S = 1 there
        n = int(np.sum(t >= at))  # censored at c means T > c: those at or beyond `at` survived it
        return (1.0, 0.0, 1.0) if n == 0 else (1.0, proportion_ci(n, n, confidence)[0], 1.0)
    data = st.CensoredData(uncensored=t[e], right=t[~e])
    res = st.ecdf(data)
    s = float(res.sf.evaluate(at))
    with warnings.catch_warnings():  # undefined where S is 0: the estimate itself is used there
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = res.sf.confidence_interval(confidence_level=confidence, method="log-log")
    lo, hi = float(ci.low.evaluate(at)), float(ci.high.evaluate(at))
    lo = s if math.isnan(lo) else lo
    hi = s if math.isnan(hi) else hi
    return s, lo, hi


def km_curve(times: Sequence[float] | np.ndarray, events: Sequence[bool] | np.ndarray, confidence: float = 0.95
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The whole Kaplan-Meier curve of `km_survival`: (t, S, lo, hi) with t = 0 and then each
    distinct event time, S the estimate of P(T > t) from t on (a right-continuous step), lo/hi
    its pointwise interval there, each as km_survival(times, events, t) gives it. Draw it
    with steps-post up to the last censoring time."""
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(events, dtype=bool)
    if t.size == 0:
        raise ValueError("km_curve needs at least one time")
    at = np.concatenate([[0.0], np.unique(t[e])])
    s, lo, hi = (np.array(v) for v in zip(*(km_survival(t, e, float(x), confidence) for x in at)))
    return at, s, lo, hi


def rank_pvalues(x: float, lower: Values, upper: Values) -> tuple[float, float]:
    """Two-sided distribution-free (conformal) p-value of a new draw `x` exchangeable with n
    runs whose values are only known to lie in [lower[i], upper[i]] (a run censored at c:
    [c, inf]). Returns (p, p_best): p counts every run that might be on x's side (valid
    whatever the censored values are); p_best the smallest p any completion would give.
    p = min(1, 2 min(#(<= x) + 1, #(>= x) + 1) / (n + 1)), so p <= alpha needs n >= 2 / alpha - 1."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    n = lo.size
    surely_above, surely_below = int(np.sum(lo > x)), int(np.sum(hi < x))
    maybe_le, maybe_ge = n - surely_above, n - surely_below
    surely_le, surely_ge = int(np.sum(hi <= x)), int(np.sum(lo >= x))

    def p(le: int, ge: int) -> float:
        return min(1.0, 2.0 * min(le + 1, ge + 1) / (n + 1))

    return p(maybe_le, maybe_ge), p(surely_le, surely_ge)


def min_rank_n(alpha: float) -> int:
    """Fewest runs for which a draw beyond all of them has a two-sided rank p-value <= alpha."""
    return int(math.ceil(2.0 / alpha - 1.0 - 1e-12))


def seeds_to_decide(decides: Callable[[int], bool], start: int, limit: int = 10_000) -> int | None:
    """The smallest n in [start, limit] with decides(n) True, assuming decides is (roughly)
    monotone in n: doubling, then bisection. None if even `limit` does not decide."""
    if start < 1:
        start = 1
    if decides(start):
        return start
    lo, hi = start, start
    while True:
        hi = min(limit, hi * 2)
        if decides(hi):
            break
        if hi >= limit:
            return None
        lo = hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if decides(mid):
            hi = mid
        else:
            lo = mid
    return hi


def across_seeds(values: Values) -> dict[str, float | list[float]]:
    """mean, median, IQM and the 95% bootstrap CI of the mean, over per-seed values."""
    lo, hi = bootstrap_ci(values, "mean")
    return {
        "n": len(values),
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "iqm": iqm(values),
        "ci95": [lo, hi],
    }


def trailing_means(steps: Sequence[float] | np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` episodes at every episode (fewer at the start)."""
    arr = np.asarray(steps, dtype=np.float64)
    if arr.size == 0:
        return arr
    c = np.concatenate([[0.0], np.cumsum(arr)])
    idx = np.arange(1, arr.size + 1)
    start = np.maximum(idx - window, 0)
    return (c[idx] - c[start]) / (idx - start)


# --- ratios of two independent samples, with censoring ----------------------------------------


def mann_whitney_null_cdf(n: int, m: int) -> np.ndarray:
    """P(U <= u) for u = 0..n*m, U the Mann-Whitney count of (x_i > y_j) pairs between n
    and m exchangeable draws (no ties): the exact null distribution, by the recursion
    p(n, m, u) = n/(n+m) p(n-1, m, u-m) + m/(n+m) p(n, m-1, u)."""
    if n < 0 or m < 0:
        raise ValueError("sample sizes must be >= 0")
    # prev[j] is the pmf for (i - 1, j); cur[j] for (i, j); each pmf over u = 0..n*m
    size = n * m + 1
    prev = [np.eye(1, size, 0).ravel() for _ in range(m + 1)]  # i = 0: U = 0 surely
    for i in range(1, n + 1):
        cur = [np.eye(1, size, 0).ravel()]  # j = 0: U = 0 surely
        for j in range(1, m + 1):
            shifted = np.zeros(size)
            shifted[j:] = prev[j][: size - j]  # x_i is the largest: it beats all j of y
            cur.append(i / (i + j) * shifted + j / (i + j) * cur[j - 1])
        prev = cur
    return np.minimum(np.cumsum(prev[m]), 1.0)


def ratio_ci(num_lower: Values, num_upper: Values, den_lower: Values,
             den_upper: Values, confidence: float = 0.95) -> dict[str, float]:
    """Distribution-free CI of the ratio of two positive quantities (say the times of two
    algorithms), from independent samples whose values may be right-censored: run i is only
    known to lie in [lower[i], upper[i]] (solved: lower = upper; censored at c: [c, inf]).

    Scale model: num ~ theta * den. The estimate is the median of the n*m pairwise ratios
    (Hodges-Lehmann on the log scale), the interval Moses' exact one from the Mann-Whitney
    null distribution: [r_(k), r_(N-k+1)] of the sorted pairwise ratios. Censoring is handled
    without a stand-in value: the lower end uses every completion that makes ratios smallest
    (numerators at their lower bound, denominators at +inf), the upper end the opposite, so
    the interval covers the interval of every possible completion. Returns est_lo/est_hi (the
    estimate's range over completions), lo, hi and coverage; lo/hi are -inf/+inf (0/inf for
    ratios) when the samples are too small for the confidence."""
    nl, nu = np.asarray(num_lower, dtype=np.float64), np.asarray(num_upper, dtype=np.float64)
    dl, du = np.asarray(den_lower, dtype=np.float64), np.asarray(den_upper, dtype=np.float64)
    n, m = nl.size, dl.size
    if n == 0 or m == 0:
        raise ValueError("ratio_ci needs at least one value on each side")
    with np.errstate(divide="ignore", invalid="ignore"):
        low = np.sort((nl[:, None] / du[None, :]).ravel())  # smallest possible pairwise ratios
        high = np.sort((nu[:, None] / dl[None, :]).ravel())  # largest possible
    low = np.where(np.isnan(low), 0.0, low)  # inf/inf or 0/0: unknown, so the least favourable end
    high = np.where(np.isnan(high), math.inf, high)
    cdf = mann_whitney_null_cdf(n, m)
    alpha = (1.0 - confidence) / 2.0
    k = int(np.sum(cdf <= alpha))  # largest k with P(U <= k - 1) <= alpha
    big_n = n * m
    lo = float(low[k - 1]) if k >= 1 else 0.0
    hi = float(high[big_n - k]) if k >= 1 else math.inf
    cover = 1.0 - 2.0 * float(cdf[k - 1]) if k >= 1 else 1.0
    def median(x: np.ndarray) -> float:  # of sorted values, +inf allowed (np.median would add inf - inf)
        return float(x[(x.size - 1) // 2] / 2 + x[x.size // 2] / 2)

    return {"est_lo": median(low), "est_hi": median(high), "lo": lo, "hi": hi,
            "coverage": cover}
