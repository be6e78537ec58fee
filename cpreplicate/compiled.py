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
LLVM fuses none without fast-math flags; tests/test_compiled.py checks the machine code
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

from cpreplicate.backprop import PARAM_SHAPES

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
# (reinforce.ROW floats; the pad is zeros with zero gradient, so no optimizer moves it).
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


def power(base: float, exponent: int) -> float:
    """base ** exponent by binary exponentiation: correctly rounded multiplies only, so the
    same on every machine (C's pow, which Python's ** calls, may differ in the last bit)."""
    result, b, e = 1.0, float(base), int(exponent)
    while e:
        if e & 1:
            result *= b
        b *= b
        e >>= 1
    return result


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
        dt = param.dtype.type
        if self.name == "sgd":
            with np.errstate(over="ignore"):
                neg_lr = dt(-self.lr)
            _sgd(param, np.ascontiguousarray(grad, dtype=param.dtype), neg_lr)
            return
        self.step_count += 1
        # the scalars as torch computes them (Python floats), then cast to the tensor's dtype
        bias_correction1 = 1 - power(BETA1, self.step_count)
        bias_correction2 = 1 - power(BETA2, self.step_count)
        step_size = self.lr / bias_correction1
        with np.errstate(over="ignore"):  # an lr beyond float32's range steps to inf: divergence, found after
            scalars = (dt(1 - BETA1), dt(BETA2), dt(1 - BETA2), dt(math.sqrt(bias_correction2)), dt(ADAM_EPS), dt(-step_size))
        _adam(param, np.ascontiguousarray(grad, dtype=param.dtype), self.exp_avg, self.exp_avg_sq, *scalars)

    def select(self, keep: list[int]) -> "Optimizer":
        """The optimizer of rows `keep` only (the others' learners have stopped)."""
        return Optimizer(self.name, self.lr, (len(keep), *self.exp_avg.shape[1:]), self.exp_avg.dtype,
                         self.step_count, self.exp_avg[keep], self.exp_avg_sq[keep])

    def state(self) -> dict:
        import torch  # checkpoints hold tensors (torch.load(weights_only=True) reads them back)

        return {"step": self.step_count, "exp_avg": torch.from_numpy(self.exp_avg.copy()),
                "exp_avg_sq": torch.from_numpy(self.exp_avg_sq.copy())}

    @classmethod
    def restore(cls, name: str, lr: float, state: dict) -> "Optimizer":
        m, v = state["exp_avg"].numpy(), state["exp_avg_sq"].numpy()
        return cls(name, lr, m.shape, m.dtype, state["step"], m, v)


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
