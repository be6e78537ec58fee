"""The baseline stage: run a hand-made controller on CartPole-v0 for a number of trials.

Trial i (0-based) resets a fresh episode with ``env_seed = derive_env_seed(seed, i)``.
Outputs (docs/formats.md), written atomically after every episode has run:

* ``<out>/returns.csv``: ``trial,env_seed,return``
* ``<out>/metrics.json``: controller, trials, seed, mean, std (population, ddof=0), min,
  max, perfect_fraction, gym_error (std / 9), solved (mean >= 195).
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cpreplicate.task.cartpole import MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.dataio.config import CONTROLLER_NAMES, MAX_SEED, MAX_TRIALS
from cpreplicate.task.controllers import get_controller
from cpreplicate.task.episodes import run_episodes
from cpreplicate.errors import BadInput
from cpreplicate.dataio import formats
from cpreplicate.dataio.files import BASELINE_RUN, claim_output_dir, staged_dir, write_csv_atomic
from cpreplicate.analysis.stats import describe

GYM_ERROR_DIVISOR = 9.0  # Gym's old "error" = std / (sqrt(100) - 1)

ENV_SEED_DERIVATION = (
    "env_seed = int(numpy.random.SeedSequence([seed, i]).generate_state(1)[0]), "
    "a uint32 hash of (base seed, 0-based trial index i)"
)


def derive_env_seed(seed: int, i: int) -> int:
    """The reset seed of trial ``i`` under base seed ``seed``.

    ``int(np.random.SeedSequence([seed, i]).generate_state(1)[0])``: numpy's SeedSequence
    hashes the pair (seed, i) into a uint32, so the result depends on nothing but (seed, i)
    (same on every machine and numpy version that keeps SeedSequence's documented
    algorithm) and differs between pairs except for ~2^-32 hash collisions (none among
    seeds 0-99 x trials 0-999; tests check a sample)."""
    return int(np.random.SeedSequence([int(seed), int(i)]).generate_state(1)[0])


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _validate(controller: Any, trials: Any, seed: Any) -> None:
    if not _is_int(trials) or trials < 1:
        raise BadInput(f"--trials {trials} is not allowed; trials must be an integer >= 1")
    if trials > MAX_TRIALS:
        raise BadInput(f"--trials {trials} is not allowed; trials must be at most {MAX_TRIALS}")
    if not _is_int(seed) or seed < 0:
        raise BadInput(f"--seed {seed} is not allowed; seed must be an integer >= 0")
    if seed > MAX_SEED:
        raise BadInput(f"--seed {seed} is not allowed; seed must be at most {MAX_SEED}")
    if controller not in CONTROLLER_NAMES:
        get_controller(controller)  # raises BadInput naming the allowed controllers


def metrics_from_returns(controller: str, trials: int, seed: int, returns: Sequence[int]) -> dict:
    """metrics.json's content for the given episode returns (std is population, ddof=0)."""
    d = describe(returns)
    return {
        "controller": controller,
        "trials": int(trials),
        "seed": int(seed),
        "mean": d["mean"],
        "std": d["std"],
        "min": d["min"],
        "max": d["max"],
        "perfect_fraction": float(np.mean(np.asarray(returns) == MAX_STEPS)),
        "gym_error": d["std"] / GYM_ERROR_DIVISOR,
        "solved": bool(d["mean"] >= SOLVE_THRESHOLD),
    }


def run_baseline(controller: str, trials: int = 100, seed: int = 0, out: Path | None = None) -> dict:
    """Run ``controller`` for ``trials`` CartPole-v0 episodes and write its outputs.

    Validates every argument before anything runs or is written (BadInput, one line naming
    the bad value and what is allowed). Trial i resets with ``derive_env_seed(seed, i)``.
    Writes ``out/returns.csv`` and ``out/metrics.json`` (default out:
    ``data/baseline/<controller>``) only after all episodes ran, and returns the metrics:
    mean, std (population std, ddof=0), min, max, perfect_fraction (share of 200-step
    episodes), gym_error (std / 9, Gym's std / (sqrt(100) - 1)) and solved (mean >= 195)."""
    _validate(controller, trials, seed)
    act = get_controller(controller)
    out = Path("data/baseline") / controller if out is None else Path(out)
    with claim_output_dir(out, BASELINE_RUN) as out:  # replaces only a baseline run's directory; locked
        env_seeds = [derive_env_seed(seed, i) for i in range(trials)]
        returns = run_episodes(act, env_seeds)
        metrics = metrics_from_returns(controller, trials, seed, returns)
        checked = formats.validate(formats.BaselineMetrics, metrics, out / formats.METRICS_NAME)

        with staged_dir(out) as tmp:  # both files replace the old ones together
            write_csv_atomic(tmp / formats.RETURNS_NAME, formats.RETURNS_HEADER, [(i, s, r) for i, (s, r) in enumerate(zip(env_seeds, returns))])
            formats.write(tmp / formats.METRICS_NAME, checked)
    return metrics


def summary_line(metrics: dict) -> str:
    """One line for the CLI, e.g. ``paper: 193.2 ± 12.9 over 100 trials (perfect 62%, solved: no)``."""
    return (
        f"{metrics['controller']}: {metrics['mean']:.1f} ± {metrics['std']:.1f} "
        f"over {metrics['trials']} trials "
        f"(perfect {100 * metrics['perfect_fraction']:.0f}%, solved: {'yes' if metrics['solved'] else 'no'})"
    )
