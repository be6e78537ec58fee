"""Figures 4 and 5 of the paper, and the figures beyond it, as PNG and PDF.

Deterministic: matplotlib's default style (whatever matplotlibrc says), fixed sizes and
dpi, and no timestamps or software tags in the files, so the same data give the same bytes.
Beside the figures, manifest.json (cpreplicate.formats.FigureManifest) lists what was
written with titles and captions, and what was not and why: the report reads it, so the
report never imports this module (nor matplotlib). The data are read through
cpreplicate.rundata, as the report reads them.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cpreplicate import formats  # noqa: E402
from cpreplicate.cartpole import MAX_STEPS, SOLVE_THRESHOLD  # noqa: E402
from cpreplicate.config import CONTROLLER_NAMES, Params, gamma_dirname  # noqa: E402
from cpreplicate.errors import BadInput  # noqa: E402
from cpreplicate.files import write_bytes_atomic, write_csv_atomic  # noqa: E402
from cpreplicate.leaderdata import REFERENCE, LeaderRun, expected_configs, read_leader  # noqa: E402
from cpreplicate.rundata import (  # noqa: E402
    REPRESENTATIVE_RULE,
    MissingInput,
    RunData,
    episodes_to_solve,
    missing_inputs,
    refuse_partial,
    representative_seed,
    solved_map,
)
from cpreplicate.stats import bootstrap_ci, trailing_means  # noqa: E402

__all__ = ["render_figures", "figure_catalog", "representative_seed", "moving_average", "HIGH_GAMMA"]

DPI = 150
PANEL_W, PANEL_H = 5.0, 3.2  # inches per panel
HIGH_GAMMA = 0.5  # Figure 4 shows gammas >= this; Figure 5 the ones below
PNG_METADATA = {"Software": None}
PDF_METADATA = {"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None}


def moving_average(steps: Sequence[float], window: int) -> np.ndarray:
    """Simple moving average of the last `window` episodes (fewer for the first ones)."""
    return trailing_means(steps, window)


def figure_catalog(window: int = 10) -> list[dict]:
    """Names, titles and captions of every figure render_figures may write."""
    rep = (f"One representative seed per gamma, the median seed: {REPRESENTATIVE_RULE}; "
           "the seed is named in each panel's title.")
    band = (f"Median over seeds of the {window}-episode moving average, with the interquartile band; "
            "a seed that stopped training keeps its last moving-average value.")
    return [
        {"name": "figure4", "title": "Learning curves, high discount factors (the paper's Figure 4)",
         "caption": f"Steps per training episode (blue) and their {window}-episode simple moving average "
                    f"(orange), one panel per gamma >= {HIGH_GAMMA:g}. {rep}"},
        {"name": "figure5", "title": "Learning curves, low discount factors (the paper's Figure 5)",
         "caption": f"As the paper's Figure 4, for gamma < {HIGH_GAMMA:g}. {rep}"},
        {"name": "figure4-all-seeds", "title": "Learning curves over all seeds, high discount factors",
         "caption": f"Beyond the paper: the panels of the paper's Figure 4 over all seeds. {band}"},
        {"name": "figure5-all-seeds", "title": "Learning curves over all seeds, low discount factors",
         "caption": f"Beyond the paper: the panels of the paper's Figure 5 over all seeds. {band}"},
        {"name": "episodes-to-solve", "title": "Episodes to solve against gamma",
         "caption": "Beyond the paper: Gym episodes before solve per seed (points; unsolved or diverged seeds as "
                    "open triangles at the episode budget) and their median with a 95% bootstrap CI of the median."},
        {"name": "baseline-returns", "title": "Baseline controllers' returns",
         "caption": "Beyond the paper: histogram of the returns of every baseline controller's trials."},
        {"name": "algorithms", "title": "REINFORCE beside the Gym leaderboard's DQN, zoo's DQN and PPO",
         "caption": f"Section 4.2 re-run. Median over seeds of the {window}-episode moving average of steps per "
                    "training episode, with the interquartile band, against episodes (left; REINFORCE is the "
                    "engine's gamma = 1 run) and against wall time on this machine (right; REINFORCE is the "
                    "paper-style per-step loop run to Gym's rule, the engine trains its seeds batched and has no "
                    "per-learner time). A run stops at Gym's rule or at its budget and keeps its last value "
                    "after that; both axes are logarithmic."},
        {"name": "sensitivity", "title": "Which choices explain the paper: verdicts per cell and stop rule",
         "caption": "The sensitivity study (data/sensitivity/scores.json): one row per training cell and stop rule, "
                    "one column per claim of the paper; the colour is the claim's verdict under that cell and rule "
                    "(not run: the cell was not trained at the gammas the claim needs)."},
    ]


def _grid(n: int) -> tuple[plt.Figure, list[plt.Axes]]:
    ncols = 1 if n == 1 else 2
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(PANEL_W * ncols, PANEL_H * nrows), dpi=DPI, squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.remove()
    return fig, flat[:n]


def _ylim(ax: plt.Axes, cap: int | None) -> None:
    if cap:
        ax.set_ylim(0, cap * 1.025)


def width_fraction(fig: plt.Figure) -> float:
    """The figure's width as a share of a two-panel figure's, so every figure keeps one
    scale in print (the report sizes it so)."""
    return round(max(0.3, min(1.0, float(fig.get_size_inches()[0]) / (2 * PANEL_W))), 4)


def _save(fig: plt.Figure, out_dir: Path, name: str, entries: dict[str, formats.FigureEntry], catalog: dict[str, dict]) -> list[Path]:
    paths = []
    for ext, meta in (("png", PNG_METADATA), ("pdf", PDF_METADATA)):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=DPI, metadata=meta)
        paths.append(write_bytes_atomic(out_dir / f"{name}.{ext}", buf.getvalue()))
    entries[name] = formats.FigureEntry(name=name, title=catalog[name]["title"], caption=catalog[name]["caption"],
                                  png=f"{name}.png", pdf=f"{name}.pdf", width_fraction=width_fraction(fig))
    plt.close(fig)
    return paths


def _finish(fig: plt.Figure, ax: plt.Axes, title: str) -> plt.Figure:
    """Suptitle, and one legend below the panels so it never hides a curve."""
    handles, labels = ax.get_legend_handles_labels()
    fig.suptitle(title)
    h = fig.get_size_inches()[1]
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    fig.tight_layout(rect=(0, 0.35 / h, 1, 1))
    return fig


def _curve_panels(run: RunData, gammas: list[float], window: int, cap: int | None, title: str) -> plt.Figure:
    fig, axes = _grid(len(gammas))
    for ax, g in zip(axes, gammas):
        curves = run.curves(g) or {}
        seed = representative_seed(solved_map(run.summary(g)), list(curves))
        steps = curves[seed]
        ep = np.arange(1, steps.size + 1)
        ax.plot(ep, steps, color="C0", linewidth=0.6, label="steps per episode")
        ax.plot(ep, moving_average(steps, window), color="C1", linewidth=1.2,
                label=f"{window}-episode moving average")
        ax.set_title(f"γ = {g!r} (seed {seed}, the median of {len(curves)})")
        ax.set_xlabel("episode")
        ax.set_ylabel("steps balanced")
        _ylim(ax, cap)
    return _finish(fig, axes[0], title)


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


def write_plot_data(run: RunData, gammas: list[float], window: int, plots_dir: Path) -> list[Path]:
    """data/plots/gamma-G.csv: the all-seeds learning curve as DVC plots reads it
    (`dvc plots show`: x episode, y median_sma)."""
    written = []
    for g in gammas:
        ep, q25, q50, q75 = seed_bands(run.curves(g), window)
        rows = ((int(e), f"{a:.4f}", f"{b:.4f}", f"{c:.4f}") for e, a, b, c in zip(ep, q50, q25, q75))
        written.append(write_csv_atomic(plots_dir / f"{gamma_dirname(g)}.csv", ["episode", "median_sma", "q25_sma", "q75_sma"], rows))
    return written


def _band_panels(run: RunData, gammas: list[float], window: int, cap: int | None, title: str) -> plt.Figure:
    fig, axes = _grid(len(gammas))
    for ax, g in zip(axes, gammas):
        curves = run.curves(g) or {}
        ep, q25, q50, q75 = seed_bands(curves, window)
        ax.fill_between(ep, q25, q75, color="C1", alpha=0.3, linewidth=0, label="interquartile range")
        ax.plot(ep, q50, color="C1", linewidth=1.2, label=f"median {window}-episode moving average")
        ax.set_title(f"γ = {g!r} ({len(curves)} seeds)")
        ax.set_xlabel("episode")
        ax.set_ylabel("steps balanced")
        _ylim(ax, cap)
    return _finish(fig, axes[0], title)


def _solve_figure(run: RunData, gammas: list[float]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(PANEL_W * 1.4, PANEL_H * 1.2), dpi=DPI)
    asc = sorted(gammas)
    budgets = []
    shown: set[str] = set()

    def once(label: str) -> str | None:  # each legend entry once
        if label in shown:
            return None
        shown.add(label)
        return label
    for x, g in enumerate(asc):
        vals, b = episodes_to_solve(run.summary(g))
        if not vals:
            continue
        budgets.append(b)
        arr = np.array([vals[s] for s in sorted(vals)], dtype=np.float64)
        offs = np.linspace(-0.15, 0.15, arr.size) if arr.size > 1 else np.zeros(1)
        solved = arr < b
        ax.scatter(x + offs[solved], arr[solved], s=12, color="0.5", zorder=2,
                   label=once("seed (solved)") if solved.any() else None)
        ax.scatter(x + offs[~solved], arr[~solved], s=18, marker="v", facecolors="none", edgecolors="0.3",
                   zorder=2, label=once("seed (unsolved, at budget)") if (~solved).any() else None)
        med = float(np.median(arr))
        lo, hi = bootstrap_ci(arr, "median")
        ax.errorbar([x], [med], yerr=[[med - lo], [hi - med]], fmt="o", color="C3", capsize=4, zorder=3,
                    label=once("median, 95% CI"))
    if budgets:
        ax.axhline(max(budgets), color="0.6", linestyle="--", linewidth=0.8, zorder=1)
    ax.set_xticks(range(len(asc)), [repr(g) for g in asc])
    ax.set_xlabel("discount factor γ")
    ax.set_ylabel("episodes before solve (Gym rule)")
    ax.set_ylim(bottom=0)
    return _finish(fig, ax, "Episodes to solve against γ")


def _baseline_figure(run: RunData, controllers: list[str], cap: int | None, threshold: float | None) -> plt.Figure:
    fig, axes = _grid(len(controllers))
    all_returns = [run.baseline(c).returns for c in controllers]
    top = cap or max(float(r.max()) for r in all_returns)
    bins = np.linspace(0, top, 21)
    for ax, c, r in zip(axes, controllers, all_returns):
        ax.hist(r, bins=bins, color="C0", edgecolor="white", linewidth=0.5)
        if threshold is not None:
            ax.axvline(threshold, color="C3", linestyle="--", linewidth=0.8, label="Gym solved threshold")
            ax.legend(loc="upper left", fontsize="small")
        ax.set_title(f"{c}: mean {r.mean():.2f} over {r.size} trials")
        ax.set_xlabel("return (steps balanced)")
        ax.set_ylabel("trials")
        ax.set_xlim(0, top * 1.025)
    fig.suptitle("Baseline controllers")
    fig.tight_layout()
    return fig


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


def _algorithms_figure(run: RunData, leader: dict[str, LeaderRun], window: int, cap: int) -> plt.Figure:
    fig, (ax_ep, ax_t) = plt.subplots(1, 2, figsize=(PANEL_W * 2, PANEL_H * 1.3), dpi=DPI)
    reinforce = run.curves(1.0) if 1.0 in run.gammas() else None
    series = [("REINFORCE", "C0", reinforce, None)]
    ref = leader.get(REFERENCE)
    series_t = [("REINFORCE", "C0", ref.curves, ref.wall)] if ref is not None else []
    for i, c in enumerate(ALGO_LABELS):
        if c in leader:
            series.append((ALGO_LABELS[c], f"C{i + 1}", leader[c].curves, None))
            series_t.append((ALGO_LABELS[c], f"C{i + 1}", leader[c].curves, leader[c].wall))
    for label, color, curves, _ in series:
        if not curves:
            continue
        ep, q25, q50, q75 = seed_bands(curves, window)
        ax_ep.fill_between(ep, q25, q75, color=color, alpha=0.2, linewidth=0)
        ax_ep.plot(ep, q50, color=color, linewidth=1.2, label=f"{label} ({len(curves)} seed{'s' if len(curves) != 1 else ''})")
    for label, color, curves, wall in series_t:
        t, q25, q50, q75 = time_bands(curves, wall, window)
        ax_t.fill_between(t, q25, q75, color=color, alpha=0.2, linewidth=0)
        ax_t.plot(t, q50, color=color, linewidth=1.2, label=f"{label} ({len(curves)} seed{'s' if len(curves) != 1 else ''})")
    for ax, xlabel in ((ax_ep, "training episode"), (ax_t, "wall time since the run started (s)")):
        ax.set_xscale("log")
        ax.axhline(SOLVE_THRESHOLD, color="0.6", linestyle="--", linewidth=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("steps balanced")
        ax.legend(loc="upper left", fontsize="x-small")
        _ylim(ax, cap)
    ax_ep.set_title("against episodes")
    ax_t.set_title("against wall time")
    fig.suptitle("REINFORCE beside DQN and PPO (stable-baselines3)")
    fig.tight_layout()
    return fig


# one colour per verdict, colour-blind safe (Okabe-Ito) and in the order of formats.SCORE_VERDICTS
VERDICT_COLORS = {formats.Label.REPRODUCED: "#009E73", formats.Label.NOT_REPRODUCED: "#D55E00",
                  formats.Label.INCONCLUSIVE: "#F0E442", formats.Label.CONSISTENT: "#56B4E9",
                  formats.Label.INCONSISTENT: "#CC79A7", formats.Label.NOT_RUN: "#DDDDDD"}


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


def present_gammas(data_dir: Path, gammas: Sequence[float]) -> list[float]:
    """Of `gammas`, those with learning curves under data_dir (train/gamma-G/curves.csv),
    in the order given."""
    run = RunData(Path(data_dir))
    have = set(run.gammas())
    return [float(g) for g in gammas if float(g) in have and run.curves(float(g))]


def needed_inputs(data_dir: Path, gammas: Sequence[float], params: Params) -> list[MissingInput]:
    """What the figures need that data_dir lacks: each gamma's training run, each of
    baseline.controllers' returns, each leader configuration's run and the sensitivity
    study's scores."""
    return missing_inputs(data_dir, gammas, controllers=params.baseline.controllers,
                          leader_configs=expected_configs(params),
                          sensitivity=True)


