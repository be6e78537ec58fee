"""params.yaml: one block per pipeline stage, validated with pydantic.

Unknown keys are rejected, types are strict (`true` is not the integer 1, "10" is not a
number) and floats must be finite, and every error names the offending key, so a typo in
params.yaml fails loudly instead of silently falling back to a default. Each field's
docstring is its documentation: `--help`, the report's table of choices and this file all
show the same text.
"""

from __future__ import annotations

import numbers
import re
from collections import Counter
from pathlib import Path
from typing import Collection, Iterable, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from cpreplicate.errors import BadInput

CONTROLLER_NAMES = ("paper", "pole-and-cart", "lqr")
EVAL_MODES = ("sample", "greedy")
"""Evaluation modes: sample acts as the stochastic policy does (the paper); greedy takes the
likelier action."""
DEFAULT_PARAMS = Path("params.yaml")


def check_gamma(gamma: float, what: str = "gamma") -> float:
    """The one rule for a discount factor: a finite number in [0, 1]. Raises BadInput."""
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma <= 1.0:
        raise BadInput(f"{what} {gamma!r} is outside [0, 1]; gamma must be a number in [0, 1]")
    return float(gamma)


# A training run keeps its finished learners' curves and final parameters in memory until
# its outputs are written, and writes one directory per seed (cpreplicate.reinforce): this
# bounds both. Larger studies split their seeds over several runs.
MAX_SEEDS = 10_000


def check_seeds(seeds: Iterable[int], what: str = "") -> list[int]:
    """The one rule for a run's seeds (params.yaml, --seeds and `reinforce.train` alike):
    1 to MAX_SEEDS integers >= 0, each once. Returns them sorted; BadInput (one line,
    prefixed by `what`) otherwise. A repeated seed would train the same learner twice."""
    pre = f"{what}: " if what else ""
    if hasattr(seeds, "__len__") and len(seeds) > MAX_SEEDS:  # before a huge list exists
        raise BadInput(f"{pre}{len(seeds)} seeds given; at most {MAX_SEEDS} seeds per run (split the set over several runs)")
    seeds = list(seeds)
    if not seeds:
        raise BadInput(f"{pre}no seeds given; give at least one seed (an integer >= 0)")
    if len(seeds) > MAX_SEEDS:
        raise BadInput(f"{pre}{len(seeds)} seeds given; at most {MAX_SEEDS} seeds per run (split the set over several runs)")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, numbers.Integral) or s < 0:
            raise BadInput(f"{pre}seed {s!r} is not allowed; seeds are integers >= 0")
    repeated = sorted(s for s, count in Counter(int(s) for s in seeds).items() if count > 1)
    if repeated:
        shown = ", ".join(map(str, repeated[:10])) + (", ..." if len(repeated) > 10 else "")
        raise BadInput(f"{pre}seeds given more than once: {shown}; each seed may appear once")
    return sorted(int(s) for s in seeds)


def gamma_dirname(gamma: float) -> str:
    """`gamma-1.0`, `gamma-0.99`: the float as Python writes it, as in params.yaml."""
    return f"gamma-{float(gamma)!r}"


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False,
                              use_attribute_docstrings=True)


class BaselineParams(_Block):
    """`baseline:` block."""

    controllers: list[Literal[CONTROLLER_NAMES]] = list(CONTROLLER_NAMES)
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
    executor: Literal["local", "ray"] = "local"
    """Where the learners train, in shards of seeds whose results are exactly the
    one-process results: local (worker processes on this machine's available cores, one
    process when there is one core) or ray (Ray tasks on the cluster RAY_ADDRESS names, or
    a local Ray instance when it is unset; needs the cluster extra). Never changes a result."""
    workers: int | None = Field(None, ge=1)
    """Processes (local) or concurrent Ray tasks (ray) at most; unset: every available core
    (local) or every CPU of the Ray cluster, divided by threads. Never changes a result."""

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
    def _seeds_once_each(cls, v: list[int]) -> list[int]:
        try:
            check_seeds(v)  # params keep their order; a run trains them sorted
        except BadInput as exc:
            raise ValueError(str(exc)) from None
        return v


class EvaluateParams(_Block):
    """`evaluate:` block."""

    trials: int = Field(100, ge=1)
    """Evaluation episodes per seed and mode (the paper's 100 trials)."""
    mode: Literal[(*EVAL_MODES, "both")] = "both"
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


def _first_error(err: ValidationError, prefix: str, options: Collection[str] = ()) -> str:
    """One line for the first problem: `<prefix>KEY: what is wrong (got VALUE)`; a key in
    `options` came from the command line and is named as its option (`--max-episodes`)."""
    e = err.errors()[0]
    key = ".".join(str(p) for p in e["loc"])
    if e["type"] == "extra_forbidden":
        return f"{prefix}unknown key '{key}'"
    where = "--" + key.replace("_", "-") if e["loc"] and e["loc"][0] in options else f"{prefix}{key}"
    return f"{where}: {e['msg'].removeprefix('Value error, ')} (got {e.get('input')!r})"


class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML reads YAML 1.1, where `1e-3` is a string; DVC (`dvc exp run -S train.lr=1e-3`)
    and YAML 1.2 write such floats without a dot. Read them as floats, as DVC does."""


_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _read_yaml(text: str):
    """yaml.safe_load with the YAML 1.2 float rule (a SafeLoader: no tags that build objects)."""
    loader = _Yaml12Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def resolve_params_path(path: Path | str | None) -> Path | None:
    """The params file to read: `path` if given (it must then exist), else params.yaml when
    there is one, else None (all defaults)."""
    if path is None:
        return DEFAULT_PARAMS if DEFAULT_PARAMS.is_file() else None
    path = Path(path)
    if not path.exists():
        raise BadInput(f"--params {path} does not exist; give an existing params.yaml")
    if not path.is_file():
        raise BadInput(f"--params {path} is not a file; give a params.yaml file")
    return path


def load_params(path: Path | str | None = None) -> Params:
    """Read and validate a params file (see `resolve_params_path`; None and no params.yaml
    here means all defaults)."""
    path = resolve_params_path(path)
    if path is None:
        return Params()
    try:
        raw = _read_yaml(path.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: not UTF-8 text (byte {exc.start}); params files are UTF-8 YAML") from exc
    except OSError as exc:
        raise BadInput(f"{path}: cannot read ({exc.strerror})") from exc
    except yaml.YAMLError as exc:
        raise BadInput(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(raw, dict):
        raise BadInput(f"{path}: expected a mapping of stage blocks, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as exc:
        raise BadInput(_first_error(exc, f"{path}: ")) from exc


def validate_block(model: type[_Block], values: dict, where: str, options: Collection[str] = ()) -> _Block:
    """Validate a block built from params plus command-line overrides (the keys `options`),
    naming the bad key, or the option a bad value came from."""
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        raise BadInput(_first_error(exc, f"{where}.", options)) from exc
