"""Which training choices explain the paper: scoring a sensitivity study against its claims.

The study trains a grid of named cells (each a full set of REINFORCE choices) over many
seeds. From one run per learner it records, for each stop rule (config.STOP_RULES), the episode at
which the rule first fired and a 100-trial evaluation of the policy then. This module turns
that into

- a verdict per (cell, stop rule, claim), decided by the dispatcher that judges the main run
  (claims.decide, on the evidence of one cell under one stop rule: CellEvidence);
- a consistency score per (cell, rule): the summed log-probability, under the cell, of the
  paper's single-run outcomes (stopping near its episode count, a perfect evaluation, and
  for cells swept over every gamma the low-gamma outcomes and gamma = 1 being fastest),
  with a seed bootstrap giving its interval and how often the (cell, rule) comes out on top;
- which claims hold under every cell and which hinge on one choice.

The loader (the other half of the study, cpreplicate.sensitivity) fills the dataclasses
below; `score_study` returns a JSON-able dict whose schema is formats.SensitivityScores
(data/sensitivity/scores.json); `explain_paragraph` says in words what it found. No published
number is written here: they come from paper/published.yaml (params report.published).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.analysis import claims
from cpreplicate.analysis.checks import (
    check_fastest,
    check_low_fails,
    check_outcome_share,
    check_single_run_time,
    check_trend,
    never_balances_outcomes,
    never_perfect_outcomes,
    win_probability,
)
from cpreplicate.analysis.claims import ClaimSpec, Evidence, Published
from cpreplicate.analysis.comparisons import check_hardware
from cpreplicate.analysis.verdict import EPISODE_BAND, HOLDS, NEVER_BALANCES_MAX_MEAN, Verdict, not_run
from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import Label
from cpreplicate.analysis.stats import BOOTSTRAP_SEED, km_survival

# The claims scored per (cell, rule), in the column order of the tables and the heat map.
CLAIMS = (
    "reinforce-train-episodes",
    "reinforce-eval-gamma1",
    "reinforce-train-minutes",
    "gamma025-never-perfect",
    "gamma01-never-balances",
    "gamma-ordering-episodes",
    "gamma1-fastest",
    "low-gamma-fails",
)

# "Stopping near the paper's episode count" uses verdict.EPISODE_BAND, the band the report's
# joint outcome uses too (a ratio band around the paper's episodes; see there why).
BOOTSTRAP_B = 1000
TERMS = ("stop_near_published", "perfect_eval", "gamma025_never_perfect", "gamma01_never_balances",
         "gamma1_fastest")
"""The log-probabilities summed into the consistency score: (a), (b) at gamma = 1; (c)-(e) swept cells only."""
GAMMA1_TERMS = TERMS[:2]


# =========================================================================================
# The contract with the loader
# =========================================================================================


@dataclass(frozen=True)
class CellRun:
    """One cell at one gamma."""

    gamma: float
    budget: int  # max episodes
    stops: dict[str, dict[int, int | None]]  # rule -> seed -> 1-based firing episode (None: never)
    curves: dict[int, np.ndarray]  # seed -> episode lengths (int), as trained
    diverged: tuple[int, ...]  # seeds whose parameters went non-finite
    evals: dict[str, dict[int, list[int]]]  # rule -> seed -> 100 returns of that rule's snapshot (absent: never fired)


@dataclass(frozen=True)
class Cell:
    name: str
    describe: str  # one line: what differs from default
    choices: dict[str, object]  # e.g. {"optimizer": "sgd", "lr": 1e-4, "normalize_returns": False, ...}
    runs: dict[float, CellRun]  # gamma -> run


@dataclass(frozen=True)
class Study:
    cells: dict[str, Cell]
    default: str  # name of the default cell
    best: str | None  # the best cell at gamma = 1 (chosen by `best_cell`)


# =========================================================================================
# Per-seed outcomes, gathered once (the bootstrap resamples them)
# =========================================================================================


@dataclass(frozen=True)
class RuleData:
    """What the checks and the score need of one (cell, rule), per seed."""

    seeds: tuple[int, ...]  # every seed of the cell at any gamma: the bootstrap's pool
    budget: int
    episodes: dict[float, dict[int, float]]  # gamma -> seed -> firing episode (+inf: never fired)
    perfect: dict[int, bool]  # gamma = 1: the rule's snapshot scored the cap on every trial
    never_perfect: dict[int, bool | None]  # gamma of gamma025-never-perfect (rule-independent)
    never_balances: dict[int, bool | None]  # gamma of gamma01-never-balances (rule-independent)
    mix: dict[int, float]  # gamma = 1: mean steps per episode over the first T_rule episodes


def _gamma_of(claim: ClaimSpec) -> float:
    if claim.subject is None or claim.subject.gamma is None:
        raise BadInput(f"published.yaml: claim {claim.id}: the sensitivity study needs its subject's gamma")
    return float(claim.subject.gamma)


def never_perfect(run: CellRun, horizon: int, level: float) -> dict[int, bool | None]:
    """checks.never_perfect_outcomes on a CellRun, by seed."""
    return dict(zip(sorted(run.curves), never_perfect_outcomes(run.curves, set(run.diverged), horizon, level)))


def gather(cell: Cell, rule: str, published: Published) -> RuleData:
    g1 = _gamma_of(published.claim("reinforce-train-episodes"))
    episodes = {g: {s: math.inf if t is None else float(t) for s, t in sorted(run.stops.get(rule, {}).items())}
                for g, run in cell.runs.items()}
    run1 = cell.runs.get(g1)
    perfect, mix = {}, {}
    if run1 is not None:
        evals = run1.evals.get(rule, {})
        perfect = {s: s in evals and len(evals[s]) > 0 and all(r >= MAX_STEPS for r in evals[s])
                   for s in episodes.get(g1, {})}
        for s, steps in sorted(run1.curves.items()):
            t = episodes[g1].get(s, math.inf)
            head = np.asarray(steps)[: (len(steps) if math.isinf(t) else int(t))]
            if head.size:
                mix[s] = float(head.mean())
    np_claim, nb_claim = published.claim("gamma025-never-perfect"), published.claim("gamma01-never-balances")
    run_np, run_nb = cell.runs.get(_gamma_of(np_claim)), cell.runs.get(_gamma_of(nb_claim))
    nperf = never_perfect(run_np, int(np_claim.value or 0), float(MAX_STEPS)) if run_np else {}
    nbal = (dict(zip(sorted(run_nb.curves), never_balances_outcomes(run_nb.curves, NEVER_BALANCES_MAX_MEAN)))
            if run_nb else {})
    seeds = tuple(sorted({s for e in episodes.values() for s in e}))
    budget = max((r.budget for r in cell.runs.values()), default=0)
    return RuleData(seeds, budget, episodes, perfect, nperf, nbal, mix)


# =========================================================================================
# Verdicts per (cell, rule): claims.decide on a cell's evidence
# =========================================================================================


class CellEvidence(Evidence):
    """A claim's numbers from one cell under one stop rule: the rule's firing episodes stand
    for the episodes to solve, its snapshots' evaluations for the final evaluation."""

    source = "a sensitivity cell (firing episodes and snapshot evaluations per stop rule)"

    def __init__(self, d: RuleData, published: Published, reference_timing: Mapping[str, Any] | None,
                 confidence: float) -> None:
        self.d, self.published, self.reference_timing, self.confidence = d, published, reference_timing, confidence

    def single_run_time(self, claim: ClaimSpec) -> Verdict:
        times = self.d.episodes.get(_gamma_of(claim), {})
        return check_single_run_time(
            float(claim.value or 0), [self.d.budget if math.isinf(x) else x for x in times.values()],
            [not math.isinf(x) for x in times.values()], confidence=self.confidence,
            unit=claim.unit if claim.unit is not None else "episodes")

    def outcome_share(self, claim: ClaimSpec) -> Verdict:
        d, confidence = self.d, self.confidence
        if claim.outcome == "published_run":
            # the paper's run as one outcome per seed: the rule fired within the band of the
            # published episodes and that snapshot evaluated perfectly
            value = float(self.published.claim(claim.episodes_from or "").value or 0)
            g1 = _gamma_of(claim)
            at = d.episodes.get(g1, {})
            joint = [value / EPISODE_BAND <= at.get(s, math.inf) <= value * EPISODE_BAND and ok
                     for s, ok in d.perfect.items()]
            return (check_outcome_share(joint, outcome=(f"stop within a factor {EPISODE_BAND:g} of {value:,.0f} episodes "
                                                        f"and evaluate perfectly (all trials at {MAX_STEPS})"),
                                        confidence=confidence)
                    if d.perfect else not_run("no gamma = 1 evaluations"))
        if claim.outcome == "perfect_eval":
            return (check_outcome_share(list(d.perfect.values()), outcome=f"evaluate perfectly (all trials at {MAX_STEPS})",
                                        confidence=confidence)
                    if d.perfect else not_run("no gamma = 1 evaluations"))
        if claim.outcome == "never_perfect":
            horizon = int(claim.value or 0)
            return (check_outcome_share(list(d.never_perfect.values()),
                                        outcome=f"never play a {MAX_STEPS}-step episode within {horizon:,} episodes",
                                        confidence=confidence)
                    if d.never_perfect else not_run("gamma not run in this cell"))
        return (check_outcome_share(list(d.never_balances.values()),
                                    outcome=f"never exceed a trailing mean of {NEVER_BALANCES_MAX_MEAN:g} steps",
                                    confidence=confidence)
                if d.never_balances else not_run("gamma not run in this cell"))

    def hardware(self, claim: ClaimSpec) -> Verdict:
        episodes = self.published.claim(claim.episodes_from or "").value
        ref = self.reference_timing
        return check_hardware(float(claim.value or 0), float(episodes or 0), list(self.d.mix.values()),
                              None if ref is None else float(ref["seconds_per_step"]), where="the reference timing")

    def trend(self, claim: ClaimSpec) -> Verdict:
        if claim.metric != "episodes_to_solve":
            raise BadInput(f"published.yaml: claim {claim.id}: the sensitivity study records episodes to each stop "
                           f"rule, not metric {claim.metric!r}")
        return check_trend(self.d.episodes, claimed=claim.direction or "decreasing", among_from=float(claim.among_from or 0),
                           confidence=self.confidence, label="episodes to the rule's stop")

    def fastest(self, claim: ClaimSpec) -> Verdict:
        d = self.d
        among = [g for g in sorted(d.episodes) if g >= float(claim.among_from or 0)]
        return (check_fastest(d.episodes, best_gamma=float(claim.best_gamma or 1), among=among,
                              confidence=self.confidence, label="episodes to the rule's stop")
                if len(among) > 1 else not_run("the cell was not swept over gamma"))

    def low_fails(self, claim: ClaimSpec) -> Verdict:
        solved = {g: (sum(not math.isinf(x) for x in e.values()), len(e)) for g, e in self.d.episodes.items()}
        return check_low_fails(solved, low=[float(x) for x in claim.low], moderate=float(claim.moderate or 0),
                               confidence=self.confidence)


