"""The evaluation trials of trained policies on gymnasium's CartPole-v0: their seeds and
the compiled kernel that plays them (the evaluate, leader and sensitivity stages share it).

Modes (cpreplicate.dataio.formats.EVAL_MODES):
  sample  acts as the paper's stochastic policy does: a ~ softmax(policy(obs));
  greedy  takes the likelier action (ties -> action 1, i.e. push right).

Seeds. Evaluation seed S and learner seed s give one root ``SeedSequence([S, s])`` with two
independent child streams, told apart by their spawn keys (as ``SeedSequence.spawn`` would
number them), so no draw of one stream shares entropy with the other:

* environments, spawn key ``(0, i)``: trial i resets ``gymnasium.make("CartPole-v0")``
  with ``2 * SeedSequence([S, s], spawn_key=(0, i)).generate_state(1)[0] + 1``. These are
  odd; training environments are seeded with the even ``2 * s``
  (`streams.train_env_seed`), so an evaluation episode never replays a training stream.
  Both modes use the same environment seeds (a paired comparison).
* action sampling, spawn key ``(1,)``: ``PCG64(SeedSequence([S, s], spawn_key=(1,)))``
  draws the sample mode's actions, trial after trial (greedy mode draws nothing).

Two implementations give the same returns. `evaluate_policy` is the reference: gymnasium's
CartPole-v0 stepped in Python, one `logit_gap` per step (~0.5 s per policy and mode).
`evaluate_batch`, which the stages use (evaluate.evaluate_run and evaluate_single), plays every policy x trial
in one compiled kernel (the same physics as training's `_play`), from the same reset states
and the same sample-mode uniforms; tests/engine/test_evaluate_fast.py checks it against the reference.
"""

from __future__ import annotations

from typing import Sequence

import numba
import numpy as np
from gymnasium.utils import seeding

from cpreplicate.engine import compiled
from cpreplicate.task import physics
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.task.episodes import run_episodes
from cpreplicate.engine.policy import MODES, make_actor

ENV_STREAM, SAMPLER_STREAM = 0, 1  # spawn keys of the two child streams of SeedSequence([S, s])
ENV_SEED_DERIVATION = (
    "root SeedSequence([S, s]) for evaluation seed S and learner seed s, two child streams told apart by "
    "spawn_key: trial i resets CartPole-v0 with 2 * SeedSequence([S, s], spawn_key=(0, i)).generate_state(1)[0] + 1 "
    "(odd; training env seeds are the even 2 * s); the sample mode draws its actions from "
    "PCG64(SeedSequence([S, s], spawn_key=(1,)))"
)


def env_seed_sequence(eval_seed: int, learner_seed: int, trial: int) -> np.random.SeedSequence:
    """Trial `trial`'s environment seed sequence: child (0, trial) of SeedSequence([S, s])."""
    return np.random.SeedSequence([eval_seed, learner_seed], spawn_key=(ENV_STREAM, trial))


def sampler_seed_sequence(eval_seed: int, learner_seed: int) -> np.random.SeedSequence:
    """The action sampler's seed sequence: child (1,) of SeedSequence([S, s])."""
    return np.random.SeedSequence([eval_seed, learner_seed], spawn_key=(SAMPLER_STREAM,))


def eval_env_seed(eval_seed: int, learner_seed: int, trial: int) -> int:
    """The odd reset seed of trial `trial` (training environments use even seeds)."""
    return 2 * int(env_seed_sequence(eval_seed, learner_seed, trial).generate_state(1)[0]) + 1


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
            returns[start + k] = evaluate_policy(one, trials, mode, eval_seed, learner_seeds[start + int(k)])
    return returns
