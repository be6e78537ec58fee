"""Which training choices explain the paper: scoring a sensitivity study against its claims.

The study trains a grid of named cells (each a full set of REINFORCE choices) over many
seeds and records, per stop rule (config.STOP_RULES), the episode at which the rule first
fired and a 100-trial evaluation of the policy then. This module turns that into
- a verdict per (cell, rule, claim), by the dispatcher that judges the main run (claims.decide
  on CellEvidence);
- per (cell, rule), the share of seeds showing each of the paper's outcomes, one outcome per
  seed, with its exact (Clopper-Pearson) interval; above all the paper's run, one joint event
  (the rule fired within the episode band AND that snapshot then evaluated perfectly);
- one paired seed bootstrap (one resample of seed numbers for every cell, rule and gamma):
  how often a (cell, rule) is on top, intervals of differences; cells identical at gamma = 1
  (sgd-scaled is sgd, discount-weights is default there) are one cell there;
- the noise floor (what float64 arithmetic alone moves a share by: the control against the
  default), the winner (cell, rule) and its lead, and whether fresh seeds (Study.fresh,
  trained once the winner is known) confirm it;
- which claims hold in every cell and which hinge on one choice, by effect size.

The loader (stages.sensitivity) fills the dataclasses below; `score_study` returns scores.json
(formats.SensitivityScores), which `explain_paragraph` (analysis.study_text) says in words."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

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
from cpreplicate.analysis.stats import BOOTSTRAP_SEED, km_survival, proportion_ci
from cpreplicate.analysis.study_text import explain_paragraph as explain_paragraph  # the paragraph, re-exported
from cpreplicate.analysis.study_text import ranked as ranked
from cpreplicate.analysis.verdict import EPISODE_BAND, NEVER_BALANCES_MAX_MEAN, Verdict, not_run
from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.dataio.formats import Label
from cpreplicate.errors import BadInput
from cpreplicate.task.cartpole import MAX_STEPS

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
TERMS = ("published_run", "stop_near_published", "perfect_eval", "gamma025_never_perfect", "gamma01_never_balances",
         "gamma1_fastest")
"""The per-seed outcomes whose shares are scored. published_run is the paper's run as one joint
outcome per seed (stopped within the band, then evaluated perfectly); stop_near_published and
perfect_eval are its two halves, shown but never multiplied; the other three need the swept gammas."""
GAMMA1_TERMS = TERMS[:3]
FULL_TERMS = ("published_run", "gamma025_never_perfect", "gamma01_never_balances", "gamma1_fastest")
"""Multiplied into the full score: one outcome per gamma, each gamma its own run, as in the paper."""
CLAIM_TERM = {"reinforce-train-episodes": "stop_near_published", "reinforce-eval-gamma1": "published_run",
              "gamma025-never-perfect": "gamma025_never_perfect", "gamma01-never-balances": "gamma01_never_balances",
              "gamma1-fastest": "gamma1_fastest"}
"""The outcome share by which "holds" and "hinges" judge a claim (claims without one are not judged so)."""
Key = tuple[str, str]  # (cell, stop rule)
Terms = Mapping[Key, Mapping[str, Any]]  # (cell, rule) -> term -> share_term (or None)
HOLD_SHARE = 0.5
"""A claim holds under a (cell, rule) when the paper's outcome is at least as likely as not there."""
MIN_EFFECT = 0.25
"""A choice the claim hinges on moves its outcome share by at least this much (and beyond the noise floor)."""


# --- The contract with the loader --------------------------------------------------------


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
    control: str | None = None  # the negative control (float64): the noise floor
    fresh: dict[str, CellRun] = field(default_factory=dict)  # cell -> its gamma-1 run on fresh seeds


# --- Per-seed outcomes, gathered once (the bootstrap resamples them) ---------------------


@dataclass(frozen=True)
class RuleData:
    """What the checks and the score need of one (cell, rule), per seed."""

    seeds: tuple[int, ...]  # every seed of the cell at any gamma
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
    return dict(zip(sorted(run.curves), never_perfect_outcomes(cast(Mapping[int, Sequence[int]], run.curves), set(run.diverged), horizon, level)))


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
    nbal = (dict(zip(sorted(run_nb.curves), never_balances_outcomes(cast(Mapping[int, Sequence[int]], run_nb.curves),
                                                                   NEVER_BALANCES_MAX_MEAN)))
            if run_nb else {})
    seeds = tuple(sorted({s for e in episodes.values() for s in e}))
    budget = max((r.budget for r in cell.runs.values()), default=0)
    return RuleData(seeds, budget, episodes, perfect, nperf, nbal, mix)


