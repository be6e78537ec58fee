"""The evaluation files: data/eval/gamma-<G>.json (`cpreplicate evaluate`) and one policy's
evaluation (`evaluate --policy`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from cpreplicate.dataio.config import EvalMode
from cpreplicate.dataio.formats.core import _Format, Gamma, NonNegInt, PosInt, RunDigest, SeedKey, Share, Steps, Stopped
from cpreplicate.task.cartpole import MAX_STEPS


# --- data/eval/gamma-<G>.json and evaluate --policy --------------------------------------


class PolicyEval(_Format):
    """One policy's evaluation in one mode (evaluate --policy: `modes.<mode>`)."""

    mean: float
    """Mean return over the trials."""
    std: float = Field(ge=0.0)
    """Population standard deviation (ddof=0) of the returns."""
    min: float
    """Smallest return."""
    max: float
    """Largest return."""
    perfect_fraction: Share
    """Share of trials that reached the 200-step cap."""
    returns: list[Steps] = Field(min_length=1)
    """Every trial's return, in trial order."""

    @model_validator(mode="after")
    def _derived(self) -> "PolicyEval":
        # every number here follows from `returns`: an edited one is an error, not a result
        _check_derived(describe_returns(self.returns), self)
        return self


def _close(a: float, b: float) -> bool:
    """Equal up to the last bits a different summation order may change."""
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


def describe_returns(returns: list[int]) -> dict[str, float]:
    """mean, population std, min, max and perfect_fraction of returns, as the writers
    compute them (stats.describe and stats.per_seed_stats)."""
    arr = np.asarray(returns, dtype=np.float64)
    return {"mean": float(arr.mean()), "std": float(arr.std(ddof=0)), "min": float(arr.min()),
            "max": float(arr.max()), "perfect_fraction": float(np.mean(arr >= MAX_STEPS))}


def _check_derived(want: dict[str, float], got: Any, of: str = "returns") -> None:
    for name, value in want.items():
        if not _close(getattr(got, name), value):
            raise ValueError(f"{name} {getattr(got, name)!r} is not what its {of} give ({value!r})")


def trimmed_mean(values: list[float], cut: float = 0.25) -> float:
    """scipy.stats.trim_mean(values, cut) (the IQM of stats.iqm), without scipy."""
    arr = np.sort(np.asarray(values, dtype=np.float64))
    lo = int(cut * arr.size)
    return float(arr[lo : arr.size - lo].mean())


class SeedEval(PolicyEval):
    """data/eval/gamma-<G>.json `modes.<mode>.per_seed.<N>`: a learner's evaluation."""

    stopped: Stopped
    """The learner's training `stopped` (from summary.json); "diverged" marks a learner whose
    parameters became non-finite (evaluated with its last finite parameters)."""


class AcrossSeeds(_Format):
    """data/eval/gamma-<G>.json `modes.<mode>.across_seeds`: over the per-seed means."""

    n: PosInt
    """Number of seeds."""
    mean: float
    """Mean of the per-seed means."""
    median: float
    """Median of the per-seed means."""
    iqm: float
    """Interquartile mean of the per-seed means."""
    ci95: list[float] = Field(min_length=2, max_length=2)
    """95% percentile bootstrap CI [lo, hi] of the mean (fixed bootstrap seed)."""


class ModeEval(_Format):
    """data/eval/gamma-<G>.json `modes.<mode>`."""

    per_seed: dict[SeedKey, SeedEval] = Field(min_length=1)
    """Learner seed -> its evaluation."""
    across_seeds: AcrossSeeds
    """Summary over the seeds."""

    @model_validator(mode="after")
    def _n(self) -> "ModeEval":
        a = self.across_seeds
        if a.n != len(self.per_seed):
            raise ValueError(f"across_seeds.n {a.n} != {len(self.per_seed)} seeds in per_seed")
        # the summary follows from the per-seed means: recomputed, and the interval checked
        # against them (a percentile bootstrap of the mean lies within their range, around
        # their mean, and is one point exactly when they are all equal)
        means = [e.mean for e in self.per_seed.values()]
        want = {"mean": float(np.mean(means)), "median": float(np.median(means)), "iqm": trimmed_mean(means)}
        try:
            _check_derived(want, a, "per-seed means")
        except ValueError as exc:
            raise ValueError(f"across_seeds.{exc}") from None
        lo, hi = a.ci95
        same = min(means) == max(means)
        if not (min(means) - 1e-9 <= lo <= a.mean + 1e-9 and a.mean - 1e-9 <= hi <= max(means) + 1e-9) \
                or (same and not _close(lo, hi)):
            raise ValueError(f"across_seeds.ci95 {a.ci95} is impossible for a mean of {a.mean!r} over per-seed means "
                             f"in [{min(means)!r}, {max(means)!r}]")
        return self


def _check_trials(trials: int, modes: dict[EvalMode, Any], per_seed: bool) -> None:
    for m, r in modes.items():
        for k, e in (r.per_seed.items() if per_seed else [("", r)]):
            if len(e.returns) != trials:
                where = f"modes.{m}" + (f".per_seed.{k}" if per_seed else "")
                raise ValueError(f"{where}.returns has {len(e.returns)} values, trials is {trials}")


class EvalRun(_Format):
    """data/eval/gamma-<G>.json: every learner of one training run, per mode."""

    gamma: Gamma
    """The training run's discount factor."""
    trials: PosInt
    """Evaluation episodes per seed and mode."""
    seed: NonNegInt
    """Evaluation seed S of the seed derivation."""
    env_seeds: str
    """How the environment and sampling seeds derive from (S, learner seed, trial), as text."""
    modes: dict[EvalMode, ModeEval] = Field(min_length=1)
    """Mode (sample, greedy) -> its evaluation."""
    train_run: RunDigest | None = None
    """SHA-256 (hex) of the training run evaluated: its summary.json and every seed's policy
    files (rundirs.run_digest); the report refuses an evaluation whose training run has
    changed since. Absent in files written before it was recorded (then only the seeds and
    their `stopped` are compared)."""

    @model_validator(mode="after")
    def _consistent(self) -> "EvalRun":
        _check_trials(self.trials, self.modes, per_seed=True)
        keys = {m: set(r.per_seed) for m, r in self.modes.items()}
        if len({frozenset(v) for v in keys.values()}) > 1:
            raise ValueError("modes evaluate different seeds: " + "; ".join(f"{m}: {sorted(v, key=int)}" for m, v in keys.items()))
        return self


class EvalSingle(_Format):
    """evaluate --policy PATH --out FILE: one policy file's evaluation."""

    policy: str
    """The policy file evaluated."""
    trials: PosInt
    """Evaluation episodes per mode."""
    seed: NonNegInt
    """Evaluation seed S (learner seed 0's streams are used)."""
    env_seeds: str
    """How the environment and sampling seeds derive, as text."""
    modes: dict[EvalMode, PolicyEval] = Field(min_length=1)
    """Mode -> its evaluation."""

    @model_validator(mode="after")
    def _consistent(self) -> "EvalSingle":
        _check_trials(self.trials, self.modes, per_seed=False)
        return self
