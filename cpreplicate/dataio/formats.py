"""The pipeline's file formats, as code: the machine-readable form of docs/formats.md.

One pydantic model per JSON file (and per nested entry), strict (no type coercion, no bools
for ints, no NaN or infinity) and closed (`extra="forbid"`), plus the headers and value
rules of the CSV files. Writers validate what they write through these models and readers
validate what they read, so a file that does not match the contract is one `BadInput`
naming the file and the offending field, never a silently different number.

Cross-file rules (e.g. that curves.csv holds exactly the episodes summary.json counts) need
both files and live with the readers in cpreplicate.dataio.rundata; the rules that need one file
only are here.
"""

from __future__ import annotations

import importlib.resources
import itertools
import json
import math
import re
import sys
from pathlib import Path
from enum import StrEnum
from typing import Annotated, Any, Literal, TypeVar, get_args

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, ValidationError, field_validator, model_validator

from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, PERFECT_RUN, SOLVE_THRESHOLD
from cpreplicate.dataio.config import STOP_RULES, ControllerName, EvalMode, LeaderConfig, StopRule, TrainParams, check_gamma
from cpreplicate.errors import BadInput
from cpreplicate.dataio.files import write_json_atomic

# --- vocabularies, defined once --------------------------------------------------------

EVAL_MODES: tuple[EvalMode, ...] = get_args(EvalMode)  # config.EVAL_MODES, the same tuple

DIVERGED = "diverged"
Stopped = Literal[StopRule, "all", "max_episodes", "diverged", "max_steps"]
STOPPED: tuple[Stopped, ...] = get_args(Stopped)
"""Why a learner stopped: its stop rule met (config.STOP_RULES), every rule met (stop all),
the episode budget used up, or its parameters became non-finite (then policy.pt holds its
last finite parameters); or, for the leader stage's stable-baselines3 runs only, the
environment-step budget used up."""


class Label(StrEnum):
    """Every label a claim's check can give (cpreplicate.analysis), each spelled here once.

    One vocabulary of five words for every claim (cpreplicate.analysis.verdict states what
    each means and which checks can give which):
    confirmed: a test rejects the claim's negation, or an equivalence holds within a stated margin;
    consistent: the paper's outcome is typical among our runs, and the check could have called it atypical;
    contradicted: the data reject the claim;
    undetermined: with these seeds the check could not have contradicted it (or neither side is rejected);
    untestable as stated: nothing here could test it (another algorithm's number, not re-run).
    NOT_TESTED: the check's data are absent (a partial run), so no word applies.
    NOT_RUN is not a verdict: the text a table shows for a value whose data are absent."""

    CONFIRMED = "confirmed"
    CONSISTENT = "consistent"
    CONTRADICTED = "contradicted"
    UNDETERMINED = "undetermined"
    UNTESTABLE = "untestable as stated"
    NOT_TESTED = "not tested"
    NOT_RUN = "not run"

# --- CSV files ---------------------------------------------------------------------------

CURVES_HEADER = ("seed", "episode", "steps")
RETURNS_HEADER = ("trial", "env_seed", "return")
PLOTS_HEADER = ("episode", "median_sma", "q25_sma", "q75_sma")
WALL_HEADER = ("seed", "episode", "elapsed_ms")
STEPS_RANGE = (1, MAX_STEPS)  # an episode lasts at least one step and at most the cap

# --- file names --------------------------------------------------------------------------

SUMMARY_NAME = "summary.json"
# `cpreplicate verify`'s committed fingerprints of the arithmetic (package data; the
# report's provenance names their digest)
FINGERPRINTS = Path(str(importlib.resources.files("cpreplicate") / "fingerprints.json"))  # package data
TIMING_NAME = "timing.json"
CURVES_NAME = "curves.csv"
POLICY_NAME = "policy.pt"


def snapshot_name(rule: str) -> str:
    """seed-<N>/policy-<rule>.pt: the policy when stop rule `rule` first fired (stop none or all)."""
    return f"policy-{rule}.pt"


METRICS_NAME = "metrics.json"
RETURNS_NAME = "returns.csv"
MANIFEST_NAME = "manifest.json"
WALL_NAME = "wall.csv"
EVAL_NAME = "eval.json"

# --- building blocks ---------------------------------------------------------------------

SeedKey = Annotated[str, StringConstraints(pattern=r"^(0|[1-9][0-9]*)$")]  # a seed as JSON writes it: "0", "12"
NonNegInt = Annotated[int, Field(ge=0)]
PosInt = Annotated[int, Field(ge=1)]
Steps = Annotated[int, Field(ge=STEPS_RANGE[0], le=STEPS_RANGE[1])]
Share = Annotated[float, Field(ge=0.0, le=1.0)]
RunDigest = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]  # a SHA-256, hex


class _Format(BaseModel):
    # strict: 1 stays 1 and "1" is an error; allow_inf_nan=False: json.load accepts NaN,
    # the contract does not; docstrings under fields become their descriptions.
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              use_attribute_docstrings=True)


def _check_gamma(v: float) -> float:
    try:
        return check_gamma(v)  # config's one rule for a discount factor
    except BadInput as exc:
        raise ValueError(str(exc)) from None


Gamma = Annotated[float, AfterValidator(_check_gamma)]


# --- data/train/gamma-<G>/ ---------------------------------------------------------------

EXECUTION_KEYS = ("executor", "workers")
"""Train keys that say where a run executes, never what it computes: not in summary.json."""
RUN_PARAM_KEYS = tuple(k for k in TrainParams.model_fields if k not in ("gammas", "seeds", *EXECUTION_KEYS))
"""The keys of summary.json `params`: the train block minus gammas, seeds, executor and workers."""


class TrainSeed(_Format):
    """summary.json `seeds.<N>`: one learner's outcome."""

    episodes: PosInt
    """Episodes the learner played (also for a diverged one)."""
    solved_gym: NonNegInt | None
    """Gym's "episodes before solve": the first 0-based i with mean(steps[i:i+100]) >= 195; null if never."""
    solved_ema: PosInt | None
    """1-based episode at which the running reward 0.05 R + 0.95 running (from 10) first exceeds 195; null if never."""
    first_perfect: PosInt | None
    """1-based episode of the first 200-step episode; null if none."""
    env_steps: NonNegInt
    """Environment steps over all its episodes: the sum of its curves.csv steps."""
    stopped: Stopped
    """Why it stopped: a stop rule (gym, ema, ema-2017, perfect-100), all, max_episodes or diverged."""
    stops: dict[StopRule, PosInt | None]
    """Per stop rule, the 1-based episode after which it first held; null if never."""

    @model_validator(mode="after")
    def _consistent(self) -> "TrainSeed":
        n = self.episodes
        if self.solved_gym is not None and self.solved_gym + GYM_WINDOW > n:
            raise ValueError(f"solved_gym {self.solved_gym} needs {self.solved_gym + GYM_WINDOW} episodes, only {n} played")
        for name in ("solved_ema", "first_perfect"):
            v = getattr(self, name)
            if v is not None and v > n:
                raise ValueError(f"{name} {v} is after the last episode {n}")
        if not n * STEPS_RANGE[0] <= self.env_steps <= n * STEPS_RANGE[1]:
            raise ValueError(f"env_steps {self.env_steps} is impossible for {n} episodes of 1..{MAX_STEPS} steps")
        if self.stopped == "gym" and self.solved_gym is None:
            raise ValueError("stopped is 'gym' but solved_gym is null")
        if set(self.stops) != set(STOP_RULES):
            raise ValueError(f"stops must have exactly the keys {', '.join(STOP_RULES)}")
        for rule, at in self.stops.items():
            if at is not None and at > n:
                raise ValueError(f"stops.{rule} {at} is after the last episode {n}")
        if self.stops["gym"] != (None if self.solved_gym is None else self.solved_gym + GYM_WINDOW):
            raise ValueError(f"stops.gym {self.stops['gym']} disagrees with solved_gym {self.solved_gym}")
        if self.stops["ema"] != self.solved_ema:
            raise ValueError(f"stops.ema {self.stops['ema']} disagrees with solved_ema {self.solved_ema}")
        if self.stopped in STOP_RULES and self.stops[self.stopped] != n:
            raise ValueError(f"stopped is {self.stopped!r} but stops.{self.stopped} is not the last episode {n}")
        if self.stopped == "all" and (None in self.stops.values() or max(self.stops.values()) != n):
            raise ValueError("stopped is 'all' but not every rule fired by the last episode")
        return self


