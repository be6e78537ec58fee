"""The report's evidence: what a claim's subject names, read from the data tree (a RunData).

`RunEvidence` has one method per check (verdict.CheckName); claims.decide calls the one a
claim's check names. Each gathers the numbers (baseline returns, evaluations, training
summaries and curves, the leader stage's runs) and applies the pure check of checks.py or
comparisons.py, adding what only the data tree knows (diverged seeds, sensitivity
alternatives, the leader stage's load).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Mapping, Sequence, TypeVar

import numpy as np

from cpreplicate.dataio import rundata
from cpreplicate.analysis.checks import (
    check_arithmetic,
    check_below_threshold,
    check_beats_reference,
    check_fastest,
    check_low_fails,
    check_outcome_share,
    check_outperforms,
    check_perfect_share,
    check_single_run_time,
    check_trend,
    check_trial_mean,
    never_balances_outcomes,
    never_perfect_outcomes,
)
from cpreplicate.analysis.claims import ClaimSpec, Evidence, Measure, Published, Subject
from cpreplicate.analysis.comparisons import Censored, check_hardware, check_leader_hardware, check_ratio
from cpreplicate.analysis.prose import diverged_note, pct, unsolved
from cpreplicate.analysis.verdict import (
    EPISODE_BAND,
    EQUIVALENCE_SENSITIVITY,
    NEVER_BALANCES_MAX_MEAN,
    NEVER_BALANCES_SENSITIVITY,
    Verdict,
    equivalence_margin,
    not_run,
)
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import EvalMode, Label
from cpreplicate.dataio.rundata import REFERENCE, LeaderRun, read_config_dir
from cpreplicate.analysis.stats import median_ci

T = TypeVar("T")
Diverged = Sequence[tuple[float, Sequence[int]]]  # (gamma, its diverged seeds)

LEADER_LABELS = {"leaderboard": "leaderboard DQN", "zoo": "zoo DQN", "ppo": "PPO",
                 "reference": "paper-style REINFORCE loop"}


def _or(value: T | None, default: T) -> T:
    return default if value is None else value


def _subj(subject: Subject | None) -> Subject:
    """A subject the claim schema requires of the claim's check (claims.REQUIRED)."""
    if subject is None:
        raise BadInput("published.yaml: a claim's check reads a subject the claim does not name")
    return subject


def _num(value: float | None) -> float:
    """A number the claim schema requires of the claim's check (claims.REQUIRED)."""
    if value is None:
        raise BadInput("published.yaml: a claim's check reads a number the claim does not give")
    return float(value)


def _div(gamma: float, seeds: Sequence[int]) -> tuple[tuple[float, tuple[int, ...]], ...]:
    return ((float(gamma), tuple(seeds)),) if seeds else ()


def _with(v: Verdict, diverged: Diverged) -> Verdict:
    """The verdict with a sentence naming the diverged seeds among its values."""
    if not v.ran:
        return v
    note = diverged_note(diverged)
    return replace(v, evidence=v.evidence + note) if note else v


def _baseline_returns(run: rundata.RunData, controller: str) -> tuple[list[float] | None, str]:
    d = run.baseline_dir(controller)
    b = run.baseline(controller)
    if b is None or b.returns is None:
        return None, f"{d / 'returns.csv'} missing"
    return [float(x) for x in b.returns], str(d / "returns.csv")


def _eval_means(run: rundata.RunData, gamma: float, mode: EvalMode) -> tuple[list[float] | None, str]:
    vals = rundata.eval_seed_means(run.evaluation(gamma), mode)
    return (vals or None), f"{run.eval_path(gamma)} missing or without mode {mode!r}"


def _gather_scores(run: rundata.RunData, subj: Subject) -> tuple[list[float] | None, str]:
    if subj.source == "baseline":
        vals, where = _baseline_returns(run, _or(subj.controller, ""))
        return vals, "trials" if vals is not None else where
    vals, where = _eval_means(run, float(_gamma(subj)), subj.mode)
    return vals, "seeds" if vals is not None else where


