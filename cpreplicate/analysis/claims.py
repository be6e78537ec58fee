"""The claims of paper/published.yaml: their schema, and the one dispatcher that decides them.

`Published` is the whole file, validated once on load (loading.load_published): an unknown
key or a value outside its vocabulary is a one-line BadInput naming it and what is allowed.
A claim's `check` (verdict.CHECK_KINDS) must be able to decide its `kind`, and its
`parents`, `episodes_from` and `of` must name claims.

`decide(claim, evidence)` is the only dispatcher: the claim's `check` picks the method of that
name on `evidence`, which gathers the check's numbers from where it reads them and applies
the pure check (checks.py, comparisons.py). The report's evidence is the data tree
(gather.RunEvidence); the sensitivity study's is one cell under one stop rule
(study.CellEvidence). A source that cannot decide a check says so (BadInput).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cpreplicate.analysis.verdict import CHECK_KINDS, STABLE_CHECKS, UNCHECKED_KINDS, CheckName, ClaimKind, Verdict, untestable
from cpreplicate.dataio.config import ControllerName
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import EvalMode, Label, LeaderConfigName

Source = Literal["baseline", "eval", "train", "curves", "leader"]
"""Where a subject's data come from: data/baseline/, data/eval/, data/train/ (summary.json),
data/train/ (curves.csv), data/leader/."""
Measure = Literal["episodes", "trained_episodes", "seconds"]
"""What a Section 4.2 subject counts until Gym's rule: episodes before solve (Gym's own
measure, the leaderboard entry's), episodes trained (those plus the 100 of the solving
window), or training wall seconds (the leader stage's timing.json; per run, each alone in a
process)."""
Outcome = Literal["perfect_eval", "published_run", "never_perfect", "never_balances"]
"""The yes/no single-run outcomes of outcome_share claims. published_run: the paper's gamma = 1
run as one outcome per seed, its episodes and its evaluation judged jointly (it stops within a
factor verdict.EPISODE_BAND of `episodes_from`'s published episodes and then evaluates
perfectly)."""
Metric = Literal["episodes_to_solve", "eval_mean"]
Direction = Literal["increasing", "decreasing"]
Relation = Literal["approx", "lt"]
LeaderConfig = LeaderConfigName
Controller = ControllerName
Number = int | float  # int stays int: the report prints published numbers as written

_SCHEMA = ConfigDict(extra="forbid", strict=True, frozen=True)


class Subject(BaseModel):
    """Which reproduced data a check reads."""

    model_config = _SCHEMA
    source: Source
    controller: Controller | None = None
    gamma: Number | None = None
    mode: EvalMode = "sample"
    config: LeaderConfig | None = None
    measure: Measure = "episodes"
    label: str | None = None
    sensitivity: list[LeaderConfig] = Field(default_factory=list)  # leader configurations decided alike

    @model_validator(mode="after")
    def _names_its_data(self) -> Subject:
        need = {"baseline": "controller", "leader": "config"}.get(self.source)
        if need and getattr(self, need) is None:
            raise ValueError(f"a {self.source} subject needs '{need}'")
        return self


class SubjectChange(BaseModel):
    """A ratio alternative's change to one side's subject."""

    model_config = _SCHEMA
    config: LeaderConfig | None = None
    measure: Measure | None = None
    gamma: Number | None = None

    def applied(self, subject: Subject) -> Subject:
        return subject.model_copy(update=self.model_dump(exclude_unset=True))


class Alternative(BaseModel):
    """A ratio claim's sensitivity: the same ratio with one side changed."""

    model_config = _SCHEMA
    label: str
    numerator: SubjectChange | None = None
    denominator: SubjectChange | None = None


class DecidedBy(BaseModel):
    """A population claim's pre-registration (issue 21, item 7), written before the fresh seeds
    were looked at: how many seeds decide it and how many fresh seeds must repeat its word."""

    model_config = _SCHEMA
    seeds: int = Field(ge=1)  # first-set seeds per gamma its check reads (paired across gammas)
    fresh: int = Field(ge=1)  # fresh seeds per gamma (report.fresh_seeds) that must give the same word
    why: str = Field(min_length=1)  # one sentence on why that number


# the keys each check reads (beyond id, section, quote, kind, check)
REQUIRED: dict[CheckName, tuple[str, ...]] = {
    "trial_mean": ("value", "subject"), "below_threshold": ("threshold", "subject"),
    "outcome_share": ("outcome", "subject"), "single_run_time": ("value", "subject"),
    "trend": ("metric", "direction", "among_from"), "fastest": ("best_gamma", "among_from"), "low_fails": ("low", "moderate"),
    "beats_reference": ("better", "worse"), "perfect_share": ("subject",), "outperforms": ("better", "worse"),
    "ratio": ("numerator", "denominator", "bound", "value"),
    "hardware": ("value", "episodes_from", "subject"), "arithmetic": ("value", "of", "relation"),
}
assert tuple(REQUIRED) == get_args(CheckName)