class TrainSummary(_Format):
    """data/train/gamma-<G>/summary.json."""

    gamma: Gamma
    """The discount factor, in [0, 1]."""
    params: dict[str, Any]
    """The train block used, without gammas and seeds (validated as params.yaml's train block)."""
    versions: dict[str, str]
    """Package versions of the training run (python, cpreplicate, torch, numpy, gymnasium)."""
    threads: PosInt
    """torch/BLAS threads during training."""
    seeds: dict[SeedKey, TrainSeed] = Field(min_length=1)
    """Learner seed (decimal string) -> its outcome; exactly the seeds of the run."""

    @field_validator("params")
    @classmethod
    def _params(cls, v: dict[str, Any]) -> dict[str, Any]:
        missing = sorted(set(RUN_PARAM_KEYS) - set(v))
        extra = sorted(set(v) - set(RUN_PARAM_KEYS))
        if missing or extra:
            raise ValueError(f"keys must be {', '.join(RUN_PARAM_KEYS)}"
                             + (f"; missing {', '.join(missing)}" if missing else "")
                             + (f"; unexpected {', '.join(extra)}" if extra else ""))
        try:
            TrainParams.model_validate(v)
        except ValidationError as exc:
            e = exc.errors()[0]
            raise ValueError(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}") from None
        return v

    @model_validator(mode="after")
    def _budget(self) -> "TrainSummary":
        budget = self.params["max_episodes"]
        for k, s in self.seeds.items():
            if s.episodes > budget:
                raise ValueError(f"seeds.{k}: {s.episodes} episodes exceed params.max_episodes {budget}")
            if s.stopped == "max_episodes" and s.episodes != budget:
                raise ValueError(f"seeds.{k}: stopped is 'max_episodes' after {s.episodes} of {budget} episodes")
            if s.stopped == "max_steps":
                raise ValueError(f"seeds.{k}: stopped 'max_steps' is the leader stage's; a REINFORCE run's budget is episodes")
        return self

    def seed_ids(self) -> list[int]:
        return sorted(int(k) for k in self.seeds)


class Timing(_Format):
    """data/train/gamma-<G>/timing.json: the one file that differs between identical runs."""

    wall_seconds: float = Field(ge=0.0)
    """Wall time of the whole, batched training run (all seeds of the gamma together)."""
    threads: PosInt
    """torch/BLAS threads during training."""


# --- data/leader/<config>/ ---------------------------------------------------------------

LeaderConfigName = Literal[LeaderConfig, "reference"]  # the leader stage's configurations and its reference loop


class LeaderSummary(_Format):
    """data/leader/<config>/summary.json: one configuration's runs, one per seed."""

    config: LeaderConfigName
    """The configuration (leaderboard, zoo, ppo; reference: the paper-style REINFORCE loop); also its directory's name."""
    algorithm: Literal["dqn", "ppo", "reinforce"]
    """The algorithm (stable-baselines3's DQN or PPO; REINFORCE for the reference loop)."""
    env_id: Literal["CartPole-v0"]
    """The environment trained on (gymnasium's, 200-step cap)."""
    gamma: Gamma
    """The configuration's discount factor."""
    hyperparameters: dict[str, Any]
    """The configuration's params block as used (the algorithm's constructor arguments of the same names, and its budget)."""
    source: str
    """Where the hyperparameters come from."""
    budget: PosInt
    """Per seed: environment steps (SB3 runs) or episodes (reference) before a run that has not met Gym's rule stops."""
    budget_unit: Literal["steps", "episodes"]
    """The unit of budget: steps for the SB3 configurations, episodes for the reference loop."""
    versions: dict[str, str]
    """Package versions (python, cpreplicate, torch, numpy, gymnasium, stable-baselines3)."""
    threads: PosInt
    """torch threads per run."""
    seeds: dict[SeedKey, TrainSeed] = Field(min_length=1)
    """Seed (decimal string) -> its outcome; stopped is gym, or max_steps (SB3) / max_episodes (reference) when censored."""
    arithmetic: dict[str, str] | None = None
    """The environment every run's torch loaded with (cpreplicate.leader.ARITHMETIC: ATEN_CPU_CAPABILITY, MKL_CBWR), which fixes its kernels' arithmetic whatever the CPU; null (or absent, in files written before it) when the runs took the machine's own kernels."""

    @model_validator(mode="after")
    def _consistent(self) -> "LeaderSummary":
        sb3 = self.algorithm != "reinforce"
        if (self.config == "reference") == sb3 or self.budget_unit != ("steps" if sb3 else "episodes"):
            raise ValueError(f"config {self.config!r}, algorithm {self.algorithm!r} and budget_unit {self.budget_unit!r} do not agree")
        censored = "max_steps" if sb3 else "max_episodes"
        for k, s in self.seeds.items():
            if s.stopped not in ("gym", censored):
                raise ValueError(f"seeds.{k}: stopped {s.stopped!r}; a {self.config} run stops with gym or {censored}")
            used = s.env_steps if sb3 else s.episodes
            if used > self.budget or (s.stopped == censored and not sb3 and used != self.budget):
                raise ValueError(f"seeds.{k}: {used} {self.budget_unit} do not fit stopped {s.stopped!r} and budget {self.budget}")
            if s.stopped == "gym" and s.solved_gym + GYM_WINDOW != s.episodes:
                raise ValueError(f"seeds.{k}: stopped at Gym's rule, so episodes must be solved_gym + {GYM_WINDOW}")
        return self

    def seed_ids(self) -> list[int]:
        return sorted(int(k) for k in self.seeds)


class LeaderSeedTiming(_Format):
    """data/leader/<config>/timing.json `per_seed.<N>`."""

    train_seconds: float = Field(ge=0.0)
    """Wall time of the run: building the model and training until Gym's rule was met or the budget used up."""
    eval_seconds: float = Field(ge=0.0)
    """Wall time of its evaluation (0 when not evaluated)."""


