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


class ShareTerm(_Format):
    """k of n seeds showing one of the paper's outcomes, with its exact interval."""

    k: NonNegInt
    """Seeds with the outcome."""
    n: PosInt
    """Seeds whose outcome is known."""
    share: Share
    """k / n."""
    ci: Interval
    """Clopper-Pearson (exact) interval of the share at `confidence`."""


class ShareAt(ShareTerm):
    """A share under one (cell, stop rule)."""

    cell: str
    """The cell."""
    rule: StopRule
    """The stop rule."""


class ScoreTerms(_Format):
    """scores.json `cells[].rules[].terms`: per outcome, the share of seeds showing it (one
    outcome per seed); null where the cell lacks the gammas."""

    published_run: ShareTerm | None
    """The paper's run, one joint outcome per seed: the rule fired within the episode band of the paper's count
    at gamma = 1 and that snapshot then scored the cap on every trial."""
    stop_near_published: ShareTerm | None
    """Its first half alone: the rule fired within the band (shown, never multiplied with the second)."""
    perfect_eval: ShareTerm | None
    """Its second half alone: the rule's snapshot scored the cap on every trial."""
    gamma025_never_perfect: ShareTerm | None
    """Gamma-0.25 seeds never playing a perfect episode within the claim's horizon."""
    gamma01_never_balances: ShareTerm | None
    """Gamma-0.1 seeds that never balance (analysis.verdict.NEVER_BALANCES_MAX_MEAN)."""
    gamma1_fastest: ShareTerm | None
    """Seeds whose gamma = 1 run fired strictly before their run at every other gamma of the claim's range."""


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
    """The share of seeds showing each of the paper's outcomes."""
    gamma1_score: Share
    """Consistency score at gamma = 1: the share of the paper's run (terms.published_run); comparable across cells."""
    gamma1_ci: Interval
    """Its exact (Clopper-Pearson) interval."""
    full_score: Share | None
    """Product of the shares of published_run and the three swept outcomes, each gamma its own run (swept cells)."""
    full_ci: Interval | None
    """Its paired-bootstrap percentile interval (swept cells only)."""
    top_share: Share
    """Share of paired bootstrap resamples in which this (cell, rule) has the top gamma-1 score (ties share; a
    cell identical at gamma = 1 to an earlier one has that cell's)."""


class CellScore(_Format):
    """scores.json `cells[]`: one cell of the study."""

    name: str
    """The cell's name."""
    describe: str
    """One line: what differs from the default cell."""
    same_as: str | None
    """The earlier cell whose gamma-1 runs are identical to this one's, seed by seed (one cell at gamma = 1)."""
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
    """scores.json `holds[]`: whether a claim's outcome stays likely across cells."""

    claim: str
    """The claim's id."""
    term: str | None
    """The outcome share that judges it (null: the claim has none, and is not judged so)."""
    rules: list[StopRule]
    """The rules under which its share is at least `hold_share` in every cell where it was run."""
    cells_run: NonNegInt
    """Cells in which it was run under some rule."""
    everywhere: bool
    """It holds under every rule with data and every cell where run."""
    lowest: ShareAt | None
    """Its lowest share over cells and rules."""


class ScoreHinge(_Format):
    """scores.json `hinges[]`: an outcome share that one choice moves by at least `min_effect`, beyond the floor."""

    claim: str
    """The claim's id."""
    rule: StopRule
    """The stop rule."""
    cell: str
    """The cell differing from the default cell in one choice."""
    choice: str
    """That choice's key."""
    default_share: Share
    """The claim's outcome share under the default cell."""
    cell_share: Share
    """Under `cell`."""
    difference: float
    """cell_share - default_share."""
    difference_ci: Interval
    """Its paired-bootstrap percentile interval."""


