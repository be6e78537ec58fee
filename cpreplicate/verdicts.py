"""Verdicts: one check per claim `kind` of paper/published.yaml, dispatched through `KINDS`.

The `check_*` functions are pure: they take the published value(s) and already-loaded
reproduced data (plain numbers and sequences; no file access) and return a `Verdict`.
`KINDS` maps every kind to the function that gathers what a claim's `subject` names from a
`cpreplicate.rundata.RunData` and calls its check; `decide` is the one entry point, and an
unknown kind is a BadInput naming the allowed ones. The published numbers themselves live
only in paper/published.yaml. Every threshold a verdict depends on is a named constant
below (the task's own: cpreplicate.cartpole), and `RULES` describes them for the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from cpreplicate import rundata as R
from cpreplicate.cartpole import GYM_WINDOW, MAX_STEPS
from cpreplicate.errors import BadInput
from cpreplicate.stats import bootstrap_ci, trailing_means

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
INCONCLUSIVE = "inconclusive"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE)

# --- thresholds ---------------------------------------------------------------------------
# Ordering claims ("higher gamma learns in fewer episodes"): Spearman's rank correlation
# between gamma and the per-gamma statistic, signed so that the claimed direction is
# positive. At least MONOTONE_RHO_REPRODUCED (and the claimed best gamma best or tied
# within CI) -> reproduced; below MONOTONE_RHO_CONTRADICTED (no clear trend, or the
# opposite one) -> not reproduced; in between -> inconclusive.
MONOTONE_RHO_REPRODUCED = 0.8
MONOTONE_RHO_CONTRADICTED = 0.4
# A rank correlation over fewer gammas than this says nothing.
MONOTONE_MIN_GAMMAS = 3
# Wall times (and shares built from them) depend on the machine, which is not the paper's.
# Outside the CI but within this factor of the reproduced mean -> inconclusive (hardware can
# explain it); beyond it -> not reproduced.
WALL_TIME_FACTOR = 2.0
# "Never balances for more than a few steps": no seed's trailing mean over the Gym window
# (published.yaml constants.gym_trials) may exceed this many steps. A uniformly random
# policy lasts about 22 steps on CartPole, so this is "no better than chance".
NEVER_BALANCES_MAX_MEAN = 30.0
# Relative slack when testing whether a published value lies in an interval, so that e.g.
# 200.0 counts as inside the collapsed interval [200.0, 200.0].
_EPS = 1e-9

RULES: tuple[tuple[str, str, str], ...] = (
    ("mean_in_ci", "published mean inside the bootstrap CI", "reproduced if the published mean lies inside the bootstrap CI of the reproduced mean (over seeds, or over trials for the baseline), else not reproduced"),
    ("below_threshold", "whole CI below the threshold", "reproduced if the CI's upper end is below the threshold, not reproduced if its lower end is at or above it, else inconclusive"),
    ("wall_time", f"factor {WALL_TIME_FACTOR:g}", "reproduced if the published time lies inside the CI of the reproduced wall times (one per training run: the seeds of a gamma train together); inconclusive if outside but within the factor (different hardware); else not reproduced"),
    ("ratio", f"factor {WALL_TIME_FACTOR:g} / whole CI", "approx: as wall_time, on the share; lt: reproduced if the whole CI of the share is below the published bound, not reproduced if entirely at or above, else inconclusive"),
    ("never_perfect", "no cap-step episode", "reproduced if no seed plays a cap-step episode within the stated number of episodes and every seed trained that long; not reproduced if any seed does; inconclusive if the runs were shorter"),
    ("never_balances", f"{NEVER_BALANCES_MAX_MEAN:g} steps", "reproduced if no seed's trailing mean over the Gym window ever exceeds this (a random policy lasts about 22 steps), else not reproduced"),
    ("monotone", f"rho >= {MONOTONE_RHO_REPRODUCED:g} / < {MONOTONE_RHO_CONTRADICTED:g}", f"Spearman rank correlation of gamma and the per-gamma statistic (signed so the claimed direction is positive, at least {MONOTONE_MIN_GAMMAS} gammas): reproduced if >= the first value and the claimed best gamma is best or its CI overlaps the best one's; not reproduced if below the second value or the best gamma is beaten; else inconclusive"),
    ("outperforms", "disjoint CIs", "reproduced if the better population's CI lies entirely above the other's; not reproduced if its CI's upper end is at or below the other's lower end; else inconclusive"),
    ("external", "not re-run", "numbers about another algorithm are references only: inconclusive"),
)


@dataclass(frozen=True)
class Verdict:
    verdict: str  # one of VERDICTS
    reproduced: str  # the reproduced value, as text
    difference: str  # reproduced minus published, as text ("n/a" when meaningless)
    evidence: str  # one or two sentences saying why

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS}")


def not_run(reason: str) -> Verdict:
    """The data a check needs are absent."""
    return Verdict(INCONCLUSIVE, "not run", "n/a", reason)


# --- helpers ------------------------------------------------------------------------------


def pct(confidence: float) -> str:
    return f"{confidence * 100:g}%"


def fmt(x: float, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}f}"


def fmt_ci(ci: Sequence[float], digits: int = 2) -> str:
    return f"[{fmt(ci[0], digits)}, {fmt(ci[1], digits)}]"


def _spread_text(ci: Sequence[float], n: int, over: str, confidence: float, pct_fmt: bool = False) -> str:
    """"95% CI [lo, hi], n = 3 seeds", or just "n = 1 run" when there is nothing to resample."""
    if n == 1:
        return f"n = 1 {over}"
    inner = f"[{ci[0]:.1%}, {ci[1]:.1%}]" if pct_fmt else fmt_ci(ci)
    return f"{pct(confidence)} CI {inner}, n = {n} {over}"


def _inside(x: float, lo: float, hi: float) -> bool:
    tol = _EPS * max(1.0, abs(x), abs(lo), abs(hi))
    return lo - tol <= x <= hi + tol


def _mean_ci(values: Sequence[float], confidence: float, ci: Sequence[float] | None = None) -> tuple[float, tuple[float, float]]:
    arr = np.asarray(values, dtype=np.float64)
    lo, hi = ci if ci is not None else bootstrap_ci(arr, "mean", confidence)
    return float(arr.mean()), (float(lo), float(hi))


def _ranks(x: Sequence[float]) -> np.ndarray:
    """Ranks 1..n, ties get their average rank."""
    arr = np.asarray(x, dtype=np.float64)
    order = np.argsort(arr, kind="stable")
    ranks = np.empty(arr.size, dtype=np.float64)
    i = 0
    while i < arr.size:
        j = i
        while j + 1 < arr.size and arr[order[j + 1]] == arr[order[i]]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation (average ranks for ties); nan if either side is constant.
    Infinite values rank above every finite one."""
    rx, ry = _ranks(x), _ranks(y)
    if rx.size < 2 or np.all(rx == rx[0]) or np.all(ry == ry[0]):
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