def _row(claim: str, v: Verdict) -> dict:
    return {"claim": claim, "verdict": v.label.value, "reproduced": v.reproduced, "detect": v.detect,
            "evidence": v.evidence}


def km_cdf(d: RuleData, at: float, gamma: float, confidence: float) -> tuple[float, float, float] | None:
    """Kaplan-Meier P(T <= at) with its CI, T the rule's firing episode, censored at the budget."""
    times = d.episodes.get(gamma, {})
    if not times:
        return None
    t = [d.budget if math.isinf(x) else x for x in times.values()]
    e = [not math.isinf(x) for x in times.values()]
    s, lo, hi = km_survival(t, e, at, confidence)
    return 1.0 - s, 1.0 - hi, 1.0 - lo


def verdicts(d: RuleData, published: Published, reference_timing: Mapping[str, Any] | None,
             confidence: float) -> list[dict]:
    """One row per claim of CLAIMS, in that order, each decided by its own check."""
    evidence = CellEvidence(d, published, reference_timing, confidence)
    return [_row(cid, claims.decide(published.claim(cid), evidence)) for cid in CLAIMS]


# =========================================================================================
# Consistency score
# =========================================================================================


def smoothed(k: float, n: int) -> float:
    """(k + 0.5) / (n + 1): a share that an unseen outcome (k = 0) does not make 0, so its
    log stays finite and a cell is not ruled out by a handful of seeds."""
    return (k + 0.5) / (n + 1)


