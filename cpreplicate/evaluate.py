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

Two implementations give the same returns. `evaluate_policy` is the reference: gymnasium's
CartPole-v0 stepped in Python, one `logit_gap` per step (~0.5 s per policy and mode).
`evaluate_batch`, which `evaluate_run` and `evaluate_single` use, plays every policy x trial
in one compiled kernel (the same physics as training's `_play`), from the same reset states
and the same sample-mode uniforms; tests/test_evaluate_fast.py checks it against the reference.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Callable, Sequence

import numba
import numpy as np
import torch
from gymnasium.utils import seeding

from cpreplicate import formats as F
from cpreplicate import compiled, physics
from cpreplicate.backprop import PARAM_SHAPES
from cpreplicate.cartpole import GYM_WINDOW, MAX_STEPS
from cpreplicate.config import MAX_SEED, MAX_TRIALS
from cpreplicate.episodes import run_episodes
from cpreplicate.errors import BadInput
from cpreplicate.policy import logit_gap
from cpreplicate.rundata import check_curves, check_seed_dirs, read_summary, run_digest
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
        with open(path, "rb") as fh:
            data = fh.read(F.MAX_POLICY_BYTES + 1)  # a bound, not the file's claim, sizes the read
    except OSError as exc:
        raise BadInput(f"policy file {path} is not a readable torch state_dict ({exc.strerror})") from exc
    if len(data) > F.MAX_POLICY_BYTES:
        raise BadInput(f"policy file {path} is larger than {F.MAX_POLICY_BYTES} bytes; a 4-128-2 policy is about 8 KB")
    try:
        F.check_torch_zip(data, f"policy file {path}")
        sd = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except BadInput as exc:
        raise BadInput(f"{exc}; not a readable torch state_dict") from exc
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
        F.check_tensor(v, f"policy file {path}: {key}")  # CPU data of exactly its size: no meta tensor, no bomb
        if tuple(v.shape) != shape:
            raise BadInput(f"policy file {path}: {key} has shape {tuple(v.shape)}, expected {shape}")
        if not bool(torch.isfinite(v).all()):
            raise BadInput(f"policy file {path}: {key} holds non-finite values (nan or inf); parameters must be finite")
    return {k: sd[k].detach().to(torch.float64).numpy()[None] for k in PARAM_SHAPES}


def load_policies(paths: list[Path]) -> dict[str, np.ndarray]:
    """Several policy.pt files (load_policy each) as one batch: row i is paths[i]."""
    policies = [load_policy(p) for p in paths]
    return {k: np.concatenate([pol[k] for pol in policies]) for k in PARAM_SHAPES}


def make_actor(params: dict[str, np.ndarray], mode: str, rng: np.random.Generator | None) -> Callable[[np.ndarray], int]:
    """obs -> action for one policy (the same network arithmetic as training's rollout)."""

    def act(obs: np.ndarray) -> int:
        gap = float(logit_gap(params, obs[None].astype(np.float64))[0])
        if mode == "greedy":
            return int(gap >= 0.0)
        return int(rng.random() < 1.0 / (1.0 + np.exp(-gap)))

    return act


def actor(policy: Path, mode: str = "greedy", seed: int = 0) -> Callable[[np.ndarray], int]:
    """obs -> action (0 or 1) for the policy.pt at `policy`: `greedy` takes the likelier
    action, `sample` draws from the policy (numpy's generator seeded with `seed`)."""
    if mode not in MODES:
        raise BadInput(f"mode {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    return make_actor(load_policy(policy), mode, np.random.default_rng(seed) if mode == "sample" else None)


def sampler(eval_seed: int, learner_seed: int) -> np.random.Generator:
    """The sample mode's action generator: one ``random()`` per step, trial after trial."""
    return np.random.Generator(np.random.PCG64(sampler_seed_sequence(eval_seed, learner_seed)))


def evaluate_policy(params: dict[str, np.ndarray], trials: int, mode: str, eval_seed: int, learner_seed: int) -> list[int]:
    """The reference evaluation of one policy (params with a batch axis of 1): gymnasium's
    CartPole-v0 stepped in Python. Slow; `evaluate_batch` must agree with it exactly."""
    seeds = [eval_env_seed(eval_seed, learner_seed, i) for i in range(trials)]
    rng = sampler(eval_seed, learner_seed) if mode == "sample" else None
    return run_episodes(make_actor(params, mode, rng), seeds)


# --------------------------------------------------------------------------------------
# The compiled evaluation: every policy x trial in one numba kernel
# --------------------------------------------------------------------------------------
# A decision closer to its boundary than this (|gap| in greedy mode, |u - P(a=1)| in sample
# mode) could go the other way in the reference: the kernel sums the network in a loop,
# numpy's matmul (BLAS) in another order, and numpy's exp may differ from the kernel's
# (compiled.exp) in the last bit. Most gaps of the committed policies differ so, by 1.1e-13 at most, so a policy with
# a closer call than MARGIN is replayed by the reference instead (the closest call of all
# the committed evaluations is 1.25e-9: none is replayed).
MARGIN = 1e-9
# Sample mode pre-draws trials * MAX_STEPS uniforms per policy; policies are played in
# groups so that the draws held at once stay below this many doubles (32 MiB).
MAX_UNIFORMS = 1 << 22

# Eqs. 21-22 exactly as physics.py writes them, compiled for scalars (as training's `_play`)
_accelerations = numba.njit(cache=True)(physics.accelerations)


def reset_state(env_seed: int) -> np.ndarray:
    """The float64 state ``gymnasium.make("CartPole-v0").reset(seed=env_seed)`` starts from:
    its generator is ``seeding.np_random(env_seed)`` and it draws uniform(-0.05, 0.05, 4)."""
    return seeding.np_random(int(env_seed))[0].uniform(low=-0.05, high=0.05, size=(4,))


@numba.njit(cache=True, nogil=True)
def _play_trials(w1, b1, w2, b2, state0, uniforms, greedy, returns, closest):  # pragma: no cover - compiled
    """Policy by policy, trial by trial, step by step: one CartPole-v0 episode per trial.

    The physics is training's `_play`'s (bit-identical to gymnasium's). The policy is
    `make_actor`'s, in float64 on the float32 observation: gap = logit(1) - logit(0);
    greedy takes action 1 iff gap >= 0, sample iff u < 1 / (1 + exp(-gap)) with u the
    policy's next uniform (one per step, trial after trial, as the reference draws them).
    Writes each episode's return and each policy's closest call (see MARGIN)."""
    n_policies, trials = returns.shape
    hidden = b1.shape[1]
    h = np.empty(hidden)
    for n in range(n_policies):
        closest[n] = np.inf
        used = 0  # uniforms consumed so far by this policy
        for i in range(trials):
            x, x_dot, theta, theta_dot = state0[n, i, 0], state0[n, i, 1], state0[n, i, 2], state0[n, i, 3]
            for t in range(MAX_STEPS):
                # gymnasium's float32 observation of its float64 state, cast back to float64
                o0, o1 = np.float64(np.float32(x)), np.float64(np.float32(x_dot))
                o2, o3 = np.float64(np.float32(theta)), np.float64(np.float32(theta_dot))
                # logit_gap's order: W1 @ obs, + b1, ReLU, W2 @ h, + b2
                for j in range(hidden):
                    z = w1[n, j, 0] * o0 + w1[n, j, 1] * o1 + w1[n, j, 2] * o2 + w1[n, j, 3] * o3
                    z += b1[n, j]
                    h[j] = z if z > 0.0 else 0.0
                z0, z1 = 0.0, 0.0
                for j in range(hidden):
                    z0 += w2[n, 0, j] * h[j]
                    z1 += w2[n, 1, j] * h[j]
                gap = (z1 + b2[n, 1]) - (z0 + b2[n, 0])
                if greedy:
                    a = gap >= 0.0
                    margin = abs(gap)
                else:
                    p = 1.0 / (1.0 + compiled.exp(-gap))  # libm-free exp: the same bits on every CPU
                    u = uniforms[n, used]
                    used += 1
                    a = u < p
                    margin = abs(u - p)
                closest[n] = min(closest[n], margin)
                force = physics.FORCE_MAG if a else -physics.FORCE_MAG
                thetaacc, xacc = _accelerations(theta, theta_dot, force)
                tau = physics.TAU
                x, x_dot, theta, theta_dot = x + tau * x_dot, x_dot + tau * xacc, theta + tau * theta_dot, theta_dot + tau * thetaacc
                returns[n, i] = t + 1  # reward 1 per step, the terminating one included
                if abs(x) > physics.X_THRESHOLD or abs(theta) > physics.THETA_THRESHOLD:
                    break


def compiled_returns(
    params: dict[str, np.ndarray], learner_seeds: Sequence[int], trials: int, mode: str, eval_seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel alone: returns (N, trials) and each policy's closest call (N,), without
    replaying close calls (`evaluate_batch` does that). Inputs as `evaluate_batch`'s."""
    state0 = np.array([[reset_state(eval_env_seed(eval_seed, s, i)) for i in range(trials)] for s in learner_seeds])
    if mode == "sample":
        # Generator.random(n) yields the doubles n successive random() calls would
        uniforms = np.stack([sampler(eval_seed, s).random(trials * MAX_STEPS) for s in learner_seeds])
    else:
        uniforms = np.zeros((len(learner_seeds), 0))
    returns = np.zeros((len(learner_seeds), trials), dtype=np.int64)
    closest = np.zeros(len(learner_seeds))
    c = np.ascontiguousarray
    _play_trials(c(params["0.weight"]), c(params["0.bias"]), c(params["2.weight"]), c(params["2.bias"]),
                 state0, uniforms, mode == "greedy", returns, closest)
    return returns, closest


def evaluate_batch(
    params: dict[str, np.ndarray], learner_seeds: Sequence[int], trials: int, mode: str, eval_seed: int,
) -> np.ndarray:
    """Returns (N, trials) of N policies (float64 params with a leading batch axis N; policy n
    evaluated with learner seed learner_seeds[n]). Row n is exactly
    ``evaluate_policy({k: v[n:n+1] for k, v in params.items()}, trials, mode, eval_seed, learner_seeds[n])``."""
    n = len(learner_seeds)
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    if trials < 1:
        raise ValueError(f"trials {trials} is not allowed; trials must be >= 1")
    for key, shape in PARAM_SHAPES.items():
        v = params[key]
        if v.dtype != np.float64 or v.shape != (n, *shape):
            raise ValueError(f"params[{key!r}] is {v.dtype} {v.shape}; expected float64 {(n, *shape)} for {n} learner seeds")
    returns = np.zeros((n, trials), dtype=np.int64)
    group = max(1, MAX_UNIFORMS // (trials * MAX_STEPS))
    for start in range(0, n, group):
        rows = slice(start, start + group)
        part = {k: v[rows] for k, v in params.items()}
        returns[rows], closest = compiled_returns(part, learner_seeds[rows], trials, mode, eval_seed)
        for k in np.flatnonzero(closest < MARGIN):
            one = {key: v[k : k + 1] for key, v in part.items()}
            returns[start + k] = evaluate_policy(one, trials, mode, eval_seed, learner_seeds[start + k])
    return returns


def per_seed_stats(returns: list[int]) -> dict:
    arr = np.asarray(returns)
    return {**describe(arr), "perfect_fraction": float(np.mean(arr >= MAX_STEPS)), "returns": [int(r) for r in returns]}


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
        raise BadInput(f"{train_dir / F.SUMMARY_NAME}: gamma {summary.gamma!r}, but gamma {gamma!r} was asked for")
    paths = check_seed_dirs(train_dir, summary, require_policies=True)
    seeds = sorted(paths)
    _validate(trials, mode, seed, len(seeds))
    curves = train_dir / F.CURVES_NAME
    if curves.is_file():  # the run is checked as the report will check it: summary.json against its curves
        check_curves(curves, summary, F.read_curves(curves, {int(k): v.episodes for k, v in summary.seeds.items()}))
    digest = run_digest(train_dir, summary)  # which run this evaluates: the report pairs only that run with it
    batch = load_policies([paths[s] for s in seeds])
    stopped = {int(k): v.stopped for k, v in summary.seeds.items()}
    result: dict = {"gamma": summary.gamma, "trials": trials, "seed": seed, "env_seeds": ENV_SEED_DERIVATION, "modes": {},
                    "train_run": digest}
    for m in modes:
        returns = evaluate_batch(batch, seeds, trials, m, seed)
        per_seed = {str(s): {**per_seed_stats(returns[i].tolist()), "stopped": stopped[s]} for i, s in enumerate(seeds)}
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
        result["modes"][m] = per_seed_stats(evaluate_batch(params, [0], trials, m, seed)[0].tolist())
    checked = F.validate(F.EvalSingle, result, out if out is not None else "evaluation")
    if out is not None:
        F.write(out, checked)
    return checked.model_dump(mode="json")
