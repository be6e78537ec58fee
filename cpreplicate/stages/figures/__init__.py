"""Figures 4 and 5 of the paper, and the figures beyond it, as PNG and PDF.

Deterministic: matplotlib's default style (whatever matplotlibrc says), fixed sizes and
dpi, and no timestamps or software tags in the files, so the same data give the same bytes.
Beside the figures, manifest.json (cpreplicate.dataio.formats.FigureManifest) lists what was
written with titles and captions, and what was not and why: the report reads it, so the
report never imports this module (nor matplotlib). The data are read through
cpreplicate.dataio.rundata, as the report reads them.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cpreplicate.analysis.loading import load_published
from cpreplicate.dataio import formats
from cpreplicate.dataio.config import CONTROLLER_NAMES, gamma_dirname, Params
from cpreplicate.dataio.files import write_bytes_atomic, write_csv_atomic
from cpreplicate.dataio.rundata import (
    budget,
    episodes_to_solve,
    eval_seed_means,
    expected_configs,
    missing_inputs,
    MissingInput,
    read_leader,
    refuse_partial,
    REPRESENTATIVE_RULE,
    representative_seed,
    RunData,
    solved_share,
)
from cpreplicate.errors import BadInput
from cpreplicate.stages.figures.panels import (
    _algorithms_figure,
    _band_panels,
    _baseline_figure,
    _curve_panels,
    _gamma_colors,
    _km_figure,
    _profile_figure,
    _sensitivity_figure,
    _solve_figure,
    ALGO_LABELS,
    CURVE_STEP,
    DPI,
    HIGH_GAMMA,
    km_curves,
    moving_average,
    PANEL_W,
    performance_profile,
    profile_band,
    PROFILE_MODE,
    published_runs,
    seed_bands,
    SOLVED_PLOT,
    SOLVED_STEP,
)
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD


__all__ = ["render_figures", "figure_catalog", "representative_seed", "moving_average", "HIGH_GAMMA",
           "performance_profile", "profile_band", "km_curves", "PROFILE_MODE"]


PNG_METADATA = {"Software": None}
PDF_METADATA = {"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None}


def figure_catalog(window: int = 10) -> list[dict]:
    """Names, titles and captions of every figure render_figures may write."""
    rep = (f"One representative seed per gamma, the median seed: {REPRESENTATIVE_RULE}; "
           "the seed is named in each panel's title.")
    rule = (f"The dashed line is Gym's threshold ({SOLVE_THRESHOLD:g} steps); a red dot marks where a seed meets "
            f"Gym's rule (its last {GYM_WINDOW} episodes average at least {SOLVE_THRESHOLD:g}).")
    band = (f"Each seed's {window}-episode moving average (grey) runs to that seed's stop; the median over seeds "
            "and the interquartile band (a seed that stopped keeps its last value) are drawn to the last episode "
            f"at which a seed met Gym's rule. {rule} Episodes on a log scale; panels share their axes.")
    return [
        {"name": "figure4", "title": "Learning curves, high discount factors (the paper's Figure 4)",
         "caption": f"Steps per training episode (blue) and their {window}-episode simple moving average "
                    f"(orange), one panel per gamma >= {HIGH_GAMMA:g}; panels share their axes. {rule} {rep}"},
        {"name": "figure5", "title": "Learning curves, low discount factors (the paper's Figure 5)",
         "caption": f"As the paper's Figure 4, for gamma < {HIGH_GAMMA:g}. {rep}"},
        {"name": "figure4-all-seeds", "title": "Learning curves over all seeds, high discount factors",
         "caption": f"Beyond the paper: the panels of the paper's Figure 4 over all seeds. {band}"},
        {"name": "figure5-all-seeds", "title": "Learning curves over all seeds, low discount factors",
         "caption": f"Beyond the paper: the panels of the paper's Figure 5 over all seeds. {band}"},
        {"name": "episodes-to-solve", "title": "Episodes to solve against gamma",
         "caption": "Beyond the paper: per seed, the episodes trained until Gym's rule is met (points; unsolved or "
                    "diverged seeds as open triangles at the episode budget, where they are censored), their median "
                    "with its exact 95% order-statistic CI (distribution-free; censored seeds rank last), and the "
                    "paper's single run (star; its number from paper/published.yaml). Log scale: the counts span two "
                    "decades."},
        {"name": "performance-profile", "title": "Performance profiles of the evaluation scores",
         "caption": f"Beyond the paper (Agarwal et al. 2021): for each gamma, the share of seeds whose evaluation score "
                    f"(the mean return over its evaluation trials, {PROFILE_MODE} mode) exceeds tau, as tau sweeps 0 to "
                    f"the episode cap ({MAX_STEPS} steps; no score exceeds it), with its exact pointwise 95% "
                    "Clopper-Pearson band (a bootstrap band of a share of 20 seeds under-covers); one panel per "
                    "gamma, gamma = 1's profile in grey for comparison; panels share their axes. A curve above "
                    "another at every tau dominates it. The scores are bimodal: each curve steps down near 10 "
                    "steps (seeds whose policy never balances) and again near the cap."},
        {"name": "km-episodes", "title": "Kaplan-Meier curves of the episodes to Gym's rule",
         "caption": "Beyond the paper: for each gamma, the Kaplan-Meier estimate of the share of seeds that have not "
                    "yet met Gym's rule after a number of training episodes (episodes trained, as in the "
                    "episodes-to-solve figure), with its pointwise 95% log-log band (before the first seed meets "
                    "it, where that band is undefined, the exact Clopper-Pearson bound of n of n still unsolved); "
                    "a seed that never met it (or "
                    "diverged) is right-censored at its episode budget (marked |), so no number stands in for it. "
                    "One panel per gamma, gamma = 1's curve in grey for comparison; panels share their axes; "
                    "episodes on a log scale, as in the episodes-to-solve figure. The dotted line is the paper's "
                    "single run (its number from paper/published.yaml)."},
        {"name": "baseline-returns", "title": "Baseline controllers' returns",
         "caption": "Beyond the paper: histogram of the returns of every baseline controller's trials, on the range "
                    "the returns take (panels share their axes), with the mean and Gym's threshold."},
        {"name": "algorithms", "title": "REINFORCE beside the Gym leaderboard's DQN, zoo's DQN and PPO",
         "caption": f"Section 4.2 re-run. Median over seeds of the {window}-episode moving average of steps per "
                    "training episode, with the interquartile band, against episodes (left) and against wall time "
                    "on this machine (right). Two REINFORCE loops appear: this package's engine (the gamma = 1 run "
                    "of the figures above; it trains its seeds batched and has no per-learner time, so it is on the "
                    "left only) and the paper-style loop (PyTorch, one forward pass and one Gym step at a time, as "
                    "the paper's code and SB3 run; the leader stage runs it to Gym's rule). A run stops at Gym's rule "
                    "or at its budget and keeps its last value after that; on the left the bands end at the last "
                    "episode a seed met the rule. Both axes are logarithmic."},
        {"name": "sensitivity", "title": "Which choices explain the paper: verdicts per cell and stop rule",
         "caption": "The sensitivity study (data/sensitivity/scores.json): one row per training cell and stop rule, "
                    "one column per claim of the paper; the colour is the claim's verdict under that cell and rule "
                    "(not run: the cell was not trained at the gammas the claim needs)."},
    ]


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


def write_plot_data(run: RunData, gammas: list[float], window: int, plots_dir: Path) -> list[Path]:
    """data/plots/gamma-G.csv: the all-seeds learning curve as DVC plots reads it
    (`dvc plots show`: x episode, y median_sma), every CURVE_STEP-th episode and the last
    (the whole curve would make an HTML page of megabytes); data/plots/solved.csv: per gamma, the share
    of seeds that met Gym's rule within each multiple of SOLVED_STEP episodes trained
    (rundata.solved_share). dvc.yaml's top-level plots overlay the gammas."""
    written = []
    for g in gammas:
        curves = run.curves(g)
        assert curves is not None  # the gammas with curves
        ep, q25, q50, q75 = seed_bands(curves, window)
        keep = (ep % CURVE_STEP == 0) | (ep == ep[-1])  # a moving average of `window`: every 10th episode shows it all
        rows = ((int(e), f"{a:.4f}", f"{b:.4f}", f"{c:.4f}") for e, a, b, c in zip(ep[keep], q50[keep], q25[keep], q75[keep]))
        written.append(write_csv_atomic(plots_dir / f"{gamma_dirname(g)}.csv", ["episode", "median_sma", "q25_sma", "q75_sma"], rows))
    summaries = {g: s for g in gammas if (s := run.summary(g)) is not None}
    if summaries:  # solved.csv: share of seeds that met Gym's rule by each episode, a column per gamma
        top = int(max(budget(s) for s in summaries.values()))
        at = list(range(0, top + 1, SOLVED_STEP)) + ([top] if top % SOLVED_STEP else [])
        shares = {g: solved_share(s, at) for g, s in summaries.items()}
        solved_rows = ([a, *(f"{shares[g][i]:.4f}" for g in summaries)] for i, a in enumerate(at))
        written.append(write_csv_atomic(plots_dir / SOLVED_PLOT, ["episode", *map(gamma_dirname, summaries)], solved_rows))
    return written


