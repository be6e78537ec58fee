"""Check the training gradients against each other, autograd and finite differences.

``run_gradcheck`` records a few CartPole-v0 episodes with a freshly initialised (untrained)
policy network, then computes the gradient of the REINFORCE loss

    L(theta) = - sum_episodes sum_t G_t * log pi(a_t | s_t, theta)     (minus Eq. 23)

with gamma = 0.99 and unnormalised returns (Eq. 3), by

1. hand backpropagation (``backprop.reinforce_gradient``, numpy, float64: the numpy backend),
2. the compiled kernel (``compiled.gradient``, the default backend), in float64 and float32,
3. torch autograd on the written-out sum (float64: the torch backend's gradient),
4. central finite differences of ``backprop.reinforce_loss`` over all 898 parameters
   (float64, eps = 1e-6),

and reports, per parameter tensor, the relative error ``max|a - b| / max(max|b|, tiny)`` of
each against autograd (and hand vs finite differences). ``ok``: hand and compiled float64
within TOLERANCE of autograd, compiled float32 within TOLERANCE_FLOAT32.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from cpreplicate.engine import backprop, compiled
from cpreplicate.task.cartpole import ENV_ID
from cpreplicate.dataio.config import MAX_SEED
from cpreplicate.errors import BadInput

GAMMA = 0.99
FD_EPS = 1e-6
TOLERANCE = 1e-12  # float64: the three agree to a few units of 2.2e-16 (sums in other orders)
# float32: each entry is a sum over the recorded steps (a few hundred at most here); a sum of
# n terms rounded in float32 may be off by about n * 6e-8 of its terms' magnitude (4e-5 at
# n = 600), and the inputs (parameters, observations) are exact float32 values, so 1e-4
# leaves the bound a margin without admitting a wrong formula (a wrong one is off by O(1)).
TOLERANCE_FLOAT32 = 1e-4
_TINY = np.finfo(np.float64).tiny
MAX_EPISODES = 1_000  # finite differences replay every episode per parameter: more is hours


def _check_int(name: str, value: Any, minimum: int, maximum: int) -> int:
    """An integer in minimum..maximum, or BadInput: the maximum is what the streams take
    (torch.manual_seed: 64 bits) or what bounds the work, so it fails here, in one line."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not minimum <= value <= maximum:
        raise BadInput(f"{name}={value!r} is not allowed: {name} must be an integer >= {minimum} and at most {maximum}")
    return int(value)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """``max|a - b| / max(max|b|, tiny)``: 0 when equal, robust to all-zero ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), _TINY))


def _grad_of(p: Any) -> np.ndarray:
    """A parameter's .grad after backward() as an array (every parameter takes part in the loss)."""
    assert p.grad is not None
    return p.grad.detach().numpy().copy()