def _km_mass(times: Sequence[float], events: Sequence[bool], lo: float, hi: float) -> float:
    """Kaplan-Meier P(lo < T <= hi). When no run is censored before hi (the usual case: only
    at the budget), Kaplan-Meier is the empirical distribution there, so the share is exact
    and much cheaper than scipy's ecdf (the bootstrap calls this thousands of times)."""
    t, e = np.asarray(times, dtype=np.float64), np.asarray(events, dtype=bool)
    if t.size == 0:
        return 0.0
    if np.all(t[~e] >= hi):
        return float(np.mean(e & (t > lo) & (t <= hi)))
    return km_survival(t, e, lo)[0] - km_survival(t, e, hi)[0]


def terms(d: RuleData, published: Published, sample: Sequence[int]) -> dict[str, float | None]:
    """The log-probabilities of TERMS over the seeds `sample` (with repeats, for the
    bootstrap; paired across gammas since a seed number stands for all its gammas). None:
    the cell lacks the gammas the term needs."""
    ep = published.claim("reinforce-train-episodes")
    g1, value = _gamma_of(ep), float(ep.value or 0)
    at1 = [d.episodes.get(g1, {})[s] for s in sample if s in d.episodes.get(g1, {})]
    out: dict[str, float | None] = dict.fromkeys(TERMS)
    n = len(at1)
    mass = _km_mass([d.budget if math.isinf(x) else x for x in at1], [not math.isinf(x) for x in at1],
                    value / EPISODE_BAND, value * EPISODE_BAND)
    out["stop_near_published"] = math.log(smoothed(mass * n, n))
    perf = [d.perfect[s] for s in sample if s in d.perfect]
    out["perfect_eval"] = math.log(smoothed(sum(perf), len(perf)))
    if d.never_perfect:
        known = [d.never_perfect[s] for s in sample if d.never_perfect.get(s) is not None]
        out["gamma025_never_perfect"] = math.log(smoothed(sum(known), len(known)))
    if d.never_balances:
        nb = [d.never_balances[s] for s in sample if d.never_balances.get(s) is not None]
        out["gamma01_never_balances"] = math.log(smoothed(sum(nb), len(nb)))
    fa = published.claim("gamma1-fastest")
    best = float(fa.best_gamma or 1)
    others = [g for g in d.episodes if g >= float(fa.among_from or 0) and g != best]
    if best in d.episodes and others:
        b = [d.episodes[best][s] for s in sample if s in d.episodes[best]]
        rest = [[d.episodes[g][s] for s in sample if s in d.episodes[g]] for g in sorted(others)]
        if b and all(rest):
            out["gamma1_fastest"] = math.log(smoothed(win_probability(b, rest) * len(b), len(b)))
    return out


