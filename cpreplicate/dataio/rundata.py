"""Reading the pipeline's outputs: the one place a data/ tree is read.

`RunData` gives cached access to one data/ tree (layout and formats: docs/formats.md,
cpreplicate.dataio.formats). Every file is validated against its schema when first read, and
against the files it must agree with: curves.csv and the seed-N/ directories against
summary.json, an eval file against its training run's summary.json, returns.csv against
metrics.json. A file that is absent reads as None (the consumer says "not run"); a file
that is present but wrong is a BadInput naming it, never a silently smaller sample.

The per-seed quantities the figures and the report share (episodes to solve, the
representative seed, ...) are defined here once.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, get_args

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.dataio.config import check_gamma, gamma_dirname
from cpreplicate.dataio.rundirs import _check_gamma_matches, check_curves, check_seed_dirs, read_summary, run_digest
from cpreplicate.errors import BadInput
from cpreplicate.task.cartpole import GYM_WINDOW, SOLVE_THRESHOLD

# =========================================================================================
# The data tree
# =========================================================================================


@dataclass(frozen=True)
class Baseline:
    """One controller's baseline outputs; either part may be absent (None)."""

    metrics: formats.BaselineMetrics | None
    env_seeds: np.ndarray | None
    returns: np.ndarray | None


def _gamma_of(path: Path, suffix: str) -> float:
    """The gamma in a `gamma-<G><suffix>` name, which must be written as gamma_dirname writes it."""
    m = re.fullmatch(r"gamma-(.*)" + re.escape(suffix), path.name)
    assert m is not None
    try:
        value = float(m.group(1))
    except ValueError:
        raise BadInput(f"{path}: {m.group(1)!r} is not a gamma; names are {gamma_dirname(1.0)}{suffix}, "
                       f"{gamma_dirname(0.99)}{suffix}, ...") from None
    g = check_gamma(value, f"{path}: gamma")
    if path.name != gamma_dirname(g) + suffix:
        raise BadInput(f"{path}: gamma written as {m.group(1)!r}; the name must be {gamma_dirname(g)}{suffix}")
    return g


