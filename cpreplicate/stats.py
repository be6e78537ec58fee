"""Summary statistics shared by the baseline, evaluation and report stages."""

from __future__ import annotations

from typing import Sequence

import numpy as np

BOOTSTRAP_SEED = 20190501  # fixed so every file that holds a CI is deterministic
BOOTSTRAP_RESAMPLES = 10_000


def describe(values: Sequence[float]) -> dict[str, float]:
    """mean, population std (ddof=0, as the paper's ± appears to be), min and max."""
    arr = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(arr.mean()),
        "std": float(arr.std(ddof=0)),
        "min": float(arr.min()),
        "max": float(arr.max()),
    }


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50% (scipy's trim_mean(x, 0.25))."""
    arr = np.sort(np.asarray(values, dtype=np.float64))
    n = arr.size
    cut = int(np.floor(0.25 * n))
    middle = arr[cut : n - cut] if n - 2 * cut > 0 else arr
    return float(middle.mean())


def bootstrap_ci(
    values: Sequence[float],
    statistic: str = "mean",
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean, median or IQM of `values`.

    Deterministic: the resampling generator has a fixed seed. With one value the interval
    collapses to that value (nothing to resample)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, arr.size, size=(resamples, arr.size))
    samples = arr[idx]
    if statistic == "mean":
        stats = samples.mean(axis=1)
    elif statistic == "median":
        stats = np.median(samples, axis=1)
    elif statistic == "iqm":
        stats = np.apply_along_axis(iqm, 1, samples)
    else:
        raise ValueError(f"unknown statistic {statistic!r}; allowed: mean, median, iqm")
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def across_seeds(values: Sequence[float]) -> dict[str, float | list[float]]:
    """mean, median, IQM and the 95% bootstrap CI of the mean, over per-seed values."""
    lo, hi = bootstrap_ci(values, "mean")
    return {
        "n": len(values),
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "iqm": iqm(values),
        "ci95": [lo, hi],
    }


def trailing_means(steps: Sequence[float], window: int) -> np.ndarray:
    """Mean of the last `window` episodes at every episode (fewer at the start)."""
    arr = np.asarray(steps, dtype=np.float64)
    if arr.size == 0:
        return arr
    c = np.concatenate([[0.0], np.cumsum(arr)])
    idx = np.arange(1, arr.size + 1)
    start = np.maximum(idx - window, 0)
    return (c[idx] - c[start]) / (idx - start)
