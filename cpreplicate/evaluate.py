"""The 100-trial evaluation of trained policies on gymnasium's CartPole-v0.

Modes:
  sample  acts as the paper's stochastic policy does: a ~ softmax(policy(obs));
  greedy  takes the likelier action (ties -> action 1, i.e. push right).

Environment seeds. Trial i of learner seed s under evaluation seed S resets
``gymnasium.make("CartPole-v0")`` with ``2 * SeedSequence([S, s, i]).generate_state(1)[0] + 1``.
These are odd; training environments are seeded with the even ``2 * s``
(`reinforce.train_env_seed`), so an evaluation episode never replays a training stream.
Both modes use the same environment seeds (paired comparison). Sampling draws come from
``SeedSequence([S, s, 1])`` (sample mode only).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from cpreplicate.backprop import PARAM_SHAPES
from cpreplicate.baseline import run_episodes
from cpreplicate.errors import BadInput
from cpreplicate.files import write_json_atomic
from cpreplicate.cartpole import MAX_STEPS
from cpreplicate.reinforce import logit_gap
from cpreplicate.stats import across_seeds, describe

MODES = ("sample", "greedy")
ENV_SEED_DERIVATION = (
    "trial i of learner seed s under evaluation seed S resets CartPole-v0 with "
    "2 * SeedSequence([S, s, i]).generate_state(1)[0] + 1 (odd; training env seeds are the even 2 * s)"
)
def eval_env_seed(eval_seed: int, learner_seed: int, trial: int) -> int:
    return 2 * int(np.random.SeedSequence([eval_seed, learner_seed, trial]).generate_state(1)[0]) + 1


def load_policy(path: Path) -> dict[str, np.ndarray]:
    """Read a policy.pt (plain state_dict of the 4-128-2 Sequential) as float64 arrays.
    Anything else is one clear error naming the path."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"policy file {path} does not exist")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types (UnpicklingError, RuntimeError, ...)
        raise BadInput(f"policy file {path} is not a readable torch state_dict ({exc.__class__.__name__})") from exc
    if not isinstance(sd, dict) or set(sd) != set(PARAM_SHAPES):
        got = sorted(sd) if isinstance(sd, dict) else type(sd).__name__
        raise BadInput(f"policy file {path} is not a 4-128-2 state_dict: expected keys {sorted(PARAM_SHAPES)}, got {got}")
    for key, shape in PARAM_SHAPES.items():
        if tuple(sd[key].shape) != shape:
            raise BadInput(f"policy file {path}: {key} has shape {tuple(sd[key].shape)}, expected {shape}")
    return {k: v.detach().to(torch.float64).numpy()[None] for k, v in sd.items()}


def make_actor(params: dict[str, np.ndarray], mode: str, rng: np.random.Generator | None) -> Callable[[np.ndarray], int]:
    """obs -> action for one policy (the same network arithmetic as training's rollout)."""

    def act(obs: np.ndarray) -> int:
        gap = float(logit_gap(params, obs[None].astype(np.float64))[0])
        if mode == "greedy":
            return int(gap >= 0.0)
        return int(rng.random() < 1.0 / (1.0 + np.exp(-gap)))

    return act


def evaluate_policy(params: dict[str, np.ndarray], trials: int, mode: str, eval_seed: int, learner_seed: int) -> list[int]:
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([eval_seed, learner_seed, 1])))
    seeds = [eval_env_seed(eval_seed, learner_seed, i) for i in range(trials)]
    return run_episodes(make_actor(params, mode, rng if mode == "sample" else None), seeds)


def per_seed_stats(returns: list[int]) -> dict:
    arr = np.asarray(returns)
    return {**describe(arr), "perfect_fraction": float(np.mean(arr >= MAX_STEPS)), "returns": [int(r) for r in returns]}


def _validate(trials: int, mode: str, seed: int) -> list[str]:
    if trials < 1:
        raise BadInput(f"--trials {trials} is not allowed; trials must be an integer >= 1")
    if seed < 0:
        raise BadInput(f"--seed {seed} is not allowed; seed must be an integer >= 0")
    if mode not in (*MODES, "both"):
        raise BadInput(f"--mode {mode!r} is not allowed; allowed: sample, greedy, both")
    return list(MODES) if mode == "both" else [mode]


def evaluate_run(
    train_dir: Path, gamma: float | None, trials: int = 100, mode: str = "both", seed: int = 0, out: Path | None = None
) -> dict:
    """Evaluate every seed-N/policy.pt under `train_dir`; write `out` (JSON) if given."""
    modes = _validate(trials, mode, seed)
    train_dir = Path(train_dir)
    seed_dirs = sorted(
        (p for p in train_dir.glob("seed-*") if p.name[5:].isdigit()), key=lambda p: int(p.name[5:])
    )
    if not seed_dirs:
        raise BadInput(f"no trained policies under {train_dir} (expected {train_dir}/seed-N/policy.pt)")
    policies = {int(p.name[5:]): load_policy(p / "policy.pt") for p in seed_dirs}
    result: dict = {"gamma": gamma, "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {}}
    for m in modes:
        per_seed = {str(s): per_seed_stats(evaluate_policy(params, trials, m, seed, s)) for s, params in policies.items()}
        result["modes"][m] = {"per_seed": per_seed, "across_seeds": across_seeds([v["mean"] for v in per_seed.values()])}
    if out is not None:
        write_json_atomic(out, result)
    return result


def evaluate_single(policy: Path, trials: int = 100, mode: str = "both", seed: int = 0, out: Path | None = None) -> dict:
    """Evaluate one policy.pt (learner seed 0's evaluation streams)."""
    modes = _validate(trials, mode, seed)
    params = load_policy(policy)
    result: dict = {"policy": str(policy), "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {}}
    for m in modes:
        result["modes"][m] = per_seed_stats(evaluate_policy(params, trials, m, seed, 0))
    if out is not None:
        write_json_atomic(out, result)
    return result