class RunData:
    """Lazy, cached, validated access to one data/ tree. Absent parts read as None.

    gammas: read only these gammas' training runs and evaluations (the others read as
    absent); None: every gamma of the tree."""

    def __init__(self, data_dir: Path | str, gammas: Sequence[float] | None = None):
        self.root = Path(data_dir)
        if not self.root.is_dir():
            raise BadInput(f"{self.root}: data directory not found")
        self.only = None if gammas is None else frozenset(float(g) for g in gammas)
        self.train_dirs: dict[float, Path] = {}
        train = self.root / "train"
        if train.is_dir():
            for p in sorted(train.glob("gamma-*")):
                if not p.is_dir():
                    raise BadInput(f"{p}: expected a training run's directory")
                g = _gamma_of(p, "")
                if self._wanted(g):
                    self.train_dirs[g] = p
        self.eval_files: dict[float, Path] = {}
        ev = self.root / "eval"
        if ev.is_dir():
            for p in sorted(ev.glob("gamma-*.json")):
                g = _gamma_of(p, ".json")
                if self._wanted(g):
                    self.eval_files[g] = p
        self._cache: dict[tuple, Any] = {}

    def _wanted(self, gamma: float) -> bool:
        return self.only is None or float(gamma) in self.only

    # ---- paths ----
    def train_dir(self, gamma: float) -> Path:
        return self.root / "train" / gamma_dirname(gamma)

    def eval_path(self, gamma: float) -> Path:
        return self.root / "eval" / f"{gamma_dirname(gamma)}.json"

    def baseline_dir(self, controller: str) -> Path:
        return self.root / "baseline" / controller

    def gammas(self) -> list[float]:
        """Every gamma with training or evaluation data, highest first."""
        return sorted(set(self.train_dirs) | set(self.eval_files), reverse=True)

    def controllers(self) -> list[str]:
        base = self.root / "baseline"
        return sorted(p.name for p in base.iterdir() if p.is_dir()) if base.is_dir() else []

    def leader_dir(self, config: str) -> Path:
        """data/leader/<config>/ (the leader stage's; read by cpreplicate.dataio.rundata)."""
        return self.root / "leader" / config

    def _cached(self, key: tuple, fn: Callable[[], Any]) -> Any:
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    cached = _cached  # for readers of parts this module does not parse (the leader stage's)

    def check_all(self) -> None:
        """Read (and so validate) every file of the tree, whether or not a consumer needs it:
        a stage that reports on a tree vouches for all of it, before it writes anything."""
        for g in self.gammas():
            self.summary(g), self.curves(g), self.timing(g), self.evaluation(g)
        for c in self.controllers():
            self.baseline(c)

    # ---- training ----
    def summary(self, gamma: float) -> formats.TrainSummary | None:
        """summary.json of gamma's training run, or None if the run is absent. The run's
        seed-N/ directories must be its seeds."""
        d = self.train_dir(gamma)

        def load() -> formats.TrainSummary | None:
            if not d.is_dir() or not self._wanted(gamma):
                return None
            s = read_summary(d)
            _check_gamma_matches(d / formats.SUMMARY_NAME, s.gamma, float(gamma))
            check_seed_dirs(d, s, require_policies=False)
            return s

        return self._cached(("summary", float(gamma)), load)

    def curves(self, gamma: float) -> dict[int, np.ndarray] | None:
        """seed -> steps of every episode, in episode order; checked against summary.json."""
        path = self.train_dir(gamma) / formats.CURVES_NAME

        def load() -> dict[int, np.ndarray] | None:
            summary = self.summary(gamma)
            if summary is None or not path.is_file():
                return None
            curves = formats.read_curves(path, {int(k): v.episodes for k, v in summary.seeds.items()})
            check_curves(path, summary, curves)
            return curves

        return self._cached(("curves", float(gamma)), load)

    def timing(self, gamma: float) -> formats.Timing | None:
        """timing.json: wall time of the whole, batched training run."""
        path = self.train_dir(gamma) / formats.TIMING_NAME

        def load() -> formats.Timing | None:
            if self.summary(gamma) is None or not path.is_file():
                return None
            return formats.load(formats.Timing, path)

        return self._cached(("timing", float(gamma)), load)

    # ---- evaluation ----
    def evaluation(self, gamma: float) -> formats.EvalRun | None:
        """eval/gamma-<G>.json; when the training run is present, its seeds and their
        `stopped` must be the summary's (an evaluation of an older run is an error)."""
        path = self.eval_path(gamma)

        def load() -> formats.EvalRun | None:
            if not path.is_file() or not self._wanted(gamma):
                return None
            ev = formats.load(formats.EvalRun, path)
            _check_gamma_matches(path, ev.gamma, float(gamma))
            summary = self.summary(gamma)
            if summary is not None and ev.train_run is not None \
                    and ev.train_run != run_digest(self.train_dir(gamma), summary):
                raise BadInput(f"{path}: evaluation of an older run; rerun evaluate (cpreplicate evaluate --gamma {gamma})")
            if summary is not None:
                want = {k: v.stopped for k, v in summary.seeds.items()}
                for m, r in ev.modes.items():
                    got = {k: v.stopped for k, v in r.per_seed.items()}
                    if got != want:
                        raise BadInput(
                            f"{path}: modes.{m} evaluates seeds {_seed_list(got)} but "
                            f"{self.train_dir(gamma) / formats.SUMMARY_NAME} lists {_seed_list(want)}"
                            + (" (same seeds, different stopped)" if set(got) == set(want) else "")
                            + "; evaluate again")
            return ev

        return self._cached(("eval", float(gamma)), load)

    # ---- baselines ----
    def baseline(self, controller: str) -> Baseline | None:
        """metrics.json and returns.csv of one controller, or None if neither exists."""
        d = self.baseline_dir(controller)

        def load() -> Baseline | None:
            mpath, rpath = d / formats.METRICS_NAME, d / formats.RETURNS_NAME
            metrics = formats.load(formats.BaselineMetrics, mpath) if mpath.is_file() else None
            if metrics is not None and metrics.controller != controller:
                raise BadInput(f"{mpath}: controller {metrics.controller!r} in the directory of {controller!r}")
            env_seeds = returns = None
            if rpath.is_file():
                env_seeds, returns = formats.read_returns(rpath, metrics.trials if metrics is not None else None)
            if metrics is not None and returns is not None:
                _check_baseline(mpath, metrics, returns)
            if metrics is None and returns is None:
                return None
            return Baseline(metrics, env_seeds, returns)

        return self._cached(("baseline", controller), load)


