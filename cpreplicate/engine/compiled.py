"""The compiled backend: REINFORCE's arithmetic in one fixed order, the same on every CPU.

Training's default backend (`train.backend: compiled`). Everything a learner's trajectory
depends on is computed here, or by exactly rounded numpy element-wise operations:

* `initial_params`: PyTorch's default initialisation of the 4-128-2 network (kaiming-uniform
  weights, uniform biases), drawn from the same mt19937 stream `torch.manual_seed` starts,
  with the same formula in float32, and the values torch's baseline kernels give
  (ATEN_CPU_CAPABILITY=default; torch's AVX2 kernels fuse the multiply-add and give others);
* `hidden_layer` and `output_gap` (the policy, used by the rollout and by the gradient),
  `gradient_rows` (Eq. 23's estimate through Algorithm 1's backward pass) and the optimizer steps `adam` and `sgd`
  (torch's single-tensor update formulas, bias corrections included);
* `exp`, and with it the logistic: no libm, whose vector and FMA variants differ by CPU.

Why this is the same on every machine: every sum runs in an order the code fixes (over
steps t = 0, 1, ..., over inputs k = 0..3, over hidden units j = 0..127), with no BLAS call,
no `fastmath` and no fused multiply-add (numba emits plain IEEE multiplies and adds, and
LLVM fuses none without fast-math flags; tests/engine/test_compiled.py checks the machine code
for FMA instructions). Loops are vectorised only across independent outputs (hidden units,
parameters), which rounds nothing differently. The one libm dependency left is CartPole's
cos/sin, which gymnasium itself takes from libm (physics.py).

A learner's arrays are touched by its own loop iterations alone, and only its real steps
enter its sums, so a learner's result does not depend on its batch-mates or on padding.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cpreplicate.task import physics
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, PERFECT_RUN, SOLVE_THRESHOLD

HIDDEN = PARAM_SHAPES["0.bias"][0]
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

# --------------------------------------------------------------------------------------
# exp and the logistic (fdlibm's e_exp.c: < 1 ulp, and only +, -, *, / and ldexp)
# --------------------------------------------------------------------------------------
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_P1, _P2, _P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
_P4, _P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08


@_jit
def exp(x):  # pragma: no cover - compiled
    """exp(x) in float64 by fdlibm's algorithm: x = k ln2 + r, |r| <= ln2/2, and a
    rational approximation of exp(r); the same bits on every machine."""
    x = np.float64(x)
    if x != x:
        return x
    if x > 709.782712893384:
        return np.inf
    if x < -745.1332191019411:
        return 0.0
    if abs(x) < 2.0 ** -28:
        return 1.0 + x
    k = int(_INV_LN2 * x + (0.5 if x >= 0 else -0.5))
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    return math.ldexp(y, k)


@_jit
def sigmoid(x):  # pragma: no cover - compiled
    """1 / (1 + exp(-x)) in float64, in the form that neither overflows nor cancels."""
    x = np.float64(x)
    if x >= 0:
        return 1.0 / (1.0 + exp(-x))
    e = exp(x)
    return e / (1.0 + e)


# --------------------------------------------------------------------------------------
# The policy's forward pass, shared by the rollout and the gradient
# --------------------------------------------------------------------------------------
# The output layer's sums over the 128 hidden units run as LANES partial sums (unit j goes
# to partial sum j mod LANES, in j order), added in a fixed tree: an order the code fixes
# that a vector unit of any width computes alike, and LANES times shorter a dependency
# chain than one running sum.
LANES = 8
assert HIDDEN % LANES == 0


@_jit
def _tree(a):  # pragma: no cover - compiled
    """((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)): the partial sums' fixed order."""
    return ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))


# A learner's parameters are one flat row: [W1 (128 x 4, row-major) | b1 | W2 (2 x 128) | b2 | pad]
# (rows.ROW floats; the pad is zeros with zero gradient, so no optimizer moves it).
W1, B1, W2, B2 = 0, 4 * HIDDEN, 5 * HIDDEN, 7 * HIDDEN
N_PARAMS = 7 * HIDDEN + 2