class ClaimSpec(BaseModel):
    """One claim of published.yaml (the file's header says what each key means)."""

    model_config = _SCHEMA
    id: str
    section: str
    quote: str
    kind: ClaimKind
    check: CheckName | None = None  # None only for an external claim (verdict.UNCHECKED_KINDS)
    what: str | None = None
    plain: str | None = None  # the claim in one plain sentence (the report's summary); default: what
    figures: list[str] = Field(default_factory=list)  # figure names (the figures' manifest) showing its data
    printed: str | None = None
    parents: list[str] = Field(default_factory=list)
    value: Number | None = None
    spread: Number | None = None
    trials: int | None = None
    unit: str | None = None
    reward: Number | None = None
    subject: Subject | None = None
    threshold: Number | None = None
    outcome: Outcome | None = None
    metric: Metric | None = None
    direction: Direction | None = None
    best_gamma: Number | None = None
    among_from: Number | None = None  # trend, fastest: the gammas from this one up
    low: list[Number] = Field(default_factory=list)
    moderate: Number | None = None
    better: Subject | None = None
    worse: Subject | None = None
    references: list[Subject] = Field(default_factory=list)
    # outperforms: other subjects that also do what the claim describes, each judged against
    # `worse` as `better` is and shown beside the verdict (which stays `better`'s: the literal reading)
    readings: list[Subject] = Field(default_factory=list)
    # why the claim as the paper states it cannot be tested here (e.g. it divides times taken on two
    # machines); its check still runs and reports the parts this machine can measure
    untestable: str | None = None
    episodes_from: str | None = None
    ratio: str | None = None
    numerator: Subject | None = None
    denominator: Subject | None = None
    bound: Number | None = None
    sensitivity: list[Alternative] = Field(default_factory=list)
    of: tuple[str, str] | None = None
    relation: Relation | None = None
    digits: int = 2
    # a population claim decided across training seeds (verdict.STABLE_CHECKS): how many seeds
    # decide it, written down before looking at the fresh seeds (analysis/stability.py)
    decided_by: DecidedBy | None = None

    @model_validator(mode="after")
    def _check_fits(self) -> ClaimSpec:
        stable = self.check in STABLE_CHECKS
        if stable and self.decided_by is None:
            raise ValueError(f"check {self.check!r} decides across training seeds: it needs 'decided_by' (how many "
                             "seeds decide it, and how many fresh seeds must repeat it, written before looking)")
        if not stable and self.decided_by is not None:
            raise ValueError(f"'decided_by' is for the checks across training seeds ({', '.join(STABLE_CHECKS)}); "
                             f"check {self.check!r} has no fresh seed set")
        if self.check is None:
            if self.kind not in UNCHECKED_KINDS:
                raise ValueError(f"a {self.kind} claim needs a 'check'")
            return self
        if self.kind in UNCHECKED_KINDS:
            raise ValueError(f"a {self.kind} claim names no check: nothing here can test it")
        if self.kind not in CHECK_KINDS[self.check]:
            raise ValueError(f"check {self.check!r} cannot decide a {self.kind} claim; it decides "
                             f"{', '.join(CHECK_KINDS[self.check])} claims")
        missing = [k for k in REQUIRED[self.check] if getattr(self, k) in (None, [])]
        if missing:
            raise ValueError(f"check {self.check!r} needs {', '.join(repr(k) for k in missing)}")
        if self.outcome == "never_perfect" and self.value is None:
            raise ValueError("outcome 'never_perfect' needs 'value' (its horizon in episodes)")
        if self.outcome == "published_run" and self.episodes_from is None:
            raise ValueError("outcome 'published_run' needs 'episodes_from' (the claim of its published episodes)")
        return self


class Constant(BaseModel):
    """A fact about the environment that the paper states."""

    model_config = _SCHEMA
    value: Number
    section: str
    quote: str