def _gamma(subj: Subject | None) -> float:
    if subj is None or subj.gamma is None:
        raise BadInput(f"published.yaml: subject {subj} names no gamma")
    return float(subj.gamma)


def perfect_eval_outcomes(run: rundata.RunData, gamma: float, mode: EvalMode) -> dict[str, list[bool]]:
    """Per seed, under each reading of "200.0 ± 0.0": every trial at the cap; mean at least
    one step short of it; Gym's solved threshold."""
    per = rundata.eval_per_seed(run.evaluation(gamma), mode)
    return {
        f"all trials at {MAX_STEPS}": [v.perfect_fraction >= 1.0 for v in per.values()],
        f"mean >= {MAX_STEPS - 1}": [v.mean >= MAX_STEPS - 1 for v in per.values()],
        f"mean >= {SOLVE_THRESHOLD:g}": [v.mean >= SOLVE_THRESHOLD for v in per.values()],
    }


def _medians_text(per: Mapping[float, Mapping[int, float]], confidence: float, digits: int = 1) -> str:
    parts = []
    for g in sorted(per, reverse=True):
        vals = list(per[g].values())
        lo, hi = median_ci(vals, confidence)
        parts.append(f"gamma {g!r}: {unsolved(float(np.median(vals)), digits)} [{unsolved(lo, digits)}, "
                     f"{unsolved(hi, digits)}]")
    return "; ".join(parts)


# --- Section 4.2: the leader stage's runs ----------------------------------------------------


def leader_run(run: rundata.RunData, config: str) -> LeaderRun | None:
    """data/leader/<config>/, validated across its files (cached); None if absent."""
    d = run.leader_dir(config)
    return run.cached(("leader", config), lambda: read_config_dir(d) if d.is_dir() else None)


def _leader_seeds(lr: LeaderRun) -> dict[int, Any]:
    """seed -> its outcome in a leader configuration's summary.json, by seed (as rundata.seeds_of)."""
    return {int(k): v for k, v in sorted(lr.summary.seeds.items(), key=lambda kv: int(kv[0]))}


def seconds_per_step(lr: LeaderRun | None) -> dict[int, float]:
    """seed -> its training seconds over its environment steps (timing.json, summary.json);
    {} without timing.json."""
    if lr is None or lr.timing is None:
        return {}
    steps = {int(k): v.env_steps for k, v in lr.summary.seeds.items()}
    return {int(k): t.train_seconds / steps[int(k)] for k, t in sorted(lr.timing.per_seed.items(), key=lambda kv: int(kv[0]))
            if steps.get(int(k))}


def reference_repeats(run: rundata.RunData) -> list[tuple[str, float]]:
    """The paper-style loop's timings in the leader stage (data/leader/reference/, one per
    seed), as check_hardware's `repeats`: [("leader stage, seed 0", seconds per step), ...]."""
    return [(f"leader stage, seed {s}", sps) for s, sps in seconds_per_step(leader_run(run, REFERENCE)).items()]


def _bounds(seeds: Mapping[int, Any], measure: Measure, seconds: Mapping[int, float] | None, label: str,
            budget: str) -> Censored:
    """Per seed what is known of `measure` at Gym's rule. A run that stopped without meeting
    the rule after n episodes had not met it by then: its episodes before solve exceed n - 100
    (the rule needs a full window), its episodes trained exceed n, its seconds exceed its own."""
    lower, upper = [], []
    for s, v in sorted(seeds.items()):
        solved = rundata.is_solved(v)
        if measure == "episodes":
            x = float(v.solved_gym) if solved else float(max(0, v.episodes - GYM_WINDOW + 1))
        elif measure == "trained_episodes":
            x = float(v.solved_gym + GYM_WINDOW) if solved else float(v.episodes + 1)
        else:  # seconds
            if seconds is None:
                raise BadInput(f"{label}: wall seconds per run are not recorded (measure 'seconds')")
            x = float(seconds[s])
        lower.append(x)
        upper.append(x if solved else math.inf)
    return Censored(label, tuple(lower), tuple(upper), budget, "s" if measure == "seconds" else "episodes")