def rows_of(params: dict, row: int) -> np.ndarray:
    """Parameters by state_dict key, with a leading learner axis N -> flat rows (N, row)."""
    n = len(params["0.bias"])
    out = np.zeros((n, row), dtype=params["0.bias"].dtype)
    for key, start in (("0.weight", W1), ("0.bias", B1), ("2.weight", W2), ("2.bias", B2)):
        flat = np.asarray(params[key]).reshape(n, -1)
        out[:, start : start + flat.shape[1]] = flat
    return out


def params_of(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The inverse of `rows_of` (copies)."""
    n = len(rows)
    return {"0.weight": rows[:, W1:B1].reshape(n, HIDDEN, 4).copy(), "0.bias": rows[:, B1:W2].copy(),
            "2.weight": rows[:, W2:B2].reshape(n, 2, HIDDEN).copy(), "2.bias": rows[:, B2 : B2 + 2].copy()}


@_jit
def transpose_w1(row, w1t):  # pragma: no cover - compiled
    """A row's W1 (128, 4) as (4, 128), so loops over hidden units read memory in order (a
    copy: no value changes)."""
    for k in range(4):
        for j in range(w1t.shape[1]):
            w1t[k, j] = row[W1 + 4 * j + k]


@_jit
def hidden_layer(w1t, row, o0, o1, o2, o3, drop, pre, h):  # pragma: no cover - compiled
    """One learner's hidden layer at observation (o0..o3), in the parameters' dtype:
    pre_j = ((((b1_j + w1_j0 o0) + w1_j1 o1) + w1_j2 o2) + w1_j3 o3) and h = ReLU(pre),
    times the dropout scale `drop` (a (128,) row) when it is not empty. `row` is the
    learner's flat row and w1t its W1 transposed (`transpose_w1`)."""
    for j in range(pre.shape[0]):
        z = row[B1 + j]
        z += w1t[0, j] * o0
        z += w1t[1, j] * o1
        z += w1t[2, j] * o2
        z += w1t[3, j] * o3
        pre[j] = z
    relu(pre, drop, h)


@_jit
def relu(pre, drop, h):  # pragma: no cover - compiled
    """h = ReLU(pre) (times the dropout scale when `drop` is not empty)."""
    for j in range(pre.shape[0]):
        h[j] = pre[j] if pre[j] > 0 else 0.0  # stored in h's dtype: an exact +0
    if drop.shape[0] > 0:
        for j in range(pre.shape[0]):
            h[j] *= drop[j]


@_jit
def output_gap(row, h, acc):  # pragma: no cover - compiled
    """z_1 - z_0 with z_a = b2_a + the LANES partial sums of w2_aj h_j (acc (2, LANES) is
    scratch)."""
    hidden = h.shape[0]
    acc[:, :] = 0
    for j0 in range(0, hidden, LANES):
        for lane in range(LANES):
            acc[0, lane] += row[W2 + j0 + lane] * h[j0 + lane]
            acc[1, lane] += row[W2 + hidden + j0 + lane] * h[j0 + lane]
    z0 = row[B2] + _tree(acc[0])
    z1 = row[B2 + 1] + _tree(acc[1])
    return z1 - z0


@_jit
def activations(rows, obs, lengths, drop, pre, gaps):  # pragma: no cover - compiled
    """The forward pass over every learner's real steps: pre-activations pre (N, T, 128)
    and logit gaps (N, T), as the rollout records them while it plays."""
    dt = rows.dtype
    w1t, h, acc = np.empty((4, HIDDEN), dtype=dt), np.empty(HIDDEN, dtype=dt), np.empty((2, LANES), dtype=dt)
    for n in range(rows.shape[0]):
        transpose_w1(rows[n], w1t)
        for t in range(lengths[n]):
            d = drop[n, t] if drop.shape[0] > 0 else h[:0]  # h[:0]: no dropout
            hidden_layer(w1t, rows[n], obs[n, t, 0], obs[n, t, 1], obs[n, t, 2], obs[n, t, 3], d, pre[n, t], h)
            gaps[n, t] = output_gap(rows[n], h, acc)


