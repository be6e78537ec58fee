"""The 100-trial evaluation of trained policies on gymnasium's CartPole-v0.

Modes (cpreplicate.formats.EVAL_MODES):
  sample  acts as the paper's stochastic policy does: a ~ softmax(policy(obs));
  greedy  takes the likelier action (ties -> action 1, i.e. push right).

Seeds. Evaluation seed S and learner seed s give one root ``SeedSequence([S, s])`` with two
independent child streams, told apart by their spawn keys (as ``SeedSequence.spawn`` would
number them), so no draw of one stream shares entropy with the other:

* environments, spawn key ``(0, i)``: trial i resets ``gymnasium.make("CartPole-v0")``
  with ``2 * SeedSequence([S, s], spawn_key=(0, i)).generate_state(1)[0] + 1``. These are
  odd; training environments are seeded with the even ``2 * s``
  (`reinforce.train_env_seed`), so an evaluation episode never replays a training stream.
  Both modes use the same environment seeds (a paired comparison).
* action sampling, spawn key ``(1,)``: ``PCG64(SeedSequence([S, s], spawn_key=(1,)))``
  draws the sample mode's actions, trial after trial (greedy mode draws nothing).

A training run is evaluated as a whole: its summary.json says which seeds it has (and how
each stopped; a diverged learner is evaluated with its last finite parameters and marked
so in the output), and the run's seed-N/ directories must be exactly those.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from cpreplicate import formats as F
from cpreplicate.backprop import PARAM_SHAPES
from cpreplicate.baseline import run_episodes
from cpreplicate.cartpole import GYM_WINDOW, MAX_STEPS
from cpreplicate.errors import BadInput
from cpreplicate.reinforce import logit_gap
from cpreplicate.rundata import check_seed_dirs, read_summary
from cpreplicate.stats import across_seeds, describe

MODES = F.EVAL_MODES
ENV_STREAM, SAMPLER_STREAM = 0, 1  # spawn keys of the two child streams of SeedSequence([S, s])
ENV_SEED_DERIVATION = (
    "root SeedSequence([S, s]) for evaluation seed S and learner seed s, two child streams told apart by "
    "spawn_key: trial i resets CartPole-v0 with 2 * SeedSequence([S, s], spawn_key=(0, i)).generate_state(1)[0] + 1 "
    "(odd; training env seeds are the even 2 * s); the sample mode draws its actions from "
    "PCG64(SeedSequence([S, s], spawn_key=(1,)))"
)
POLICY_DTYPES = (torch.float32, torch.float64)


def env_seed_sequence(eval_seed: int, learner_seed: int, trial: int) -> np.random.SeedSequence:
    """Trial `trial`'s environment seed sequence: child (0, trial) of SeedSequence([S, s])."""
    return np.random.SeedSequence([eval_seed, learner_seed], spawn_key=(ENV_STREAM, trial))


def sampler_seed_sequence(eval_seed: int, learner_seed: int) -> np.random.SeedSequence:
    """The action sampler's seed sequence: child (1,) of SeedSequence([S, s])."""
    return np.random.SeedSequence([eval_seed, learner_seed], spawn_key=(SAMPLER_STREAM,))


def eval_env_seed(eval_seed: int, learner_seed: int, trial: int) -> int:
    """The odd reset seed of trial `trial` (training environments use even seeds)."""
    return 2 * int(env_seed_sequence(eval_seed, learner_seed, trial).generate_state(1)[0]) + 1