class LeaderTiming(_Format):
    """data/leader/<config>/timing.json: wall times, the one file that differs between identical runs."""

    per_seed: dict[SeedKey, LeaderSeedTiming] = Field(min_length=1)
    """Seed -> its wall times (each run alone in its worker process)."""
    threads: PosInt
    """torch threads per run."""
    workers: PosInt
    """Worker processes the stage ran its runs in, side by side."""
    load_average: list[float] = Field(min_length=3, max_length=3)
    """os.getloadavg() when the stage started: how busy the machine was (timings on a shared machine are noisy)."""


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
    compute them (stats.describe and evaluate.per_seed_stats)."""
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


def _check_trials(trials: int, modes: dict[str, Any], per_seed: bool) -> None:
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
    files (rundata.run_digest); the report refuses an evaluation whose training run has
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


# --- data/baseline/<controller>/ ---------------------------------------------------------


class BaselineMetrics(_Format):
    """data/baseline/<controller>/metrics.json."""

    controller: ControllerName
    """The controller (paper, pole-and-cart, lqr)."""
    trials: PosInt
    """Episodes run (rows of returns.csv)."""
    seed: NonNegInt
    """Base seed of the trials' environment seeds."""
    mean: float
    """Mean return."""
    std: float = Field(ge=0.0)
    """Population standard deviation (ddof=0) of the returns."""
    min: float
    """Smallest return."""
    max: float
    """Largest return."""
    perfect_fraction: Share
    """Share of 200-step episodes."""
    gym_error: float = Field(ge=0.0)
    """Gym's old error, std / 9."""
    solved: bool
    """Whether the mean reaches Gym's threshold of 195."""


# --- paper/figures/manifest.json ---------------------------------------------------------

FigureName = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9-]*$")]


class FigureEntry(_Format):
    """paper/figures/manifest.json `figures[]`: one rendered figure."""

    name: FigureName
    """File stem; the figure is <name>.png and <name>.pdf beside the manifest."""
    title: str
    """The figure's title."""
    caption: str
    """Its caption (what it shows and how)."""
    png: str
    """PNG file name, relative to the manifest's directory."""
    pdf: str
    """PDF file name, relative to the manifest's directory."""
    width_fraction: float = Field(gt=0.0, le=1.0)
    """Its width as a share of a two-panel figure's, so every figure keeps one scale in print."""

    @model_validator(mode="after")
    def _files(self) -> "FigureEntry":
        if (self.png, self.pdf) != (f"{self.name}.png", f"{self.name}.pdf"):
            raise ValueError(f"png/pdf must be {self.name}.png and {self.name}.pdf")
        return self


class FigureSkipped(_Format):
    """paper/figures/manifest.json `not_rendered[]`: a figure the data did not allow."""

    name: FigureName
    """File stem it would have had."""
    reason: str
    """Why it was not rendered."""


class FigureManifest(_Format):
    """paper/figures/manifest.json, written by the figures stage, read by the report."""

    figures: list[FigureEntry]
    """The figures written, in display order."""
    not_rendered: list[FigureSkipped]
    """The figures of the catalog not written, with the reason."""


MODELS: tuple[type[_Format], ...] = (TrainSummary, TrainSeed, Timing, EvalRun, ModeEval, SeedEval, AcrossSeeds,
                                     EvalSingle, PolicyEval, BaselineMetrics, FigureManifest, FigureEntry,
                                     FigureSkipped, LeaderSummary, LeaderTiming, LeaderSeedTiming)

# The stop rules recomputed from a curve, independently of the training engine's RuleState
# (cpreplicate.engine.reinforce), with the same arithmetic: summary.json's numbers must be what
# curves.csv gives, so an edited first_perfect or solve episode is an error, not a result.


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def derived_from_curve(steps: np.ndarray) -> dict[str, Any]:
    """What TrainSeed holds that follows from a learner's curve: episodes, env_steps,
    solved_gym, solved_ema, first_perfect and stops (per rule, the 1-based episode after
    which it first held)."""
    arr = np.asarray(steps, dtype=np.int64)
    n = int(arr.size)
    c = np.concatenate([[0], np.cumsum(arr)])
    window = c[GYM_WINDOW:] - c[: max(n - GYM_WINDOW + 1, 0)] if n >= GYM_WINDOW else np.zeros(0, np.int64)
    solved_gym = _first(window >= GYM_WINDOW * SOLVE_THRESHOLD)
    ema, ema17 = (a[1:] for a in _running(arr.tolist()))
    perfect = arr >= MAX_STEPS
    p = np.concatenate([[0], np.cumsum(perfect)])
    run100 = p[PERFECT_RUN:] - p[: max(n - PERFECT_RUN + 1, 0)] if n >= PERFECT_RUN else np.zeros(0, np.int64)
    solved_ema = _first(ema > SOLVE_THRESHOLD)
    first_perfect = _first(perfect)

    def at(i: int | None, plus: int) -> int | None:
        return None if i is None else i + plus

    perfect100 = _first(run100 == PERFECT_RUN)
    return {
        "episodes": n, "env_steps": int(c[-1]), "solved_gym": solved_gym, "solved_ema": at(solved_ema, 1),
        "first_perfect": at(first_perfect, 1),
        "stops": {"gym": at(solved_gym, GYM_WINDOW), "ema": at(solved_ema, 1),
                  "ema-2017": at(_first(ema17 > SOLVE_THRESHOLD), 1), "perfect-100": at(perfect100, PERFECT_RUN)},
    }


