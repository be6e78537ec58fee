"""Verdict stability (issue 21, item 7): does a population verdict hold on seeds it has not seen?

Each population claim decided across training seeds (STABLE_CHECKS) is decided three ways:

- on the first seed set (data/train, data/eval: train.seeds, train.gamma1_seeds at gamma = 1),
  exactly as the report always decided it;
- on the fresh seed set (data/fresh/train, data/fresh/eval: report.fresh_seeds, disjoint from
  the first at every gamma), trained and evaluated by the train-fresh and evaluate-fresh stages
  with the same settings;
- on seed-bootstrap resamples of the first set (report.stability_resamples, seeded by
  report.stability_seed): the seeds drawn with replacement, jointly across gammas, so a drawn
  seed brings its runs at every gamma and the paired tests stay paired (a seed trained at some
  gammas only, gamma = 1's extra seeds, is drawn among the seeds of those gammas).

The claim's word is the first set's, unless it flips on the fresh seeds: a decided verdict
(confirmed, consistent, contradicted) that the fresh seeds do not repeat is undetermined,
however small its p (`final_word`). The bootstrap share says how often the word recurs on
resamples of the same seeds: it is shown, not deciding.

How many seeds decide each claim was written down before the fresh seeds were looked at: the
claim's `decided_by` in paper/published.yaml (claims.DecidedBy), which the report's appendix
states beside the seeds the data have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.dataio import rundata
from cpreplicate.analysis.checks import beats_reference_word, perfect_share_word
from cpreplicate.analysis.claims import ClaimSpec, Evidence, decide
from cpreplicate.analysis.verdict import STABLE_CHECKS, Verdict
from cpreplicate.dataio.formats import Label

FRESH_DIR = "fresh"
"""The fresh seed set's data tree, under the data directory: fresh/train/gamma-G/, fresh/eval/gamma-G.json."""

DECIDED = (Label.CONFIRMED, Label.CONSISTENT, Label.CONTRADICTED)
"""The words a fresh seed set must repeat (an undetermined verdict has nothing to repeat)."""

Draw = Mapping[float, Sequence[tuple[int, int]]]
"""One resample: per gamma, (new seed id, the first set's seed it repeats), in order."""


def final_word(first: Label, fresh: Label | None) -> Label:
    """The claim's word: the first set's, unless it is decided and the fresh set gives another
    word (it flips on fresh seeds: undetermined). Without fresh data (None) the first set's."""
    if first in DECIDED and fresh is not None and fresh != first:
        return Label.UNDETERMINED
    return first


class SeedView:
    """A data tree whose training runs and evaluations are `seeds`' (each seed relabelled by
    `draw` when given, so one seed may appear several times), everything else (baselines, the
    leader runs) `rest`'s. It answers what the population checks read of a RunData."""

    def __init__(self, seeds: rundata.RunData, rest: rundata.RunData, draw: Draw | None = None) -> None:
        self.seeds, self.rest, self.draw = seeds, rest, draw
        self._memo: dict[tuple, Any] = {}

    def __getattr__(self, name: str) -> Any:  # baselines, leader runs, paths of the rest
        return getattr(self.rest, name)

    def gammas(self) -> list[float]:
        return self.seeds.gammas()

    def train_dir(self, gamma: float):
        return self.seeds.train_dir(gamma)

    def eval_path(self, gamma: float):
        return self.seeds.eval_path(gamma)

    def timing(self, gamma: float) -> None:
        return None  # a resample's wall time is no run's

    def _pairs(self, gamma: float) -> Sequence[tuple[int, int]] | None:
        return None if self.draw is None else self.draw.get(float(gamma), ())

    def _once(self, key: tuple, make: Any) -> Any:
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def summary(self, gamma: float) -> formats.TrainSummary | None:
        s, pairs = self.seeds.summary(gamma), self._pairs(gamma)
        if s is None or pairs is None:
            return s
        return self._once(("summary", float(gamma)), lambda: s.model_copy(
            update={"seeds": {str(new): s.seeds[str(old)] for new, old in pairs}}))

    def curves(self, gamma: float) -> dict[int, np.ndarray] | None:
        c, pairs = self.seeds.curves(gamma), self._pairs(gamma)
        if c is None or pairs is None:
            return c
        return {new: c[old] for new, old in pairs}

    def evaluation(self, gamma: float) -> formats.EvalRun | None:
        ev, pairs = self.seeds.evaluation(gamma), self._pairs(gamma)
        if ev is None or pairs is None:
            return ev

        def make() -> formats.EvalRun:
            modes = {m: r.model_copy(update={"per_seed": {str(new): r.per_seed[str(old)] for new, old in pairs
                                                          if str(old) in r.per_seed}})
                     for m, r in ev.modes.items()}
            return ev.model_copy(update={"modes": modes})
        return self._once(("eval", float(gamma)), make)