# --- one function per kind ----------------------------------------------------------------


def check_mean_in_ci(
    published: float,
    values: Sequence[float],
    *,
    confidence: float = 0.95,
    over: str = "seeds",
    unit: str = "",
    spread: float | None = None,
    ci: Sequence[float] | None = None,
) -> Verdict:
    """Published mean inside the bootstrap CI of the mean of `values` -> reproduced.

    `ci` may pass an interval computed elsewhere (e.g. an eval file's across_seeds.ci95)."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    mean, (lo, hi) = _mean_ci(values, confidence, ci)
    std = float(np.std(np.asarray(values, dtype=np.float64), ddof=0))
    n = len(values)
    u = f" {unit}" if unit else ""
    inside = _inside(published, lo, hi)
    text = f"{fmt(mean)} ± {fmt(std)}{u} ({_spread_text((lo, hi), n, over, confidence)})"
    evidence = (
        f"The published {published:g} lies {'inside' if inside else 'outside'} the "
        f"{pct(confidence)} bootstrap CI {fmt_ci((lo, hi))} of the mean over {n} {over}."
    )
    if spread is not None:
        evidence += f" Published spread ± {fmt(spread)}; reproduced std {fmt(std)}."
    if n > 1:
        # the paper reports one run: say where its number falls among ours, not only the mean
        arr = np.asarray(values, dtype=np.float64)
        evidence += (
            f" Per {over.rstrip('s')}: min {fmt(arr.min())}, median {fmt(float(np.median(arr)))}, max {fmt(arr.max())};"
            f" {int(np.sum(arr >= published - _EPS))} of {n} at or above the published value."
        )
    if n == 1:
        evidence += " With a single value the interval is that value."
    return Verdict(REPRODUCED if inside else NOT_REPRODUCED, text, f"{mean - published:+.2f}{u}", evidence)


def check_below_threshold(
    threshold: float,
    values: Sequence[float],
    *,
    confidence: float = 0.95,
    over: str = "trials",
    unit: str = "",
) -> Verdict:
    """The claim "does not reach `threshold`": whole CI below -> reproduced; whole CI at or
    above -> not reproduced; straddling -> inconclusive."""
    if len(values) == 0:
        return not_run(f"no reproduced values over {over}")
    mean, (lo, hi) = _mean_ci(values, confidence)
    u = f" {unit}" if unit else ""
    if hi < threshold:
        verdict, how = REPRODUCED, "lies entirely below"
    elif lo >= threshold:
        verdict, how = NOT_REPRODUCED, "lies entirely at or above"
    else:
        verdict, how = INCONCLUSIVE, "straddles"
    return Verdict(
        verdict,
        f"{fmt(mean)}{u} ({_spread_text((lo, hi), len(values), over, confidence)})",
        f"{mean - threshold:+.2f}{u}",
        f"The {pct(confidence)} CI {fmt_ci((lo, hi))} of the mean over {len(values)} {over} {how} the threshold {threshold:g}.",
    )


def _factor_verdict(published: float, mean: float, lo: float, hi: float) -> tuple[str, str]:
    if _inside(published, lo, hi):
        return REPRODUCED, "inside"
    if mean > 0 and published > 0 and 1.0 / WALL_TIME_FACTOR <= published / mean <= WALL_TIME_FACTOR:
        return INCONCLUSIVE, f"outside the CI but within a factor {WALL_TIME_FACTOR:g} of"
    return NOT_REPRODUCED, f"more than a factor {WALL_TIME_FACTOR:g} away from"


def check_wall_time(
    published: float,
    values: Sequence[float],
    *,
    confidence: float = 0.95,
    unit: str = "minutes",
    over: str = "seeds",
) -> Verdict:
    """Training wall time (one value per training run, same unit as `published`)."""
    if len(values) == 0:
        return not_run("no wall times (timing.json)")
    mean, (lo, hi) = _mean_ci(values, confidence)
    verdict, how = _factor_verdict(published, mean, lo, hi)
    return Verdict(
        verdict,
        f"{fmt(mean)} {unit} ({_spread_text((lo, hi), len(values), over, confidence)})",
        f"{mean - published:+.2f} {unit}",
        f"The published {published:g} {unit} is {how} the reproduced mean wall time (over {len(values)} {over}); "
        "the machine differs from the paper's, so only the order of magnitude is comparable.",
    )


def check_ratio(
    published: float,
    values: Sequence[float],
    reference: float,
    *,
    relation: str,
    form: str,
    confidence: float = 0.95,
    paper_value: float | None = None,
    over: str = "seeds",
) -> Verdict:
    """A share between a reproduced quantity (`values`, per seed) and an external reference.

    form: "reproduced/reference" or "reference/reproduced"; the share is computed from the
    mean of `values` and its CI (the map is monotone, so the CI's ends map to the share's).
    relation: "approx" (the share itself; hardware tolerance as for wall times) or "lt"
    (the share is below `published`). `paper_value` is the paper's own reproduced-side
    number, reported as an arithmetic check of the published share."""
    if len(values) == 0:
        return not_run("no reproduced values for the share")
    if form not in ("reproduced/reference", "reference/reproduced"):
        raise ValueError(f"unknown ratio form {form!r}")
    mean, (lo, hi) = _mean_ci(values, confidence)

    def share(v: float) -> float:
        if form == "reproduced/reference":
            return v / reference
        return reference / v if v > 0 else float("inf")

    s = share(mean)
    s_lo, s_hi = sorted((share(lo), share(hi)))
    if relation == "approx":
        verdict, how = _factor_verdict(published, s, s_lo, s_hi)
        why = f"The published share {published:.0%} is {how} the reproduced share."
    elif relation == "lt":
        if s_hi < published:
            verdict, how = REPRODUCED, "lies entirely below"
        elif s_lo >= published:
            verdict, how = NOT_REPRODUCED, "lies entirely at or above"
        else:
            verdict, how = INCONCLUSIVE, "straddles"
        why = f"The {pct(confidence)} CI of the reproduced share {how} the published bound {published:.0%}."
    else:
        raise ValueError(f"unknown ratio relation {relation!r}")
    if paper_value is not None:
        why += f" The paper's own numbers give {share(paper_value):.1%}."
    return Verdict(
        verdict,
        f"{s:.1%} ({_spread_text((s_lo, s_hi), len(values), over, confidence, pct_fmt=True)})",
        f"{(s - published) * 100:+.1f} points",
        why,
    )


def check_external(published: float, unit: str = "") -> Verdict:
    """A number about another algorithm (the Gym leaderboard entry); not re-run."""
    return Verdict(
        INCONCLUSIVE,
        "not re-run",
        "n/a",
        f"An external leaderboard number ({published:g}{' ' + unit if unit else ''}); this project "
        "does not re-run that algorithm and uses the number only as the reference of the share claims.",
    )


def check_never_perfect(episodes: int, curves: Mapping[int, Sequence[int]], cap: int) -> Verdict:
    """"Never a perfect (cap-step) episode within `episodes` episodes": reproduced iff no
    seed's curve has an episode of `cap` steps among its first `episodes` episodes (and every
    seed trained that long); any such episode -> not reproduced; shorter runs -> inconclusive."""
    if not curves:
        return not_run("no learning curves")
    first: dict[int, int] = {}
    for seed, steps in curves.items():
        arr = np.asarray(steps)[:episodes]
        hit = np.flatnonzero(arr >= cap)
        if hit.size:
            first[seed] = int(hit[0]) + 1  # 1-based episode
    n = len(curves)
    lengths = [len(s) for s in curves.values()]
    if first:
        s0 = min(first, key=lambda k: (first[k], k))
        return Verdict(
            NOT_REPRODUCED,
            f"{len(first)} of {n} seeds perfect; first at episode {first[s0]} (seed {s0})",
            f"{first[s0] - episodes:+d} episodes",
            f"{len(first)} of {n} seeds played a {cap}-step episode within {episodes} episodes.",
        )
    if min(lengths) < episodes:
        return Verdict(
            INCONCLUSIVE,
            f"no perfect episode in {min(lengths)}-{max(lengths)} episodes ({n} seeds)",
            "n/a",
            f"No seed played a {cap}-step episode, but the runs lasted {min(lengths)}-{max(lengths)} "
            f"episodes, fewer than the {episodes} the claim covers.",
        )
    return Verdict(
        REPRODUCED,
        f"no perfect episode in {episodes} episodes ({n} seeds)",
        "n/a",
        f"None of {n} seeds played a {cap}-step episode within {episodes} episodes.",
    )


def check_never_balances(
    curves: Mapping[int, Sequence[int]], window: int, max_mean: float = NEVER_BALANCES_MAX_MEAN
) -> Verdict:
    """"Never balances for more than a few steps": reproduced iff no seed's trailing
    `window`-episode mean exceeds `max_mean` steps at any point of training."""
    if not curves:
        return not_run("no learning curves")
    peaks = {seed: float(trailing_means(s, window).max()) for seed, s in curves.items() if len(s)}
    if not peaks:
        return not_run("empty learning curves")
    top = max(peaks, key=lambda k: (peaks[k], -k))
    over = [s for s, p in peaks.items() if p > max_mean]
    verdict = NOT_REPRODUCED if over else REPRODUCED
    return Verdict(
        verdict,
        f"highest {window}-episode mean {fmt(peaks[top], 1)} steps (seed {top}, {len(peaks)} seeds)",
        f"{peaks[top] - max_mean:+.1f} steps vs the {max_mean:g}-step level",
        f"{len(over)} of {len(peaks)} seeds' trailing {window}-episode mean exceeded {max_mean:g} steps "
        "(a random policy lasts about 22).",
    )


def check_monotone(
    per_gamma: Mapping[float, Sequence[float]],
    *,
    direction: str,
    best_gamma: float,
    lower_is_better: bool,
    statistic: str = "median",
    confidence: float = 0.95,
    censor: float | None = None,
    label: str = "statistic",
) -> Verdict:
    """The per-gamma `statistic` (median or mean of per-seed values) is monotone in gamma.

    direction: "increasing" or "decreasing" (the claimed relation of the statistic to gamma).
    lower_is_better: whether a lower statistic is better (episodes to solve) or worse (reward).
    `censor`: per-seed values at or above it are unsolved runs; shown as such."""
    if direction not in ("increasing", "decreasing"):
        raise ValueError(f"unknown direction {direction!r}")
    data = {float(g): list(v) for g, v in per_gamma.items() if len(v)}
    if len(data) < MONOTONE_MIN_GAMMAS:
        return not_run(f"only {len(data)} gamma(s) with data; the ordering needs at least {MONOTONE_MIN_GAMMAS}")
    gammas = sorted(data)
    reduce = np.median if statistic == "median" else np.mean
    stat = {g: float(reduce(np.asarray(data[g], dtype=np.float64))) for g in gammas}
    cis = {g: bootstrap_ci(data[g], statistic, confidence) for g in gammas}
    rho = spearman(gammas, [stat[g] for g in gammas])

    def show(g: float) -> str:
        if censor is not None and stat[g] >= censor:
            return f"gamma {g!r}: unsolved"
        return f"gamma {g!r}: {fmt(stat[g], 1)} {fmt_ci(cis[g], 1)}"

    listing = "; ".join(show(g) for g in reversed(gammas))
    if math.isnan(rho):
        return Verdict(INCONCLUSIVE, f"{label} constant across gammas", "n/a", f"No ordering to test: {listing}.")
    signed = rho if direction == "increasing" else -rho
    best_val = min(stat.values()) if lower_is_better else max(stat.values())
    best_all = [g for g in gammas if stat[g] == best_val]
    if best_gamma not in stat:
        best_ok, best_text = None, f"gamma {best_gamma!r} not run"
    elif best_gamma in best_all:
        best_ok, best_text = True, f"gamma {best_gamma!r} best"
    else:
        champ = max(best_all)
        blo, bhi = cis[best_gamma]
        clo, chi = cis[champ]
        overlap = blo <= chi and clo <= bhi
        best_ok = overlap
        best_text = f"gamma {champ!r} best, gamma {best_gamma!r} {'tied within CI' if overlap else 'worse'}"
    if best_ok is None:
        verdict = INCONCLUSIVE
    elif signed >= MONOTONE_RHO_REPRODUCED and best_ok:
        verdict = REPRODUCED
    elif signed < MONOTONE_RHO_CONTRADICTED or not best_ok:
        verdict = NOT_REPRODUCED
    else:
        verdict = INCONCLUSIVE
    return Verdict(
        verdict,
        f"Spearman rho {rho:+.2f} over {len(gammas)} gammas; {best_text}",
        "n/a",
        f"Rank correlation of gamma and the {statistic} {label} is {rho:+.2f} (claimed {direction}; "
        f"reproduced needs {'<= -' if direction == 'decreasing' else '>= +'}{MONOTONE_RHO_REPRODUCED:g}). "
        f"{statistic.capitalize()}s with {pct(confidence)} CIs: {listing}.",
    )


def check_outperforms(
    better: Sequence[float],
    worse: Sequence[float],
    *,
    better_label: str,
    worse_label: str,
    confidence: float = 0.95,
    better_over: str = "seeds",
    worse_over: str = "trials",
    references: Sequence[tuple[str, Sequence[float] | None, str]] = (),
) -> Verdict:
    """`better` outperforms `worse`: the CI of its mean lies entirely above the other's ->
    reproduced; its CI's upper end at or below the other's lower end -> not reproduced;
    overlapping -> inconclusive. `references` (label, values or None, over) are described in
    the evidence only."""
    if len(better) == 0 or len(worse) == 0:
        missing = better_label if len(better) == 0 else worse_label
        return not_run(f"no data for {missing}")
    bm, (blo, bhi) = _mean_ci(better, confidence)
    wm, (wlo, whi) = _mean_ci(worse, confidence)
    if blo > whi:
        verdict, how = REPRODUCED, "lies entirely above"
    elif bhi <= wlo:
        verdict, how = NOT_REPRODUCED, "is not above"
    else:
        verdict, how = INCONCLUSIVE, "overlaps"
    evidence = (
        f"The {pct(confidence)} CI of {better_label}'s mean {fmt_ci((blo, bhi))} (n = {len(better)} {better_over}) "
        f"{how} that of {worse_label} {fmt_ci((wlo, whi))} (n = {len(worse)} {worse_over})."
    )
    refs = []
    for label, values, over in references:
        if values is None or len(values) == 0:
            refs.append(f"{label}: not run")
        else:
            m, ci = _mean_ci(values, confidence)
            refs.append(f"{label}: {fmt(m)} {fmt_ci(ci)} (n = {len(values)} {over})")
    if refs:
        evidence += " For reference: " + "; ".join(refs) + "."
    return Verdict(
        verdict,
        f"{fmt(bm)} vs {fmt(wm)}",
        f"{bm - wm:+.2f}",
        evidence,
    )


# =========================================================================================
# The claim kinds: gather what a claim's subject names, then decide
# =========================================================================================


@dataclass(frozen=True)
class Claim:
    """One claim of published.yaml with everything its kind needs."""

    claim: Mapping[str, Any]
    published: Mapping[str, Any]  # the whole published.yaml (claims refer to each other)
    run: R.RunData
    confidence: float


@dataclass(frozen=True)
class Gathered:
    """The reproduced values a subject names: None if absent (`where` says what is missing)."""

    values: list[float] | None
    over: str  # what the values range over: "seeds", "trials", "run, 10 seeds trained together"
    where: str
    diverged: tuple[tuple[float, tuple[int, ...]], ...] = ()  # (gamma, diverged seeds) among the values


def _div(gamma: float, seeds: Sequence[int]) -> tuple[tuple[float, tuple[int, ...]], ...]:
    return ((float(gamma), tuple(seeds)),) if seeds else ()


def gather(run: R.RunData, subj: Mapping[str, Any]) -> Gathered:
    """The values of one subject ({source: baseline|eval|train_episodes|train_minutes, ...})."""
    src = subj.get("source")
    if src == "baseline":
        d = run.baseline_dir(subj["controller"])
        b = run.baseline(subj["controller"])
        if b is None or b.returns is None:
            return Gathered(None, "trials", f"{d / 'returns.csv'} missing")
        return Gathered([float(x) for x in b.returns], "trials", str(d / "returns.csv"))
    g = subj.get("gamma")
    if src == "eval":
        path, mode = run.eval_path(g), subj.get("mode", "sample")
        ev = run.evaluation(g)
        vals = R.eval_seed_means(ev, mode)
        if not vals:
            return Gathered(None, "seeds", f"{path} missing or without mode {mode!r}")
        return Gathered(vals, "seeds", str(path), _div(g, R.eval_diverged(ev)))
    path = run.train_dir(g) / "summary.json"
    summary = run.summary(g)
    if summary is None:
        return Gathered(None, "seeds", f"{path} missing")
    div = _div(g, R.diverged_seeds(summary))
    if src == "train_episodes":
        return Gathered(R.seed_episodes(summary), "seeds", str(path), div)
    if src == "train_minutes":
        vals, over = R.wall_minutes(run, g)
        timing = run.train_dir(g) / "timing.json"
        if not vals:
            return Gathered(None, "runs", f"{timing} missing")
        return Gathered(vals, over, str(timing), div)
    raise BadInput(f"published.yaml: unknown subject source {src!r}; allowed: baseline, eval, train_episodes, "
                   "train_minutes")


def diverged_note(diverged: Sequence[tuple[float, Sequence[int]]]) -> str:
    """A sentence naming the diverged seeds among a verdict's values, or ""."""
    groups = [(g, sorted(set(s))) for g, s in sorted(diverged, reverse=True) if s]
    if not groups:
        return ""
    n = sum(len(s) for _, s in groups)
    listing = "; ".join(f"gamma {g!r}: seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}" for g, s in groups)
    return (f" The values include {n} diverged seed{'s' if n > 1 else ''} (parameters became non-finite in "
            f"training; counted as not solved, evaluated with the last finite parameters): {listing}.")