def _running(lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The ema and ema-2017 running rewards after each episode (RuleState's arithmetic)."""
    n = len(lengths)
    ema = np.fromiter(itertools.accumulate(lengths, lambda run, r: 0.05 * r + 0.95 * run, initial=10.0), float, n + 1)
    ema17 = np.fromiter(itertools.accumulate(lengths, lambda run, r: 0.99 * run + 0.01 * (r - 1), initial=10.0),
                        float, n + 1)
    return ema, ema17


def rule_state_of(steps: np.ndarray) -> dict[str, Any]:
    """reinforce.RuleState.state() after `steps`, recomputed: what a checkpoint's learner
    must hold for its curve (so a resumed run's stop rules are its curve's)."""
    arr = np.asarray(steps, dtype=np.int64)
    ema, ema17 = _running(arr.tolist())
    trailing = int(np.argmin(arr[::-1] >= MAX_STEPS)) if arr.size and not (arr >= MAX_STEPS).all() else int(arr.size)
    stops = derived_from_curve(arr)["stops"]
    return {"running": float(ema[-1]), "running_2017": float(ema17[-1]), "window": int(arr[-GYM_WINDOW:].sum()),
            "perfect_run": trailing, "fired": {r: v for r, v in stops.items() if v is not None}}


# --- torch files: policies and checkpoints ---------------------------------------------
# torch.load(weights_only=True) runs no code, but it allocates what the file claims: a zip
# entry deflated from 1 GiB to 1 MB, a storage of 1 GiB behind a (128, 4) view, a tensor on
# the meta device (no data at all). These checks, shared by every reader of a torch file
# (policy.load_policy; checkpoints, read by torchfile.loads, which admits only exact dense
# CPU tensors, through check_checkpoint), refuse them in one line.

MAX_POLICY_BYTES = 1 << 20  # a 4-128-2 policy is about 4 KB (float32) or 8 KB (float64)
_MAX_ZIP_ENTRIES = 100_000


def check_torch_zip(data: bytes, where: Path | str) -> None:
    """`data` must be torch.save's zip archive with every entry stored (torch.save never
    compresses), so nothing in it unpacks to more than the file's own size; BadInput
    otherwise. The legacy (pre-zip) format is refused: it allocates storages of the sizes
    it claims before reading them."""
    import io
    import zipfile

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            entries = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
        raise BadInput(f"{where}: not a torch.save zip archive ({exc.__class__.__name__})") from exc
    if len(entries) > _MAX_ZIP_ENTRIES:
        raise BadInput(f"{where}: {len(entries)} entries in its archive; not torch.save's")
    packed = [e for e in entries if e.compress_type != zipfile.ZIP_STORED]
    if packed:
        raise BadInput(f"{where}: entry {packed[0].filename[:60]!r} is compressed; torch.save stores every entry as it is")
    total = sum(e.file_size for e in entries)
    if total > len(data):
        raise BadInput(f"{where}: its entries claim {total} bytes in a {len(data)}-byte file")


def check_tensor(t: Any, where: str) -> None:
    """A tensor as our writers save it: dense (strided), on the CPU (not the meta device),
    contiguous, and exactly the size of its storage (no 1 GiB storage behind a small view).
    BadInput naming `where` otherwise."""
    import torch

    if not isinstance(t, torch.Tensor):
        raise BadInput(f"{where}: a {type(t).__name__}, expected a tensor")
    if t.layout != torch.strided or t.is_quantized:
        raise BadInput(f"{where}: a {t.layout} tensor; expected a dense one")
    if t.device.type != "cpu":
        raise BadInput(f"{where}: a tensor on the {t.device.type} device; expected a CPU tensor with its data")
    if t.is_conj() or t.is_neg() or t.requires_grad:
        raise BadInput(f"{where}: a tensor with lazy conj/neg or autograd state; expected plain data")
    need = t.numel() * t.element_size()
    held = t.untyped_storage().nbytes()
    if held != need or t.storage_offset() != 0 or not t.is_contiguous():
        raise BadInput(f"{where}: a {tuple(t.shape)} {t.dtype} tensor ({need} bytes) stored in {held} bytes"
                       f"{'' if t.is_contiguous() else ', not contiguous'}; expected exactly its own data")


def load_torch(data: bytes, where: Path | str, max_depth: int = 64) -> Any:
    """torch.load(weights_only=True) of bytes that passed `check_torch_zip`, every tensor in
    the result through `check_tensor` and its nesting at most `max_depth` deep. BadInput
    (one line naming `where`) for anything else, whatever torch raises."""
    import io

    import torch

    check_torch_zip(data, where)
    try:
        obj = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # the safe unpickler's refusals; its advice to unpickle unsafely is not repeated
        raise BadInput(f"{where}: not plain torch data ({exc.__class__.__name__})") from exc
    check_plain(obj, str(where), max_depth)
    return obj


def check_plain(obj: Any, where: str, max_depth: int = 64) -> None:
    """Plain data as our torch files hold it: dicts (string or integer keys), lists,
    tuples, numbers, strings, None and arrays, nested at most `max_depth` deep. Arrays are
    numpy's, as torchfile.loads returns them (each exactly its own data), or, read by
    torch.load, `check_tensor` tensors (torch dtypes allowed beside them). Iterative: a deep
    structure is an error, never a RecursionError."""
    torch = sys.modules.get("torch")  # tensors can only be here if torch is loaded: never import it
    tensor, dtype = (torch.Tensor, (torch.dtype,)) if torch is not None else ((), ())
    todo: list[tuple[Any, str, int]] = [(obj, where, 0)]
    while todo:
        x, at, depth = todo.pop()
        if depth > max_depth:
            raise BadInput(f"{at}: nested deeper than {max_depth} levels")
        if type(x) is np.ndarray:
            continue
        if isinstance(x, tensor):
            check_tensor(x, at)
        elif isinstance(x, dict):
            for k, v in x.items():
                if not isinstance(k, (str, int)) or isinstance(k, bool):
                    raise BadInput(f"{at}: a key of type {type(k).__name__}; expected strings or integers")
                todo.append((v, f"{at}.{str(k)[:40]}", depth + 1))
        elif isinstance(x, (list, tuple)):
            todo.extend((v, f"{at}[{i}]", depth + 1) for i, v in enumerate(x))
        elif not (x is None or isinstance(x, (bool, int, float, str, *dtype))):
            raise BadInput(f"{at}: a {type(x).__name__}; expected plain data")


# --- training checkpoints (reinforce.write_checkpoint's payload) ------------------------
# A checkpoint whose SHA-256 is valid can still hold the wrong structure (written by other
# code, or crafted): resuming it raised TypeError or RuntimeError, or trained on meta
# tensors and wrote policies without data. reinforce.parse_checkpoint calls
# check_checkpoint on what torchfile.loads returned (tensors as numpy arrays), so such a
# file is one "corrupt" line.
# The structure is RunJob.save's and RunJob.shard_blob's, with Batch.state's batch: keep
# _check_batch in step with reinforce.Batch / Group.

_PCG_KEYS = {"bit_generator", "state", "has_uint32", "uinteger"}


class _Bad(Exception):
    """A structural problem, as its message; check_checkpoint turns it into BadInput."""


def _need(ok: bool, what: str) -> None:
    if not ok:
        raise _Bad(what)


def _int(x: Any, where: str, lo: int = 0) -> int:
    _need(isinstance(x, int) and not isinstance(x, bool) and x >= lo, f"{where} is not an integer >= {lo}")
    return x


def _ints(x: Any, where: str, lo: int = 0) -> list[int]:
    _need(isinstance(x, list), f"{where} is not a list")
    return [_int(v, f"{where}[{i}]", lo) for i, v in enumerate(x)]


def _dict(x: Any, where: str, keys: set[str] | None = None) -> dict:
    _need(isinstance(x, dict), f"{where} is not a mapping")
    if keys is not None:
        _need(keys <= x.keys(), f"{where} lacks {', '.join(sorted(keys - x.keys()))}")
    return x


def _no_tensors(x: Any, where: str) -> None:
    """Values the caller compares with == (a run's config, a shard's learners): no tensor
    (array), whose truth value would raise instead of comparing."""
    todo = [x]
    while todo:
        v = todo.pop()
        _need(not isinstance(v, np.ndarray), f"{where} holds a tensor")
        todo.extend(v.values() if isinstance(v, dict) else v if isinstance(v, (list, tuple)) else ())


def _tensor(x: Any, where: str, ndim: int, dtypes: tuple[str, ...]) -> Any:
    """A tensor of the file, as torchfile.loads returns it: a numpy array."""
    _need(isinstance(x, np.ndarray) and x.ndim == ndim and x.dtype.name in dtypes,
          f"{where} is not a {ndim}-d {' or '.join(dtypes)} tensor")
    return x


def _rows(x: Any, where: str, n: int | None, width: list[int]) -> Any:
    t = _tensor(x, where, 2, ("float32", "float64"))
    _need(n is None or t.shape[0] == n, f"{where} has {t.shape[0]} rows, expected {n}")
    if not width:
        width.append(t.shape[1])
    _need(t.shape[1] == width[0], f"{where} rows are {t.shape[1]} wide, the others {width[0]}")
    return t


def _check_curves_blob(c: Any, where: str, n: int) -> None:
    _dict(c, where, {"lengths", "steps"})
    lengths = _tensor(c["lengths"], f"{where}.lengths", 1, ("int64",))
    steps = _tensor(c["steps"], f"{where}.steps", 1, ("int16",))
    _need(lengths.shape[0] == n, f"{where}.lengths has {lengths.shape[0]} entries for {n} learners")
    _need(bool((lengths >= 0).all()) and int(lengths.sum()) == steps.shape[0], f"{where}: lengths do not add up to steps")
    _need(bool(((steps >= STEPS_RANGE[0]) & (steps <= STEPS_RANGE[1])).all()), f"{where}.steps outside 1..{MAX_STEPS}")


def _curves_of(c: dict) -> list[np.ndarray]:
    ends = np.cumsum(c["lengths"])
    steps = c["steps"]
    return [steps[e - n : e] for e, n in zip(ends.tolist(), c["lengths"].tolist())]


def _check_rules(rules: dict, curve: np.ndarray, where: str) -> None:
    """A learner's stop-rule state must be its curve's (rule_state_of): otherwise a resumed
    run would report rules firing that its curves.csv does not show."""
    want = rule_state_of(curve)
    for k, v in want.items():
        _need(rules.get(k) == v, f"{where}.{k} is not what the learner's {len(curve)} episodes give")


def _check_snapshots(sn: Any, where: str, owners: set[int], width: list[int]) -> None:
    _dict(sn, where, {"owner", "rule", "rows"})
    own = _ints(sn["owner"], f"{where}.owner")
    _need(isinstance(sn["rule"], list) and all(r in STOP_RULES for r in sn["rule"]) and len(sn["rule"]) == len(own),
          f"{where}.rule is not one stop rule per owner")
    _need(set(own) <= owners, f"{where}.owner names a learner that is not there")
    _rows(sn["rows"], f"{where}.rows", len(own), width)


def _optimizer_group(name: str, lr: float) -> dict:
    """The param group reinforce.make_optimizer's optimizer saves (keep in step with it):
    load_state_dict adopts the saved group's hyperparameters, so they must be these."""
    import torch

    make = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}[name]
    return make([torch.zeros(1)], lr=lr, fused=True).state_dict()["param_groups"][0]


def _check_compiled_optimizer(st: Any, where: str, param: Any) -> None:
    """compiled.Optimizer.state(): its step count and Adam's moments, each of the parameter
    matrix's shape and dtype (the second moment never negative)."""
    _dict(st, where, {"step", "exp_avg", "exp_avg_sq"})
    _int(st["step"], f"{where}.step")
    for k in ("exp_avg", "exp_avg_sq"):
        v = _tensor(st[k], f"{where}.{k}", 2, ("float32", "float64"))
        _need(tuple(v.shape) == tuple(param.shape) and v.dtype == param.dtype, f"{where}.{k} is not of the parameter's shape")
    _need(bool((st["exp_avg_sq"] >= 0).all()), f"{where}.exp_avg_sq is negative")


def _check_optimizer(st: Any, where: str, param: Any, name: str, lr: float, backend: str) -> None:
    if backend == "compiled":
        return _check_compiled_optimizer(st, where, param)
    _dict(st, where, {"state", "param_groups"})
    groups = st["param_groups"]
    _need(isinstance(groups, list) and len(groups) == 1 and isinstance(groups[0], dict)
          and groups[0].get("params") == [0], f"{where}.param_groups is not one group of one parameter")
    _no_tensors(groups, f"{where}.param_groups")
    _need(groups[0] == _optimizer_group(name, lr), f"{where}.param_groups holds other hyperparameters than {name}'s")
    state = _dict(st["state"], f"{where}.state")
    _need(set(state) <= {0}, f"{where}.state is not of parameter 0")
    for name, v in _dict(state.get(0, {}), f"{where}.state.0").items():
        _need(v is None or isinstance(v, np.ndarray) and v.dtype.kind == "f"
              and (v.ndim == 0 or tuple(v.shape) == tuple(param.shape)), f"{where}.state.0.{name} is not of the parameter's shape")


def _check_streams(st: Any, where: str) -> None:
    _dict(st, where, {"init_seed", "env", "actions", "dropout"})
    _int(st["init_seed"], f"{where}.init_seed")
    for name in ("env", "actions", "dropout"):
        g = _dict(st[name], f"{where}.{name}", _PCG_KEYS)
        inner = _dict(g["state"], f"{where}.{name}.state", {"state", "inc"})
        _need(g["bit_generator"] == "PCG64", f"{where}.{name} is not a PCG64 state")
        for k in ("state", "inc"):
            _int(inner[k], f"{where}.{name}.state.{k}")
        _int(g["has_uint32"], f"{where}.{name}.has_uint32"), _int(g["uinteger"], f"{where}.{name}.uinteger")


def _check_batch(b: Any, where: str, width: list[int], backend: str) -> None:
    """reinforce.Batch.state(): what Batch.restore reads (its optimizer states are the
    `backend`'s: compiled.Optimizer's or torch.optim's)."""
    _dict(b, where, {"episode", "final_rows", "groups", "learners", "curves", "snapshots"})
    _int(b["episode"], f"{where}.episode")
    _need(isinstance(b["learners"], list), f"{where}.learners is not a list")
    n = len(b["learners"])
    _rows(b["final_rows"], f"{where}.final_rows", n, width)
    _need(isinstance(b["groups"], list), f"{where}.groups is not a list")
    seen: list[int] = []
    for i, g in enumerate(b["groups"]):
        at = f"{where}.groups[{i}]"
        _dict(g, at, {"optimizer", "lr", "active", "param", "state"})
        _need(g["optimizer"] in ("adam", "sgd"), f"{at}.optimizer is not adam or sgd")
        _need(isinstance(g["lr"], float) and math.isfinite(g["lr"]) and g["lr"] > 0, f"{at}.lr is not a step > 0")
        active = _ints(g["active"], f"{at}.active")
        seen += active
        _check_optimizer(g["state"], f"{at}.state", _rows(g["param"], f"{at}.param", len(active), width),
                         g["optimizer"], g["lr"], backend)
    _need(len(set(seen)) == len(seen) and set(seen) <= set(range(n)), f"{where}.groups: active learners repeat or are unknown")
    for i, l in enumerate(b["learners"]):
        at = f"{where}.learners[{i}]"
        _dict(l, at, {"rules", "stopped", "streams"})
        r = _dict(l["rules"], f"{at}.rules", {"running", "running_2017", "window", "perfect_run", "fired"})
        _need(all(isinstance(r[k], float) and math.isfinite(r[k]) for k in ("running", "running_2017")),
              f"{at}.rules: running rewards are not finite floats")
        _int(r["window"], f"{at}.rules.window"), _int(r["perfect_run"], f"{at}.rules.perfect_run")
        fired = _dict(r["fired"], f"{at}.rules.fired")
        _need(set(fired) <= set(STOP_RULES), f"{at}.rules.fired names an unknown rule")
        [_int(v, f"{at}.rules.fired.{k}", 1) for k, v in fired.items()]
        _need(l["stopped"] is None or l["stopped"] in STOPPED, f"{at}.stopped is not a stop")
        _check_streams(l["streams"], f"{at}.streams")
    _check_curves_blob(b["curves"], f"{where}.curves", n)
    for i, (l, curve) in enumerate(zip(b["learners"], _curves_of(b["curves"]))):
        _need(len(curve) <= b["episode"], f"{where}.learners[{i}] played more episodes than the batch")
        _check_rules(l["rules"], curve, f"{where}.learners[{i}].rules")
    _check_snapshots(b["snapshots"], f"{where}.snapshots", set(range(n)), width)


def _check_finished(f: Any, where: str, width: list[int]) -> None:
    """reinforce._pack_finished(): what _unpack_finished reads."""
    _dict(f, where, {"index", "seeds", "stopped", "running", "fired", "rows", "snapshots", "lengths", "steps"})
    index = _ints(f["index"], f"{where}.index")
    m = len(index)
    _need(len(_ints(f["seeds"], f"{where}.seeds")) == m, f"{where}.seeds: not one per learner")
    _need(isinstance(f["stopped"], list) and len(f["stopped"]) == m and all(s in STOPPED for s in f["stopped"]),
          f"{where}.stopped: not one stop per learner")
    _need(isinstance(f["running"], list) and len(f["running"]) == m
          and all(isinstance(v, float) and math.isfinite(v) for v in f["running"]), f"{where}.running: not one float per learner")
    _need(isinstance(f["fired"], list) and len(f["fired"]) == m and all(isinstance(d, dict) and set(d) <= set(STOP_RULES)
          and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in d.values()) for d in f["fired"]),
          f"{where}.fired: not one rule -> episode mapping per learner")
    _need(len(set(index)) == m, f"{where}.index repeats a learner")
    _rows(f["rows"], f"{where}.rows", m, width)
    _check_snapshots(f["snapshots"], f"{where}.snapshots", set(index), width)
    _check_curves_blob({"lengths": f["lengths"], "steps": f["steps"]}, where, m)
    for i, curve in enumerate(_curves_of(f)):
        want = rule_state_of(curve)
        _need(f["fired"][i] == want["fired"] and f["running"][i] == want["running"],
              f"{where}: learner {index[i]}'s rules are not what its {len(curve)} episodes give")