def seed_gammas(run: Any) -> dict[int, frozenset[float]]:
    """seed -> the gammas at which `run` has its training run or its evaluation."""
    out: dict[int, set[float]] = {}
    for g in run.gammas():
        seeds = set(rundata.seeds_of(run.summary(g)))
        ev = run.evaluation(g)
        for m in (ev.modes.values() if ev is not None else ()):
            seeds |= {int(k) for k in m.per_seed}
        for s in seeds:
            out.setdefault(s, set()).add(float(g))
    return {s: frozenset(gs) for s, gs in sorted(out.items())}


def seed_draws(run: Any, resamples: int, seed: int) -> list[dict[float, list[tuple[int, int]]]]:
    """`resamples` seed-bootstrap draws of `run`'s seeds (numpy default_rng(seed)): the seeds
    trained at the same gammas form a stratum, each stratum is drawn with replacement to its
    own size, and a drawn seed keeps its runs at every gamma of its stratum under one new id
    (so draws of the same seed stay distinct, and the gammas stay paired)."""
    strata: dict[frozenset[float], list[int]] = {}
    for s, gs in seed_gammas(run).items():
        strata.setdefault(gs, []).append(s)
    order = sorted(strata, key=lambda gs: (-len(gs), sorted(gs, reverse=True)))
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(resamples):
        draw: dict[float, list[tuple[int, int]]] = {}
        new = 0
        for gs in order:
            members = np.asarray(strata[gs])
            # sorted: a resample is a multiset of seeds, so equal multisets are one draw (assess decides it once)
            for old in np.sort(members[rng.integers(0, members.size, members.size)]):
                for g in sorted(gs, reverse=True):
                    draw.setdefault(g, []).append((new, int(old)))
                new += 1
        draws.append(draw)
    return draws


def claim_gammas(claim: ClaimSpec, run: Any) -> list[float]:
    """The gammas whose seeds decide a stable claim (highest first)."""
    subjects = [x for x in (claim.subject, claim.better) if x is not None and x.gamma is not None]
    if claim.check in ("trend", "fastest"):
        lo = float(claim.among_from if claim.among_from is not None else 0.0)
        return [g for g in run.gammas() if g >= lo]
    if claim.check == "low_fails":
        return sorted({float(g) for g in claim.low} | {float(claim.moderate or 0.5)}, reverse=True)
    return sorted({float(x.gamma) for x in subjects if x.gamma is not None}, reverse=True)


def seeds_deciding(claim: ClaimSpec, run: Any) -> tuple[int, list[int]]:
    """(seeds per gamma, the seeds) that decide the claim in `run`: the seeds present at every
    gamma it reads (the paired count); (0, []) without data."""
    per = seed_gammas(run)
    gs = set(claim_gammas(claim, run))
    if not gs:
        return 0, []
    seeds = [s for s, have in per.items() if gs <= have]
    if claim.check == "low_fails":  # unpaired: the smallest gamma's count
        counts = [sum(float(g) in have for have in per.values()) for g in gs]
        return min(counts), seeds
    return len(seeds), seeds


def seed_ranges(seeds: Sequence[int]) -> str:
    """0, 1, 2, 5 -> "0-2, 5"."""
    out: list[str] = []
    run_: list[int] = []
    for s in sorted(seeds):
        if run_ and s == run_[-1] + 1:
            run_.append(s)
            continue
        if run_:
            out.append(f"{run_[0]}-{run_[-1]}" if len(run_) > 1 else str(run_[0]))
        run_ = [s]
    if run_:
        out.append(f"{run_[0]}-{run_[-1]}" if len(run_) > 1 else str(run_[0]))
    return ", ".join(out) or "none"


def quick_word(claim: ClaimSpec, evidence: Any) -> Label:
    """The word decide(claim, evidence) gives, without the text around it: the checks whose
    shown numbers cost a bootstrap each (perfect_share, beats_reference) take their word from
    the same function the check decides with; the others are decided in full."""
    run, conf = evidence.run, evidence.confidence
    if claim.check == "perfect_share" and claim.subject is not None and claim.subject.gamma is not None:
        per = rundata.eval_per_seed(run.evaluation(float(claim.subject.gamma)), claim.subject.mode)
        if not per:
            return Label.NOT_TESTED
        return perfect_share_word([x.perfect_fraction for x in per.values()], conf)
    if claim.check == "beats_reference" and claim.better is not None and claim.worse is not None \
            and claim.better.gamma is not None:
        vals = rundata.eval_seed_means(run.evaluation(float(claim.better.gamma)), claim.better.mode)
        b = run.baseline(claim.worse.controller or "")
        if not vals or b is None or b.returns is None:
            return Label.NOT_TESTED
        return beats_reference_word(vals, [float(x) for x in b.returns], conf)
    return decide(claim, evidence).verdict


