"""The training run's files (data/train/gamma-<G>/), the leader stage's (data/leader/<config>/),
the baseline's metrics, the figures' manifest, and the stop rules recomputed from a curve.
"""

from __future__ import annotations

import itertools
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, StringConstraints, ValidationError, field_validator, model_validator

from cpreplicate.dataio.config import ControllerName, LeaderConfig, STOP_RULES, StopRule, TrainParams
from cpreplicate.dataio.formats.core import _Format, Gamma, NonNegInt, PosInt, SeedKey, Share, STEPS_RANGE, Stopped
from cpreplicate.dataio.formats.evals import AcrossSeeds, EvalRun, EvalSingle, ModeEval, PolicyEval, SeedEval
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, PERFECT_RUN, SOLVE_THRESHOLD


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
        if self.stopped == "all" and (None in self.stops.values() or max(v for v in self.stops.values() if v is not None) != n):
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
    """The environment every run's torch loaded with (cpreplicate.stages.leader.ARITHMETIC: ATEN_CPU_CAPABILITY, MKL_CBWR), which fixes its kernels' arithmetic whatever the CPU; null (or absent, in files written before it) when the runs took the machine's own kernels."""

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
            if s.stopped == "gym" and (s.solved_gym is None or s.solved_gym + GYM_WINDOW != s.episodes):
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
    """stops.RuleState.state() after `steps`, recomputed: what a checkpoint's learner
    must hold for its curve (so a resumed run's stop rules are its curve's)."""
    arr = np.asarray(steps, dtype=np.int64)
    ema, ema17 = _running(arr.tolist())
    trailing = int(np.argmin(arr[::-1] >= MAX_STEPS)) if arr.size and not (arr >= MAX_STEPS).all() else int(arr.size)
    stops = derived_from_curve(arr)["stops"]
    return {"running": float(ema[-1]), "running_2017": float(ema17[-1]), "window": int(arr[-GYM_WINDOW:].sum()),
            "perfect_run": trailing, "fired": {r: v for r, v in stops.items() if v is not None}}