def _backend_of(config: dict) -> str:
    """The train backend a checkpoint's config names (a train_many job's: its first run's;
    they agree), which says whose optimizer state its batch holds."""
    runs = config.get("runs")
    first = runs[0] if isinstance(runs, list) and runs and isinstance(runs[0], dict) else config
    backend = first.get("backend", "torch")
    _need(backend in ("compiled", "torch", "numpy"), "config names no known backend")
    return backend


def check_checkpoint(blob: Any, keys: set[str]) -> None:
    """The structure of a training checkpoint's payload (a run's: config, plan, chunk,
    finished, batch; a shard's: config, shard, learners, batch) as torchfile.loads returns
    it, tensors as numpy arrays; BadInput naming the first problem. What the checkpoint is
    *of* (its config against the run's) is the caller's to compare."""
    try:
        check_plain(blob, "payload")
    except BadInput as exc:
        raise BadInput(f"unexpected contents: {exc}") from None
    try:
        _dict(blob, "payload", keys)
        _dict(blob["config"], "config")
        _no_tensors(blob["config"], "config")
        width: list[int] = []
        if "plan" in blob:
            plan = _ints(blob["plan"], "plan", 1)
            _need(0 <= _int(blob["chunk"], "chunk") <= len(plan), "chunk is not one of the plan's")
            _check_finished(blob["finished"], "finished", width)
        if "shard" in blob:
            _int(blob["shard"], "shard")
            _need(isinstance(blob["learners"], list), "learners is not a list")
            _no_tensors(blob["learners"], "learners")
        if blob["batch"] is not None:
            _check_batch(blob["batch"], "batch", width, _backend_of(blob["config"]))
    except _Bad as exc:
        raise BadInput(f"unexpected contents: {exc}") from None