class Published(BaseModel):
    """paper/published.yaml: every number and claim of the paper the report judges."""

    model_config = _SCHEMA
    paper: str = ""
    constants: dict[str, Constant] = Field(default_factory=dict)
    claims: list[ClaimSpec]

    @model_validator(mode="after")
    def _references_are_claims(self) -> Published:
        ids = [c.id for c in self.claims]
        twice = sorted({i for i in ids if ids.count(i) > 1})
        if twice:
            raise ValueError(f"claim ids must be unique: {', '.join(twice)} appear more than once")
        for c in self.claims:
            for key, names in (("parents", c.parents), ("episodes_from", [c.episodes_from] if c.episodes_from else []),
                               ("of", list(c.of or ()))):
                for name in names:
                    if name not in ids:
                        raise ValueError(f"claim {c.id}: {key} {name!r} is not a claim")
        return self

    def claim(self, cid: str) -> ClaimSpec:
        """The claim `cid` (BadInput if there is none)."""
        for c in self.claims:
            if c.id == cid:
                return c
        raise BadInput(f"published.yaml: no claim {cid!r}; claims: {', '.join(c.id for c in self.claims)}")


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The schema model a validation error's location points into (for its allowed keys)."""
    model: type[BaseModel] = Published
    for part in loc[:-1]:
        if isinstance(part, int) or part not in model.model_fields:
            continue  # a list index or a dict key
        sub = _find_model(model.model_fields[part].annotation)
        if sub is None:
            return None
        model = sub
    return model


def _find_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        found = _find_model(arg)
        if found is not None:
            return found
    return None


def error_line(exc: ValidationError, raw: Any) -> str:
    """The first problem of a published.yaml, on one line: where (the claim's id when it is
    in a claim), the bad key or value, and what is allowed."""
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    rest, where = loc, []
    if len(loc) >= 2 and loc[0] == "claims" and isinstance(loc[1], int):
        claims = raw.get("claims") if isinstance(raw, dict) else None
        claim = claims[loc[1]] if isinstance(claims, list) and loc[1] < len(claims) else None
        cid = claim.get("id") if isinstance(claim, dict) else None
        where.append(f"claim {cid}" if isinstance(cid, str) else f"claims[{loc[1]}]")
        rest = loc[2:]

    def dotted(parts: tuple[Any, ...]) -> str:
        return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts).lstrip(".")

    # a union's branch (value: int | float -> value.int) names a type, not a key
    tags = {p for p in rest if isinstance(p, str) and (p in ("int", "float", "str", "bool") or "[" in p)}
    rest = tuple(p for p in rest if p not in tags)
    kind = err["type"]
    if kind == "extra_forbidden":
        where += [dotted(rest[:-1])] if rest[:-1] else []
        model = _model_at(loc)
        allowed = f"; allowed: {', '.join(model.model_fields)}" if model is not None else ""
        return f"{': '.join(where) or 'top level'}: unknown key {rest[-1]!r}{allowed}"
    where += [dotted(rest)] if rest else []
    at = ": ".join(where)
    if not at:  # a check across claims: its message names them
        return err["msg"].removeprefix("Value error, ")
    if kind == "missing":
        return f"{at}: required key missing"
    if kind == "literal_error":
        return f"{at}: {err['input']!r} is not allowed; allowed: {err['ctx']['expected']}"
    msg = err["msg"].removeprefix("Value error, ")
    if kind.endswith("_type") or kind.endswith("_parsing"):
        expected = "a number" if tags and tags <= {"int", "float"} else msg.removeprefix("Input should be ")
        return f"{at}: {err['input']!r} is not allowed; expected {expected}"
    return f"{at}: {msg}"


class Evidence:
    """Where a claim's numbers come from. Each check this source can decide is a method named
    after it (verdict.CheckName) that takes the claim and returns its Verdict."""

    source: ClassVar[str] = "this source"

    @classmethod
    def checks(cls) -> tuple[CheckName, ...]:
        """The checks this source can decide."""
        return tuple(c for c in get_args(CheckName) if callable(getattr(cls, c, None)))


def decide(claim: ClaimSpec, evidence: Evidence) -> Verdict:
    """A claim's verdict: the method of `evidence` that its check names gathers the numbers
    and applies the pure check. The report and the sensitivity study both decide through
    here. An external claim (no check) is untestable as stated; so is a claim whose `untestable`
    says why, with what its check measured here as its evidence."""
    if claim.check is None:
        return untestable(f"Another algorithm's number ({claim.value:g}{' ' + claim.unit if claim.unit else ''}), not "
                          "re-run here: a reference only." if claim.value is not None else
                          "Another algorithm's claim, not re-run here: a reference only.")
    if claim.check not in evidence.checks():
        raise BadInput(f"published.yaml: claim {claim.id}: check {claim.check!r} cannot be decided from "
                       f"{evidence.source}; it decides {', '.join(evidence.checks())}")
    method = getattr(evidence, claim.check)
    v = method(claim)
    if claim.untestable is None or not v.ran:
        return v
    return Verdict(Label.UNTESTABLE, v.reproduced, v.difference,
                   f"Untestable as stated: {claim.untestable}. Its parts, measured here: {v.evidence}",
                   sensitivity=(("the same comparison on this machine", v.verdict.value), *v.sensitivity),
                   detect=f"nothing, as stated; on this machine the comparison could detect {v.detect}")