def gather_censored(run: rundata.RunData, subj: Subject, measure: Measure | None = None) -> tuple[Censored | None, str]:
    """A Section 4.2 subject: {source: leader, config} or {source: train, gamma}, with its
    measure. (None, why) when its data are absent."""
    measure = measure or subj.measure
    if subj.source == "leader":
        cfg = _or(subj.config, "")
        lr = leader_run(run, cfg)
        if lr is None:
            return None, f"{run.leader_dir(cfg)} missing (cpreplicate leader writes it)"
        secs = None
        if lr.timing is not None:
            secs = {int(k): v.train_seconds for k, v in lr.timing.per_seed.items()}
        elif measure == "seconds":
            return None, f"{run.leader_dir(cfg) / 'timing.json'} missing"
        return _bounds(_leader_seeds(lr), measure, secs, _or(subj.label, LEADER_LABELS.get(cfg, cfg)),
                       f"{lr.summary.budget:,} {lr.summary.budget_unit}"), str(run.leader_dir(cfg))
    if subj.source == "train":
        g = _gamma(subj)
        summary = run.summary(g)
        if summary is None:
            return None, f"{run.train_dir(g) / 'summary.json'} missing"
        if measure == "seconds":
            raise BadInput("published.yaml: the engine trains a gamma's seeds together; no per-run seconds "
                           "(use the leader stage's reference loop)")
        return _bounds(rundata.seeds_of(summary), measure, None, _or(subj.label, f"REINFORCE (gamma = {g!r})"),
                       f"{rundata.budget(summary):,.0f} episodes"), str(run.train_dir(g))
    raise BadInput(f"published.yaml: unknown source {subj.source!r} for a Section 4.2 check; allowed: leader, train")


