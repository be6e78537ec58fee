"""The checks that compare times and counts: the paper's wall times against loops timed on
this machine (hardware claims), and Section 4.2's two methods against each other from
independent runs with censored ones (Censored, check_ratio). Pure: numbers in, a Verdict out.
A hardware claim is consistent (a straightforward loop on a machine within HARDWARE_FACTOR of
this one takes that long) or contradicted; it states the range of published minutes it would
have flagged."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cpreplicate.analysis.prose import fmt, fmt_ci, pct, unsolved
from cpreplicate.analysis.verdict import HARDWARE_FACTOR, Verdict, alphas, not_run
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.dataio.formats import Label
from cpreplicate.analysis.stats import ci_pvalue, median_ci, ratio_ci


def check_hardware(published_minutes: float, published_episodes: float, steps_per_episode: Sequence[float],
                   reference_seconds_per_step: float | None, *, engine_seconds_per_episode: float | None = None,
                   where: str = "", measured: str = "", repeats: Sequence[tuple[str, float]] = ()) -> Verdict:
    """The paper's time per episode against the reference loop on this machine over our
    episode-length mix (the median over seeds of each run's mean steps per episode).

    `repeats`: further timings of the same loop on this machine, (what, seconds per step)
    (the leader stage's reference runs, one per seed). With them the hardware factor is a
    range, k from the slowest timing to the fastest, not a point: consistent if that range
    overlaps HARDWARE_FACTOR (some timing of the loop here puts the paper's machine within
    it), contradicted if it lies wholly outside."""
    if reference_seconds_per_step is None:
        return not_run(f"No reference-loop timing: {where} missing (python benchmarks/reference_timing.py writes it).")
    if len(steps_per_episode) == 0:
        return not_run("no gamma = 1 learning curves for the episode-length mix")
    mix = float(np.median(steps_per_episode))
    paper = published_minutes * 60.0 / published_episodes
    ours = reference_seconds_per_step * mix
    k = paper / ours
    timings = [reference_seconds_per_step, *(float(sps) for _, sps in repeats)]
    fast, slow = min(timings), max(timings)
    k_lo, k_hi = paper / (slow * mix), paper / (fast * mix)
    ok = k_lo <= HARDWARE_FACTOR[1] and k_hi >= HARDWARE_FACTOR[0]
    ev = (f"The paper: {published_minutes:g} min / {published_episodes:g} episodes = {paper * 1000:.1f} ms per episode. "
          f"The paper-style loop (cpreplicate/engine/reference.py) here{' (' + measured + ')' if measured else ''}: "
          f"{reference_seconds_per_step * 1e3:.3f} ms per step x "
          f"{mix:.1f} steps per episode (median over our gamma = 1 runs) = {ours * 1000:.1f} ms per episode. So the "
          f"paper's time is that loop on a machine k = {k:.2f} times slower than this one")
    if repeats:
        ev += (f". The same loop timed again on this machine ({'; '.join(f'{w}: {sps * 1e3:.3f} ms' for w, sps in repeats)} "
               f"per step) gives {len(timings)} timings from {fast * 1e3:.3f} to {slow * 1e3:.3f} ms per step, so k = "
               f"{k_lo:.2f} to {k_hi:.2f} (the machine's own spread, load and all); the range "
               f"{'overlaps' if ok else 'misses'} a straightforward loop (k in {HARDWARE_FACTOR[0]:g} to "
               f"{HARDWARE_FACTOR[1]:g}).")
    else:
        ev += (f"; {'consistent' if ok else 'not consistent'} with a straightforward loop (k in {HARDWARE_FACTOR[0]:g} to "
               f"{HARDWARE_FACTOR[1]:g}).")
    if engine_seconds_per_episode is not None:
        ev += f" This project's batched engine took {engine_seconds_per_episode * 1000:.2f} ms per learner-episode."
    lo_min = HARDWARE_FACTOR[0] * fast * mix * published_episodes / 60.0
    hi_min = HARDWARE_FACTOR[1] * slow * mix * published_episodes / 60.0
    shown = f"k = {k:.2f}" if not repeats else f"k = {k_lo:.2f} to {k_hi:.2f}"
    how = "reference loop, this machine" + (f", {len(timings)} timings" if repeats else "")
    return Verdict(Label.CONSISTENT if ok else Label.CONTRADICTED, f"{shown} ({how})", "n/a", ev,
                   detect=f"a published time outside {lo_min:.2f} to {hi_min:.2f} minutes for {published_episodes:g} episodes")




@dataclass(frozen=True)
class Censored:
    """Per run, what is known of a time or count to Gym's rule: solved runs lower = upper,
    a run that never met the rule lower = where it stopped, upper = +inf."""

    label: str  # "leaderboard DQN", "REINFORCE (gamma = 1)"
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    budget: str = ""  # "50,000 steps": what a censored run used up
    unit: str = "episodes"

    @property
    def n(self) -> int:
        return len(self.lower)

    @property
    def solved(self) -> int:
        return sum(not math.isinf(u) for u in self.upper)

    def solved_text(self) -> str:
        """'3 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps': said plainly,
        since a configuration that never solves is a result, not a footnote."""
        within = f" within {self.budget}" if self.budget else ""
        return f"{self.solved} of {self.n} {self.label} runs meet Gym's rule{within}"

    def median_text(self, confidence: float, digits: int = 1) -> str:
        """The median with its exact order-statistic interval (censored runs rank last)."""
        if not self.n:
            return "no runs"
        vals = np.sort(np.asarray(self.upper))
        med = vals[(vals.size - 1) // 2] / 2 + vals[vals.size // 2] / 2
        lo, hi = median_ci(vals, confidence)
        ci = "too few runs for its CI" if lo == -math.inf else f"{pct(confidence)} CI [{unsolved(lo, digits)}, {unsolved(hi, digits)}]"
        return f"median {unsolved(float(med), digits)} {self.unit if not math.isinf(med) else ''}".rstrip() + f", {ci}"


def check_ratio(num: Censored, den: Censored, *, bound: float, published: float | None, confidence: float = 0.95,
                what: str = "ratio", sensitivity: Sequence[tuple[str, Censored, Censored]] = ()) -> Verdict:
    """The claim "num / den is below `bound`" (REINFORCE takes less time than the leader:
    bound 1; the leader takes under 5% of REINFORCE's episodes: bound 0.05), from independent
    runs of both, censored runs without a stand-in value (stats.ratio_ci). `published` is the
    paper's printed ratio of its two single runs, placed against the interval only (None when
    the paper prints the bound itself, "less than 5%").
    `sensitivity`: (label, num, den) alternatives (another configuration), decided alike."""
    if num.n == 0 or den.n == 0:
        return not_run(f"no runs of {num.label if num.n == 0 else den.label}")

    def decide(n_: Censored, d_: Censored, conf: float) -> tuple[Label, dict[str, float]]:
        r = ratio_ci(n_.lower, n_.upper, d_.lower, d_.upper, conf)
        if r["hi"] < bound:
            return Label.CONFIRMED, r
        if r["lo"] >= bound:
            return Label.CONTRADICTED, r
        return Label.UNDETERMINED, r

    verdict, r = decide(num, den, confidence)
    est = (fmt(r["est_lo"], 3) if r["est_lo"] == r["est_hi"]
           else f"between {fmt(r['est_lo'], 3)} and {fmt(r['est_hi'], 3)} (censored runs)")
    where = ("too few runs for an interval at this confidence" if r["coverage"] >= 1.0 and r["hi"] == math.inf
             and r["lo"] == 0.0 else f"exact coverage {r['coverage']:.3f}")
    ci = fmt_ci((r["lo"], r["hi"]), 3)
    inside = published is not None and r["lo"] <= published <= r["hi"]
    how = {Label.CONFIRMED: "lies entirely below", Label.CONTRADICTED: "lies entirely at or above",
           Label.UNDETERMINED: "straddles"}[verdict]
    ev = (f"{num.solved_text()} ({num.median_text(confidence)}); {den.solved_text()} ({den.median_text(confidence)}). "
          f"{what[:1].upper() + what[1:]}: median of the {num.n * den.n} pairwise ratios {est}; Moses' "
          f"{pct(confidence)} interval {ci} ({where}) {how} {bound:g}.")
    if published is not None:
        ev += (f" The paper's printed {published:g} (one run per side) lies {'inside' if inside else 'outside'} "
               "the interval.")
    censored = num.solved < num.n or den.solved < den.n
    if verdict == Label.UNDETERMINED and censored:
        ev += (" Censored runs leave the interval open at the least favourable end; a larger budget "
               f"({num.budget or 'numerator'}, {den.budget or 'denominator'}) would narrow it.")
    sens = [(f"alpha {a:g}", decide(num, den, 1 - a)[0]) for a in alphas(confidence)]
    for label, n_, d_ in sensitivity:
        if n_.n and d_.n:
            v2, r2 = decide(n_, d_, confidence)
            sens.append((label, v2))
            changed = "; ".join(x.solved_text() for x, main in ((n_, num), (d_, den)) if x != main)
            ev += f" With {label}: {changed}; interval {fmt_ci((r2['lo'], r2['hi']), 3)}, {v2}."
        else:
            sens.append((label, Label.NOT_TESTED))
    if r["lo"] == 0.0 and r["hi"] == math.inf:
        detect = (f"nothing: with {num.n} x {den.n} runs{' (censored ones at their least favourable completion)' if censored else ''} "
                  f"the interval is unbounded at this confidence; more runs, or a budget that lets them solve, would decide")
    elif 0.0 < r["lo"] and r["hi"] < math.inf:
        detect = (f"a ratio more than a factor {r['hi'] / r['lo']:.2f} (the interval's spread) from {bound:g}, "
                  f"with {num.n} x {den.n} runs")
    else:
        # open above: "below the bound" can never be confirmed, only contradicted (and vice versa)
        side, word = ("above", "contradicted") if r["hi"] == math.inf else ("below", "confirmed")
        detect = (f"with {num.n} x {den.n} runs the interval is unbounded {side} ({ci}), so the claim could only be "
                  f"{word}: by an interval clear of {bound:g} on its finite side")
    def interval(conf: float) -> tuple[float, float]:
        rr = ratio_ci(num.lower, num.upper, den.lower, den.upper, conf)
        return rr["lo"], rr["hi"]

    # the alpha at which Moses' exact interval leaves the bound (no resampling limits its resolution)
    p = ci_pvalue(interval, bound, floor=1e-8)
    return Verdict(verdict, f"median pairwise ratio {est}; {pct(confidence)} CI {ci} ({num.n} x {den.n} runs)", "n/a", ev,
                   tuple(sens), detect=detect, p=p)


def check_leader_hardware(published_minutes: float, published_episodes: float, seconds_per_step: float | None,
                          solved_steps: Sequence[float], *, label: str, n_runs: int, solved_text: str = "",
                          per_run: Sequence[float] = ()) -> Verdict:
    """The leaderboard entry's minutes against stable-baselines3's time per step on this
    machine: k = the paper's time / (our time per step x the steps of its run). Its steps are
    unknown; they are taken as our solved runs' median steps to Gym's rule, or, with no solved
    run, bounded by the rule itself: a run solved after `published_episodes` episodes before
    solve played at least GYM_WINDOW x SOLVE_THRESHOLD steps in its solving window plus one
    per earlier episode, and at most MAX_STEPS per episode.

    `per_run`: each run's own seconds per step; with them the time per step is the range
    from the fastest run to the slowest (and the pooled value), not the pooled point, so k's
    range also carries the machine's spread between runs."""
    if seconds_per_step is None:
        return not_run(f"no {label} timing.json")
    paper = published_minutes * 60.0
    fast, slow = min([seconds_per_step, *per_run]), max([seconds_per_step, *per_run])
    lo_steps = GYM_WINDOW * SOLVE_THRESHOLD + published_episodes
    hi_steps = (published_episodes + GYM_WINDOW) * MAX_STEPS
    k_lo, k_hi = paper / (slow * hi_steps), paper / (fast * lo_steps)
    spread = (f"; per run {fast * 1e3:.3f} to {slow * 1e3:.3f} ms, the range used below" if per_run else "")
    ev = (f"{label} here: {seconds_per_step * 1e3:.3f} ms per environment step (training time over steps, all "
          f"{n_runs} runs{spread}). The paper's run took between {lo_steps:,.0f} and {hi_steps:,.0f} steps (Gym's rule after "
          f"{published_episodes:g} episodes before solve), so its {published_minutes:g} min is {label} on a machine "
          f"k = {k_lo:.2f} to {k_hi:.2f} times slower than this one.")
    if solved_steps:
        steps = float(np.median(solved_steps))
        k = paper / (seconds_per_step * steps)
        ks = (paper / (slow * steps), paper / (fast * steps))
        ok = ks[0] <= HARDWARE_FACTOR[1] and ks[1] >= HARDWARE_FACTOR[0]
        shown = f"k = {k:.2f}" if not per_run else f"k = {ks[0]:.2f} to {ks[1]:.2f}"
        ev += (f" With our solved runs' median {steps:,.0f} steps to Gym's rule ({len(solved_steps)} of {n_runs} runs): "
               f"{shown}, {'consistent' if ok else 'not consistent'} with a straightforward implementation "
               f"(k in {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}).")
        lo_min, hi_min = HARDWARE_FACTOR[0] * fast * steps / 60.0, HARDWARE_FACTOR[1] * slow * steps / 60.0
        return Verdict(Label.CONSISTENT if ok else Label.CONTRADICTED, f"{shown} ({label}, this machine)", "n/a", ev,
                       detect=f"a published time outside {lo_min:.2f} to {hi_min:.2f} minutes")
    ok = k_lo <= HARDWARE_FACTOR[1] and k_hi >= HARDWARE_FACTOR[0]
    ev += (f" {solved_text or 'No run met Gym rule'}, so only the range decides: it "
           f"{'overlaps' if ok else 'misses'} k = {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g}.")
    lo_min = HARDWARE_FACTOR[0] * fast * lo_steps / 60.0
    hi_min = HARDWARE_FACTOR[1] * slow * hi_steps / 60.0
    return Verdict(Label.CONSISTENT if ok else Label.CONTRADICTED, f"k = {k_lo:.2f} to {k_hi:.2f} ({label}, this machine)",
                   "n/a", ev, detect=f"a published time outside {lo_min:.2f} to {hi_min:.2f} minutes (the steps' range)")