def totals(t: Mapping[str, float | None]) -> tuple[float, float | None]:
    """(gamma-1 score, full score); the full score only when every term is there."""
    g1 = sum(t[k] for k in GAMMA1_TERMS)
    full = None if any(t[k] is None for k in TERMS) else sum(t[k] for k in TERMS)
    return g1, full


def _interval(x: np.ndarray, confidence: float) -> list[float]:
    q = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(x, [q, 100 - q])
    return [float(lo), float(hi)]


def bootstrap(data: Mapping[tuple[str, str], RuleData], published: Published,
              b: int = BOOTSTRAP_B) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray | None]]:
    """Per (cell, rule): `b` resampled gamma-1 and full scores. Seed numbers are resampled
    with replacement within each cell (the same draw for all its rules and gammas, so gammas
    stay paired); one Generator seeded with stats.BOOTSTRAP_SEED, cells in study order."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws: dict[str, np.ndarray] = {}
    out = {}
    for (cell, rule), d in data.items():
        if cell not in draws:
            pool = np.asarray(d.seeds)
            draws[cell] = pool[rng.integers(0, pool.size, size=(b, pool.size))] if pool.size else np.zeros((b, 0), int)
        g1, full = np.empty(b), np.empty(b)
        has_full = True
        for i, sample in enumerate(draws[cell]):
            g1[i], f = totals(terms(d, published, sample.tolist()))
            has_full = has_full and f is not None
            full[i] = f if f is not None else np.nan
        out[(cell, rule)] = (g1, full if has_full else None)
    return out


def top_shares(g1: Mapping[tuple[str, str], np.ndarray]) -> dict[tuple[str, str], float]:
    """Share of resamples in which each (cell, rule) has the top gamma-1 score (a tie shares)."""
    keys = list(g1)
    m = np.vstack([g1[k] for k in keys])
    top = m == m.max(axis=0, keepdims=True)
    share = (top / top.sum(axis=0, keepdims=True)).mean(axis=1)
    return {k: float(s) for k, s in zip(keys, share)}


# =========================================================================================
# Across cells: what holds everywhere, what hinges on one choice
# =========================================================================================


def differing(a: Mapping[str, object], b: Mapping[str, object]) -> list[str]:
    """The choices two cells differ in."""
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def holds_everywhere(cells: Sequence[dict]) -> list[dict]:
    """Per claim: the rules under which it holds in every cell where it was run (and the number
    of such cells); `everywhere` if that is every rule with data."""
    out = []
    for i, claim in enumerate(CLAIMS):
        held, run_cells, rules_run = [], set(), []
        for rule in STOP_RULES:
            got = [(c["name"], r["verdicts"][i]["verdict"]) for c in cells for r in c["rules"] if r["rule"] == rule]
            got = [(n, v) for n, v in got if v != Label.NOT_TESTED]
            if not got:
                continue
            rules_run.append(rule)
            run_cells |= {n for n, _ in got}
            if all(v in HOLDS for _, v in got):
                held.append(rule)
        out.append({"claim": claim, "rules": held, "cells_run": len(run_cells),
                    "everywhere": bool(rules_run) and held == rules_run})
    return out


def hinges(cells: Sequence[dict], default: str) -> list[dict]:
    """(claim, rule) whose verdict under the default cell differs from that under a cell
    that differs from default in one choice; both run."""
    by = {c["name"]: c for c in cells}
    if default not in by:
        return []
    base = by[default]
    out = []
    for c in cells:
        diff = differing(base["choices"], c["choices"])
        if c["name"] == default or len(diff) != 1:
            continue
        for rb, rc in zip(base["rules"], c["rules"]):
            for vb, vc in zip(rb["verdicts"], rc["verdicts"]):
                if Label.NOT_TESTED not in (vb["verdict"], vc["verdict"]) and vb["verdict"] != vc["verdict"]:
                    out.append({"claim": vb["claim"], "rule": rb["rule"], "cell": c["name"], "choice": diff[0],
                                "default_verdict": vb["verdict"], "cell_verdict": vc["verdict"]})
    return out


def ordering(cells: Sequence[dict]) -> dict[str, list[dict]]:
    """The cells and rules in which gamma1-fastest is confirmed / contradicted / undetermined."""
    i = CLAIMS.index("gamma1-fastest")
    words = (Label.CONFIRMED, Label.CONTRADICTED, Label.UNDETERMINED)
    out: dict[str, list[dict]] = {w.value: [] for w in words}
    key = {w: w.value for w in words}
    for c in cells:
        for r in c["rules"]:
            v = r["verdicts"][i]["verdict"]
            if v in key:
                out[key[v]].append({"cell": c["name"], "rule": r["rule"], "win_probability": r["win_probability"]})
    return out


# =========================================================================================
# The whole study
# =========================================================================================


def _jsonable(v: object) -> object:
    return v if v is None or isinstance(v, (str, bool, int, float)) else str(v)


def score_study(study: Study, published: Published, reference_timing: dict | None, confidence: float = 0.95,
                *, resamples: int = BOOTSTRAP_B) -> dict:
    """Every (cell, rule) scored against the paper (schema: formats.SensitivityScores)."""
    ep = published.claim("reinforce-train-episodes")
    g1, value = _gamma_of(ep), float(ep.value or 0)
    data = {(name, rule): gather(cell, rule, published) for name, cell in study.cells.items() for rule in STOP_RULES}
    boot = bootstrap(data, published, resamples)
    tops = top_shares({k: v[0] for k, v in boot.items()})
    fa = published.claim("gamma1-fastest")
    best_gamma, among_from = float(fa.best_gamma or 1), float(fa.among_from or 0)
    cells = []
    for name, cell in study.cells.items():
        rules = []
        for rule in STOP_RULES:
            d = data[(name, rule)]
            t = terms(d, published, list(d.seeds))
            g1_score, full = totals(t)
            cdf = km_cdf(d, value, g1, confidence)
            samples_g1, samples_full = boot[(name, rule)]
            others = [g for g in d.episodes if g >= among_from and g != best_gamma]
            win = (win_probability(list(d.episodes[best_gamma].values()),
                                   [list(d.episodes[g].values()) for g in sorted(others)])
                   if others and best_gamma in d.episodes else None)
            rules.append({
                "rule": rule,
                "verdicts": verdicts(d, published, reference_timing, confidence),
                "km_cdf": None if cdf is None else cdf[0],
                "km_cdf_ci": None if cdf is None else [cdf[1], cdf[2]],
                "win_probability": win,
                "terms": {k: t[k] for k in TERMS},
                "gamma1_score": g1_score,
                "gamma1_ci": _interval(samples_g1, confidence),
                "full_score": full,
                "full_ci": None if samples_full is None or full is None else _interval(samples_full, confidence),
                "top_share": tops[(name, rule)],
            })
        run1 = cell.runs.get(g1)
        cells.append({"name": name, "describe": cell.describe,
                      "choices": {k: _jsonable(v) for k, v in sorted(cell.choices.items())},
                      "gammas": sorted(cell.runs, reverse=True),
                      "seeds_gamma1": 0 if run1 is None else len(run1.curves),
                      "swept": all(r["full_score"] is not None for r in rules), "rules": rules})
    scores = {"confidence": confidence, "resamples": resamples, "episode_band": EPISODE_BAND,
              "published_episodes": value, "claims": list(CLAIMS), "rules": list(STOP_RULES), "default": study.default,
              "study_best": study.best, "cells": cells, "holds": holds_everywhere(cells),
              "hinges": hinges(cells, study.default), "ordering": ordering(cells)}
    scores["best"] = best_cell(scores)
    return formats.validate(formats.SensitivityScores, scores, "sensitivity scores").model_dump(mode="json")


def best_cell(study_or_scores: Study | Mapping[str, Any], published: Published | None = None) -> str:
    """The cell whose best rule has the highest gamma-1 consistency score (ties: the earlier
    cell). On a Study (as after training gamma = 1 only) the scores are computed here, without
    the bootstrap, against `published` (needed then)."""
    if isinstance(study_or_scores, Study):
        if published is None:
            raise ValueError("best_cell: scoring a Study needs the published claims")
        scored = {}
        for name, cell in study_or_scores.cells.items():
            scored[name] = max(totals(terms(d, published, list(d.seeds)))[0]
                               for d in (gather(cell, rule, published) for rule in STOP_RULES))
    else:
        scored = {c["name"]: max(r["gamma1_score"] for r in c["rules"]) for c in study_or_scores["cells"]}
    if not scored:
        raise ValueError("best_cell: the study has no cells")
    top = max(scored.values())
    return next(n for n, s in scored.items() if s == top)


def write_scores(path: Path | str, scores: Mapping[str, Any]) -> Path:
    """data/sensitivity/scores.json, validated."""
    return formats.write(path, formats.validate(formats.SensitivityScores, scores, path))


# =========================================================================================
# In words
# =========================================================================================


def ranked(scores: Mapping[str, Any]) -> list[tuple[dict, dict]]:
    """Each cell with its most consistent rule, by gamma-1 score, best first (ties: study
    order, then STOP_RULES order)."""
    pairs = [(c, max(c["rules"], key=lambda r: r["gamma1_score"])) for c in scores["cells"]]
    return sorted(pairs, key=lambda p: -p[1]["gamma1_score"])


def _score_text(r: Mapping[str, Any], conf: str) -> str:
    lo, hi = r["gamma1_ci"]
    return (f"{r['gamma1_score']:.2f} ({conf} bootstrap interval {lo:.2f} to {hi:.2f}; this cell and rule top in "
            f"{r['top_share']:.0%} of resamples)")


def _join(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def explain_paragraph(scores: Mapping[str, Any], top: int = 3) -> str:
    """One plain-English paragraph: which choices make the paper's numbers plausible and which
    claims survive every cell. Every number and direction comes from `scores`."""
    conf = f"{scores['confidence']:.0%}"
    best = ranked(scores)[:top]
    c0, r0 = best[0]
    lead = (f"Of {len(scores['cells'])} training cells and {len(scores['rules'])} stop rules, the paper's single run "
            f"(stopping within a factor {scores['episode_band']:g} of {scores['published_episodes']:,.0f} episodes and "
            f"then evaluating perfectly at gamma = 1) is most plausible under the {c0['name']} cell ({c0['describe']}) "
            f"with the {r0['rule']} rule, whose gamma-1 consistency score (a summed log-probability; 0 would be certain) is "
            f"{_score_text(r0, conf)}")
    rest = [f"{c['name']} with {r['rule']} at {_score_text(r, conf)}" for c, r in best[1:]]
    text = lead + (f"; next come {_join(rest)}." if rest else ".")
    default = next((c for c in scores["cells"] if c["name"] == scores["default"]), None)
    if default is not None and all(default is not c for c, _ in best):  # not already named above
        dr = max(default["rules"], key=lambda r: r["gamma1_score"])
        text += f" The default cell's best rule, {dr['rule']}, scores {_score_text(dr, conf)}."
    swept = [(c, r) for c in scores["cells"] for r in c["rules"] if r["full_score"] is not None]
    if swept:
        fs = max(swept, key=lambda p: p[1]["full_score"])
        lo, hi = fs[1]["full_ci"]
        text += (f" Adding the low-gamma outcomes and gamma = 1 being fastest, the most consistent swept cell is "
                 f"{fs[0]['name']} with {fs[1]['rule']} ({fs[1]['full_score']:.2f}, interval {lo:.2f} to {hi:.2f}).")
    held = [f"{h['claim']} ({h['cells_run']} cell{'s' if h['cells_run'] != 1 else ''})"
            for h in scores["holds"] if h["everywhere"]]
    text += (f" Claims that hold under every cell and rule where they were run (cells run): {_join(held)}." if held
             else " No claim holds under every cell and rule where it was run.")
    hinge = scores["hinges"]
    if hinge:
        shown = sorted({(h["claim"], h["cell"], h["choice"]) for h in hinge})
        text += " Claims that hinge on one choice: " + _join(
            [f"{cl} (changing {ch}, cell {ce})" for cl, ce, ch in shown]) + "."
    od = scores["ordering"]  # word -> (cell, rule) pairs, in the order the study wrote them
    parts = [f"{len(v)} {k.replace('_', ' ')}" for k, v in od.items() if v]
    if parts:
        held_cells = sorted({x["cell"] for x in od.get(Label.CONFIRMED.value, [])})
        text += (f" Gamma = 1 learning fastest is, over the swept cells' (cell, rule) pairs, {_join(parts)}"
                 + (f" (confirmed in {_join(held_cells)})." if held_cells else "."))
        text += _win_sentence(scores)
    return text


def _win_sentence(scores: Mapping[str, Any]) -> str:
    """How likely gamma = 1 is fastest with one draw per gamma, as the paper had, per swept
    cell (over its stop rules), with the cell's return treatment: where the ordering lives."""
    per = []
    for c in scores["cells"]:
        wins = [r["win_probability"] for r in c["rules"] if r["win_probability"] is not None]
        if not wins:
            continue
        span = f"{min(wins):.2f}" if min(wins) == max(wins) else f"{min(wins):.2f} to {max(wins):.2f}"
        returns = c["choices"].get("normalize_returns")
        treat = "" if returns is None else " (standardised returns)" if returns else " (raw returns)"
        per.append(f"{span} under {c['name']}{treat}")
    if not per:
        return ""
    return (" With one draw per gamma, as the paper had, gamma = 1 is the fastest of gamma >= 0.5 with probability "
            + _join(per) + ".")