def _record(net: Any, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Roll out ``episodes`` CartPole-v0 episodes sampling from the net's softmax."""
    import gymnasium
    import torch

    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # CartPole-v0 is flagged "out of date"; v0 is the paper's
        env = gymnasium.make(ENV_ID)
    out = []
    try:
        for ep in range(episodes):
            # Seed the env on the first reset only; later resets continue its RNG (gymnasium's
            # convention), so the whole recording is a function of ``seed``.
            state, _ = env.reset(seed=seed) if ep == 0 else env.reset()
            obs, acts, rews = [], [], []
            while True:
                s = np.asarray(state, dtype=np.float64)
                with torch.no_grad():
                    p1 = float(torch.softmax(net(torch.from_numpy(s)), dim=-1)[1])
                a = int(rng.random() < p1)
                state, r, terminated, truncated, _ = env.step(a)
                obs.append(s)
                acts.append(a)
                rews.append(float(r))
                if terminated or truncated:
                    break
            out.append(
                {"obs": np.array(obs), "actions": np.array(acts), "rewards": np.array(rews)}
            )
    finally:
        env.close()
    return out


def run_gradcheck(episodes: int = 3, seed: int = 0) -> dict[str, Any]:
    """Record ``episodes`` CartPole-v0 episodes (seed-derived) with a random float64 policy
    and compare hand-backprop, autograd and finite-difference gradients of the REINFORCE
    loss. Returns a JSON-serialisable dict (see ``format_table``); ``ok`` is True when every
    parameter tensor's hand-vs-autograd relative error is <= 1e-10."""
    episodes = _check_int("episodes", episodes, 1, MAX_EPISODES)
    seed = _check_int("seed", seed, 0, MAX_SEED)

    import torch
    from torch import nn

    torch.manual_seed(seed)
    # Default nn.Linear init (drawn in float32, as the training network), then float64.
    net = nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2)).to(torch.float64)
    eps_data = _record(net, episodes, seed)

    # Returns per episode (Eq. 3) via the padded/masked batch path, then concatenate the
    # valid steps of all episodes: the loss is the sum over episodes.
    lengths = [len(e["rewards"]) for e in eps_data]
    tmax = max(lengths)
    rew = np.zeros((episodes, tmax))
    mask = np.zeros((episodes, tmax), dtype=bool)
    for i, e in enumerate(eps_data):
        rew[i, : lengths[i]] = e["rewards"]
        mask[i, : lengths[i]] = True
    g_pad = backprop.discounted_returns(rew, GAMMA, mask)
    returns = g_pad[mask]
    obs = np.concatenate([e["obs"] for e in eps_data])
    actions = np.concatenate([e["actions"] for e in eps_data])

    params = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}

    # 1. hand backprop
    hand = backprop.reinforce_gradient(params, obs, actions, returns)

    # 2. the compiled kernel, float64 and float32 (the parameters are float32 values already)
    def kernel(dtype: type) -> dict[str, np.ndarray]:
        batch = {k: v[None].astype(dtype) for k, v in params.items()}
        grads = compiled.gradient(batch, obs[None], actions[None], returns[None], np.array([len(actions)]))
        return {k: v[0] for k, v in grads.items()}

    kernel64, kernel32 = kernel(np.float64), kernel(np.float32)

    # 2. torch autograd of the written-out sum
    net.zero_grad()
    logp = torch.log_softmax(net(torch.from_numpy(obs)), dim=-1)
    idx = torch.from_numpy(actions)
    loss = -(logp[torch.arange(len(actions)), idx] * torch.from_numpy(returns)).sum()
    loss.backward()
    auto = {k: _grad_of(p) for k, p in net.named_parameters()}

    # 3. central finite differences over every parameter
    fd: dict[str, np.ndarray] = {}
    for k in backprop.PARAM_KEYS:
        grad = np.zeros_like(params[k])
        flat = params[k].reshape(-1)  # view: perturb in place
        gflat = grad.reshape(-1)
        for j in range(flat.size):
            orig = flat[j]
            flat[j] = orig + FD_EPS
            lp = backprop.reinforce_loss(params, obs, actions, returns)
            flat[j] = orig - FD_EPS
            lm = backprop.reinforce_loss(params, obs, actions, returns)
            flat[j] = orig
            gflat[j] = (lp - lm) / (2 * FD_EPS)
        fd[k] = grad

    per: dict[str, dict[str, Any]] = {}
    for k in backprop.PARAM_KEYS:
        per[k] = {
            "shape": list(params[k].shape),
            "rel_err_autograd": rel_err(hand[k], auto[k]),
            "rel_err_compiled": rel_err(kernel64[k], auto[k]),
            "rel_err_compiled_float32": rel_err(kernel32[k], auto[k]),
            "rel_err_finite_diff": rel_err(hand[k], fd[k]),
            "max_abs_grad": float(np.max(np.abs(auto[k]))),
        }
    max_auto = max(v["rel_err_autograd"] for v in per.values())
    max_fd = max(v["rel_err_finite_diff"] for v in per.values())
    max_compiled = max(v["rel_err_compiled"] for v in per.values())
    max_compiled32 = max(v["rel_err_compiled_float32"] for v in per.values())
    return {
        "env": ENV_ID,
        "episodes": episodes,
        "seed": seed,
        "episode_lengths": lengths,
        "gamma": GAMMA,
        "fd_eps": FD_EPS,
        "n_params": int(sum(v.size for v in params.values())),
        "loss": float(loss.item()),
        "params": per,
        "max_rel_err_autograd": max_auto,
        "max_rel_err_finite_diff": max_fd,
        "max_rel_err_compiled": max_compiled,
        "max_rel_err_compiled_float32": max_compiled32,
        "tolerance": TOLERANCE,
        "tolerance_float32": TOLERANCE_FLOAT32,
        "ok": bool(max(max_auto, max_compiled) <= TOLERANCE and max_compiled32 <= TOLERANCE_FLOAT32),
    }


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of ``run_gradcheck``'s result, for the CLI."""
    lines = [
        f"gradcheck: {result['env']}, {result['episodes']} episode(s) "
        f"(lengths {result['episode_lengths']}), seed {result['seed']}, "
        f"gamma {result['gamma']}, {result['n_params']} params, loss {result['loss']:.6g}",
        "relative error against autograd (float64) of: hand = numpy backend, compiled = the default",
        f"{'param':<10} {'shape':<8} {'max|grad|':>10} {'hand':>10} {'compiled':>10} {'compiled32':>11} "
        f"{'hand vs fd':>11}",
    ]
    for k, v in [*result["params"].items(), ("max", None)]:
        v = v or {"shape": [], "max_abs_grad": None, **{f: result[f"max_{f}"] for f in _ERRS}}
        grad = "" if v["max_abs_grad"] is None else f"{v['max_abs_grad']:.4g}"
        lines.append(f"{k:<10} {'x'.join(map(str, v['shape'])):<8} {grad:>10} {v['rel_err_autograd']:>10.2e} "
                     f"{v['rel_err_compiled']:>10.2e} {v['rel_err_compiled_float32']:>11.2e} {v['rel_err_finite_diff']:>11.2e}")
    verdict = "OK" if result["ok"] else "FAIL"
    lines.append(
        f"{verdict}: hand and compiled within {result['tolerance']:.0e} of autograd in float64 "
        f"(max {max(result['max_rel_err_autograd'], result['max_rel_err_compiled']):.2e}), compiled float32 within "
        f"{result['tolerance_float32']:.0e} (max {result['max_rel_err_compiled_float32']:.2e}); finite differences "
        f"(eps {result['fd_eps']:.0e}) are a sanity check only"
    )
    return "\n".join(lines)


_ERRS = ("rel_err_autograd", "rel_err_compiled", "rel_err_compiled_float32", "rel_err_finite_diff")
