"""The per-gamma seed tables the report shows beside the verdicts: what each seed did in
training, how its final policy evaluates, and its fate (learned, collapsed, never learned)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

from cpreplicate import rundata
from cpreplicate.analysis.verdict import COLLAPSE_STEPS, NEVER_BALANCES_MAX_MEAN
from cpreplicate.stats import proportion_ci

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
