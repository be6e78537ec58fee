"""Hand-written backpropagation for the paper's 4-128-2 policy (Section 2.4, Algorithm 1).

numpy only (no torch). The network is the paper's Section 3.2.2 policy,

    z^[2] = W^[2] s + b^[2],        a^[2] = ReLU(z^[2])          (hidden, 128 units)
    z^[3] = W^[3] a^[2] + b^[3],    a^[3] = softmax(z^[3])       (output, 2 actions)

i.e. L = 3 layers in the paper's numbering (layer 1 is the input, a^[1] = s). Parameters are
stored under PyTorch ``state_dict`` names of ``nn.Sequential(nn.Linear(4, 128), nn.ReLU(),
nn.Linear(128, 2))`` so the dicts interchange with torch:

    "0.weight" = W^[2] (128, 4)   "0.bias" = b^[2] (128,)
    "2.weight" = W^[3] (2, 128)   "2.bias" = b^[3] (2,)

Batched form: every parameter gets a leading learner axis N (independent networks), and
``obs`` is (N, T, 4). The unbatched form (no N axis, ``obs`` (T, 4)) is handled by the same
code: it is lifted to N = 1 and squeezed back.

The quantity differentiated is the REINFORCE *loss*

    L(theta) = - sum_t  mask_t * G_t * log pi(a_t | s_t, theta),

whose gradient is minus the paper's Eq. 23 estimate, so the result can be written to
``param.grad`` and handed to a minimising torch optimizer (gradient descent on L is the
paper's gradient ascent, Eq. 7, on U).

Notes on the paper's equations (see paper/errata.yaml):
* Eqs. 8-13 and Algorithm 1's first delta line treat the output activation as element-wise
  (delta^[L] = grad_a U (.) sigma'_L(z^[L])). Softmax is not element-wise; its Jacobian is
  diag(p) - p p^T. For log-softmax the chain rule collapses to the standard
  d(-G log p_a)/dz = G (p - onehot(a)), which is what is used for delta^[L] below.
* Eq. 20 / Algorithm 1 print W^[l]T in the delta recursion; the chain rule (Eq. 15) needs
  W^[l+1]T, which is what is used below.

Determinism: the large products use ``np.matmul`` on stacks of matrices, which computes each
learner's matrix product with the same kernel and the same operands regardless of N, and the
step sums reduce along the same axis layout; so a learner's gradient is bit-identical whether
it is computed alone or inside a batch (for the same padded T). tests/engine/test_backprop.py checks
this with ``np.array_equal``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numba
import numpy as np

from cpreplicate.errors import BadInput

#: state_dict names, in layer order: W^[2], b^[2], W^[3], b^[3].
PARAM_KEYS: tuple[str, str, str, str] = ("0.weight", "0.bias", "2.weight", "2.bias")
#: Unbatched shapes of the paper's 4-128-2 policy.
PARAM_SHAPES: dict[str, tuple[int, ...]] = {
    "0.weight": (128, 4),
    "0.bias": (128,),
    "2.weight": (2, 128),
    "2.bias": (2,),
}
N_OBS = 4
N_ACTIONS = 2

Params = Mapping[str, np.ndarray]


# --------------------------------------------------------------------------------------
# Eq. 3: discounted returns
# --------------------------------------------------------------------------------------
def discounted_returns(
    rewards: Any, gamma: float, mask: Any | None = None
) -> np.ndarray:
    """Eq. 3, ``G_t = sum_{t'=t}^{T} gamma^(t'-t) r_t'``, by the backward recursion
    ``G_t = m_t * (r_t + gamma * G_{t+1})``, ``G_{T+1} = 0``.

    ``rewards`` is (T,) or (N, T) (N episodes / learners padded to a common T); ``mask``
    (same shape, bool or 0/1) marks valid steps. Masked steps get ``G_t = 0`` and, because
    the recursion multiplies by ``m_t``, nothing recorded after an episode ended leaks into
    the returns of its earlier steps (a masked step acts as an episode boundary). The result
    has the rewards' float dtype (float64 for integer/bool rewards).
    """
    r = np.asarray(rewards)
    if r.ndim not in (1, 2):
        raise ValueError(f"rewards must be 1-D (T,) or 2-D (N, T), got shape {r.shape}")
    gamma = float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise BadInput(f"gamma={gamma!r} is not allowed: the discount factor must lie in [0, 1]")
    dtype = r.dtype if np.issubdtype(r.dtype, np.floating) else np.dtype(np.float64)
    r = r.astype(dtype, copy=False)
    if mask is None:
        m = np.ones(r.shape, dtype=dtype)
    else:
        m = np.asarray(mask)
        if m.shape != r.shape:
            raise ValueError(f"mask shape {m.shape} does not match rewards shape {r.shape}")
        m = m.astype(dtype)
    out = np.zeros(r.shape, dtype=dtype)
    _discount(r.reshape(-1, r.shape[-1]), m.reshape(-1, r.shape[-1]), dtype.type(gamma), out.reshape(-1, r.shape[-1]))
    return out


@numba.njit(cache=True)
def _discount(r, m, g, out):  # pragma: no cover - compiled
    """Eq. 3 as a recursion, row by row: G_t = m_t * (r_t + gamma * G_{t+1}), G_{T+1} = 0.
    Multiplying by m_t zeroes masked steps and cuts the sum there."""
    for n in range(r.shape[0]):
        running = g * 0  # G_{t+1}, zero past the horizon (in the rewards' dtype)
        for t in range(r.shape[1] - 1, -1, -1):
            running = m[n, t] * (r[n, t] + g * running)
            out[n, t] = running


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _lift(params: Params, obs: Any) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
    """Validate and lift to the batched layout. Returns (params, obs, batched)."""
    missing = [k for k in PARAM_KEYS if k not in params]
    if missing:
        raise ValueError(f"params lack keys {missing}; expected {list(PARAM_KEYS)}")
    w1 = np.asarray(params["0.weight"])
    if w1.ndim == 2:
        batched = False
    elif w1.ndim == 3:
        batched = True
    else:
        raise ValueError(f"params['0.weight'] must be (128, 4) or (N, 128, 4), got {w1.shape}")
    dtype = w1.dtype
    if not np.issubdtype(dtype, np.floating):
        raise ValueError(f"params must be floating point, got {dtype}")
    p: dict[str, np.ndarray] = {}
    n = w1.shape[0] if batched else 1
    for k in PARAM_KEYS:
        a = np.asarray(params[k], dtype=dtype)
        if not batched:
            a = a[None]
        if a.shape != (n, *PARAM_SHAPES[k]):
            want = ("N, " if batched else "") + ", ".join(map(str, PARAM_SHAPES[k]))
            raise ValueError(f"params[{k!r}] has shape {np.shape(params[k])}, expected ({want})")
        p[k] = a
    o = np.asarray(obs, dtype=dtype)
    if not batched:
        o = o[None]
    if o.ndim != 3 or o.shape[0] != n or o.shape[2] != N_OBS:
        want = "(N, T, 4)" if batched else "(T, 4)"
        raise ValueError(f"obs has shape {np.shape(obs)}, expected {want} with N={n}")
    return p, o, batched


def _steps(x: Any, n: int, t: int, batched: bool, name: str, dtype: Any) -> np.ndarray:
    a = np.asarray(x, dtype=dtype)
    if not batched:
        a = a[None]
    if a.shape != (n, t):
        want = "(N, T)" if batched else "(T,)"
        raise ValueError(f"{name} has shape {np.shape(x)}, expected {want} = {(n, t)[not batched:]}")
    return a


def _forward_lifted(p: dict[str, np.ndarray], obs: np.ndarray) -> dict[str, np.ndarray]:
    w1, b1, w2, b2 = (p[k] for k in PARAM_KEYS)
    # Algorithm 1, "set a^[1] to s" and the forward loop; Eq. 5 / Eq. 4 per layer.
    # l = 2 (hidden): z^[2] = W^[2] a^[1] + b^[2]; row-vector form per step: s_t @ W^T.
    z1 = np.matmul(obs, w1.transpose(0, 2, 1)) + b1[:, None, :]  # (N, T, 128)
    a1 = np.maximum(z1, 0)  # a^[2] = ReLU(z^[2])  (Sec. 3.2.2)
    # l = 3 = L (output): z^[3] = W^[3] a^[2] + b^[3]
    z2 = np.matmul(a1, w2.transpose(0, 2, 1)) + b2[:, None, :]  # (N, T, 2)
    # a^[3] = softmax(z^[3]) (Sec. 3.2.2), shifted by the max for stability.
    zs = z2 - z2.max(axis=-1, keepdims=True)
    e = np.exp(zs)
    s = e.sum(axis=-1, keepdims=True)
    probs = e / s
    logp = zs - np.log(s)  # log-softmax, log pi(.|s_t)
    return {"obs": obs, "z1": z1, "a1": a1, "z2": z2, "probs": probs, "logp": logp}


# --------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------
def forward(params: Params, obs: Any) -> dict[str, np.ndarray]:
    """Eq. 5 / Algorithm 1's forward loop for the 4-128-2 ReLU/softmax policy.

    Batched: params with a leading learner axis N, ``obs`` (N, T, 4). Unbatched: params
    without N, ``obs`` (T, 4). Returns the cache ``{"z1", "a1", "z2", "probs", "logp"}``
    (pre-activations z^[2], activations a^[2], logits z^[3], a^[3] = pi(.|s_t), log pi) with
    shapes (N, T, 128), (N, T, 128), (N, T, 2), (N, T, 2), (N, T, 2) -- without N when
    unbatched -- in the params' dtype.
    """
    p, o, batched = _lift(params, obs)
    cache = _forward_lifted(p, o)
    cache.pop("obs")
    if not batched:
        cache = {k: v[0] for k, v in cache.items()}
    return cache


def _episode_inputs(params: Params, obs: Any, actions: Any, returns: Any, mask: Any | None):
    """Lift to the batched form and validate shapes: (params, obs, actions, per-step weight
    mask_t * G_t, batched). Padded obs are zeroed: they may be anything, keep them finite."""
    p, o, batched = _lift(params, obs)
    n, t = o.shape[:2]
    dtype = o.dtype
    a = _steps(actions, n, t, batched, "actions", np.int64)
    g = _steps(returns, n, t, batched, "returns", dtype)
    m = np.ones((n, t), dtype) if mask is None else _steps(mask, n, t, batched, "mask", dtype)
    valid = m != 0
    o = np.where(valid[..., None], o, 0)
    w = np.where(valid, g, 0).astype(dtype, copy=False)
    return p, o, a, w, batched


def reinforce_loss(
    params: Params, obs: Any, actions: Any, returns: Any, mask: Any | None = None
) -> np.ndarray | float:
    """``L = -sum_t mask_t * G_t * log pi(a_t|s_t)`` (minus Eq. 23's summand, summed over
    steps): shape (N,) when batched, a float when unbatched. Used for finite differences."""
    p, o, a, w, batched = _episode_inputs(params, obs, actions, returns, mask)
    logp = _forward_lifted(p, o)["logp"]
    onehot = a[..., None] == np.arange(N_ACTIONS)
    logp_a = np.where(onehot, logp, 0).sum(axis=-1)
    loss = -(w * logp_a).sum(axis=-1)
    return loss if batched else float(loss[0])


def reinforce_gradient(
    params: Params, obs: Any, actions: Any, returns: Any, mask: Any | None = None
) -> dict[str, np.ndarray]:
    """Gradient of the REINFORCE loss ``L = -sum_t mask_t * G_t * log pi(a_t|s_t)`` by
    backpropagation as Algorithm 1 structures it (with the index slips fixed, see module doc).

    Shapes, batched: params (N, ...) as in ``PARAM_SHAPES``, ``obs`` (N, T, 4), ``actions``
    (N, T) ints in {0, 1}, ``returns`` (N, T) (G_t of Eq. 3, e.g. from
    ``discounted_returns``), ``mask`` (N, T) of valid steps (None = all valid). Unbatched: the
    same without the N axis. Padded steps (mask 0) contribute exactly nothing whatever their
    obs/action/return values. Returns grads with the params' keys, shapes and dtype; this is
    ``-grad U`` of Eq. 23, ready to be used as ``param.grad`` for a minimising optimizer.
    """
    p, o, a, w, batched = _episode_inputs(params, obs, actions, returns, mask)
    dtype = o.dtype

    # ---- forward pass: Algorithm 1 lines 1-4 (Eq. 5 per layer) ----
    c = _forward_lifted(p, o)
    z1, a1, probs = c["z1"], c["a1"], c["probs"]

    # ---- delta^[L] = dL/dz^[L] (Algorithm 1 line 5; Eqs. 10/13 with the softmax Jacobian) ----
    # For l_t = -G_t log softmax(z_t)[a_t]:  dl_t/dz_t = G_t (pi(.|s_t) - onehot(a_t)).
    onehot = (a[..., None] == np.arange(N_ACTIONS)).astype(dtype)
    delta2 = (probs - onehot) * w[..., None]  # (N, T, 2)

    # ---- output-layer gradients (Eq. 10 / Eq. 13 in matrix form), summed over steps t ----
    # grad W^[L] = sum_t delta^[L]_t a^[L-1]_t^T
    g_w2 = np.matmul(delta2.transpose(0, 2, 1), a1)  # (N, 2, 128)
    # grad b^[L] = sum_t delta^[L]_t
    g_b2 = delta2.sum(axis=1)  # (N, 2)

    # ---- delta^[l] = sigma'_l(z^[l]) (.) (W^[l+1]^T delta^[l+1])  (Eq. 15 / corrected Eq. 20,
    # Algorithm 1 line 7 with W^[l+1]); per step as rows: delta1_t = relu'(z1_t) * (delta2_t @ W2).
    # ReLU'(z) = 1 for z > 0 else 0 (0 at z = 0, as torch's ReLU backward).
    delta1 = np.matmul(delta2, p["2.weight"]) * (z1 > 0)  # (N, T, 128)

    # ---- hidden-layer gradients (Eq. 19 / Eq. 20 with Algorithm 1's last line) ----
    # grad W^[l] = sum_t delta^[l]_t a^[l-1]_t^T with a^[1] = s
    g_w1 = np.matmul(delta1.transpose(0, 2, 1), o)  # (N, 128, 4)
    # grad b^[l] = sum_t delta^[l]_t
    g_b1 = delta1.sum(axis=1)  # (N, 128)

    grads = {"0.weight": g_w1, "0.bias": g_b1, "2.weight": g_w2, "2.bias": g_b2}
    if not batched:
        grads = {k: v[0] for k, v in grads.items()}
    return {k: np.ascontiguousarray(v, dtype=dtype) for k, v in grads.items()}


def init_params(n: int | None = None, seed: int = 0, dtype: Any = np.float64) -> dict[str, np.ndarray]:
    """Random parameters in nn.Linear's default init distribution (U(-1/sqrt(fan_in),
    1/sqrt(fan_in)) for weights and biases) from ``np.random.default_rng(seed)``; a
    convenience for tests and benchmarks (the training engine initialises with torch)."""
    rng = np.random.default_rng(seed)
    lead = () if n is None else (n,)
    out = {}
    for k in PARAM_KEYS:
        fan_in = N_OBS if k.startswith("0.") else 128
        bound = 1.0 / np.sqrt(fan_in)
        out[k] = rng.uniform(-bound, bound, size=lead + PARAM_SHAPES[k]).astype(dtype)
    return out