def _check_baseline(path: Path, metrics: formats.BaselineMetrics, returns: np.ndarray) -> None:
    """metrics.json's numbers must be what returns.csv gives."""
    want = formats.describe_returns(returns.tolist())
    want.update(gym_error=want["std"] / (math.sqrt(GYM_WINDOW) - 1))  # baseline.GYM_ERROR_DIVISOR, Gym's std / 9
    for name, value in want.items():
        if not math.isclose(getattr(metrics, name), value, rel_tol=1e-9, abs_tol=1e-9):
            raise BadInput(f"{path}: {name} {getattr(metrics, name)!r} is not what returns.csv gives ({value!r})")
    if metrics.solved != (want["mean"] >= SOLVE_THRESHOLD):
        raise BadInput(f"{path}: solved {metrics.solved} disagrees with the mean {want['mean']!r} of returns.csv")


def _seed_list(d: Mapping[str, Any]) -> str:
    return ", ".join(sorted(d, key=int)) or "none"


# =========================================================================================
# Per-seed quantities
# =========================================================================================


def seeds_of(summary: formats.TrainSummary | None) -> dict[int, formats.TrainSeed]:
    if summary is None:
        return {}
    return {int(k): v for k, v in sorted(summary.seeds.items(), key=lambda kv: int(kv[0]))}


def solved_at(seed: formats.TrainSeed) -> int | None:
    """Gym's episodes before solve, or None when not solved. A diverged learner is a result,
    and counts as not solved: its policy is whatever its last finite parameters were,
    whatever it reached before."""
    return seed.solved_gym if seed.stopped != formats.DIVERGED else None


def is_solved(seed: formats.TrainSeed) -> bool:
    """Solved by Gym's rule (`solved_at`)."""
    return solved_at(seed) is not None


def budget(summary: formats.TrainSummary) -> float:
    """Episode budget of a training run (params.max_episodes)."""
    return float(summary.params["max_episodes"])


def episodes_to_solve(summary: formats.TrainSummary | None) -> tuple[dict[int, float], float]:
    """Per seed, Gym's episodes before solve (solved_gym); an unsolved or diverged seed
    counts as the budget (censored, larger than any solved value). Returns (values, budget)."""
    if summary is None:
        return {}, math.nan
    b = budget(summary)
    return {s: (b if (at := solved_at(v)) is None else float(at)) for s, v in seeds_of(summary).items()}, b


def solved_map(summary: formats.TrainSummary | None) -> dict[int, int | None]:
    """seed -> solved_gym, None for an unsolved or diverged seed."""
    return {s: (v.solved_gym if is_solved(v) else None) for s, v in seeds_of(summary).items()}


def diverged_seeds(summary: formats.TrainSummary | None) -> list[int]:
    return [s for s, v in seeds_of(summary).items() if v.stopped == formats.DIVERGED]


def seed_episodes(summary: formats.TrainSummary | None) -> list[float]:
    return [float(v.episodes) for v in seeds_of(summary).values()]


def wall_minutes(run: RunData, gamma: float) -> tuple[list[float], str]:
    """Training wall time in minutes and what it ranges over: timing.json's wall_seconds of
    the whole run (the seeds of one gamma train together in one batched process, so this
    bounds one learner's time from above). ([], ...) without timing.json."""
    timing = run.timing(gamma)
    n = len(seeds_of(run.summary(gamma)))
    if timing is None:
        return [], "runs"
    return [timing.wall_seconds / 60.0], f"run, {n} seeds trained together"


