"""The figures' drawing: each figure's panels, styles and colours (matplotlib, Agg), from the
data tree's readers (cpreplicate.dataio.rundata). The figures stage (this package's
__init__) chooses the figures, saves them and writes their manifest.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cpreplicate.analysis.stats import km_curve, median_ci, proportion_ci, trailing_means
from cpreplicate.dataio import formats
from cpreplicate.dataio.rundata import (
    budget,
    eval_seed_means,
    is_solved,
    LeaderRun,
    REFERENCE,
    representative_seed,
    RunData,
    seeds_of,
    solved_map,
    time_to_solve,
)
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD


DPI = 150
PANEL_W, PANEL_H = 5.0, 3.2  # inches per panel
HIGH_GAMMA = 0.5  # Figure 4 shows gammas >= this; Figure 5 the ones below


def moving_average(steps: Sequence[float] | np.ndarray, window: int) -> np.ndarray:
    """Simple moving average of the last `window` episodes (fewer for the first ones)."""
    return trailing_means(steps, window)


PROFILE_MODE: formats.EvalMode = "sample"  # the evaluation mode the claims judge (published.yaml's eval subjects)


def _grid(n: int) -> tuple[plt.Figure, list[plt.Axes]]:
    """n panels, two a row, sharing both axes (so panels compare at a glance); every panel
    keeps its tick labels."""
    ncols = 1 if n == 1 else 2
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(PANEL_W * ncols, PANEL_H * nrows), dpi=DPI, squeeze=False,
                             sharex=True, sharey=True)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.remove()
    for ax in flat[:n]:
        ax.tick_params(labelbottom=True, labelleft=True)
    return fig, flat[:n]


THRESHOLD_STYLE: dict[str, Any] = {"color": "0.45", "linestyle": "--", "linewidth": 0.8, "zorder": 1}
SOLVE_STYLE: dict[str, Any] = {"marker": "o", "s": 16, "color": "C3", "edgecolors": "white", "linewidths": 0.4, "zorder": 4}


def _threshold(ax: plt.Axes, label: bool = True) -> None:
    ax.axhline(SOLVE_THRESHOLD, label=f"Gym's threshold ({SOLVE_THRESHOLD:g} steps)" if label else None,
               **THRESHOLD_STYLE)


def solve_episode(seed: formats.TrainSeed) -> int | None:
    """The episode (1-based) at whose end Gym's rule is met: the last of the first
    GYM_WINDOW episodes averaging >= 195; None if the seed never met it (or diverged)."""
    return seed.solved_gym + GYM_WINDOW if is_solved(seed) and seed.solved_gym is not None else None


def _ylim(ax: plt.Axes, cap: int | None) -> None:
    if cap:
        ax.set_ylim(0, cap * 1.025)


def _finish(fig: plt.Figure, axes: plt.Axes | Sequence[plt.Axes], title: str) -> plt.Figure:
    """Suptitle, and one legend below the panels so it never hides a curve (each label
    once, from whichever panel has it)."""
    handles, labels = [], []
    for ax in ([axes] if isinstance(axes, plt.Axes) else axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.suptitle(title)
    w, h = fig.get_size_inches()
    # as many entries a row as fit the width (about 13 characters an inch at this font size,
    # and a marker's width each)
    ncol = max(1, min(len(labels), int(w * 13 // max(len(lab) + 6 for lab in labels)))) if labels else 1
    rows = math.ceil(len(labels) / ncol) if labels else 0
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize="small", frameon=False)
    fig.tight_layout(rect=(0, (0.1 + 0.22 * rows) / h, 1, 1))
    return fig


def _curve_panels(run: RunData, gammas: list[float], window: int, cap: int | None, title: str) -> plt.Figure:
    fig, axes = _grid(len(gammas))
    longest = 1
    for ax, g in zip(axes, gammas):
        curves = run.curves(g) or {}
        seeds = seeds_of(run.summary(g))
        seed = representative_seed(solved_map(run.summary(g)), list(curves))
        steps = curves[seed]
        ep = np.arange(1, steps.size + 1)
        ax.plot(ep, steps, color="C0", linewidth=0.5, label="steps per episode")
        ma = moving_average(steps, window)
        ax.plot(ep, ma, color="C1", linewidth=1.2, label=f"{window}-episode moving average")
        _threshold(ax)
        at = solve_episode(seeds[seed]) if seed in seeds else None
        if at is not None:
            ax.axvline(at, color="C3", linestyle=":", linewidth=1.0, zorder=1)
            ax.scatter([at], [SOLVE_THRESHOLD], label="Gym's rule met (100-episode mean >= 195)", **SOLVE_STYLE)
        when = f"solved at episode {at}" if at is not None else "unsolved"
        ax.set_title(f"γ = {g!r}: seed {seed}, the median of {len(curves)}; {when}", fontsize="medium")
        ax.set_xlabel("episode")
        ax.set_ylabel("steps balanced")
        _ylim(ax, cap)
        longest = max(longest, steps.size)
    axes[0].set_xlim(0, longest * 1.02)  # shared by every panel
    return _finish(fig, axes, title)


def seed_bands(curves: dict, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """episode, and the 25th/50th/75th percentile over seeds of the `window`-episode moving
    average; a seed that stopped learning keeps its last value."""
    length = max(c.size for c in curves.values())
    mas = np.empty((len(curves), length))
    for i, s in enumerate(sorted(curves)):
        ma = moving_average(curves[s], window)
        mas[i, : ma.size] = ma
        mas[i, ma.size :] = ma[-1]
    q25, q50, q75 = np.percentile(mas, [25, 50, 75], axis=0)
    return np.arange(1, length + 1), q25, q50, q75


SOLVED_PLOT, SOLVED_STEP, CURVE_STEP = "solved.csv", 50, 10


def band_end(curves: dict, solved: dict[int, int | None]) -> int:
    """Where an all-seeds band stops: the last episode at which a seed met Gym's rule (after
    it, the band would only hold stopped seeds' last values flat); the longest curve when
    none solved."""
    ends = [v for v in solved.values() if v is not None]
    return max(ends) if ends else max(c.size for c in curves.values())


def _band_panels(run: RunData, gammas: list[float], window: int, cap: int | None, title: str) -> plt.Figure:
    fig, axes = _grid(len(gammas))
    longest = 1
    for ax, g in zip(axes, gammas):
        curves = run.curves(g) or {}
        seeds = seeds_of(run.summary(g))
        solved = {s: solve_episode(seeds[s]) if s in seeds else None for s in curves}
        for i, s in enumerate(sorted(curves)):  # each seed to its own stop
            ma = moving_average(curves[s], window)
            ax.plot(np.arange(1, ma.size + 1), ma, color="0.55", alpha=0.35, linewidth=0.5, zorder=1,
                    label="one seed, to its stop" if i == 0 else None)
        ep, q25, q50, q75 = seed_bands(curves, window)
        end = band_end(curves, solved)
        ax.fill_between(ep[:end], q25[:end], q75[:end], color="C1", alpha=0.25, linewidth=0, zorder=2,
                        label="interquartile range over seeds")
        ax.plot(ep[:end], q50[:end], color="C1", linewidth=1.4, zorder=3, label="median over seeds")
        at = sorted(v for v in solved.values() if v is not None)
        if at:
            ax.scatter(at, [SOLVE_THRESHOLD] * len(at), label="a seed meets Gym's rule", **{**SOLVE_STYLE, "s": 10})
        _threshold(ax)
        ax.set_title(f"γ = {g!r}: {len(at)} of {len(curves)} seeds solved", fontsize="medium")
        ax.set_xscale("log")
        ax.set_xlabel("episode (log scale)")
        ax.set_ylabel("steps balanced")
        _ylim(ax, cap)
        longest = max(longest, ep.size)
    axes[0].set_xlim(1, longest * 1.1)  # shared by every panel
    return _finish(fig, axes, title)


def published_runs(published) -> dict[float, tuple[float, str]]:
    """gamma -> (value, printed) of each single-run time claim on a training run in
    published.yaml (the paper's episodes at gamma = 1): what the figure marks."""
    out = {}
    for c in published.claims if published is not None else ():
        if c.check == "single_run_time" and c.subject is not None and c.subject.source == "train":
            out[float(c.subject.gamma)] = (float(c.value), c.printed or f"{c.value:g}")
    return out


def _solve_figure(run: RunData, gammas: list[float], paper: dict[float, tuple[float, str]]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(PANEL_W * 1.4, PANEL_H * 1.3), dpi=DPI)
    asc = sorted(gammas)
    budgets = []
    shown: set[str] = set()

    def once(label: str) -> str | None:  # each legend entry once
        if label in shown:
            return None
        shown.add(label)
        return label
    for x, g in enumerate(asc):
        tt = time_to_solve(run.summary(g))
        if not tt:
            continue
        summary = run.summary(g)
        assert summary is not None  # time_to_solve found seeds in it
        b = budget(summary)
        budgets.append(b)
        arr = np.array([tt[s][0] for s in sorted(tt)], dtype=np.float64)
        solved = np.array([tt[s][1] for s in sorted(tt)])
        offs = np.linspace(-0.18, 0.18, arr.size) if arr.size > 1 else np.zeros(1)
        ax.scatter(x + offs[solved], arr[solved], s=12, color="0.45", alpha=0.8, zorder=2,
                   label=once("one seed (solved)") if solved.any() else None)
        ax.scatter(x + offs[~solved], arr[~solved], s=18, marker="v", facecolors="none", edgecolors="0.3",
                   zorder=2, label=once("one seed, unsolved (at the budget)") if (~solved).any() else None)
        med = float(np.median(arr))
        lo, hi = median_ci(arr)  # exact order-statistic interval; the budget ranks censored seeds last
        # too few seeds for a bounded interval (n < 6 at 95%): the bar runs to the frame's edge
        # (a tiny run's median can lie below that edge: the bar then starts at the median)
        lo = lo if math.isfinite(lo) else min(med, GYM_WINDOW * 0.8)
        hi = hi if math.isfinite(hi) else max(med, b * 1.6)
        ax.errorbar([x], [med], yerr=[[med - lo], [hi - med]], fmt="o", color="C3", capsize=4, zorder=3,
                    label=once("median over seeds, exact 95% CI"))
        if float(g) in paper:
            value, printed = paper[float(g)]
            ax.scatter([x + 0.28], [value], marker="*", s=110, color="C0", edgecolors="black", linewidths=0.5,
                       zorder=4, label=once("the paper's single run"))
            ax.annotate(f"paper: {printed}", (x + 0.28, value), xytext=(-8, -3), textcoords="offset points",
                        ha="right", va="top", fontsize="small", color="C0")
    if budgets:
        ax.axhline(max(budgets), color="0.6", linestyle="--", linewidth=0.8, zorder=1,
                   label=f"episode budget ({max(budgets):,.0f})")
    ax.set_xticks(range(len(asc)), [repr(g) for g in asc])
    ax.set_xlim(-0.5, len(asc) - 0.35)
    ax.set_xlabel("discount factor γ")
    ax.set_yscale("log")
    ax.set_ylabel("episodes until Gym's rule is met")
    ax.set_ylim(GYM_WINDOW * 0.8, max(budgets, default=GYM_WINDOW * 10) * 1.6)
    return _finish(fig, ax, "Episodes to solve against γ")


def performance_profile(scores: Sequence[float] | np.ndarray, taus: Sequence[float] | np.ndarray) -> np.ndarray:
    """The share of `scores` strictly above each tau (Agarwal et al. 2021's run-score
    distribution): non-increasing in tau; 1 below the lowest score, 0 from the highest on."""
    x = np.sort(np.asarray(scores, dtype=np.float64))
    if x.size == 0:
        raise ValueError("performance_profile needs at least one score")
    return 1.0 - np.searchsorted(x, np.asarray(taus, dtype=np.float64), side="right") / x.size


def profile_band(scores: Sequence[float] | np.ndarray, taus: Sequence[float] | np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise exact (Clopper-Pearson, stats.proportion_ci) interval of performance_profile:
    at each tau, k of n seeds above it."""
    n = len(scores)
    k = np.rint(performance_profile(scores, taus) * n).astype(int)
    cache = {int(v): proportion_ci(int(v), n, confidence) for v in np.unique(k)}
    return np.array([cache[int(v)][0] for v in k]), np.array([cache[int(v)][1] for v in k])


GAMMA_COLORS = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")  # the default cycle without its grey (C7)


def _gamma_colors(gammas: Sequence[float]) -> dict[float, str]:
    """One colour per gamma, highest first, none of them the grey of the comparison curve."""
    return {g: GAMMA_COLORS[i % len(GAMMA_COLORS)] for i, g in enumerate(sorted(gammas, reverse=True))}


REFERENCE_GAMMA = 1.0  # drawn in grey in every other gamma's panel, as the comparison the report makes
REFERENCE_STYLE: dict[str, Any] = {"color": "0.55", "linewidth": 1.0, "zorder": 2}
PROFILE_TAUS = np.linspace(0.0, float(MAX_STEPS), 4 * MAX_STEPS + 1)


def _profile_figure(run: RunData, gammas: list[float], colors: dict[float, str]) -> plt.Figure:
    """One panel per gamma: its profile and exact band, and gamma = 1's profile in grey."""
    fig, axes = _grid(len(gammas))
    scores = {g: eval_seed_means(run.evaluation(g), PROFILE_MODE) for g in gammas}
    ref = scores.get(REFERENCE_GAMMA)
    for ax, g in zip(axes, gammas):
        x = scores[g]
        prof = performance_profile(x, PROFILE_TAUS)
        lo, hi = profile_band(x, PROFILE_TAUS)
        if ref and g != REFERENCE_GAMMA:
            ax.step(PROFILE_TAUS, performance_profile(ref, PROFILE_TAUS), where="post",
                    label=f"γ = {REFERENCE_GAMMA!r}, for comparison", **REFERENCE_STYLE)
        ax.fill_between(PROFILE_TAUS, lo, hi, step="post", color=colors[g], alpha=0.2, linewidth=0,
                        label="exact 95% band (Clopper-Pearson, pointwise)")
        ax.step(PROFILE_TAUS, prof, where="post", color=colors[g], linewidth=1.5, zorder=3, label="this γ")
        ax.axvline(SOLVE_THRESHOLD, label=f"Gym's threshold ({SOLVE_THRESHOLD:g} steps)", **THRESHOLD_STYLE)
        above = int(np.sum(np.asarray(x) > SOLVE_THRESHOLD))
        ax.set_title(f"γ = {g!r}: {above} of {len(x)} seeds score above {SOLVE_THRESHOLD:g}", fontsize="medium")
        ax.set_xlabel("τ: evaluation score (mean steps over the trials)")
        ax.set_ylabel("share of seeds above τ")
    axes[0].set_xlim(0, MAX_STEPS * 1.02)
    axes[0].set_ylim(-0.02, 1.02)
    return _finish(fig, axes, f"Performance profiles of the evaluation scores ({PROFILE_MODE} mode)")


def km_curves(run: RunData, gammas: Sequence[float], confidence: float = 0.95) -> dict[float, dict[str, np.ndarray]]:
    """Per gamma with a training summary: the Kaplan-Meier curve of the episodes trained until
    Gym's rule is met (rundata.time_to_solve: a seed that never met it is censored at the
    budget), as stats.km_curve gives it (t, s, lo, hi) extended to the last censoring time
    (`end`), and the censoring times (`censored`)."""
    out = {}
    for g in gammas:
        tt = time_to_solve(run.summary(g))
        if not tt:
            continue
        times = np.array([v[0] for v in tt.values()], dtype=np.float64)
        events = np.array([v[1] for v in tt.values()], dtype=bool)
        t, s, lo, hi = km_curve(times, events, confidence)
        out[float(g)] = {"t": t, "s": s, "lo": lo, "hi": hi, "censored": np.sort(times[~events]),
                         "end": np.array(max(float(times.max()), float(t[-1])))}
    return out


def _km_figure(run: RunData, gammas: list[float], colors: dict[float, str], paper: dict[float, tuple[float, str]]) -> plt.Figure:
    """One panel per gamma: its Kaplan-Meier step curve and band, and gamma = 1's in grey."""
    curves = km_curves(run, gammas)
    shown = [g for g in gammas if g in curves]
    fig, axes = _grid(len(shown))
    left = GYM_WINDOW * 0.8  # no seed can meet the rule before GYM_WINDOW episodes: t = 0 is drawn here

    def xs(c: dict) -> np.ndarray:
        return np.append(np.maximum(c["t"], left), float(c["end"]))

    def ys(v: np.ndarray) -> np.ndarray:
        return np.append(v, v[-1])

    ref = curves.get(REFERENCE_GAMMA)
    for ax, g in zip(axes, shown):
        c = curves[g]
        n = len(time_to_solve(run.summary(g)))
        if ref is not None and g != REFERENCE_GAMMA:
            ax.step(xs(ref), ys(ref["s"]), where="post", label=f"γ = {REFERENCE_GAMMA!r}, for comparison", **REFERENCE_STYLE)
        ax.fill_between(xs(c), ys(c["lo"]), ys(c["hi"]), step="post", color=colors[g], alpha=0.2, linewidth=0,
                        label="95% pointwise band (log-log)")
        ax.step(xs(c), ys(c["s"]), where="post", color=colors[g], linewidth=1.5, zorder=3, label="Kaplan-Meier, this γ")
        if c["censored"].size:
            ax.scatter([float(c["end"])], [c["s"][-1]], marker="|", s=120, color=colors[g], zorder=4,
                       label="censored at the budget (never met the rule)")
        if g in paper:
            value, printed = paper[g]
            ax.axvline(value, color="C3", linestyle=":", linewidth=1.2, label="the paper's single run")
            ax.annotate(f"paper: {printed}", (value, 0.97), xytext=(-4, 0), textcoords="offset points", ha="right",
                        va="top", fontsize="small", color="C3")
        solved = n - c["censored"].size
        ax.set_title(f"γ = {g!r}: {solved} of {n} seeds met Gym's rule", fontsize="medium")
        ax.set_xscale("log")
        ax.set_xlabel("episodes trained (log scale)")
        ax.set_ylabel("share not yet solved")
    ends = [float(c["end"]) for c in curves.values()]
    axes[0].set_xlim(left, max(ends, default=GYM_WINDOW * 10) * 1.6)
    axes[0].set_ylim(-0.02, 1.02)
    return _finish(fig, axes, "Kaplan-Meier: episodes to Gym's rule, unsolved seeds censored at the budget")


def baseline_bins(all_returns: Sequence[np.ndarray], cap: int) -> np.ndarray:
    """Histogram edges over the range the returns take (not from 0): whole steps per bin,
    about 25 bins from the lowest return (rounded down to 5) to the cap."""
    low = min(float(r.min()) for r in all_returns)
    lo = max(0.0, math.floor(min(low, SOLVE_THRESHOLD - 5) / 5) * 5)
    width = max(1, math.ceil((cap - lo) / 25))
    return np.arange(lo, cap + width + 1, width) - 0.5  # integer returns sit mid-bin; the cap is inside the last


def baseline_returns(run: RunData, controller: str) -> np.ndarray:
    """A controller's returns.csv returns (the figure is drawn only for controllers that have them)."""
    baseline = run.baseline(controller)
    assert baseline is not None and baseline.returns is not None
    return baseline.returns


def _baseline_figure(run: RunData, controllers: list[str], cap: int | None, threshold: float | None) -> plt.Figure:
    fig, axes = _grid(len(controllers))
    all_returns = [baseline_returns(run, c) for c in controllers]
    top = cap or int(max(float(r.max()) for r in all_returns))
    bins = baseline_bins(all_returns, top)
    for ax, c, r in zip(axes, controllers, all_returns):
        ax.hist(r, bins=bins, color="C0", edgecolor="white", linewidth=0.5)  # type: ignore[arg-type]  # bin edges as an array, which matplotlib takes
        ax.axvline(r.mean(), color="C1", linewidth=1.2, label="mean of the trials")
        if threshold is not None:
            ax.axvline(threshold, label=f"Gym's threshold ({threshold:g} steps)", **THRESHOLD_STYLE)
        ax.set_title(f"{c}: mean {r.mean():.2f} over {r.size} trials", fontsize="medium")
        ax.set_xlabel("return (steps balanced)")
        ax.set_ylabel("trials")
        ax.set_xlim(bins[0] - 1, bins[-1] + 1)
    return _finish(fig, axes, "Baseline controllers")


ALGO_LABELS = {"leaderboard": "DQN, leaderboard setup", "zoo": "DQN, zoo's tuned setup", "ppo": "PPO, SB3 defaults"}


def time_bands(curves: dict, wall_ms: dict, window: int, points: int = 300) -> tuple[np.ndarray, ...]:
    """Seconds (a log-spaced grid from when every seed has finished an episode to the last
    episode's end) and the 25th/50th/75th percentile over seeds of the `window`-episode
    moving average at that time: a seed's value is that of its last finished episode, and
    a seed that stopped keeps its last value."""
    ends = {s: np.asarray(wall_ms[s], dtype=np.float64) / 1000.0 for s in curves}
    start = max(max(e[0] for e in ends.values()), 1e-3)
    stop = max(e[-1] for e in ends.values())
    grid = np.geomspace(start, max(stop, start * 1.001), points)
    vals = np.empty((len(curves), points))
    for i, s in enumerate(sorted(curves)):
        ma = moving_average(curves[s], window)
        idx = np.searchsorted(ends[s], grid, side="right") - 1
        vals[i] = ma[np.clip(idx, 0, ma.size - 1)]
    q25, q50, q75 = np.percentile(vals, [25, 50, 75], axis=0)
    return grid, q25, q50, q75


ENGINE_LABEL = "REINFORCE, this package's engine (γ = 1)"
REFERENCE_LABEL = "REINFORCE, paper-style loop (PyTorch, per step)"


def _algorithms_figure(run: RunData, leader: dict[str, LeaderRun], window: int, cap: int) -> plt.Figure:
    fig, (ax_ep, ax_t) = plt.subplots(1, 2, figsize=(PANEL_W * 2, PANEL_H * 1.45), dpi=DPI, sharey=True)
    engine = run.curves(1.0) if 1.0 in run.gammas() else None
    engine_solved = ({s: solve_episode(v) for s, v in seeds_of(run.summary(1.0)).items()} if engine else {})
    series: list[tuple[str, str, Any, Any, dict]] = [(ENGINE_LABEL, "C0", engine, None, engine_solved)]  # the engine has no per-learner wall time
    series_t: list[tuple[str, str, Any, Any, dict]] = []
    ref = leader.get(REFERENCE)
    if ref is not None:
        solved = {int(k): solve_episode(v) for k, v in ref.summary.seeds.items()}
        series.append((REFERENCE_LABEL, "C4", ref.curves, ref.wall, solved))
        series_t.append(series[-1])
    for i, c in enumerate(ALGO_LABELS):
        if c in leader:
            solved = {int(k): solve_episode(v) for k, v in leader[c].summary.seeds.items()}
            series.append((ALGO_LABELS[c], f"C{i + 1}", leader[c].curves, leader[c].wall, solved))
            series_t.append(series[-1])

    def named(label: str, curves: dict) -> str:
        return f"{label} ({len(curves)} seed{'s' if len(curves) != 1 else ''})"
    for label, color, curves, _, solved in series:
        if not curves:
            continue
        ep, q25, q50, q75 = seed_bands(curves, window)
        end = band_end(curves, solved)
        ax_ep.fill_between(ep[:end], q25[:end], q75[:end], color=color, alpha=0.18, linewidth=0)
        ax_ep.plot(ep[:end], q50[:end], color=color, linewidth=1.2, label=named(label, curves))
    for label, color, curves, wall, solved in series_t:
        t, q25, q50, q75 = time_bands(curves, wall, window)
        ax_t.fill_between(t, q25, q75, color=color, alpha=0.18, linewidth=0)
        ax_t.plot(t, q50, color=color, linewidth=1.2, label=named(label, curves))
    for ax, xlabel in ((ax_ep, "training episode (log scale)"), (ax_t, "wall time since the run started (s, log scale)")):
        ax.set_xscale("log")
        _threshold(ax, label=ax is ax_ep)
        ax.set_xlabel(xlabel)
        ax.tick_params(labelleft=True)
        _ylim(ax, cap)
    ax_ep.set_ylabel("steps balanced")
    ax_ep.set_title("against episodes", fontsize="medium")
    ax_t.set_title("against wall time (the engine trains its seeds batched: no per-seed time)", fontsize="small")
    return _finish(fig, [ax_ep, ax_t], "REINFORCE beside DQN and PPO (stable-baselines3)")


# one colour per verdict, colour-blind safe (Okabe-Ito) and in the order of formats.SCORE_VERDICTS
VERDICT_COLORS: dict[str, str] = {formats.Label.CONFIRMED: "#009E73", formats.Label.CONSISTENT: "#56B4E9",
                  formats.Label.CONTRADICTED: "#D55E00", formats.Label.UNDETERMINED: "#F0E442",
                  formats.Label.UNTESTABLE: "#CC79A7", formats.Label.NOT_TESTED: "#DDDDDD"}


def _sensitivity_figure(scores: formats.SensitivityScores) -> plt.Figure:
    """Heat map: rows cell / rule, columns claims, colour the verdict."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    rows = [(c.name, r) for c in scores.cells for r in c.rules]
    codes = np.array([[formats.SCORE_VERDICTS.index(v.verdict) for v in r.verdicts] for _, r in rows])
    fig, ax = plt.subplots(figsize=(PANEL_W * 2, 1.6 + 0.22 * len(rows)), dpi=DPI)
    ax.imshow(codes, cmap=ListedColormap([VERDICT_COLORS[v] for v in formats.SCORE_VERDICTS]),
              vmin=-0.5, vmax=len(formats.SCORE_VERDICTS) - 0.5, aspect="auto", interpolation="nearest")
    ax.set_xticks(range(len(scores.claims)), scores.claims, rotation=30, ha="right", fontsize="small")
    ax.set_yticks(range(len(rows)), [f"{n} / {r.rule}" for n, r in rows], fontsize="small")
    # a line between cells, so each cell's rules read as one block
    for i in range(1, len(rows)):
        if rows[i][0] != rows[i - 1][0]:
            ax.axhline(i - 0.5, color="white", linewidth=2)
    used = [v for v in formats.SCORE_VERDICTS if (codes == formats.SCORE_VERDICTS.index(v)).any()]
    ax.legend(handles=[Patch(facecolor=VERDICT_COLORS[v], edgecolor="0.5", label=v) for v in used],
              loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", title="verdict")
    ax.set_title("Verdicts per training cell and stop rule")
    fig.tight_layout()
    return fig