@dataclass(frozen=True)
class Stability:
    """A stable claim's verdict on the fresh seeds and on the first set's seed-bootstrap resamples."""

    first: Label  # the first set's word (the check's, unchanged)
    fresh: Verdict | None  # the fresh set's verdict; None without fresh data
    resample_words: tuple[Label, ...]  # the word on each resample
    first_n: int  # seeds per gamma that decided it (first set)
    fresh_n: int  # and on the fresh set
    fresh_seeds: str  # the fresh seeds, as ranges
    registered: tuple[int, int] | None  # decided_by: (seeds, fresh) written down before looking

    @property
    def final(self) -> Label:
        return final_word(self.first, None if self.fresh is None or not self.fresh.ran else self.fresh.verdict)

    @property
    def flips(self) -> bool:
        return self.final != self.first

    @property
    def share(self) -> float:
        """The share of resamples giving the first set's word (NaN without resamples)."""
        n = len(self.resample_words)
        return sum(w == self.first for w in self.resample_words) / n if n else math.nan

    @property
    def on_fresh(self) -> str:
        """"yes", "no", "n/a (...)" or "not run"."""
        if self.fresh is None or not self.fresh.ran:
            return "not run"
        if self.first == Label.NOT_TESTED:
            return f"n/a (not tested on the first set; fresh: {self.fresh.verdict.value})"
        if self.first not in DECIDED:
            return f"n/a (undetermined on the first set; fresh: {self.fresh.verdict.value})"
        return "yes" if self.fresh.verdict == self.first else f"no ({self.fresh.verdict.value})"

    def matches_registration(self) -> bool:
        return self.registered is None or (self.first_n, self.fresh_n) == self.registered

    def text(self) -> str:
        """The stability cell: 'holds on fresh seeds: yes; holds in 87% of 200 seed-bootstrap resamples'."""
        n = len(self.resample_words)
        boot = f"{self.first.value} in {self.share:.0%} of {n} seed-bootstrap resamples" if n else "no resamples"
        return f"holds on fresh seeds: {self.on_fresh}; {boot}"

    def sentence(self) -> str:
        """The evidence's closing sentence."""
        if self.fresh is None or not self.fresh.ran:
            return " Fresh seeds: not run, so whether this verdict holds on seeds it has not seen is unknown."
        base = (f" On the fresh seeds ({self.fresh_seeds}; {self.fresh_n} per gamma) the check gives "
                f"{self.fresh.verdict.value}: {self.fresh.reproduced}.")
        if self.flips:
            return base + (f" The first set's {self.first.value} flips on fresh seeds, so the claim is "
                           f"{Label.UNDETERMINED.value}, however small its p.")
        return base


def stability(claim: ClaimSpec, first: Verdict, fresh_evidence: Evidence | None, resample_evidence: Sequence[Evidence],
              first_run: Any, fresh_run: Any | None) -> Stability:
    """A stable claim's Stability: its first-set verdict `first`, decided again on the fresh
    evidence (None: no fresh data) and, for its word, on each resample's evidence."""
    fresh = decide(claim, fresh_evidence) if fresh_evidence is not None else None
    memo: dict[int, Label] = {}  # the same evidence (a repeated draw) is decided once

    def word(e: Evidence) -> Label:
        if id(e) not in memo:
            memo[id(e)] = quick_word(claim, e)
        return memo[id(e)]

    words = tuple(word(e) for e in resample_evidence) if first.ran else ()
    first_n, _ = seeds_deciding(claim, first_run)
    fresh_n, fresh_seeds = seeds_deciding(claim, fresh_run) if fresh_run is not None else (0, [])
    reg = (claim.decided_by.seeds, claim.decided_by.fresh) if claim.decided_by is not None else None
    if fresh_run is not None and claim.check not in ("trend", "fastest"):  # unpaired: every seed it reads
        gs = set(claim_gammas(claim, fresh_run))
        fresh_seeds = [s for s, have in seed_gammas(fresh_run).items() if have & gs]
    return Stability(first.verdict, fresh, words, first_n, fresh_n, seed_ranges(fresh_seeds), reg)


def is_stable(claim: ClaimSpec) -> bool:
    """Whether the claim's verdict is checked for stability (a population check across training seeds)."""
    return claim.check in STABLE_CHECKS


