"""params.yaml: one block per pipeline stage, validated with pydantic.

Unknown keys are rejected and every error names the offending key, so a typo in
params.yaml fails loudly instead of silently falling back to a default.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from cpreplicate.errors import BadInput

CONTROLLER_NAMES = ("paper", "pole-and-cart", "lqr")


def check_gamma(gamma: float, what: str = "gamma") -> float:
    """The one rule for a discount factor: a finite number in [0, 1]. Raises BadInput."""
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma <= 1.0:
        raise BadInput(f"{what} {gamma!r} is outside [0, 1]; gamma must be a number in [0, 1]")
    return float(gamma)


def gamma_dirname(gamma: float) -> str:
    """`gamma-1.0`, `gamma-0.99`: the float as Python writes it, as in params.yaml."""
    return f"gamma-{float(gamma)!r}"


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False, frozen=True)


class BaselineParams(_Block):
    """`baseline:` block."""

    controllers: list[Literal["paper", "pole-and-cart", "lqr"]] = list(CONTROLLER_NAMES)
    """Controllers the baseline stage evaluates."""
    trials: int = Field(100, ge=1)
    """Episodes per controller (the paper used 100)."""
    seed: int = Field(0, ge=0)
    """Base seed; trial i resets CartPole-v0 with a seed derived from (seed, i)."""


class TrainParams(_Block):
    """`train:` block. Every choice the paper leaves open is a field here."""

    gammas: list[float] = [1.0, 0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.1]
    """Discount factors the pipeline trains (Figure 4's high gammas, Figure 5's 0.25, 0.1)."""
    seeds: list[int] = list(range(10))
    """Learner seeds; each seed fixes its initial network, reset and sampling streams."""
    optimizer: Literal["adam", "sgd"] = "adam"
    """Optimizer (the PyTorch example the paper's network matches used Adam)."""
    lr: float = Field(1e-2, gt=0)
    """Learning rate alpha of Eq. 7."""
    normalize_returns: bool = True
    """Standardise each episode's G_t to zero mean, unit std (PyTorch example); not in Algorithm 2."""
    dropout: float = Field(0.0, ge=0.0, lt=1.0)
    """Dropout after the hidden layer; 0 as in the paper."""
    max_episodes: int = Field(10_000, ge=1)
    """Episode budget per learner (the length of the paper's Figure 5 runs)."""
    stop: Literal["gym", "ema", "none"] = "gym"
    """When a learner stops learning: gym (trailing 100-episode mean >= 195, the rule the
    paper cites as "solved"), ema (running reward 0.05 R + 0.95 running, from 10, > 195; the
    PyTorch example's rule), none (always the full max_episodes)."""
    threads: int = Field(1, ge=1)
    """torch/BLAS threads. 1 is fastest for a 4-128-2 network and keeps results bit-stable."""
    checkpoint_every: int = Field(500, ge=1)
    """Write a resumable checkpoint every this many episodes."""
    backend: Literal["torch", "numpy"] = "torch"
    """Gradient of Eq. 23: torch autograd, or the hand-written backprop of Algorithm 1."""
    dtype: Literal["float32", "float64"] = "float32"
    """Floating point type of the policy (float32 is PyTorch's default)."""

    @field_validator("gammas")
    @classmethod
    def _gammas_in_range(cls, v: list[float]) -> list[float]:
        for g in v:
            try:
                check_gamma(g)
            except BadInput as exc:
                raise ValueError(str(exc)) from None
        return v

    @field_validator("seeds")
    @classmethod
    def _seeds_non_negative(cls, v: list[int]) -> list[int]:
        for s in v:
            if s < 0:
                raise ValueError(f"seed {s} is negative; seeds are integers >= 0")
        return v


class EvaluateParams(_Block):
    """`evaluate:` block."""

    trials: int = Field(100, ge=1)
    """Evaluation episodes per seed and mode (the paper's 100 trials)."""
    mode: Literal["sample", "greedy", "both"] = "both"
    """sample: act as the stochastic policy does (the paper); greedy: the likelier action."""
    seed: int = Field(0, ge=0)
    """Base seed of the evaluation environments (disjoint from every training stream)."""


class FiguresParams(_Block):
    """`figures:` block."""

    window: int = Field(10, ge=1)
    """Simple moving average window of the learning curves (the paper's 10)."""


class ReportParams(_Block):
    """`report:` block."""

    confidence: float = Field(0.95, gt=0, lt=1)
    """Confidence level of the bootstrap intervals the verdicts use."""


class Params(_Block):
    baseline: BaselineParams = BaselineParams()
    train: TrainParams = TrainParams()
    evaluate: EvaluateParams = EvaluateParams()
    figures: FiguresParams = FiguresParams()
    report: ReportParams = ReportParams()


def _first_error(err: ValidationError, path: Path) -> str:
    e = err.errors()[0]
    key = ".".join(str(p) for p in e["loc"])
    if e["type"] == "extra_forbidden":
        return f"{path}: unknown key '{key}'"
    return f"{path}: {key}: {e['msg']} (got {e.get('input')!r})"


def load_params(path: Path | str = "params.yaml") -> Params:
    """Read and validate params.yaml; a missing file means all defaults."""
    path = Path(path)
    if not path.exists():
        return Params()
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise BadInput(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(raw, dict):
        raise BadInput(f"{path}: expected a mapping of stage blocks, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as exc:
        raise BadInput(_first_error(exc, path)) from exc


def validate_block(model: type[_Block], values: dict, where: str) -> _Block:
    """Validate a block built from params plus CLI overrides, naming the bad key."""
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        e = exc.errors()[0]
        key = ".".join(str(p) for p in e["loc"])
        return_msg = f"{where}.{key}: {e['msg']} (got {e.get('input')!r})"
        raise BadInput(return_msg) from exc