def _with(v: Verdict, *gathered: Gathered) -> Verdict:
    if v.reproduced == "not run":
        return v
    note = diverged_note([d for g in gathered for d in g.diverged])
    return replace(v, evidence=v.evidence + note) if note else v


def _kind_mean_in_ci(c: Claim) -> Verdict:
    subj = c.claim.get("subject") or {}
    got = gather(c.run, subj)
    if got.values is None:
        return not_run(got.where)
    ci = None
    if subj.get("source") == "eval" and abs(c.confidence - 0.95) < 1e-12:
        acr = R.eval_across(c.run.evaluation(subj["gamma"]), subj.get("mode", "sample"))
        if acr is not None and acr.n == len(got.values):
            ci = acr.ci95  # the eval stage's own interval, so the report matches the file
    v = check_mean_in_ci(float(c.claim["value"]), got.values, confidence=c.confidence, over=got.over,
                         unit=c.claim.get("unit", ""), spread=c.claim.get("spread"), ci=ci)
    return _with(v, got)


def _kind_below_threshold(c: Claim) -> Verdict:
    got = gather(c.run, c.claim.get("subject") or {})
    if got.values is None:
        return not_run(got.where)
    return _with(check_below_threshold(float(c.claim["threshold"]), got.values, confidence=c.confidence,
                                       over=got.over, unit=c.claim.get("unit", "")), got)


