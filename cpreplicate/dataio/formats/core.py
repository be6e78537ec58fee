"""The contract's vocabulary and building blocks: stop outcomes and verdict labels, the CSV
headers, the file names, strict base model and field types; and the one way to validate,
load and write a JSON file and to read a CSV file.
"""

from __future__ import annotations

import importlib.resources
import json
import re
from pathlib import Path
from enum import StrEnum
from typing import Annotated, Any, Literal, TypeVar, get_args

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from cpreplicate.dataio.config import check_gamma, EvalMode, StopRule
from cpreplicate.dataio.files import write_json_atomic
from cpreplicate.errors import BadInput
from cpreplicate.task.cartpole import MAX_STEPS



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