# --------------------------------------------------------------------------------------
# The rollout: one CartPole-v0 episode per learner
# --------------------------------------------------------------------------------------
# Eqs. 21-22 exactly as physics.py writes them, compiled for scalars
_accelerations = numba.njit(cache=True)(physics.accelerations)


@numba.njit(cache=True, nogil=True)
def play(rows, state0, uniforms, drop, obs, actions, lengths, pre, gaps):  # pragma: no cover - compiled
    """Compiled body of `rollout`: learner by learner, step by step, one CartPole-v0 episode.

    The physics is `physics.accelerations` itself (compiled) and gymnasium's Euler step,
    operation for operation (libm cos/sin, no fused multiply-adds: numba's default is strict
    IEEE arithmetic), so episodes stay bit-identical to gymnasium's. The policy is
    `hidden_layer` and `output_gap`, the forward pass the compiled gradient
    differentiates, in the parameters' dtype with sums in a fixed order; action 1 iff
    u < P(a=1) = logistic(gap). Every step's pre-activations and gap are kept for the
    compiled gradient."""
    n_learners, hidden, dt = rows.shape[0], HIDDEN, rows.dtype
    w1t, h = np.empty((4, hidden), dtype=dt), np.empty(hidden, dtype=dt)
    acc = np.empty((2, LANES), dtype=dt)
    for n in range(n_learners):
        transpose_w1(rows[n], w1t)
        x, x_dot, theta, theta_dot = state0[n, 0], state0[n, 1], state0[n, 2], state0[n, 3]
        for t in range(MAX_STEPS):
            # gymnasium hands the agent float32 observations of its float64 state
            obs[n, t, 0], obs[n, t, 1], obs[n, t, 2], obs[n, t, 3] = x, x_dot, theta, theta_dot
            d = drop[n, t] if drop.shape[0] > 0 else h[:0]  # h[:0]: no dropout
            hidden_layer(w1t, rows[n], obs[n, t, 0], obs[n, t, 1], obs[n, t, 2], obs[n, t, 3], d, pre[n, t], h)
            gap = output_gap(rows[n], h, acc)
            gaps[n, t] = gap
            a = uniforms[n, t] < sigmoid(gap)
            actions[n, t] = a
            force = physics.FORCE_MAG if a else -physics.FORCE_MAG
            thetaacc, xacc = _accelerations(theta, theta_dot, force)
            tau = physics.TAU
            x, x_dot, theta, theta_dot = x + tau * x_dot, x_dot + tau * xacc, theta + tau * theta_dot, theta_dot + tau * thetaacc
            lengths[n] = t + 1
            if abs(x) > physics.X_THRESHOLD or abs(theta) > physics.THETA_THRESHOLD:
                break