def _kind_wall_time(c: Claim) -> Verdict:
    got = gather(c.run, c.claim.get("subject") or {})
    if got.values is None:
        return not_run(got.where)
    return _with(check_wall_time(float(c.claim["value"]), got.values, confidence=c.confidence,
                                 unit=c.claim.get("unit", ""), over=got.over), got)


def _kind_external(c: Claim) -> Verdict:
    return check_external(float(c.claim["value"]), c.claim.get("unit", ""))


def _kind_ratio(c: Claim) -> Verdict:
    got = gather(c.run, c.claim.get("subject") or {})
    if got.values is None:
        return not_run(got.where)
    by_id = {x["id"]: x for x in c.published["claims"]}
    ref = by_id.get(c.claim["reference"])
    if ref is None or "value" not in ref:
        raise BadInput(f"published.yaml: claim {c.claim['id']}: reference {c.claim['reference']!r} is not a claim "
                       "with a value")
    paper = by_id.get(c.claim.get("paper_reproduced", ""), {}).get("value")
    v = check_ratio(float(c.claim["value"]), got.values, float(ref["value"]), relation=c.claim["relation"],
                    form=c.claim["form"], confidence=c.confidence,
                    paper_value=None if paper is None else float(paper), over=got.over)
    return _with(v, got)