def render_figures(
    data_dir: Path = Path("data"),
    out_dir: Path = Path("paper/figures"),
    window: int = 10,
    gammas: list[float] | None = None,
    plots_dir: Path | None = None,
    *,
    params: Params | None = None,
    allow_partial: bool = False,
) -> list[Path]:
    """Render every figure the data allow into out_dir as <name>.png and <name>.pdf, list
    them in out_dir/manifest.json, and write the all-seeds learning curves as CSV into
    plots_dir (None: no CSV; nothing is ever written into data_dir).

    gammas: draw these (each must have data/train/gamma-<G>/curves.csv); default: params'
    train.gammas. Every input the figures need (`needed_inputs`: params' gammas, baseline
    controllers and leader configurations, the sensitivity scores) must be present, or
    BadInput names what is missing and nothing is written; with allow_partial, the figures
    the data present allow are drawn (the gammas present of train.gammas) and the manifest
    says what was not. params: default the built-in ones.
    Returns the written paths (the manifest last)."""
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    if window < 1:
        raise BadInput(f"window: must be >= 1 (got {window})")
    params = params if params is not None else Params()
    run = RunData(data_dir)
    have = [g for g in run.gammas() if run.curves(g)]
    if gammas is not None:
        for g in gammas:
            if float(g) not in have:
                raise BadInput(f"{data_dir / 'train' / gamma_dirname(g) / 'curves.csv'}: not found")
    wanted = [float(g) for g in (gammas if gammas is not None else params.train.gammas)]
    if not allow_partial:
        refuse_partial("figures", needed_inputs(data_dir, wanted, params), "the figures")
    have = sorted({g for g in wanted if g in have}, reverse=True)
    controllers = [c for c in list(CONTROLLER_NAMES) + sorted(set(run.controllers()) - set(CONTROLLER_NAMES))
                   if run.baseline(c) is not None and run.baseline(c).returns is not None]
    if not have and not controllers:
        raise BadInput(f"{data_dir}: no learning curves (train/gamma-*/curves.csv) or baseline returns to plot")
    cap, threshold = MAX_STEPS, SOLVE_THRESHOLD
    catalog = {f["name"]: f for f in figure_catalog(window)}
    entries: dict[str, formats.FigureEntry] = {}
    skipped: dict[str, str] = {}

    written: list[Path] = []
    high = [g for g in have if g >= HIGH_GAMMA]
    low = [g for g in have if g < HIGH_GAMMA]
    with plt.style.context("default"):
        plt.rcParams["svg.hashsalt"] = "cpreplicate"
        for name, sel, label, rel in (("figure4", high, "high", ">="), ("figure5", low, "low", "<")):
            if not sel:
                skipped[name] = skipped[f"{name}-all-seeds"] = f"no gamma {rel} {HIGH_GAMMA:g} with learning curves"
                continue
            written += _save(_curve_panels(run, sel, window, cap, f"REINFORCE learning curves, {label} γ"),
                             out_dir, name, entries, catalog)
            written += _save(_band_panels(run, sel, window, cap, f"REINFORCE learning curves over seeds, {label} γ"),
                             out_dir, f"{name}-all-seeds", entries, catalog)
        if any(episodes_to_solve(run.summary(g))[0] for g in have):
            written += _save(_solve_figure(run, [g for g in have if run.summary(g)]), out_dir, "episodes-to-solve",
                             entries, catalog)
        else:
            skipped["episodes-to-solve"] = "no training summaries"
        if controllers:
            written += _save(_baseline_figure(run, controllers, cap, threshold), out_dir, "baseline-returns",
                             entries, catalog)
        else:
            skipped["baseline-returns"] = "no baseline returns"
        leader = read_leader(data_dir)
        if any(c in leader for c in ALGO_LABELS):
            written += _save(_algorithms_figure(run, leader, window, cap), out_dir, "algorithms", entries, catalog)
        else:
            skipped["algorithms"] = "no leader runs (data/leader/<config>/)"
        # the sensitivity study is optional: without its scores the heat map is simply not part of the figures
        scores_path = data_dir / formats.SENSITIVITY_DIR / formats.SCORES_NAME
        if scores_path.is_file():
            written += _save(_sensitivity_figure(formats.load(formats.SensitivityScores, scores_path)), out_dir, "sensitivity",
                             entries, catalog)
    # after the figures: a run that fails drawing leaves no CSV in a directory it created
    if plots_dir is not None:
        written += write_plot_data(run, have, window, Path(plots_dir))
    manifest = formats.FigureManifest(
        figures=[entries[n] for n in catalog if n in entries],
        not_rendered=[formats.FigureSkipped(name=n, reason=skipped[n]) for n in catalog if n in skipped],
    )
    written.append(formats.write(out_dir / formats.MANIFEST_NAME, manifest))
    return written