class RunEvidence(Evidence):
    """A claim's numbers from the data tree: baseline, train, eval and leader outputs."""

    source = "the data tree"

    def __init__(self, run: rundata.RunData, published: Published, confidence: float,
                 reference_timing: Mapping[str, Any] | None = None, reference_timing_path: str = "") -> None:
        self.run = run
        self.published = published  # claims refer to each other (episodes_from, of)
        self.confidence = confidence
        self.reference_timing = reference_timing  # paper/reference_timing.json (loading.load_reference_timing)
        self.reference_timing_path = reference_timing_path

    # --- single-run and population tests ------------------------------------------------

    def trial_mean(self, claim: ClaimSpec) -> Verdict:
        vals, where = _baseline_returns(self.run, _or(_subj(claim.subject).controller, ""))
        if vals is None:
            return not_run(where)
        value = _num(claim.value)
        margins = [(f"margin {f:g} x gap", equivalence_margin(value, f)) for f in EQUIVALENCE_SENSITIVITY]
        return check_trial_mean(value, vals, spread=claim.spread, margin=equivalence_margin(value),
                                n_published=int(_or(claim.trials, len(vals))), alpha=1.0 - self.confidence,
                                unit=_or(claim.unit, ""), margins=margins)

    def below_threshold(self, claim: ClaimSpec) -> Verdict:
        vals, where = _baseline_returns(self.run, _or(_subj(claim.subject).controller, ""))
        if vals is None:
            return not_run(where)
        return check_below_threshold(_num(claim.threshold), vals, confidence=self.confidence,
                                     unit=_or(claim.unit, ""), window=GYM_WINDOW)

    def outcome_share(self, claim: ClaimSpec) -> Verdict:
        run, subj, outcome = self.run, _subj(claim.subject), claim.outcome
        g = _gamma(subj)
        div = _div(g, rundata.diverged_seeds(run.summary(g)))
        if outcome == "published_run":
            return _with(self._published_run(claim), div)
        if outcome == "perfect_eval":
            mode = subj.mode
            if not rundata.eval_per_seed(run.evaluation(g), mode):
                return not_run(f"{run.eval_path(g)} missing or without mode {mode!r}")
            readings = perfect_eval_outcomes(run, g, mode)
            first = next(iter(readings))
            v = check_outcome_share(readings[first], outcome=f"evaluate perfectly ({first}, {mode} mode)",
                                    confidence=self.confidence, sensitivity=list(readings.items()))
            return _with(v, div)
        curves = run.curves(g)
        if not curves:
            return not_run(f"{run.train_dir(g) / 'curves.csv'} missing")
        summary = run.summary(g)
        if outcome == "never_perfect":
            horizon = int(_num(claim.value))
            levels = (float(MAX_STEPS), SOLVE_THRESHOLD, 150.0)
            diverged = set(rundata.diverged_seeds(summary))
            sens = [(f"perfect = {lv:g} steps", never_perfect_outcomes(curves, diverged, horizon, lv)) for lv in levels]
            v = check_outcome_share(sens[0][1], outcome=f"never play a {MAX_STEPS}-step episode within {horizon:,} episodes",
                                    confidence=self.confidence, sensitivity=sens)
            return _with(v, div)
        # never_balances
        sens = [(f"{lv:g} steps", never_balances_outcomes(curves, lv)) for lv in NEVER_BALANCES_SENSITIVITY]
        v = check_outcome_share(never_balances_outcomes(curves, NEVER_BALANCES_MAX_MEAN),
                                outcome=f"never exceed a trailing {GYM_WINDOW}-episode mean of "
                                        f"{NEVER_BALANCES_MAX_MEAN:g} steps",
                                confidence=self.confidence, sensitivity=sens)
        return _with(v, div)

    def _published_run(self, claim: ClaimSpec) -> Verdict:
        """The paper's gamma = 1 run as one outcome per seed: it met Gym's rule within a factor
        EPISODE_BAND of the published episodes trained and its evaluation was perfect (every
        trial at the cap). The evaluation alone and wider bands are the sensitivity."""
        run, subj = self.run, _subj(claim.subject)
        g, mode = _gamma(subj), subj.mode
        per = rundata.eval_per_seed(run.evaluation(g), mode)
        summary = run.summary(g)
        if not per or summary is None:
            return not_run(f"{run.eval_path(g)} (mode {mode!r}) or {run.train_dir(g) / 'summary.json'} missing")
        published = _num(self.published.claim(_or(claim.episodes_from, "")).value)
        tt = rundata.time_to_solve(summary)
        seeds = sorted(set(per) & set(tt))

        def joint(band: float | None, perfect: str = "all") -> list[bool]:
            out = []
            for s in seeds:
                t, solved = tt[s]
                near = band is None or (solved and published / band <= t <= published * band)
                good = per[s].perfect_fraction >= 1.0 if perfect == "all" else per[s].mean >= SOLVE_THRESHOLD
                out.append(bool(near and good))
            return out

        sens = [(f"band x{EPISODE_BAND:g}, all trials at {MAX_STEPS}", joint(EPISODE_BAND)),
                (f"band x{EPISODE_BAND ** 2:g}, all trials at {MAX_STEPS}", joint(EPISODE_BAND ** 2)),
                (f"band x{EPISODE_BAND:g}, mean >= {SOLVE_THRESHOLD:g}", joint(EPISODE_BAND, "gym")),
                (f"evaluation alone (all trials at {MAX_STEPS})", joint(None))]
        lo, hi = published / EPISODE_BAND, published * EPISODE_BAND
        return check_outcome_share(sens[0][1], outcome=(f"both meet Gym's rule after {lo:,.0f} to {hi:,.0f} episodes "
                                                        f"trained (a factor {EPISODE_BAND:g} of {published:,.0f}) and "
                                                        f"evaluate perfectly ({mode} mode)"),
                                   confidence=self.confidence, sensitivity=sens)

    def single_run_time(self, claim: ClaimSpec) -> Verdict:
        if _subj(claim.subject).source == "leader":
            return self._leader_single_run(claim)
        g = _gamma(_subj(claim.subject))
        summary = self.run.summary(g)
        if summary is None:
            return not_run(f"{self.run.train_dir(g) / 'summary.json'} missing")
        tt = rundata.time_to_solve(summary)
        v = check_single_run_time(_num(claim.value), [t for t, _ in tt.values()], [e for _, e in tt.values()],
                                  confidence=self.confidence, unit=_or(claim.unit, "episodes"))
        return _with(v, _div(g, rundata.diverged_seeds(summary)))

    def _per_gamma_metric(self, claim: ClaimSpec, metric: str) -> tuple[dict[float, dict[int, float]], list]:
        per: dict[float, dict[int, float]] = {}
        diverged: list = []
        for g in self.run.gammas():
            if metric == "episodes_to_solve":
                summary = self.run.summary(g)
                if summary is None:
                    continue
                per[g] = rundata.solve_episodes(summary)
                diverged += _div(g, rundata.diverged_seeds(summary))
            else:  # eval_mean
                mode = _subj(claim.subject).mode if _subj(claim.subject) is not None else "sample"
                ev = self.run.evaluation(g)
                vals = rundata.eval_per_seed(ev, mode)
                if vals:
                    per[g] = {s: v.mean for s, v in vals.items()}
                    diverged += _div(g, rundata.eval_diverged(ev))
        return per, diverged

    def trend(self, claim: ClaimSpec) -> Verdict:
        metric = _or(claim.metric, "episodes_to_solve")
        per, diverged = self._per_gamma_metric(claim, metric)
        label = "episodes to solve" if metric == "episodes_to_solve" else "evaluation mean"
        v = check_trend(per, claimed=_or(claim.direction, "decreasing"), among_from=float(_or(claim.among_from, 0.0)),
                        confidence=self.confidence, label=label)
        if not v.ran:
            return v
        ev = (v.evidence + f" Medians with exact (order-statistic) {pct(self.confidence)} CIs: "
              + _medians_text(per, self.confidence) + ".")
        return _with(replace(v, evidence=ev), diverged)

    def fastest(self, claim: ClaimSpec) -> Verdict:
        per, diverged = self._per_gamma_metric(claim, "episodes_to_solve")
        lo = float(_or(claim.among_from, 0.0))
        among = [g for g in per if g >= lo]
        v = check_fastest(per, best_gamma=float(_or(claim.best_gamma, 1.0)), among=among, confidence=self.confidence)
        return _with(v, diverged)

    def low_fails(self, claim: ClaimSpec) -> Verdict:
        solved: dict[float, tuple[int, int]] = {}
        diverged: list = []
        for g in self.run.gammas():
            summary = self.run.summary(g)
            if summary is None:
                continue
            sm = rundata.solved_map(summary)
            solved[g] = (sum(v is not None for v in sm.values()), len(sm))
            diverged += _div(g, rundata.diverged_seeds(summary))
        v = check_low_fails(solved, low=[float(x) for x in claim.low], moderate=float(_or(claim.moderate, 0.5)),
                            confidence=self.confidence)
        return _with(v, diverged)

    def beats_reference(self, claim: ClaimSpec) -> Verdict:
        b, w = _subj(claim.better), _subj(claim.worse)
        vals, where = _eval_means(self.run, _gamma(b), b.mode)
        if vals is None:
            return not_run(where)
        ref, rwhere = _baseline_returns(self.run, _or(w.controller, ""))
        if ref is None:
            return not_run(rwhere)
        v = check_beats_reference(vals, ref, label=_or(b.label, "better"), reference_label=_or(w.label, "reference"),
                                  confidence=self.confidence)
        return _with(v, _div(_gamma(b), rundata.eval_diverged(self.run.evaluation(_gamma(b)))))

    def perfect_share(self, claim: ClaimSpec) -> Verdict:
        g, mode = _gamma(_subj(claim.subject)), _subj(claim.subject).mode
        ev = self.run.evaluation(g)
        per = rundata.eval_per_seed(ev, mode)
        if not per:
            return not_run(f"{self.run.eval_path(g)} missing or without mode {mode!r}")
        v = check_perfect_share([(x.perfect_fraction, x.mean) for _, x in sorted(per.items())], cap=float(MAX_STEPS),
                                label=f"REINFORCE (gamma = {g!r}, {mode} mode)", confidence=self.confidence)
        return _with(v, _div(g, rundata.eval_diverged(ev)))

    def outperforms(self, claim: ClaimSpec) -> Verdict:
        b, bo = _gather_scores(self.run, _subj(claim.better))
        w, wo = _gather_scores(self.run, _subj(claim.worse))
        if b is None or w is None:
            return not_run(bo if b is None else wo)
        refs = []
        for r in claim.references:
            vals, over = _gather_scores(self.run, r)
            refs.append((_or(r.label, _or(r.controller, "reference")), vals, over))
        worse_label = _or(_subj(claim.worse).label, "worse")
        v = check_outperforms(b, w, better_label=_or(_subj(claim.better).label, "better"), worse_label=worse_label,
                              confidence=self.confidence, better_over=bo, worse_over=wo, references=refs)
        for reading in claim.readings:
            vals, over = _gather_scores(self.run, reading)
            label = _or(reading.label, _or(reading.controller, "reading"))
            if vals is None:
                v = replace(v, sensitivity=(*v.sensitivity, (label, Label.NOT_TESTED.value)))
                continue
            rv = check_outperforms(vals, w, better_label=label, worse_label=worse_label, confidence=self.confidence,
                                   better_over=over, worse_over=wo)
            v = replace(v, sensitivity=(*v.sensitivity, (label, rv.verdict.value)),
                        evidence=f"{v.evidence} Read as {label}: {rv.verdict.value}; {rv.evidence}")
        return v

    def ratio(self, claim: ClaimSpec) -> Verdict:
        run = self.run
        num, nwhere = gather_censored(run, _subj(claim.numerator))
        den, dwhere = gather_censored(run, _subj(claim.denominator))
        if num is None or den is None:
            return not_run(nwhere if num is None else dwhere)
        alts = []
        for alt in claim.sensitivity:
            n_alt = gather_censored(run, alt.numerator.applied(_subj(claim.numerator)) if alt.numerator else _subj(claim.numerator))[0]
            d_alt = gather_censored(run, alt.denominator.applied(_subj(claim.denominator)) if alt.denominator
                                    else _subj(claim.denominator))[0]
            alts.append((alt.label, n_alt or Censored(alt.label, (), ()), d_alt or Censored(alt.label, (), ())))
        bound, value = _num(claim.bound), _num(claim.value)
        v = check_ratio(num, den, bound=bound, published=None if value == bound else value,
                        confidence=self.confidence, what=_or(claim.ratio, "ratio"), sensitivity=alts)
        sides = (_subj(claim.numerator), _subj(claim.denominator))
        if v.ran and all(x.measure == "seconds" for x in sides):
            loads: list[str] = []  # one entry per distinct stage run (usually both sides ran in one)
            for x in sides:
                lr = leader_run(run, _or(x.config, ""))
                if lr is not None and lr.timing is not None:
                    text = f"{', '.join(f'{a:g}' for a in lr.timing.load_average)} with {lr.timing.workers} workers"
                    loads += [text] if text not in loads else []
            v = replace(v, evidence=v.evidence + " Both sides ran on this machine, each run alone in a worker process "
                        "of the leader stage, so the ratio needs no hardware normalisation (load average when the "
                        "stage started: " + "; ".join(loads) + ").")
        return v

    # --- hardware, arithmetic ------------------------------------------------------------

    def hardware(self, claim: ClaimSpec) -> Verdict:
        if _subj(claim.subject).source == "leader":
            return self._leader_hardware(claim)
        g = _gamma(_subj(claim.subject))
        episodes = _num(self.published.claim(_or(claim.episodes_from, "")).value)
        curves = self.run.curves(g) or {}
        mix = [float(np.mean(s)) for s in curves.values() if len(s)]
        timing, summary = self.run.timing(g), self.run.summary(g)
        engine = None
        if timing is not None and summary is not None:
            total = sum(v.episodes for v in rundata.seeds_of(summary).values())
            engine = timing.wall_seconds / total if total else None
        ref = self.reference_timing
        return check_hardware(_num(claim.value), episodes, mix,
                              None if ref is None else float(ref["seconds_per_step"]),
                              engine_seconds_per_episode=engine,
                              where=self.reference_timing_path or "the reference timing",
                              measured="" if ref is None else ", ".join(str(ref[k]) for k in ("sample", "machine")
                                                                        if k in ref),
                              repeats=reference_repeats(self.run))

    def arithmetic(self, claim: ClaimSpec) -> Verdict:
        if claim.of is None:
            raise BadInput(f"published.yaml: claim {claim.id}: check 'arithmetic' needs 'of'")
        a, b = claim.of
        num, den = _num(self.published.claim(a).value), _num(self.published.claim(b).value)
        return check_arithmetic(_num(claim.value), num / den, relation=_or(claim.relation, "approx"),
                                digits=claim.digits, what=f"{a} / {b} = {num:g} / {den:g}")

    # --- Section 4.2 -----------------------------------------------------------------------

    def _leader_single_run(self, claim: ClaimSpec) -> Verdict:
        """leaderboard-episodes: the published episodes before solve among our runs of the
        configuration, as check_single_run_time; each `sensitivity` configuration decided alike."""
        subj = _subj(claim.subject)

        def one(cfg: str) -> tuple[Verdict | None, Censored | None, str]:
            cen, where = gather_censored(self.run, subj.model_copy(update={"config": cfg}), "episodes")
            if cen is None:
                return None, None, where
            v = check_single_run_time(_num(claim.value), cen.lower, [not math.isinf(u) for u in cen.upper],
                                      confidence=self.confidence, unit=_or(claim.unit, "episodes"))
            return v, cen, where

        v, cen, where = one(_or(subj.config, ""))
        if v is None or cen is None:
            return not_run(where)
        ev = (f"{cen.solved_text()}. " + v.evidence + f" A run that never met the rule is censored at its last "
              f"episode minus {GYM_WINDOW - 1} (it had not solved by then); no number stands in for it.")
        sens = list(v.sensitivity)
        for cfg in subj.sensitivity:
            v2, cen2, _ = one(cfg)
            if v2 is None or cen2 is None:
                sens.append((f"{cfg} config", Label.NOT_TESTED))
                continue
            sens.append((f"{cfg} config", v2.verdict))
            ev += f" Sensitivity, {cen2.label}: {cen2.solved_text()}; {v2.reproduced}; {v2.verdict}."
        return replace(v, evidence=ev, sensitivity=tuple(sens))

    def _leader_hardware(self, claim: ClaimSpec) -> Verdict:
        run, cfg = self.run, _or(_subj(claim.subject).config, "")
        lr = leader_run(run, cfg)
        if lr is None:
            return not_run(f"{run.leader_dir(cfg)} missing (cpreplicate leader writes it)")
        if lr.timing is None:
            return not_run(f"{run.leader_dir(cfg) / 'timing.json'} missing")
        seeds = _leader_seeds(lr)
        steps = sum(v.env_steps for v in seeds.values())
        seconds = sum(t.train_seconds for t in lr.timing.per_seed.values())
        cen, _ = gather_censored(run, _subj(claim.subject), "episodes")
        label = LEADER_LABELS.get(cfg, cfg)
        episodes = _num(self.published.claim(_or(claim.episodes_from, "")).value)
        return check_leader_hardware(_num(claim.value), episodes, seconds / steps if steps else None,
                                     [float(v.env_steps) for v in seeds.values() if rundata.is_solved(v)],
                                     label=f"stable-baselines3's {label}" if lr.summary.algorithm != "reinforce"
                                     else label,
                                     n_runs=len(seeds), solved_text=cen.solved_text() if cen else "",
                                     per_run=list(seconds_per_step(lr).values()))