def _curves(c: Claim) -> tuple[dict[int, np.ndarray] | None, str, Gathered]:
    g = c.claim["subject"]["gamma"]
    curves = c.run.curves(g)
    div = Gathered(None, "seeds", "", _div(g, R.diverged_seeds(c.run.summary(g))))
    return curves, f"{c.run.train_dir(g) / 'curves.csv'} missing", div


def _kind_never_perfect(c: Claim) -> Verdict:
    curves, missing, div = _curves(c)
    if not curves:
        return not_run(missing)
    return _with(check_never_perfect(int(c.claim["value"]), curves, MAX_STEPS), div)


def _kind_never_balances(c: Claim) -> Verdict:
    curves, missing, div = _curves(c)
    if not curves:
        return not_run(missing)
    return _with(check_never_balances(curves, GYM_WINDOW), div)


def _kind_monotone(c: Claim) -> Verdict:
    metric, run = c.claim.get("metric"), c.run
    per: dict[float, list[float]] = {}
    diverged: list[tuple[float, tuple[int, ...]]] = []
    censor = None
    if metric == "episodes_to_solve":
        budgets = []
        for g in run.gammas():
            summary = run.summary(g)
            vals, b = R.episodes_to_solve(summary)
            if vals:
                per[g] = list(vals.values())
                budgets.append(b)
                diverged += _div(g, R.diverged_seeds(summary))
        censor = min(budgets) if budgets else None
        lower_better, statistic, label = True, "median", "episodes to solve"
    elif metric == "eval_mean":
        mode = (c.claim.get("subject") or {}).get("mode", "sample")
        for g in run.gammas():
            ev = run.evaluation(g)
            vals = R.eval_seed_means(ev, mode)
            if vals:
                per[g] = vals
                diverged += _div(g, R.eval_diverged(ev))
        lower_better, statistic, label = False, "mean", "evaluation return"
    else:
        raise BadInput(f"published.yaml: claim {c.claim['id']}: unknown metric {metric!r}; allowed: "
                       "episodes_to_solve, eval_mean")
    v = check_monotone(per, direction=c.claim["direction"], best_gamma=float(c.claim["best_gamma"]),
                       lower_is_better=lower_better, statistic=statistic, confidence=c.confidence,
                       censor=censor, label=label)
    return _with(v, Gathered(None, "seeds", "", tuple(diverged)))