# --------------------------------------------------------------------------------------
# The gradient of minus Eq. 23, by Algorithm 1's backward pass
# --------------------------------------------------------------------------------------
@_jit
def gradient_rows(rows, pre, gaps, obs, actions, returns, lengths, drop, grad):  # pragma: no cover - compiled
    """Per learner n, over its real steps t < lengths[n] in order, from the forward pass's
    pre-activations and gaps (`activations`, or the rollout's): the loss
    l_t = -G_t log pi(a_t | s_t) has dl/dz_1 = G_t (pi(1|s_t) - [a_t = 1]) = -dl/dz_0
    (softmax of two logits is the logistic of their gap); back through W2, ReLU'(pre) and
    the dropout scale to W1. Each gradient entry is a sum over t, added step after step
    into `grad` (N, ROW), which is zeroed first."""
    n_learners = rows.shape[0]
    hidden = HIDDEN
    dt = rows.dtype
    gw1t, h = np.empty((4, hidden), dtype=dt), np.empty(hidden, dtype=dt)
    scalar = np.zeros(2, dtype=dt)  # [0]: a typed zero; [1]: the logistic rounded to dt
    zero = scalar[0]
    grad[:, :] = 0
    for n in range(n_learners):
        row, g_row = rows[n], grad[n]
        gw1t[:, :] = 0
        for t in range(lengths[n]):
            o0, o1, o2, o3 = obs[n, t, 0], obs[n, t, 1], obs[n, t, 2], obs[n, t, 3]
            d = drop[n, t] if drop.shape[0] > 0 else h[:0]  # h[:0]: no dropout
            p = pre[n, t]
            relu(p, d, h)
            gap = gaps[n, t]
            g = returns[n, t]
            if actions[n, t] == 1:
                scalar[1] = sigmoid(-gap)  # 1 - pi(1|s) = pi(0|s)
                d1 = -g * scalar[1]
            else:
                scalar[1] = sigmoid(gap)  # pi(1|s)
                d1 = g * scalar[1]
            d0 = -d1
            g_row[B2] += d0
            g_row[B2 + 1] += d1
            for j in range(hidden):
                g_row[W2 + j] += d0 * h[j]
                g_row[W2 + hidden + j] += d1 * h[j]
            for j in range(hidden):
                back = d0 * row[W2 + j] + d1 * row[W2 + hidden + j]
                if d.shape[0] > 0:
                    back *= d[j]
                back = back if p[j] > 0 else zero  # ReLU'(pre): 0 at 0, as torch's
                g_row[B1 + j] += back
                gw1t[0, j] += back * o0
                gw1t[1, j] += back * o1
                gw1t[2, j] += back * o2
                gw1t[3, j] += back * o3
        for j in range(hidden):
            for k in range(4):
                g_row[W1 + 4 * j + k] = gw1t[k, j]


def gradient_of(rows: np.ndarray, obs, actions, returns, lengths, drop=None, pre=None, gaps=None) -> np.ndarray:
    """d(-Eq. 23)/d(rows) (N, ROW) of flat parameter rows, from the rollout's activations
    (pre, gaps) when given, else by running the forward pass first."""
    dt = rows.dtype
    c = np.ascontiguousarray
    obs, actions, returns, lengths = c(obs, dtype=dt), c(actions, dtype=np.int64), c(returns, dtype=dt), c(lengths, dtype=np.int64)
    drop = np.zeros((0, 0, 0), dt) if drop is None else c(drop, dtype=dt)
    if pre is None or gaps is None:
        pre, gaps = np.empty((*obs.shape[:2], HIDDEN), dtype=dt), np.empty(obs.shape[:2], dtype=dt)
        activations(rows, obs, lengths, drop, pre, gaps)
    grad = np.empty_like(rows)
    gradient_rows(rows, pre, gaps, obs, actions, returns, lengths, drop, grad)
    return grad


