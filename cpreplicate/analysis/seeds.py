"""The per-gamma seed tables the report shows beside the verdicts: what each seed did in
training, how its final policy evaluates, and its fate (learned, collapsed, never learned);
and the per-gamma IQM and probability-of-improvement table of the evaluation scores
(Agarwal et al. 2021)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

from cpreplicate.dataio import rundata
from cpreplicate.dataio.config import EvalMode
from cpreplicate.analysis.verdict import COLLAPSE_STEPS, NEVER_BALANCES_MAX_MEAN
from cpreplicate.analysis.prose import fmt, fmt_ci
from cpreplicate.analysis.stats import iqm_ci, probability_of_improvement, proportion_ci, stratified_iqm_ci

Fate = Literal["learned", "collapsed", "never learned", "not evaluated"]


@dataclass(frozen=True)
class SeedRow:
    seed: int
    episodes: int
    solved_gym: int | None
    first_perfect: int | None
    max_trailing: float
    final_sample: float | None
    final_greedy: float | None
    stopped: str
    fate: Fate


def seed_fate(final: float | None, max_trailing: float) -> Fate:
    """collapsed: the final policy lasts under COLLAPSE_STEPS steps although the trailing
    Gym-window mean once exceeded NEVER_BALANCES_MAX_MEAN; never learned: under it and never
    above; learned otherwise."""
    if final is None:
        return "not evaluated"
    if final < COLLAPSE_STEPS:
        return "collapsed" if max_trailing > NEVER_BALANCES_MAX_MEAN else "never learned"
    return "learned"


def seed_rows(run: rundata.RunData, gamma: float) -> list[SeedRow]:
    summary = run.summary(gamma)
    if summary is None:
        return []
    curves = run.curves(gamma) or {}
    ev = run.evaluation(gamma)
    sample, greedy = rundata.eval_per_seed(ev, "sample"), rundata.eval_per_seed(ev, "greedy")
    rows = []
    for s, v in rundata.seeds_of(summary).items():
        mt = rundata.max_trailing_mean(curves[s]) if s in curves else math.nan
        fs = sample[s].mean if s in sample else None
        fg = greedy[s].mean if s in greedy else None
        rows.append(SeedRow(s, v.episodes, v.solved_gym if rundata.is_solved(v) else None, v.first_perfect, mt, fs, fg,
                            v.stopped, seed_fate(fs, mt)))
    return rows


def fate_shares(rows: Sequence[SeedRow], confidence: float) -> dict[Fate, tuple[int, int, tuple[float, float]]]:
    """fate -> (k, n, Clopper-Pearson CI) over the evaluated seeds."""
    known = [r for r in rows if r.fate != "not evaluated"]
    n = len(known)
    out: dict[Fate, tuple[int, int, tuple[float, float]]] = {}
    fates: tuple[Fate, ...] = ("collapsed", "never learned")
    for fate in fates:
        k = sum(r.fate == fate for r in known)
        out[fate] = (k, n, proportion_ci(k, n, confidence) if n else (math.nan, math.nan))
    return out


# --- IQM and probability of improvement per gamma -------------------------------------------

Interval = tuple[float, float, float]  # (estimate, lo, hi)


@dataclass(frozen=True)
class IqmRow:
    """One gamma's evaluation scores (per seed, the mean over its evaluation trials): their
    IQM with its BCa interval, and the probability of improvement P(X_gamma > X_other) over
    the reference gamma and over the adjacent higher gamma, each with its BCa interval.
    gamma None: every gamma's seeds pooled (the IQM's interval a stratified bootstrap); n 0:
    no evaluation (every interval None)."""

    gamma: float | None
    n: int
    iqm: Interval | None
    vs_reference: Interval | None  # None for the reference itself
    adjacent: float | None  # the next higher gamma of the table
    vs_adjacent: Interval | None


def iqm_table(run: rundata.RunData, gammas: Sequence[float] | None = None, *, mode: EvalMode = "sample",
              reference: float = 1.0, confidence: float = 0.95, pooled: bool = True) -> list[IqmRow]:
    """Per gamma (highest first; default every gamma of the run), IqmRow of its evaluation
    scores in `mode` (stats.iqm_ci, stats.probability_of_improvement); with `pooled`, a last
    row over every evaluated gamma (stats.stratified_iqm_ci). The adjacent gamma is the next
    higher one of `gammas`, evaluated or not (a missing one leaves vs_adjacent None)."""
    order = sorted({float(g) for g in (gammas if gammas is not None else run.gammas())}, reverse=True)
    scores = {g: rundata.eval_seed_means(run.evaluation(g), mode) for g in order}
    ref = scores.get(float(reference)) or rundata.eval_seed_means(run.evaluation(float(reference)), mode)
    rows = []
    for i, g in enumerate(order):
        x = scores[g]
        up = order[i - 1] if i > 0 else None
        if not x:
            rows.append(IqmRow(g, 0, None, None, up, None))
            continue
        vs_ref = probability_of_improvement(x, ref, confidence) if ref and g != float(reference) else None
        vs_up = probability_of_improvement(x, scores[up], confidence) if up is not None and scores[up] else None
        rows.append(IqmRow(g, len(x), iqm_ci(x, confidence), vs_ref, up, vs_up))
    have = [scores[g] for g in order if scores[g]]
    if pooled and len(have) > 1:
        rows.append(IqmRow(None, sum(map(len, have)), stratified_iqm_ci(have, confidence), None, None, None))
    return rows


def iqm_table_rows(rows: Sequence[IqmRow], reference: float = 1.0, not_run: str = "not run") -> list[dict[str, str]]:
    """IqmRow as the report's table cells: gamma, seeds, iqm ("199.46 [195.34, 200.00]"),
    vs_reference and vs_adjacent ("0.38 [0.25, 0.52]"; "reference" / "none higher" where
    there is nothing to compare), adjacent (the gamma compared)."""
    def poi(v: Interval | None) -> str:
        return not_run if v is None else f"{v[0]:.2f} {fmt_ci(v[1:])}"

    out = []
    for r in rows:
        g = "all (pooled, stratified)" if r.gamma is None else f"{r.gamma!r}"
        if r.n == 0:
            out.append({"gamma": g, "seeds": "0", "iqm": not_run, "vs_reference": not_run,
                        "adjacent": "" if r.adjacent is None else f"{r.adjacent!r}", "vs_adjacent": not_run})
            continue
        pooled = r.gamma is None
        assert r.iqm is not None
        out.append({"gamma": g, "seeds": str(r.n), "iqm": f"{fmt(r.iqm[0])} {fmt_ci(r.iqm[1:])}",
                    "vs_reference": "n/a" if pooled else "reference" if r.gamma == float(reference) else poi(r.vs_reference),
                    "adjacent": "" if r.adjacent is None else f"{r.adjacent!r}",
                    "vs_adjacent": "n/a" if pooled else "none higher" if r.adjacent is None else poi(r.vs_adjacent)})
    return out