def present_gammas(data_dir: Path, gammas: Sequence[float]) -> list[float]:
    """Of `gammas`, those with learning curves under data_dir (train/gamma-G/curves.csv),
    in the order given."""
    run = RunData(Path(data_dir))
    have = set(run.gammas())
    return [float(g) for g in gammas if float(g) in have and run.curves(float(g))]


def needed_inputs(data_dir: Path, gammas: Sequence[float], params: Params) -> list[MissingInput]:
    """What the figures need that is absent: each gamma's training run and evaluation, each
    of baseline.controllers' returns, each leader configuration's run and the sensitivity
    study's scores under data_dir, and the published numbers (report.published)."""
    missing = missing_inputs(data_dir, gammas, controllers=params.baseline.controllers,
                             leader_configs=expected_configs(params), evaluations=True, sensitivity=True)
    published = Path(params.report.published)
    if not published.is_file():  # the paper's numbers the figures mark (report.published)
        missing.append(MissingInput("no published numbers", published))
    return missing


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
                   if (b := run.baseline(c)) is not None and b.returns is not None]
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
            published_path = Path(params.report.published)
            paper = published_runs(load_published(published_path) if published_path.is_file() else None)
            written += _save(_solve_figure(run, [g for g in have if run.summary(g)], paper), out_dir, "episodes-to-solve",
                             entries, catalog)
        else:
            skipped["episodes-to-solve"] = skipped["km-episodes"] = "no training summaries"
        colors = _gamma_colors(have)
        evaluated = [g for g in have if eval_seed_means(run.evaluation(g), PROFILE_MODE)]
        if evaluated:
            written += _save(_profile_figure(run, evaluated, colors), out_dir, "performance-profile", entries, catalog)
        else:
            skipped["performance-profile"] = f"no evaluations ({PROFILE_MODE} mode)"
        if "episodes-to-solve" in entries:
            written += _save(_km_figure(run, [g for g in have if run.summary(g)], colors, paper), out_dir, "km-episodes",
                             entries, catalog)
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