def load_policy(path: Path) -> dict[str, np.ndarray]:
    """Read a policy.pt (plain state_dict of the 4-128-2 Sequential) as float64 arrays.
    Anything else is one clear error naming the path (and the key): never a pickle's code
    (torch.load with weights_only=True), never a list, an integer or complex tensor, a
    wrong shape or a non-finite value."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"policy file {path} does not exist")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types (UnpicklingError, RuntimeError, ...)
        raise BadInput(f"policy file {path} is not a readable torch state_dict ({exc.__class__.__name__})") from exc
    if not isinstance(sd, dict) or set(sd) != set(PARAM_SHAPES):
        got = sorted(map(str, sd)) if isinstance(sd, dict) else type(sd).__name__
        raise BadInput(f"policy file {path} is not a 4-128-2 state_dict: expected keys {sorted(PARAM_SHAPES)}, got {got}")
    allowed = "a dense float32 or float64 tensor"
    for key, shape in PARAM_SHAPES.items():
        v = sd[key]
        if not isinstance(v, torch.Tensor):
            raise BadInput(f"policy file {path}: {key} is a {type(v).__name__}; expected {allowed} of shape {shape}")
        if v.layout != torch.strided or v.dtype not in POLICY_DTYPES:
            raise BadInput(f"policy file {path}: {key} is a {v.layout} {v.dtype} tensor; expected {allowed}")
        if tuple(v.shape) != shape:
            raise BadInput(f"policy file {path}: {key} has shape {tuple(v.shape)}, expected {shape}")
        if not bool(torch.isfinite(v).all()):
            raise BadInput(f"policy file {path}: {key} holds non-finite values (nan or inf); parameters must be finite")
    return {k: sd[k].detach().to(torch.float64).numpy()[None] for k in PARAM_SHAPES}


def make_actor(params: dict[str, np.ndarray], mode: str, rng: np.random.Generator | None) -> Callable[[np.ndarray], int]:
    """obs -> action for one policy (the same network arithmetic as training's rollout)."""

    def act(obs: np.ndarray) -> int:
        gap = float(logit_gap(params, obs[None].astype(np.float64))[0])
        if mode == "greedy":
            return int(gap >= 0.0)
        return int(rng.random() < 1.0 / (1.0 + np.exp(-gap)))

    return act


def evaluate_policy(params: dict[str, np.ndarray], trials: int, mode: str, eval_seed: int, learner_seed: int) -> list[int]:
    seeds = [eval_env_seed(eval_seed, learner_seed, i) for i in range(trials)]
    rng = np.random.Generator(np.random.PCG64(sampler_seed_sequence(eval_seed, learner_seed))) if mode == "sample" else None
    return run_episodes(make_actor(params, mode, rng), seeds)


def per_seed_stats(returns: list[int]) -> dict:
    arr = np.asarray(returns)
    return {**describe(arr), "perfect_fraction": float(np.mean(arr >= MAX_STEPS)), "returns": [int(r) for r in returns]}


def _validate(trials: int, mode: str, seed: int) -> list[str]:
    if trials < 1:
        raise BadInput(f"--trials {trials} is not allowed; trials must be an integer >= 1")
    if seed < 0:
        raise BadInput(f"--seed {seed} is not allowed; seed must be an integer >= 0")
    if mode not in (*MODES, "both"):
        raise BadInput(f"--mode {mode!r} is not allowed; allowed: {', '.join(MODES)}, both")
    return list(MODES) if mode == "both" else [mode]


def evaluate_run(
    train_dir: Path, gamma: float | None, trials: int = GYM_WINDOW, mode: str = "both", seed: int = 0,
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
        raise BadInput(f"{train_dir / F.SUMMARY_NAME}: gamma {summary.gamma!r}, but gamma {gamma!r} was asked for")
    paths = check_seed_dirs(train_dir, summary, require_policies=True)
    policies = {s: load_policy(p) for s, p in sorted(paths.items())}
    stopped = {int(k): v.stopped for k, v in summary.seeds.items()}
    result: dict = {"gamma": summary.gamma, "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {}}
    for m in modes:
        per_seed = {str(s): {**per_seed_stats(evaluate_policy(params, trials, m, seed, s)), "stopped": stopped[s]}
                    for s, params in policies.items()}
        result["modes"][m] = {"per_seed": per_seed, "across_seeds": across_seeds([v["mean"] for v in per_seed.values()])}
    checked = F.validate(F.EvalRun, result, out if out is not None else "evaluation")
    if out is not None:
        F.write(out, checked)
    return checked.model_dump(mode="json")


def evaluate_single(policy: Path, trials: int = GYM_WINDOW, mode: str = "both", seed: int = 0, out: Path | None = None) -> dict:
    """Evaluate one policy.pt (learner seed 0's evaluation streams); formats.EvalSingle."""
    modes = _validate(trials, mode, seed)
    params = load_policy(policy)
    result: dict = {"policy": str(policy), "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {}}
    for m in modes:
        result["modes"][m] = per_seed_stats(evaluate_policy(params, trials, m, seed, 0))
    checked = F.validate(F.EvalSingle, result, out if out is not None else "evaluation")
    if out is not None:
        F.write(out, checked)
    return checked.model_dump(mode="json")
