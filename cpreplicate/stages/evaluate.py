"""The evaluate stage: the 100-trial evaluation of a training run's policies, or of one
policy.pt, written as JSON (formats.EvalRun, formats.EvalSingle).

A training run is evaluated as a whole: its summary.json says which seeds it has (and how
each stopped; a diverged learner is evaluated with its last finite parameters and marked
so in the output), and the run's seed-N/ directories must be exactly those. The trials
themselves (modes, seeds, the compiled kernel) are cpreplicate.engine.trials'.
"""

from __future__ import annotations

from pathlib import Path

from cpreplicate.dataio import formats
from cpreplicate.task.cartpole import GYM_WINDOW
from cpreplicate.dataio.config import MAX_SEED, MAX_TRIALS
from cpreplicate.errors import BadInput
from cpreplicate.engine.policy import MODES, load_policies, load_policy
from cpreplicate.dataio.rundirs import check_curves, check_seed_dirs, read_summary, run_digest
from cpreplicate.analysis.stats import across_seeds, per_seed_stats
from cpreplicate.engine.trials import ENV_SEED_DERIVATION, evaluate_batch


# An evaluation holds every return of every seed in memory and in its JSON file: at most
# this many per mode (10,000 seeds x 200 trials; the pipeline's largest is 40 x 100).
MAX_RETURNS = 2_000_000


def _validate(trials: int, mode: str, seed: int, n_policies: int = 1) -> list[str]:
    if trials < 1:
        raise BadInput(f"--trials {trials} is not allowed; trials must be an integer >= 1")
    if trials > MAX_TRIALS:
        raise BadInput(f"--trials {trials} is not allowed; trials must be at most {MAX_TRIALS}")
    if trials * n_policies > MAX_RETURNS:
        raise BadInput(f"--trials {trials} for {n_policies} seeds is {trials * n_policies} episodes per mode; "
                       f"at most {MAX_RETURNS} (evaluate fewer trials, or the seeds in several runs)")
    if seed < 0:
        raise BadInput(f"--seed {seed} is not allowed; seed must be an integer >= 0")
    if seed > MAX_SEED:
        raise BadInput(f"--seed {seed} is not allowed; seed must be at most {MAX_SEED}")
    if mode not in (*MODES, "both"):
        raise BadInput(f"--mode {mode!r} is not allowed; allowed: {', '.join(MODES)}, both")
    return list(MODES) if mode == "both" else [mode]


def evaluate_run(
    train_dir: Path, gamma: float | None = None, trials: int = GYM_WINDOW, mode: str = "both", seed: int = 0,
    out: Path | None = None,
) -> dict:
    """Evaluate the seeds summary.json lists (each seed-N/policy.pt) under `train_dir`;
    write `out` (JSON, formats.EvalRun) if given. Every input is checked before any episode
    runs: summary.json present and valid, the seed-N/ directories exactly its seeds, every
    policy readable, `gamma` (if given) the run's."""
    modes = _validate(trials, mode, seed)
    train_dir = Path(train_dir)
    summary = read_summary(train_dir)
    if gamma is not None and float(gamma) != summary.gamma:
        raise BadInput(f"{train_dir / formats.SUMMARY_NAME}: gamma {summary.gamma!r}, but gamma {gamma!r} was asked for")
    paths = check_seed_dirs(train_dir, summary, require_policies=True)
    seeds = sorted(paths)
    _validate(trials, mode, seed, len(seeds))
    curves = train_dir / formats.CURVES_NAME
    if curves.is_file():  # the run is checked as the report will check it: summary.json against its curves
        check_curves(curves, summary, formats.read_curves(curves, {int(k): v.episodes for k, v in summary.seeds.items()}))
    digest = run_digest(train_dir, summary)  # which run this evaluates: the report pairs only that run with it
    batch = load_policies([paths[s] for s in seeds])
    stopped = {int(k): v.stopped for k, v in summary.seeds.items()}
    result: dict = {"gamma": summary.gamma, "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {},
                    "train_run": digest}
    for m in modes:
        returns = evaluate_batch(batch, seeds, trials, m, seed)
        per_seed = {str(s): {**per_seed_stats(returns[i].tolist()), "stopped": stopped[s]} for i, s in enumerate(seeds)}
        result["modes"][m] = {"per_seed": per_seed, "across_seeds": across_seeds([v["mean"] for v in per_seed.values()])}
    checked = formats.validate(formats.EvalRun, result, out if out is not None else "evaluation")
    if out is not None:
        formats.write(out, checked)
    return checked.model_dump(mode="json")


def evaluate_single(policy: Path, trials: int = GYM_WINDOW, mode: str = "both", seed: int = 0, out: Path | None = None) -> dict:
    """Evaluate one policy.pt (learner seed 0's evaluation streams); formats.EvalSingle."""
    modes = _validate(trials, mode, seed)
    params = load_policy(policy)
    result: dict = {"policy": str(policy), "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {}}
    for m in modes:
        result["modes"][m] = per_seed_stats(evaluate_batch(params, [0], trials, m, seed)[0].tolist())
    checked = formats.validate(formats.EvalSingle, result, out if out is not None else "evaluation")
    if out is not None:
        formats.write(out, checked)
    return checked.model_dump(mode="json")