def assess(claims: Sequence[ClaimSpec], first: Mapping[str, Verdict], run: Any, fresh_run: Any | None,
           make_evidence: Any, *, resamples: int, seed: int) -> dict[str, Stability]:
    """claim id -> Stability for each stable claim of `claims`, given its first-set verdict
    (`first`), the first set's data tree `run`, the fresh set's (None: absent) and
    `make_evidence(tree)`, the report's evidence over a tree. One set of seed-bootstrap draws
    (seed_draws) serves every claim."""
    stable = [c for c in claims if is_stable(c)]
    if not stable:
        return {}
    draws = seed_draws(run, resamples, seed)
    views: dict[tuple, Evidence] = {}  # a multiset drawn twice is decided once (few seeds repeat draws)
    resampled = [views.setdefault(_key(d), make_evidence(SeedView(run, run, d))) for d in draws]
    fresh_ev = make_evidence(SeedView(fresh_run, run)) if fresh_run is not None else None
    return {c.id: stability(c, first[c.id], fresh_ev, resampled, run, fresh_run) for c in stable}


def _key(draw: Draw) -> tuple:
    return tuple((g, tuple(draw[g])) for g in sorted(draw))


def stability_rows(claims: Sequence[ClaimSpec], found: Mapping[str, Stability]) -> list[dict[str, str]]:
    """The report's stability table: per stable claim the first set's word, on fresh seeds, the
    bootstrap share, and the claim's word."""
    rows = []
    for c in claims:
        st = found.get(c.id)
        if st is None:
            continue
        n = len(st.resample_words)
        rows.append({"id": c.id, "first": st.first.value, "fresh": st.on_fresh,
                     "bootstrap": f"{st.share:.0%} of {n}" if n else "none", "verdict": st.final.value,
                     "seeds": f"{st.first_n} + {st.fresh_n} fresh"})
    return rows


def registration_rows(claims: Sequence[ClaimSpec], found: Mapping[str, Stability]) -> list[dict[str, str]]:
    """The appendix's pre-registration table: per stable claim the seeds per gamma that decide
    it and the fresh seeds that must repeat it, as written in published.yaml, the seeds the
    data have, and why that number."""
    rows = []
    for c in claims:
        if c.decided_by is None:
            continue
        st = found.get(c.id)
        ran = f"{st.first_n} + {st.fresh_n}" if st is not None else "not run"
        ok = st is None or st.matches_registration()
        rows.append({"id": c.id, "registered": f"{c.decided_by.seeds} + {c.decided_by.fresh}",
                     "ran": ran + ("" if ok else " (differs from the pre-registration)"), "why": c.decided_by.why})
    return rows


def stability_note(found: Mapping[str, Stability], fresh_seeds: str, resamples: int, seed: int) -> str:
    """The Method's paragraph on verdict stability."""
    flipped = [k for k, st in found.items() if st.flips]
    absent = [k for k, st in found.items() if st.fresh is None or not st.fresh.ran]
    text = (f"Each of the {len(found)} population verdicts decided across training seeds is decided again, by the "
            f"same check, on a fresh seed set disjoint from the first at every gamma ({fresh_seeds}; the train-fresh "
            f"and evaluate-fresh stages, data/fresh/), and on {resamples} seed-bootstrap resamples of the first set "
            f"(seeds drawn with replacement jointly across gammas, so the paired tests stay paired; numpy seed "
            f"{seed}). A verdict that the fresh seeds do not repeat (confirmed, consistent or contradicted, and "
            f"another word there) flips on fresh seeds and is {Label.UNDETERMINED.value}, however small its p; the "
            "bootstrap share, how often the first set's word recurs on resamples of the same seeds, is shown, not "
            "deciding. How many seeds decide each claim was written down before the fresh seeds were looked at "
            "(published.yaml `decided_by`; Appendix A). ")
    if absent:
        text += (f"The fresh seeds are absent for {', '.join(absent)} (run the train-fresh and evaluate-fresh "
                 "stages): their verdicts are the first set's, unconfirmed. ")
    if flipped:
        text += f"Flipped on fresh seeds, so {Label.UNDETERMINED.value}: {', '.join(flipped)}."
    elif found and not absent:
        text += "No verdict flips on fresh seeds."
    return text.strip()


def fresh_set_text(report: Any, train: Any) -> str:
    """The fresh seeds as params give them (config.ReportParams.fresh_seeds_for): "40-59 at every
    gamma, 40-79 at gamma = 1"."""
    gammas = [float(g) for g in train.gammas]
    parts = []
    other = next((g for g in gammas if g != 1.0), None)
    if other is not None:
        parts.append(f"seeds {seed_ranges(report.fresh_seeds_for(train, other))} at every gamma")
    if 1.0 in gammas:
        parts.append(f"{seed_ranges(report.fresh_seeds_for(train, 1.0))} at gamma = 1")
    return ", ".join(parts) or "none"