def _kind_outperforms(c: Claim) -> Verdict:
    better, worse = gather(c.run, c.claim["better"]), gather(c.run, c.claim["worse"])
    if better.values is None or worse.values is None:
        return not_run(better.where if better.values is None else worse.where)
    refs = []
    for r in c.claim.get("references", []):
        got = gather(c.run, r)
        refs.append((r.get("label", r.get("controller", "reference")), got.values, got.over))
    v = check_outperforms(better.values, worse.values, better_label=c.claim["better"].get("label", "better"),
                          worse_label=c.claim["worse"].get("label", "worse"), confidence=c.confidence,
                          better_over=better.over, worse_over=worse.over, references=refs)
    return _with(v, better, worse)


KINDS: dict[str, Callable[[Claim], Verdict]] = {
    "mean_in_ci": _kind_mean_in_ci,
    "below_threshold": _kind_below_threshold,
    "wall_time": _kind_wall_time,
    "external": _kind_external,
    "ratio": _kind_ratio,
    "never_perfect": _kind_never_perfect,
    "never_balances": _kind_never_balances,
    "monotone": _kind_monotone,
    "outperforms": _kind_outperforms,
}
"""Every claim kind published.yaml may use -> the function that gathers its data and decides."""


def check_kind(claim: Mapping[str, Any]) -> Callable[[Claim], Verdict]:
    """The function of a claim's kind, or BadInput naming the kind and the allowed ones."""
    kind = claim.get("kind")
    fn = KINDS.get(kind) if isinstance(kind, str) else None
    if fn is None:
        raise BadInput(f"published.yaml: claim {claim.get('id', '?')}: unknown kind {kind!r}; allowed: "
                       f"{', '.join(KINDS)}")
    return fn


def decide(claim: Mapping[str, Any], published: Mapping[str, Any], run: R.RunData, confidence: float) -> Verdict:
    """Gather the reproduced data a claim's `subject` names and apply its kind's check."""
    return check_kind(claim)(Claim(claim, published, run, confidence))