def outcomes(d: RuleData, published: Published) -> dict[str, dict[int, bool]]:
    """term of TERMS -> seed -> whether that seed shows the paper's outcome; a term is absent
    when the cell lacks its gammas, a seed when its outcome is unknown. Every term is one
    outcome per seed, so its share is a binomial proportion."""
    ep = published.claim("reinforce-train-episodes")
    g1, value = _gamma_of(ep), float(ep.value or 0)
    at = d.episodes.get(g1, {})
    near = {s: value / EPISODE_BAND <= t <= value * EPISODE_BAND for s, t in at.items()}
    out = {"published_run": {s: near[s] and d.perfect.get(s, False) for s in near},
           "stop_near_published": near, "perfect_eval": dict(d.perfect)}
    if d.never_perfect:
        out["gamma025_never_perfect"] = {s: v for s, v in d.never_perfect.items() if v is not None}
    if d.never_balances:
        out["gamma01_never_balances"] = {s: v for s, v in d.never_balances.items() if v is not None}
    fa = published.claim("gamma1-fastest")
    best = float(fa.best_gamma or 1)
    others = [g for g in sorted(d.episodes) if g >= float(fa.among_from or 0) and g != best]
    if best in d.episodes and others:
        paired = sorted(set(d.episodes[best]).intersection(*(d.episodes[g] for g in others)))
        # this seed's gamma = 1 run fired strictly before its run at every other gamma
        out["gamma1_fastest"] = {s: all(d.episodes[best][s] < d.episodes[g][s] for g in others) for s in paired}
    return {k: v for k, v in out.items() if v}


# --- Verdicts per (cell, rule): claims.decide on a cell's evidence -----------------------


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


# --- Shares, the paired bootstrap, identical cells ---------------------------------------


def share_term(o: Mapping[int, bool], confidence: float) -> dict | None:
    """k of n seeds with the outcome, its share and exact (Clopper-Pearson) interval."""
    n, k = len(o), sum(bool(v) for v in o.values())
    if n == 0:
        return None
    lo, hi = proportion_ci(k, n, confidence)
    return {"k": k, "n": n, "share": k / n, "ci": [lo, hi]}