def gradient(params: dict, obs: np.ndarray, actions: np.ndarray, returns: np.ndarray, lengths: np.ndarray,
             drop: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """d(-Eq. 23)/d(params) of every learner: params by state_dict key with a leading learner
    axis N (float32 or float64), obs (N, T, 4), actions (N, T), returns (N, T) G_t, lengths
    (N,) real steps, drop (N, T, 128) dropout scale or None. Grads have the params' keys,
    shapes and dtype. Steps at or past a learner's length are never read."""
    return params_of(gradient_of(rows_of(params, N_PARAMS), obs, actions, returns, lengths, drop))


# --------------------------------------------------------------------------------------
# Eq. 3's returns, standardised per episode (the PyTorch example's treatment)
# --------------------------------------------------------------------------------------
@_jit
def returns_into(lengths, gamma, normalize, discount_weights, eps, out):  # pragma: no cover - compiled
    """Reward 1 per real step: G_t = 1 + gamma G_{t+1} (float64, 0 on padding); with
    `normalize`, (G - mean) / (std + eps) with the mean and the unbiased std (std := 0 for a
    one-step episode) over the episode's steps, each sum added in step order; with
    `discount_weights`, times gamma^t = gamma^(t-1) * gamma."""
    out[:, :] = 0.0
    for n in range(out.shape[0]):
        length = lengths[n]
        running = 0.0
        for t in range(length - 1, -1, -1):
            running = 1.0 * (1.0 + gamma * running)
            out[n, t] = running
        if normalize:
            total = 0.0
            for t in range(length):
                total += out[n, t]
            mean = total / length
            squares = 0.0
            for t in range(length):
                dev = out[n, t] - mean
                squares += dev * dev
            std = np.sqrt(squares / max(length - 1, 1))
            for t in range(length):
                out[n, t] = (out[n, t] - mean) / (std + eps)
        if discount_weights:
            weight = 1.0
            for t in range(length):
                out[n, t] = out[n, t] * weight
                weight = weight * gamma


# --------------------------------------------------------------------------------------
# Optimizer steps: torch.optim's single-tensor formulas, element by element
# --------------------------------------------------------------------------------------
BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8  # torch.optim.Adam's defaults


@_jit
def _adam(param, grad, m, v, w1, beta2, w2, bc2_sqrt, eps, neg_step_size):  # pragma: no cover - compiled
    """torch's `_single_tensor_adam`, element-wise in the parameters' dtype:
    m.lerp_(g, 1 - beta1); v.mul_(beta2).addcmul_(g, g, value=1 - beta2);
    denom = v.sqrt() / sqrt(bias_correction2) + eps; p.addcdiv_(m, denom, value=-step_size).
    (lerp with a weight below 0.5 is m + w (g - m); addcmul is v + value * g * g.)"""
    flat_p, flat_g, flat_m, flat_v = param.ravel(), grad.ravel(), m.ravel(), v.ravel()
    for i in range(flat_p.size):
        g = flat_g[i]
        mi = flat_m[i] + w1 * (g - flat_m[i])
        vi = flat_v[i] * beta2
        vi = vi + w2 * g * g
        flat_m[i], flat_v[i] = mi, vi
        denom = np.sqrt(vi) / bc2_sqrt + eps
        flat_p[i] = flat_p[i] + neg_step_size * mi / denom


@_jit
def _sgd(param, grad, neg_lr):  # pragma: no cover - compiled
    """torch's SGD without momentum: p.add_(g, alpha=-lr), i.e. p + (-lr) g."""
    flat_p, flat_g = param.ravel(), grad.ravel()
    for i in range(flat_p.size):
        flat_p[i] = flat_p[i] + neg_lr * flat_g[i]


@_jit
def power(base, exponent):  # pragma: no cover - compiled
    """base ** exponent by binary exponentiation: correctly rounded multiplies only, so the
    same on every machine (C's pow, which Python's ** calls, may differ in the last bit)."""
    result, b, e = 1.0, np.float64(base), exponent
    while e:
        if e & 1:
            result *= b
        b *= b
        e >>= 1
    return result


@_jit
def _adam_scalars(lr, first, out):  # pragma: no cover - compiled
    """Adam's scalars of steps first, first + 1, ... (one row of `out` each, in its dtype),
    as torch computes them in Python floats: bias_correction1 = 1 - beta1^step,
    bias_correction2 = 1 - beta2^step, step_size = lr / bias_correction1; then
    1-beta1, beta2, 1-beta2, sqrt(bias_correction2), eps, -step_size cast to the dtype."""
    for i in range(out.shape[0]):
        step = first + i
        bias_correction1 = 1.0 - power(BETA1, step)
        bias_correction2 = 1.0 - power(BETA2, step)
        step_size = lr / bias_correction1
        out[i, 0], out[i, 1], out[i, 2] = 1.0 - BETA1, BETA2, 1.0 - BETA2
        out[i, 3], out[i, 4], out[i, 5] = math.sqrt(bias_correction2), ADAM_EPS, -step_size


class Optimizer:
    """Adam or SGD over an (N, ROW) parameter matrix, updated in place. Adam's moments are
    per element and its step count shared, as torch keeps them for one parameter tensor."""

    def __init__(self, name: str, lr: float, shape: tuple[int, ...], dtype, step: int = 0,
                 exp_avg: np.ndarray | None = None, exp_avg_sq: np.ndarray | None = None):
        if name not in ("adam", "sgd"):
            raise ValueError(f"optimizer {name!r} is not allowed; allowed: adam, sgd")
        self.name, self.lr, self.step_count = name, float(lr), int(step)
        zeros = lambda: np.zeros(shape, dtype=dtype)  # noqa: E731 - two fresh buffers
        self.exp_avg = zeros() if exp_avg is None else np.ascontiguousarray(exp_avg, dtype=dtype)
        self.exp_avg_sq = zeros() if exp_avg_sq is None else np.ascontiguousarray(exp_avg_sq, dtype=dtype)

    def step(self, param: np.ndarray, grad: np.ndarray) -> None:
        """One update of every row of `param` (C-contiguous, modified in place) by `grad`."""
        grad = np.ascontiguousarray(grad, dtype=param.dtype)
        s = self.scalars(1, param.dtype)[0]
        if self.name == "sgd":
            _sgd(param, grad, s[5])
        else:
            self.step_count += 1
            _adam(param, grad, self.exp_avg, self.exp_avg_sq, *s)

    def scalars(self, steps: int, dtype) -> np.ndarray:
        """The scalars of the next `steps` updates (steps, 6), in the parameters' dtype:
        Adam's (`_adam_scalars`, from the step count), or SGD's -lr at [5]."""
        out = np.zeros((steps, 6), dtype=dtype)
        with np.errstate(over="ignore"):  # an lr beyond float32's range steps to inf: divergence, found after
            if self.name == "sgd":
                out[:, 5] = np.dtype(dtype).type(-self.lr)
            else:
                _adam_scalars(self.lr, self.step_count + 1, out)
        return out

    def select(self, keep: list[int]) -> "Optimizer":
        """The optimizer of rows `keep` only (the others' learners have stopped)."""
        return Optimizer(self.name, self.lr, (len(keep), *self.exp_avg.shape[1:]), self.exp_avg.dtype,
                         self.step_count, self.exp_avg[keep], self.exp_avg_sq[keep])

    def state(self) -> dict:
        """Plain data and arrays (a checkpoint's; its file holds them as tensors)."""
        return {"step": self.step_count, "exp_avg": self.exp_avg.copy(), "exp_avg_sq": self.exp_avg_sq.copy()}

    @classmethod
    def restore(cls, name: str, lr: float, state: dict) -> "Optimizer":
        m, v = np.asarray(state["exp_avg"]), np.asarray(state["exp_avg_sq"])
        return cls(name, lr, m.shape, m.dtype, state["step"], m, v)


# --------------------------------------------------------------------------------------
# Many episodes in one call: Algorithm 2's loop for learners whose streams are drawn ahead
# --------------------------------------------------------------------------------------
# Codes of `learn_block`'s `stop` and `stopped`: the stop rules by their index in
# config.STOP_RULES, then these.
STOP_ALL, STOP_NONE, STOPPED_MAX, STOPPED_DIVERGED, ACTIVE = 4, 5, 6, 7, -1
N_RULES = 4  # gym, ema, ema-2017, perfect-100 (config.STOP_RULES' order)


@_jit
def learn_block(rows, exp_avg, exp_avg_sq, group, kind, scalars, gammas, normalize, dweights, eps, state0, uniforms,
                ring, count, running, counters, fired, stop, max_episodes, lengths, played, stopped, final,
                snaps, snapped):  # pragma: no cover - compiled
    """Up to K episodes of Algorithm 2 for each of N learners, each learner on its own (its
    arrays are touched by its own iterations alone), with the kernels and the order of
    operations of one `batch.Batch` step: `play`, `returns_into` (cast to the
    parameters' dtype), `gradient_rows` from the rollout's activations, the group's
    optimizer step (`_adam` or `_sgd`), then the divergence test and the stop rules of
    `stops.RuleState` (same float64 arithmetic). A learner ends the block early when it
    stops.

    rows, exp_avg, exp_avg_sq (N, ROW) dtype, updated in place; group (N,) the learner's
    optimizer group; kind (G,) 0 adam, 1 sgd; scalars (G, K, 6) the group's step scalars
    (adam: 1-beta1, beta2, 1-beta2, sqrt(bias_correction2), eps, -step_size; sgd: [5] = -lr);
    gammas, normalize, dweights (N,) the learner's returns; state0 (N, K, 4) reset states and
    uniforms (N, K, 200) action draws, drawn ahead from the learner's streams;
    ring (N, GYM_WINDOW) its latest episode lengths (episode e, 0-based, at e % GYM_WINDOW);
    count (N,) its episodes so far; running (N, 2) the two running rewards; counters (N, 2)
    the gym window sum and the perfect run; fired (N, N_RULES) the 1-based episode a rule
    first held (0: not yet); all updated. Out: lengths (N, K), played (N,) episodes played,
    stopped (N,) a code above or ACTIVE, final (N, ROW) the final parameters of a learner
    that stopped, snaps (N, N_RULES, ROW) and snapped (N, N_RULES) the parameters when a rule
    first held within the block (stop all/none only)."""
    n_learners, n_block = rows.shape[0], state0.shape[1]
    dt = rows.dtype
    obs = np.zeros((1, MAX_STEPS, 4), dtype=np.float32)
    obs_dt = np.zeros((1, MAX_STEPS, 4), dtype=dt)
    actions = np.zeros((1, MAX_STEPS), dtype=np.int64)
    length = np.zeros(1, dtype=np.int64)
    pre, gaps = np.empty((1, MAX_STEPS, HIDDEN), dtype=dt), np.empty((1, MAX_STEPS), dtype=dt)
    ret64, ret = np.zeros((1, MAX_STEPS)), np.zeros((1, MAX_STEPS), dtype=dt)
    grad, before = np.empty((1, rows.shape[1]), dtype=dt), np.empty(rows.shape[1], dtype=dt)
    nodrop = np.zeros((0, 0, 0), dtype=dt)
    holds = np.zeros(N_RULES, dtype=np.bool_)
    new = np.zeros(N_RULES, dtype=np.bool_)
    threshold = GYM_WINDOW * SOLVE_THRESHOLD
    for n in range(n_learners):
        row, g = rows[n : n + 1], group[n]
        stopped[n], played[n] = ACTIVE, n_block
        for k in range(n_block):
            before[:] = rows[n]
            play(row, state0[n, k : k + 1], uniforms[n, k : k + 1], nodrop, obs, actions, length, pre, gaps)
            steps = length[0]
            returns_into(length, gammas[n], normalize[n], dweights[n], eps, ret64)
            for t in range(steps):
                ret[0, t] = ret64[0, t]
                for i in range(4):
                    obs_dt[0, t, i] = obs[0, t, i]
            gradient_rows(row, pre, gaps, obs_dt, actions, ret, length, nodrop, grad)
            s = scalars[g, k]
            if kind[g] == 0:
                _adam(rows[n], grad[0], exp_avg[n], exp_avg_sq[n], s[0], s[1], s[2], s[3], s[4], s[5])
            else:
                _sgd(rows[n], grad[0], s[5])
            bad = False
            for i in range(rows.shape[1]):
                if not np.isfinite(rows[n, i]):
                    bad = True
            # the stop rules (stops.RuleState.update), after this episode
            lengths[n, k] = steps
            c = count[n]
            running[n, 0] = 0.05 * steps + 0.95 * running[n, 0]
            running[n, 1] = 0.99 * running[n, 1] + 0.01 * (steps - 1)
            counters[n, 0] += steps - (ring[n, c % GYM_WINDOW] if c >= GYM_WINDOW else 0)
            ring[n, c % GYM_WINDOW] = steps
            counters[n, 1] = counters[n, 1] + 1 if steps >= MAX_STEPS else 0
            c += 1
            count[n] = c
            holds[0] = c >= GYM_WINDOW and counters[n, 0] >= threshold
            holds[1] = running[n, 0] > SOLVE_THRESHOLD
            holds[2] = running[n, 1] > SOLVE_THRESHOLD
            holds[3] = counters[n, 1] >= PERFECT_RUN
            any_new, all_fired = False, True
            for r in range(N_RULES):
                new[r] = holds[r] and fired[n, r] == 0
                if new[r]:
                    fired[n, r] = c
                    any_new = True
                all_fired = all_fired and fired[n, r] > 0
            code = ACTIVE
            if stop < N_RULES and fired[n, stop] > 0:
                code = stop
            elif stop == STOP_ALL and all_fired:
                code = STOP_ALL
            if bad:
                code = STOPPED_DIVERGED
            elif code == ACTIVE and c >= max_episodes:
                code = STOPPED_MAX
            kept = before if bad else rows[n]  # the parameters it keeps: the last finite ones
            if any_new and (stop == STOP_ALL or stop == STOP_NONE):
                for r in range(N_RULES):
                    if new[r]:
                        snaps[n, r, :] = kept
                        snapped[n, r] = True
            if code != ACTIVE:
                stopped[n], played[n] = code, k + 1
                final[n, :] = kept
                break


# --------------------------------------------------------------------------------------
# PyTorch's default initialisation, without torch's dispatched kernels
# --------------------------------------------------------------------------------------
def _torch_uniform(bits: np.random.MT19937, n: int, low: float, high: float) -> np.ndarray:
    """`torch.empty(n).uniform_(low, high)` on the CPU generator whose mt19937 is `bits`:
    per element the 24 low bits of one 32-bit draw, x = bits * 2^-24, then
    x * (high - low) + low in float32, a multiply and an add each rounded."""
    x = (bits.random_raw(n) & 0xFFFFFF).astype(np.float32) * np.float32(2.0**-24)
    lo, hi = np.float32(low), np.float32(high)
    return x * (hi - lo) + lo


_A = math.sqrt(5.0)  # nn.Linear's kaiming_uniform_(a=sqrt(5)); torch squares it with **, here a*a


def initial_params(init_seed: int) -> dict[str, np.ndarray]:
    """nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2))'s float32 parameters
    after `torch.manual_seed(init_seed)`: each Linear draws its weight by kaiming_uniform_
    (a = sqrt(5): bound sqrt(3) * sqrt(2 / 6) / sqrt(fan_in)), then its bias from
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)), from torch's mt19937 (seeded with the seed's low 32
    bits, as torch's CPU generator is)."""
    bits = np.random.MT19937(0)
    bits._legacy_seeding(int(init_seed) & 0xFFFFFFFF)  # init_genrand: torch's mt19937(seed)
    out = {}
    for layer in ("0", "2"):
        fan_out, fan_in = PARAM_SHAPES[f"{layer}.weight"]
        bound = math.sqrt(3.0) * (math.sqrt(2.0 / (1 + _A * _A)) / math.sqrt(fan_in))
        out[f"{layer}.weight"] = _torch_uniform(bits, fan_out * fan_in, -bound, bound).reshape(fan_out, fan_in)
        out[f"{layer}.bias"] = _torch_uniform(bits, fan_out, -1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in))
    return out
