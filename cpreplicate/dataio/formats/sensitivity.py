"""The sensitivity study's files: data/sensitivity/scores.json, pilot.json and evals.json.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from cpreplicate.dataio.config import EvalMode, StopRule
from cpreplicate.dataio.formats.core import _Format, Gamma, Label, NonNegInt, PosInt, SeedKey, Share, Steps
from cpreplicate.dataio.formats.runs import MODELS


# --- data/sensitivity/scores.json ----------------------------------------------------------
# Written by the sensitivity study (cpreplicate.analysis.study.score_study), read by the report and the
# figures stage. Kept at the end of this file and added to MODELS here.

SENSITIVITY_DIR = "sensitivity"
SCORES_NAME = "scores.json"
SCORE_VERDICTS = tuple(label.value for label in Label if label is not Label.NOT_RUN)
"""The five verdict words and "not tested" (the cell lacks the data, e.g. a gamma ordering in
a cell trained at gamma = 1 only)."""
ScoreVerdict = Literal[SCORE_VERDICTS]  # type: ignore[valid-type]  # the Label words computed above; pydantic reads them at run time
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