def share_samples(o: Mapping[int, bool], pool: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The share of `o` in each resample: row i of `idx` indexes `pool` (seed numbers); a
    drawn seed without a known outcome is left out; NaN where none is known."""
    x = np.array([bool(o.get(int(s), False)) for s in pool])
    v = np.array([int(s) in o for s in pool])
    if not pool.size:
        return np.full(idx.shape[0], np.nan)
    k, n = (x & v)[idx].sum(axis=1), v[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, k / np.maximum(n, 1), np.nan)


def resample(pool: Sequence[int], b: int, rng: np.random.Generator) -> np.ndarray:
    """`b` resamples of seed positions with replacement: ONE draw, applied to every cell,
    rule and gamma, so cells are compared on the same seeds (paired) and gammas stay paired."""
    return rng.integers(0, len(pool), size=(b, len(pool))) if len(pool) else np.zeros((b, 0), dtype=np.int64)


def interval(x: np.ndarray, confidence: float) -> list[float] | None:
    """Percentile interval of bootstrap samples (NaN left out); None if none is finite."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if not x.size:
        return None
    q = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(x, [q, 100 - q])
    return [float(lo), float(hi)]


def same_run(a: CellRun, b: CellRun) -> bool:
    """Two runs with the same outcome, seed by seed: every stop, evaluation and curve."""
    return (a.budget == b.budget and a.stops == b.stops and a.evals == b.evals and a.diverged == b.diverged
            and a.curves.keys() == b.curves.keys() and all(np.array_equal(a.curves[s], b.curves[s]) for s in a.curves))


def twins(cells: Mapping[str, Cell], gamma: float) -> dict[str, str]:
    """cell -> the first cell (in study order) whose run at `gamma` is identical to its own
    (itself if none): at gamma = 1, sgd-scaled is sgd and discount-weights is default."""
    out: dict[str, str] = {}
    for name, c in cells.items():
        run = c.runs.get(gamma)
        out[name] = next((m for m in out if out[m] == m and run is not None and cells[m].runs.get(gamma) is not None
                          and same_run(cells[m].runs[gamma], run)), name)
    return out


def top_shares(g1: Mapping[tuple[str, str], np.ndarray]) -> dict[tuple[str, str], float]:
    """Share of resamples in which each (cell, rule) has the top gamma-1 score (a tie shares)."""
    keys = list(g1)
    m = np.nan_to_num(np.vstack([g1[k] for k in keys]), nan=-1.0)
    top = m == m.max(axis=0, keepdims=True)
    share = (top / top.sum(axis=0, keepdims=True)).mean(axis=1)
    return {k: float(s) for k, s in zip(keys, share)}


def _share(t: Mapping[str, Any] | None) -> float:
    return 0.0 if t is None else float(t["share"])


def _first_max(keys: Sequence[tuple[str, str]], value: Mapping[tuple[str, str], float]) -> tuple[str, str] | None:
    return max(keys, key=lambda k: value[k], default=None)  # max keeps the first of ties: study, then rule order


def _at(key: tuple[str, str], term: Mapping[str, Any] | None) -> dict | None:
    return None if term is None else {"cell": key[0], "rule": key[1], **term}


# --- Across cells: the noise floor, the winner, what holds everywhere, what hinges on one choice ---


def differing(a: Mapping[str, object], b: Mapping[str, object]) -> list[str]:
    """The choices two cells differ in."""
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def noise_floor(terms_of: Terms, default: str, control: str | None) -> dict:
    """Per gamma-1 outcome, the largest |control - default| of its share under any rule: what
    float64 arithmetic alone moves that share by. `value` is the paper's run's (the score's),
    `largest` the largest of all (the floor of the swept outcomes, which the control lacks)."""
    out: dict = {"control": control, "value": 0.0, "rule": None, "terms": dict.fromkeys(GAMMA1_TERMS, 0.0),
                 "largest": 0.0}
    if control is None:
        return out
    for rule in STOP_RULES:
        for t in GAMMA1_TERMS:
            a, b = terms_of[(default, rule)].get(t), terms_of[(control, rule)].get(t)
            if a is not None and b is not None and abs(b["k"] * a["n"] - a["k"] * b["n"]) / (a["n"] * b["n"]) > out["terms"][t]:
                out["terms"][t] = abs(b["k"] * a["n"] - a["k"] * b["n"]) / (a["n"] * b["n"])
                if t == "published_run":
                    out["rule"] = rule
    out["value"], out["largest"] = out["terms"]["published_run"], max(out["terms"].values())
    return out


def beyond(effect: float, floor: float) -> bool:
    """|effect| exceeds the floor (a lead of as many seeds as the floor is not beyond it,
    whatever the rounding of k / n)."""
    return abs(effect) > floor + 1e-9


def holds_everywhere(terms_of: Terms, hold: float) -> list[dict]:
    """Per claim with an outcome share: the rules under which the paper's outcome is at least
    `hold` likely in every cell where it was run, and the lowest share with its interval."""
    out = []
    for claim in CLAIMS:
        term = CLAIM_TERM.get(claim)
        got = {k: v[term] for k, v in terms_of.items() if term is not None and v.get(term) is not None}
        rules = [r for r in STOP_RULES if any(k[1] == r for k in got)]
        held = [r for r in rules if all(v["share"] >= hold for k, v in got.items() if k[1] == r)]
        low = min(got, key=lambda k: got[k]["share"], default=None)
        out.append({"claim": claim, "term": term, "rules": held, "cells_run": len({k[0] for k in got}),
                    "everywhere": bool(rules) and held == rules, "lowest": None if low is None else _at(low, got[low])})
    return out


def hinges(cells: Mapping[str, Cell], default: str, terms_of: Terms, samples: Mapping[Key, Mapping[str, np.ndarray]],
           floor: Mapping[str, Any], min_effect: float,
           confidence: float) -> list[dict]:
    """(claim, rule, cell): a cell differing from default in one choice moves the claim's
    outcome share by at least `min_effect` and by more than the noise floor (the term's own,
    or the largest for the swept outcomes the control lacks); the difference
    has a paired-bootstrap interval."""
    out = []
    for name, c in cells.items():
        diff = differing(cells[default].choices, c.choices)
        if name == default or len(diff) != 1:
            continue
        for rule in STOP_RULES:
            for claim in CLAIMS:
                term = CLAIM_TERM.get(claim)
                if term is None:
                    continue
                a, b = terms_of[(default, rule)].get(term), terms_of[(name, rule)].get(term)
                if a is None or b is None:
                    continue
                d = b["share"] - a["share"]
                if abs(d) >= min_effect - 1e-9 and beyond(d, floor["terms"].get(term, floor["largest"])):
                    ci = interval(samples[(name, rule)][term] - samples[(default, rule)][term], confidence)
                    out.append({"claim": claim, "rule": rule, "cell": name, "choice": diff[0],
                                "default_share": a["share"], "cell_share": b["share"], "difference": d,
                                "difference_ci": ci if ci is not None else [d, d]})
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


def fresh_check(study: Study, winner: Mapping[str, Any], published: Published, confidence: float, resamples: int,
                seed: int, floor: float) -> dict | None:
    """The winner (cell, rule) and its baseline on the fresh seeds (Study.fresh), trained once
    the winner was known: its share, the baseline's, the lead with a paired-bootstrap
    interval, and `confirmed`: the lead is beyond the noise floor there too (and was on the
    study's seeds). None until both cells have fresh runs."""
    w, base = (winner["cell"], winner["rule"]), (winner["baseline"]["cell"], winner["baseline"]["rule"])
    if w[0] not in study.fresh or base[0] not in study.fresh:
        return None
    g1 = _gamma_of(published.claim("reinforce-train-episodes"))

    def joint(key: tuple[str, str]) -> dict[int, bool]:
        c = study.cells[key[0]]
        d = gather(Cell(c.name, c.describe, c.choices, {g1: study.fresh[key[0]]}), key[1], published)
        return outcomes(d, published).get("published_run", {})

    ow, ob = joint(w), joint(base)
    pool = np.asarray(sorted(set(ow) | set(ob)))
    idx = resample(pool.tolist(), resamples, np.random.default_rng([seed, 1]))
    tw, tb = share_term(ow, confidence), share_term(ob, confidence)
    if tw is None or tb is None:
        return None
    lead = tw["share"] - tb["share"]
    ci = interval(share_samples(ow, pool, idx) - share_samples(ob, pool, idx), confidence)
    return {"seeds": [int(s) for s in pool], "cell": w[0], "rule": w[1], "run": tw,
            "baseline": _at(base, tb), "lead": lead, "lead_ci": ci if ci is not None else [lead, lead],
            "confirmed": bool(winner["beyond_floor"] and beyond(lead, floor) and lead > 0)}


# --- The whole study ---------------------------------------------------------------------


def _jsonable(v: object) -> object:
    return v if v is None or isinstance(v, (str, bool, int, float)) else str(v)


def score_study(study: Study, published: Published, reference_timing: dict | None, confidence: float = 0.95,
                *, resamples: int = BOOTSTRAP_B, seed: int = BOOTSTRAP_SEED, min_effect: float = MIN_EFFECT) -> dict:
    """Every (cell, rule) scored against the paper (schema: formats.SensitivityScores)."""
    ep = published.claim("reinforce-train-episodes")
    g1, value = _gamma_of(ep), float(ep.value or 0)
    keys: list[Key] = [(name, rule) for name in study.cells for rule in STOP_RULES]
    data = {k: gather(study.cells[k[0]], k[1], published) for k in keys}
    outs = {k: outcomes(d, published) for k, d in data.items()}
    terms_of: dict[Key, dict[str, Any]] = {k: {t: share_term(o[t], confidence) if t in o else None for t in TERMS}
                                                  for k, o in outs.items()}
    pool = np.asarray(sorted({s for d in data.values() for s in d.seeds}))
    idx = resample(pool.tolist(), resamples, np.random.default_rng(seed))  # one draw for every cell: paired
    samples = {k: {t: share_samples(o.get(t, {}), pool, idx) for t in TERMS} for k, o in outs.items()}
    same = twins(study.cells, g1)
    reps = [k for k in keys if same[k[0]] == k[0]]
    tops = top_shares({k: samples[k]["published_run"] for k in reps})
    score = {k: _share(terms_of[k]["published_run"]) for k in keys}
    floor = noise_floor(terms_of, study.default, study.control if study.control in study.cells else None)
    win = _first_max(reps, score)
    base = _first_max([k for k in reps if k[0] == same[study.default] and k != win], score) or win
    if win is None or base is None:
        raise ValueError("score_study: the study has no cells")
    lead = score[win] - score[base]
    lead_ci = interval(samples[win]["published_run"] - samples[base]["published_run"], confidence)
    winner = {"cell": win[0], "rule": win[1], "same_as": [n for n in study.cells if same[n] == win[0] and n != win[0]],
              "run": terms_of[win]["published_run"], "baseline": _at(base, terms_of[base]["published_run"]),
              "lead": lead, "lead_ci": lead_ci if lead_ci is not None else [lead, lead],
              "beyond_floor": lead > 0 and beyond(lead, floor["value"])}
    fa = published.claim("gamma1-fastest")
    best_gamma, among_from = float(fa.best_gamma or 1), float(fa.among_from or 0)
    cells = []
    for name, cell in study.cells.items():
        rules = []
        for rule in STOP_RULES:
            k, d = (name, rule), data[(name, rule)]
            t = terms_of[k]
            cdf = km_cdf(d, value, g1, confidence)
            full = None if any(t[x] is None for x in FULL_TERMS) else float(np.prod([t[x]["share"] for x in FULL_TERMS]))
            full_s = np.prod([samples[k][x] for x in FULL_TERMS], axis=0)
            others = [g for g in d.episodes if g >= among_from and g != best_gamma]
            win_p = (win_probability(list(d.episodes[best_gamma].values()),
                                     [list(d.episodes[g].values()) for g in sorted(others)])
                     if others and best_gamma in d.episodes else None)
            run = t["published_run"]
            rules.append({
                "rule": rule,
                "verdicts": verdicts(d, published, reference_timing, confidence),
                "km_cdf": None if cdf is None else cdf[0],
                "km_cdf_ci": None if cdf is None else [cdf[1], cdf[2]],
                "win_probability": win_p,
                "terms": t,
                "gamma1_score": score[k],
                "gamma1_ci": [0.0, 1.0] if run is None else run["ci"],
                "full_score": full,
                "full_ci": None if full is None else interval(full_s, confidence),
                "top_share": tops[(same[name], rule)],
            })
        run1 = cell.runs.get(g1)
        cells.append({"name": name, "describe": cell.describe, "same_as": None if same[name] == name else same[name],
                      "choices": {k: _jsonable(v) for k, v in sorted(cell.choices.items())},
                      "gammas": sorted(cell.runs, reverse=True),
                      "seeds_gamma1": 0 if run1 is None else len(run1.curves),
                      "swept": all(r["full_score"] is not None for r in rules), "rules": rules})
    scores = {"confidence": confidence, "resamples": resamples, "bootstrap_seed": seed, "episode_band": EPISODE_BAND,
              "published_episodes": value, "hold_share": HOLD_SHARE, "min_effect": min_effect,
              "claims": list(CLAIMS), "rules": list(STOP_RULES), "default": study.default,
              "control": study.control if study.control in study.cells else None,
              "study_best": study.best, "best": win[0], "noise_floor": floor, "winner": winner,
              "fresh": fresh_check(study, winner, published, confidence, resamples, seed, floor["value"]),
              "cells": cells, "holds": holds_everywhere(terms_of, HOLD_SHARE),
              "hinges": hinges(study.cells, study.default, terms_of, samples, floor, min_effect, confidence),
              "ordering": ordering(cells)}
    return formats.validate(formats.SensitivityScores, scores, "sensitivity scores").model_dump(mode="json")


def best_cell(study_or_scores: Study | Mapping[str, Any], published: Published | None = None) -> str:
    """The cell whose best rule shows the paper's run (the joint outcome at gamma = 1) in the
    largest share of seeds (ties: the earlier cell). On a Study (as after training gamma = 1
    only) the shares are computed here, against `published` (needed then); it is the winner
    score_study names."""
    if isinstance(study_or_scores, Study):
        if published is None:
            raise ValueError("best_cell: scoring a Study needs the published claims")
        scored = {}
        for name, cell in study_or_scores.cells.items():
            joint = [outcomes(gather(cell, rule, published), published).get("published_run", {}) for rule in STOP_RULES]
            scored[name] = max(sum(o.values()) / len(o) if o else 0.0 for o in joint)
    else:
        scored = {c["name"]: max(r["gamma1_score"] for r in c["rules"]) for c in study_or_scores["cells"]
                  if c.get("same_as") is None}
    if not scored:
        raise ValueError("best_cell: the study has no cells")
    top = max(scored.values())
    return next(n for n, s in scored.items() if s == top)


def write_scores(path: Path | str, scores: Mapping[str, Any]) -> Path:
    """data/sensitivity/scores.json, validated."""
    return formats.write(path, formats.validate(formats.SensitivityScores, scores, path))