def eval_seed_means(evaluation: formats.EvalRun | None, mode: formats.EvalMode) -> list[float]:
    m = evaluation.modes.get(mode) if evaluation is not None else None
    if m is None:
        return []
    return [v.mean for _, v in sorted(m.per_seed.items(), key=lambda kv: int(kv[0]))]


def eval_across(evaluation: formats.EvalRun | None, mode: formats.EvalMode) -> formats.AcrossSeeds | None:
    m = evaluation.modes.get(mode) if evaluation is not None else None
    return m.across_seeds if m is not None else None


def eval_diverged(evaluation: formats.EvalRun | None) -> list[int]:
    """Seeds the eval file marks as diverged in training (the same in every mode)."""
    if evaluation is None:
        return []
    first = next(iter(evaluation.modes.values()))
    return sorted(int(k) for k, v in first.per_seed.items() if v.stopped == formats.DIVERGED)


# =========================================================================================
# The representative seed
# =========================================================================================

REPRESENTATIVE_RULE = ("seeds sorted by Gym episodes to solve (unsolved or diverged = +inf), ties to the "
                       "lower seed, the lower median taken")


def representative_seed(solved: Mapping[Any, int | float | None], seeds: Sequence[int] | None = None) -> int:
    """The median seed by episodes to solve (Gym rule), as REPRESENTATIVE_RULE says: seeds
    sorted by (solved_gym, seed) with an unsolved seed (None, or absent from `solved`)
    counted as +inf; the lower median (index (n - 1) // 2), so ties and even counts go to
    the lower seed. Figures 4 and 5 show it and the report names it."""
    table = {int(k): v for k, v in solved.items()}
    pool = sorted(int(s) for s in (seeds if seeds is not None else table))
    if not pool:
        raise ValueError("no seeds to choose from")

    def key(s: int) -> tuple[float, int]:
        v = table.get(s)
        return (math.inf if v is None else float(v), s)

    ranked = sorted(pool, key=key)
    return ranked[(len(ranked) - 1) // 2]


# =========================================================================================
# Times to solve, with censoring (no placeholder for unsolved runs)
# =========================================================================================


def solve_episodes(summary: formats.TrainSummary | None) -> dict[int, float]:
    """seed -> Gym's episodes before solve; +inf for an unsolved or diverged seed (only its
    rank is used: it is later than every solved one). Unlike `episodes_to_solve`, no budget
    stands in for the unknown value."""
    return {s: (math.inf if (at := solved_at(v)) is None else float(at)) for s, v in seeds_of(summary).items()}


def time_to_solve(summary: formats.TrainSummary | None) -> dict[int, tuple[float, bool]]:
    """seed -> (episodes trained until Gym's rule is met, True), or (the budget, False) for a
    seed that did not meet it within the budget: right-censored there (a diverged seed never
    will; it is censored at the budget too)."""
    if summary is None:
        return {}
    b = budget(summary)
    return {s: ((b, False) if (at := solved_at(v)) is None else (float(at + GYM_WINDOW), True))
            for s, v in seeds_of(summary).items()}


def max_trailing_mean(steps: Sequence[float] | np.ndarray, window: int = GYM_WINDOW, horizon: int | None = None) -> float:
    """The highest mean over `window` consecutive episodes among the first `horizon`,
    full windows only (NaN with fewer than `window` episodes): a partial window at the
    start would count the random initial policy's first episodes as balancing."""
    arr = np.asarray(steps, dtype=np.float64)[:horizon]
    if arr.size < window:
        return math.nan
    c = np.concatenate([[0.0], np.cumsum(arr)])
    return float(np.max(c[window:] - c[:-window]) / window)


def eval_per_seed(evaluation: formats.EvalRun | None, mode: formats.EvalMode) -> dict[int, formats.SeedEval]:
    m = evaluation.modes.get(mode) if evaluation is not None else None
    if m is None:
        return {}
    return {int(k): v for k, v in sorted(m.per_seed.items(), key=lambda kv: int(kv[0]))}


def solved_share(summary: formats.TrainSummary | None, at: Sequence[int]) -> list[float]:
    """Share of the run's seeds that met Gym's rule within each episode count of `at`
    (episodes trained, as time_to_solve counts them): an empirical CDF that needs no value
    for an unsolved seed, which never counts. Empty without a summary."""
    times = time_to_solve(summary)
    if not times:
        return []
    done = np.sort([t for t, solved in times.values() if solved])
    return [float(np.searchsorted(done, a, side="right")) / len(times) for a in at]


def median_to_solve(summary: formats.TrainSummary | None) -> float:
    """The median over seeds of Gym's episodes before solve, an unsolved or diverged seed
    ranked last (+inf when the middle falls among them; NaN without seeds): the report's
    "median, unsolved ranked last", not the median of the solved runs alone."""
    vals = list(solve_episodes(summary).values())
    return float(np.median(vals)) if vals else math.nan


def run_metrics(summary: formats.TrainSummary | None, evaluation: formats.EvalRun | None) -> dict[str, float | None]:
    """The few numbers of one gamma's run that `dvc metrics show` lists (paper/metrics/
    gamma-G.json): `solved`, the share of seeds that met Gym's rule; `median_ep`, Gym's
    episodes before solve, median with unsolved seeds ranked last (median_to_solve; None
    when it falls among them); `return`, the mean over seeds of the sampled policy's
    evaluation return (None without an evaluation). Short keys: the table fits 120 columns.
    Per-seed data stay out: they are in summary.json and the evaluation file."""
    vals = list(solve_episodes(summary).values())
    med = median_to_solve(summary)
    across = eval_across(evaluation, "sample")
    return {"solved": round(sum(map(math.isfinite, vals)) / len(vals), 4) if vals else None,
            "median_ep": None if not math.isfinite(med) else med,
            "return": None if across is None else round(across.mean, 1)}


# =========================================================================================
# What a stage needs that is absent (figures and report refuse without --allow-partial)
# =========================================================================================


@dataclass(frozen=True)
class MissingInput:
    """An input a stage needs that is absent: what it is, and where it should be."""

    what: str
    path: Path

    def __str__(self) -> str:
        return f"{self.what} ({self.path})"


def missing_inputs(
    data_dir: Path | str,
    gammas: Sequence[float],
    *,
    controllers: Sequence[str] = (),
    leader_configs: Sequence[str] = (),
    evaluations: bool = False,
    baseline_metrics: bool = False,
    sensitivity: bool = False,
) -> list[MissingInput]:
    """The inputs under data_dir that are absent, in pipeline order: per gamma its training
    run (summary.json and curves.csv) and, with `evaluations`, eval/gamma-G.json; per
    controller its returns.csv (and metrics.json with `baseline_metrics`); per leader
    configuration its summary.json; with `sensitivity`, sensitivity/scores.json. Only
    presence is checked here; what is present is validated when it is read."""
    root = Path(data_dir)
    out: list[MissingInput] = []
    for g in gammas:
        d = root / "train" / gamma_dirname(g)
        for name in (formats.SUMMARY_NAME, formats.CURVES_NAME):
            if not (d / name).is_file():
                out.append(MissingInput(f"no training data for gamma {float(g)!r}", d / name))
                break
    if evaluations:
        for g in gammas:
            p = root / "eval" / f"{gamma_dirname(g)}.json"
            if not p.is_file():
                out.append(MissingInput(f"no evaluation for gamma {float(g)!r}", p))
    for c in controllers:
        names = (formats.RETURNS_NAME, formats.METRICS_NAME) if baseline_metrics else (formats.RETURNS_NAME,)
        for name in names:
            p = root / "baseline" / c / name
            if not p.is_file():
                out.append(MissingInput(f"no baseline for controller {c}", p))
                break
    for cfg in leader_configs:
        p = root / "leader" / cfg / formats.SUMMARY_NAME
        if not p.is_file():
            out.append(MissingInput(f"no leader data for {cfg}", p))
    if sensitivity:
        p = root / formats.SENSITIVITY_DIR / formats.SCORES_NAME
        if not p.is_file():
            out.append(MissingInput("no sensitivity scores", p))
    return out


def refuse_partial(stage: str, missing: Sequence[MissingInput], writes: str, shown: int = 3) -> None:
    """BadInput (one line, exit 2 on the command line) naming what is missing and that
    --allow-partial exists; nothing returned when nothing is missing."""
    if not missing:
        return
    listed = "; ".join(map(str, missing[:shown])) + (f"; and {len(missing) - shown} more" if len(missing) > shown else "")
    n = len(missing)
    raise BadInput(f"{stage}: {n} input{'s' if n != 1 else ''} missing: {listed}. Run the stages that write "
                   f"{'them' if n != 1 else 'it'} (dvc repro), or give --allow-partial to write {writes} from "
                   "the data present")


# =========================================================================================
# data/leader/: one configuration's directory, validated across its files (the leader
# stage writes it; the figures and the report read it here, without stable-baselines3)
# =========================================================================================


REFERENCE = "reference"
DIRS: tuple[formats.LeaderConfigName, ...] = get_args(formats.LeaderConfigName)  # LEADER_CONFIGS, then REFERENCE


@dataclass(frozen=True)
class LeaderRun:
    """One configuration's directory, validated across its files."""

    summary: formats.LeaderSummary
    curves: dict[int, np.ndarray]  # seed -> steps per episode
    wall: dict[int, np.ndarray]  # seed -> elapsed ms at the end of each episode
    timing: formats.LeaderTiming | None
    evaluation: formats.EvalRun | None


def read_config_dir(d: Path) -> LeaderRun:
    d = Path(d)
    summary = formats.load(formats.LeaderSummary, d / formats.SUMMARY_NAME)
    if summary.config != d.name:
        raise BadInput(f"{d / formats.SUMMARY_NAME}: config {summary.config!r} in the directory {d.name!r}")
    episodes = {int(k): v.episodes for k, v in summary.seeds.items()}
    curves = formats.read_curves(d / formats.CURVES_NAME, episodes)
    for k, v in summary.seeds.items():
        if int(curves[int(k)].sum()) != v.env_steps:
            raise BadInput(f"{d / formats.CURVES_NAME}: seed {k}'s steps do not sum to summary.json's env_steps {v.env_steps}")
    wall = formats.read_wall(d / formats.WALL_NAME, episodes)
    timing = formats.load(formats.LeaderTiming, d / formats.TIMING_NAME) if (d / formats.TIMING_NAME).is_file() else None
    if timing is not None and set(timing.per_seed) != set(summary.seeds):
        raise BadInput(f"{d / formats.TIMING_NAME}: its seeds are not summary.json's")
    evaluation = formats.load(formats.EvalRun, d / formats.EVAL_NAME) if (d / formats.EVAL_NAME).is_file() else None
    if evaluation is not None:
        for m, r in evaluation.modes.items():
            if {k: v.stopped for k, v in r.per_seed.items()} != {k: v.stopped for k, v in summary.seeds.items()}:
                raise BadInput(f"{d / formats.EVAL_NAME}: modes.{m} does not evaluate summary.json's seeds")
    return LeaderRun(summary, curves, wall, timing, evaluation)


def read_leader(data_dir: Path) -> dict[str, LeaderRun]:
    """config -> its run, for every directory under data_dir/leader ({} if none)."""
    root = Path(data_dir) / "leader"
    if not root.is_dir():
        return {}
    out: dict[str, LeaderRun] = {}
    for p in sorted(root.iterdir()):
        if p.name.startswith("."):
            continue
        if p.name not in DIRS or not p.is_dir():
            raise BadInput(f"{p}: not a leader configuration's directory ({', '.join(DIRS)})")
        out[p.name] = read_config_dir(p)
    return out


def expected_configs(params) -> list[str]:
    """The leader stage's directories params call for: leader.configs, and the reference loop
    when leader.reference_seeds > 0 (params: a config.Params)."""
    return [*params.leader.configs, *([REFERENCE] if params.leader.reference_seeds else [])]