# --- reading and writing -----------------------------------------------------------------

M = TypeVar("M", bound=_Format)


def _first_error(exc: ValidationError) -> str:
    e = exc.errors()[0]
    loc = ".".join(str(p) for p in e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    got = "" if e["type"] in ("missing", "value_error") else f" (got {e.get('input')!r:.60})"
    return f"{loc + ': ' if loc else ''}{msg}{got}"


def validate(model: type[M], data: Any, where: Path | str) -> M:
    """`data` as a `model`, or BadInput naming `where` and the first offending field."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise BadInput(f"{where}: not a valid {model.__name__} ({_first_error(exc)})") from exc


def load(model: type[M], path: Path | str) -> M:
    """Read and validate a JSON file; one BadInput line for every way it can be wrong."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError as exc:
        raise BadInput(f"{path}: not found") from exc
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise BadInput(f"{path}: cannot read JSON ({exc.__class__.__name__}: {str(exc)[:200]})") from exc
    except RecursionError as exc:  # json's decoder recurses per nesting level: [[[[...]]]] 20,000 deep
        raise BadInput(f"{path}: cannot read JSON (nested too deep)") from exc
    return validate(model, data, path)


def write(path: Path | str, model: _Format) -> Path:
    """Write a validated model as JSON (sorted keys, via files.write_json_atomic). An optional
    field added to a format later (its only defaults) is written only when set, so a writer
    that does not know it writes the bytes it always wrote."""
    return write_json_atomic(path, model.model_dump(mode="json", exclude_unset=True))


def read_int_csv(path: Path | str, header: tuple[str, ...]) -> np.ndarray:
    """The rows of a CSV of integers with exactly `header`, as an int64 array (rows x columns).

    Every line, the last included, ends in "\\n" (a file cut inside its last line is caught
    even when the cut leaves a number); blank lines, spaces and other separators are errors."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError as exc:
        raise BadInput(f"{path}: not found") from exc
    except (OSError, ValueError) as exc:
        raise BadInput(f"{path}: cannot read ({exc.__class__.__name__}: {exc})") from exc
    lines = text.split("\n")
    if lines[0] != ",".join(header):
        raise BadInput(f"{path}: header must be {','.join(header)} (got {lines[0][:60]!r})")
    if lines[-1] != "":
        raise BadInput(f"{path}: the last line ({lines[-1][:40]!r}) does not end in a newline; the file is cut")
    body = lines[1:-1]
    row = re.compile(r"-?[0-9]+" + r",-?[0-9]+" * (len(header) - 1))
    for i, line in enumerate(body):
        if not row.fullmatch(line):
            raise BadInput(f"{path}: line {i + 2} ({line[:60]!r}) is not {len(header)} comma-separated integers "
                           f"({','.join(header)})")
    if not body:
        return np.empty((0, len(header)), dtype=np.int64)
    try:
        return np.array(",".join(body).split(","), dtype=np.int64).reshape(len(body), len(header))
    except OverflowError as exc:
        raise BadInput(f"{path}: a value does not fit a 64-bit integer") from exc


def _check_steps(path: Path, column: np.ndarray, name: str, first_line: int = 2) -> None:
    lo, hi = STEPS_RANGE
    bad = np.flatnonzero((column < lo) | (column > hi))
    if bad.size:
        raise BadInput(f"{path}: line {int(bad[0]) + first_line}: {name} {int(column[bad[0]])} is outside {lo}..{hi}")


def read_curves(path: Path | str, episodes: dict[int, int]) -> dict[int, np.ndarray]:
    """curves.csv checked against summary.json's `episodes` per seed: exactly those seeds,
    each with rows for episodes 1..n in file order, steps integers in 1..200."""
    path = Path(path)
    arr = read_int_csv(path, CURVES_HEADER)
    _check_steps(path, arr[:, 2], "steps")
    out: dict[int, np.ndarray] = {}
    present = set(np.unique(arr[:, 0]).tolist())
    extra = sorted(present - set(episodes))
    if extra:
        raise BadInput(f"{path}: seed {extra[0]} is not in summary.json (its seeds: {', '.join(map(str, sorted(episodes)))})")
    for seed, n in sorted(episodes.items()):
        rows = arr[arr[:, 0] == seed]
        if rows.shape[0] != n:
            raise BadInput(f"{path}: seed {seed} has {rows.shape[0]} episodes, summary.json says {n}")
        if not np.array_equal(rows[:, 1], np.arange(1, n + 1)):
            at = int(np.flatnonzero(rows[:, 1] != np.arange(1, n + 1))[0])
            raise BadInput(f"{path}: seed {seed}: row {at + 1} of the seed is episode {int(rows[at, 1])}, "
                           f"expected {at + 1} (episodes 1..{n} in order)")
        out[seed] = rows[:, 2].copy()
    return out


def read_returns(path: Path | str, trials: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """returns.csv: trials 0..n-1 in order, env_seed >= 0, return in 1..200; n = `trials`
    (metrics.json's) when given. Returns (env_seeds, returns)."""
    path = Path(path)
    arr = read_int_csv(path, RETURNS_HEADER)
    n = arr.shape[0]
    if n == 0:
        raise BadInput(f"{path}: no trials")
    if trials is not None and n != trials:
        raise BadInput(f"{path}: {n} trials, metrics.json says {trials}")
    if not np.array_equal(arr[:, 0], np.arange(n)):
        at = int(np.flatnonzero(arr[:, 0] != np.arange(n))[0])
        raise BadInput(f"{path}: line {at + 2}: trial {int(arr[at, 0])}, expected {at} (trials 0..{n - 1} in order)")
    neg = np.flatnonzero(arr[:, 1] < 0)
    if neg.size:
        raise BadInput(f"{path}: line {int(neg[0]) + 2}: env_seed {int(arr[neg[0], 1])} is negative")
    _check_steps(path, arr[:, 2], "return")
    return arr[:, 1].copy(), arr[:, 2].copy()


def read_wall(path: Path | str, episodes: dict[int, int]) -> dict[int, np.ndarray]:
    """wall.csv (the leader stage's) checked against summary.json's `episodes` per seed, as
    curves.csv is: exactly those seeds, episodes 1..n in order; elapsed_ms >= 0 and never
    decreasing within a seed. Returns seed -> elapsed milliseconds per episode."""
    path = Path(path)
    arr = read_int_csv(path, WALL_HEADER)
    out: dict[int, np.ndarray] = {}
    extra = sorted(set(np.unique(arr[:, 0]).tolist()) - set(episodes))
    if extra:
        raise BadInput(f"{path}: seed {extra[0]} is not in summary.json")
    for seed, n in sorted(episodes.items()):
        rows = arr[arr[:, 0] == seed]
        if rows.shape[0] != n or not np.array_equal(rows[:, 1], np.arange(1, n + 1)):
            raise BadInput(f"{path}: seed {seed} must have rows for episodes 1..{n} in order (summary.json)")
        ms = rows[:, 2]
        if ms.size and (ms[0] < 0 or np.any(np.diff(ms) < 0)):
            raise BadInput(f"{path}: seed {seed}: elapsed_ms must be >= 0 and never decrease")
        out[seed] = ms.copy()
    return out


# --- data/sensitivity/scores.json ----------------------------------------------------------
# Written by the sensitivity study (cpreplicate.analysis.study.score_study), read by the report and the
# figures stage. Kept at the end of this file and added to MODELS here.

SENSITIVITY_DIR = "sensitivity"
SCORES_NAME = "scores.json"
SCORE_VERDICTS = tuple(label.value for label in Label if label is not Label.NOT_RUN)
"""The five verdict words and "not tested" (the cell lacks the data, e.g. a gamma ordering in
a cell trained at gamma = 1 only)."""
ScoreVerdict = Literal[SCORE_VERDICTS]
Interval = Annotated[list[float], Field(min_length=2, max_length=2)]
Choice = str | int | float | bool | None


class ScoreVerdictRow(_Format):
    """scores.json `cells[].rules[].verdicts[]`: one claim under one (cell, stop rule)."""

    claim: str
    """The claim's id in paper/published.yaml."""
    verdict: ScoreVerdict
    """Its verdict under this cell and rule."""
    reproduced: str
    """The reproduced value, as text (analysis.verdict.Verdict.reproduced)."""
    detect: str
    """What its check could detect with this cell's seeds (analysis.verdict.Verdict.detect)."""
    evidence: str
    """Why, in a sentence or two."""


class ScoreTerms(_Format):
    """scores.json `cells[].rules[].terms`: the log-probabilities of the paper's single-run
    outcomes under the cell, smoothed as (k + 0.5) / (n + 1); null where the cell lacks the gammas."""

    stop_near_published: float
    """(a) log Kaplan-Meier mass of the rule's gamma-1 stop within the episode band around the paper's count."""
    perfect_eval: float
    """(b) log share of gamma-1 seeds whose rule snapshot scores the cap on every trial."""
    gamma025_never_perfect: float | None
    """(c) log share of gamma-0.25 seeds never playing a perfect episode within the claim's horizon."""
    gamma01_never_balances: float | None
    """(d) log share of gamma-0.1 seeds that never balance (analysis.verdict.NEVER_BALANCES_MAX_MEAN)."""
    gamma1_fastest: float | None
    """(e) log probability that gamma = 1 stops first with one draw per gamma (analysis.checks.win_probability)."""


class RuleScore(_Format):
    """scores.json `cells[].rules[]`: one (cell, stop rule)."""

    rule: StopRule
    """The stop rule."""
    verdicts: list[ScoreVerdictRow]
    """One row per claim, in the order of `claims`."""
    km_cdf: Share | None
    """Kaplan-Meier P(T <= the paper's episodes) at gamma = 1 (T censored at the budget); x 100 is the paper's percentile."""
    km_cdf_ci: Interval | None
    """Its pointwise confidence interval."""
    win_probability: Share | None
    """P(gamma = 1 stops first, one draw per gamma among the claim's range); null when not swept."""
    terms: ScoreTerms
    """The score's log-probability terms."""
    gamma1_score: float
    """Consistency score at gamma = 1: terms (a) + (b); comparable across every cell."""
    gamma1_ci: Interval
    """Percentile bootstrap interval of the gamma-1 score (seeds resampled, `confidence`)."""
    full_score: float | None
    """Sum of all five terms (swept cells only)."""
    full_ci: Interval | None
    """Its bootstrap interval (swept cells only)."""
    top_share: Share
    """Share of bootstrap resamples in which this (cell, rule) has the top gamma-1 score (ties share)."""


class CellScore(_Format):
    """scores.json `cells[]`: one cell of the study."""

    name: str
    """The cell's name."""
    describe: str
    """One line: what differs from the default cell."""
    choices: dict[str, Choice]
    """Its training choices (key -> value; non-scalar values as text)."""
    gammas: list[float]
    """The gammas it was trained at, descending."""
    seeds_gamma1: NonNegInt
    """Seeds trained at gamma = 1."""
    swept: bool
    """Whether it has every gamma the full score needs."""
    rules: list[RuleScore]
    """One entry per stop rule, in the order of `rules`."""


class ClaimHolds(_Format):
    """scores.json `holds[]`: whether a claim holds across cells."""

    claim: str
    """The claim's id."""
    rules: list[StopRule]
    """The rules under which it holds (confirmed, or consistent) in every cell where it was run."""
    cells_run: NonNegInt
    """Cells in which it was run under some rule."""
    everywhere: bool
    """It holds under every rule with data and every cell where run."""


class ScoreHinge(_Format):
    """scores.json `hinges[]`: a verdict that one choice changes."""

    claim: str
    """The claim's id."""
    rule: StopRule
    """The stop rule."""
    cell: str
    """The cell differing from the default cell in one choice."""
    choice: str
    """That choice's key."""
    default_verdict: ScoreVerdict
    """The verdict under the default cell."""
    cell_verdict: ScoreVerdict
    """The verdict under `cell`."""


class OrderingEntry(_Format):
    """scores.json `ordering.*[]`: one (cell, rule) with a gamma1-fastest verdict."""

    cell: str
    """The cell."""
    rule: StopRule
    """The stop rule."""
    win_probability: Share | None
    """P(gamma = 1 stops first with one draw per gamma)."""


class ScoreOrdering(_Format):
    """scores.json `ordering`: where gamma1-fastest is confirmed, contradicted or undetermined."""

    confirmed: list[OrderingEntry]
    """(cell, rule) pairs where it is confirmed."""
    contradicted: list[OrderingEntry]
    """Where it is contradicted."""
    undetermined: list[OrderingEntry]
    """Where it is undetermined."""


class SensitivityScores(_Format):
    """data/sensitivity/scores.json: every (cell, stop rule) of the sensitivity study scored
    against the paper (cpreplicate.analysis.study.score_study)."""

    confidence: float = Field(gt=0.0, lt=1.0)
    """Confidence level of the tests and intervals."""
    resamples: PosInt
    """Bootstrap resamples of the seeds."""
    episode_band: float = Field(gt=1.0)
    """Ratio band of term (a): the paper's episodes divided and multiplied by it."""
    published_episodes: float = Field(gt=0.0)
    """The paper's episode count (published.yaml reinforce-train-episodes)."""
    claims: list[str]
    """The claims scored, in column order."""
    rules: list[StopRule]
    """The stop rules, in order."""
    default: str
    """The default cell's name."""
    study_best: str | None
    """The cell the study swept as best at gamma = 1, as the loader recorded it."""
    best: str
    """The cell whose best rule has the top gamma-1 score here (study.best_cell)."""
    cells: list[CellScore]
    """Every cell, in study order."""
    holds: list[ClaimHolds]
    """Per claim: where it holds across cells."""
    hinges: list[ScoreHinge]
    """Verdicts that change with one choice from the default cell."""
    ordering: ScoreOrdering
    """The gamma1-fastest verdicts across (cell, rule)."""

    @model_validator(mode="after")
    def _shape(self) -> "SensitivityScores":
        names = [c.name for c in self.cells]
        if len(set(names)) != len(names):
            raise ValueError("cells: names must be unique")
        for name in (self.default, self.best):
            if name not in names:
                raise ValueError(f"{name!r} is not a cell")
        for c in self.cells:
            if [r.rule for r in c.rules] != self.rules:
                raise ValueError(f"cells.{c.name}: rules must be {', '.join(self.rules)} in order")
            for r in c.rules:
                if [v.claim for v in r.verdicts] != self.claims:
                    raise ValueError(f"cells.{c.name}.{r.rule}: verdicts must follow `claims`")
        return self


MODELS = MODELS + (SensitivityScores, CellScore, RuleScore, ScoreVerdictRow, ScoreTerms, ClaimHolds, ScoreHinge,
                   ScoreOrdering, OrderingEntry)


# --- data/sensitivity/pilot.json and evals.json -------------------------------------------


class PilotCandidate(_Format):
    """pilot.json `candidates[]`: one candidate step."""

    lr: float = Field(gt=0)
    """The step tried."""
    diverged: list[NonNegInt]
    """Pilot seeds whose parameters became non-finite."""
    collapsed: list[NonNegInt]
    """Pilot seeds whose last 50 episodes averaged fewer than analysis.verdict.COLLAPSE_STEPS steps."""
    last_mean: dict[SeedKey, float]
    """Per pilot seed, the mean steps of its last 50 episodes."""


class Pilot(_Format):
    """data/sensitivity/pilot.json: how the step of `lr: pilot` cells was chosen."""

    gamma: Gamma
    """The pilot's discount factor (1)."""
    optimizer: Literal["sgd"]
    """Plain gradient ascent (Eq. 7)."""
    normalize_returns: bool
    """False: raw returns, as Algorithm 2 writes them."""
    seeds: list[NonNegInt]
    """Pilot seeds (sensitivity.pilot.seeds)."""
    episodes: PosInt
    """Episodes per pilot run."""
    rule: str
    """How the step is chosen, in words."""
    candidates: list[PilotCandidate]
    """Every candidate, in sensitivity.pilot.lrs order."""
    chosen: float = Field(gt=0)
    """The largest candidate with no diverged or collapsed seed."""


class SnapshotEvals(_Format):
    """data/sensitivity/evals.json: the evaluation of every stop rule's policy snapshot."""

    trials: PosInt
    """Episodes per snapshot (evaluate.trials)."""
    mode: EvalMode
    """sample: the policy acts stochastically, as the paper's did."""
    seed: NonNegInt
    """Evaluation seed S (streams as in data/eval/: learner seed s, trial i)."""
    cells: dict[str, dict[str, dict[StopRule, dict[SeedKey, list[Steps]]]]]
    """cell -> gamma directory name (gamma-1.0) -> stop rule -> seed -> returns, one per trial;
    a seed is absent under a rule that never fired for it."""

    @model_validator(mode="after")
    def _trials(self) -> "SnapshotEvals":
        for cell, per in self.cells.items():
            for g, rules in per.items():
                for rule, seeds in rules.items():
                    for s, returns in seeds.items():
                        if len(returns) != self.trials:
                            raise ValueError(f"cells.{cell}.{g}.{rule}.{s}: {len(returns)} returns, not {self.trials}")
        return self


MODELS = MODELS + (Pilot, PilotCandidate, SnapshotEvals)