class NoiseFloor(_Format):
    """scores.json `noise_floor`: what float64 arithmetic alone changes."""

    control: str | None
    """The control cell (null: none, and every floor is 0)."""
    value: Share
    """The largest |control - default| of the paper's run's share (the gamma-1 score) under any rule: the winner's floor."""
    rule: StopRule | None
    """The rule it was reached under (null: 0 everywhere)."""
    terms: dict[str, Share]
    """The same per gamma-1 outcome (published_run, stop_near_published, perfect_eval): each hinge's floor."""
    largest: Share
    """The largest of `terms`: the floor of the swept outcomes, which the control lacks."""


class Winner(_Format):
    """scores.json `winner`: the (cell, rule) with the paper's run most frequent on the study's seeds."""

    cell: str
    """The cell (the first of its gamma-1 twins)."""
    rule: StopRule
    """The stop rule."""
    same_as: list[str]
    """Cells identical to it at gamma = 1."""
    run: ShareTerm | None
    """Its share of the paper's run."""
    baseline: ShareAt | None
    """The default cell's best other (cell, rule)."""
    lead: float
    """run.share - baseline.share."""
    lead_ci: Interval
    """Its paired-bootstrap percentile interval."""
    beyond_floor: bool
    """lead > noise_floor.value."""


class FreshCheck(_Format):
    """scores.json `fresh`: the winner and its baseline retrained on fresh seeds."""

    seeds: list[NonNegInt]
    """The fresh seeds."""
    cell: str
    """The winner's cell."""
    rule: StopRule
    """Its rule."""
    run: ShareTerm
    """Its share of the paper's run on the fresh seeds."""
    baseline: ShareAt
    """The baseline's, on the same seeds."""
    lead: float
    """run.share - baseline.share."""
    lead_ci: Interval
    """Its paired-bootstrap percentile interval."""
    confirmed: bool
    """The lead is beyond the noise floor here and was on the study's seeds."""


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
    """Paired bootstrap resamples of the seeds."""
    bootstrap_seed: NonNegInt
    """Seed of the bootstrap's numpy Generator."""
    episode_band: float = Field(gt=1.0)
    """Ratio band of term (a): the paper's episodes divided and multiplied by it."""
    published_episodes: float = Field(gt=0.0)
    """The paper's episode count (published.yaml reinforce-train-episodes)."""
    hold_share: Share
    """A claim holds under a (cell, rule) when its outcome share is at least this."""
    min_effect: Share
    """A claim hinges on a choice that moves its outcome share by at least this (and beyond the noise floor)."""
    claims: list[str]
    """The claims scored, in column order."""
    rules: list[StopRule]
    """The stop rules, in order."""
    default: str
    """The default cell's name."""
    control: str | None
    """The negative control cell (float64), if the study has one."""
    study_best: str | None
    """The cell the study swept as best at gamma = 1, as the loader recorded it."""
    best: str
    """The cell whose best rule has the top gamma-1 score here (study.best_cell): the winner's."""
    noise_floor: NoiseFloor
    """What float64 arithmetic alone moves a share by."""
    winner: Winner
    """The winning (cell, rule) on the study's seeds."""
    fresh: FreshCheck | None
    """The winner on fresh seeds (null: not retrained)."""
    cells: list[CellScore]
    """Every cell, in study order."""
    holds: list[ClaimHolds]
    """Per claim: where its outcome share stays at least hold_share across cells."""
    hinges: list[ScoreHinge]
    """Outcome shares that one choice from the default cell moves by at least min_effect."""
    ordering: ScoreOrdering
    """The gamma1-fastest verdicts across (cell, rule)."""

    @model_validator(mode="after")
    def _shape(self) -> "SensitivityScores":
        names = [c.name for c in self.cells]
        if len(set(names)) != len(names):
            raise ValueError("cells: names must be unique")
        for name in (self.default, self.best, self.winner.cell, *([self.control] if self.control else [])):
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
                   ScoreOrdering, OrderingEntry, ShareTerm, ShareAt, NoiseFloor, Winner, FreshCheck)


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
