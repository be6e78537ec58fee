"""The compiled backend's kernels: exp, the gradient, the optimizers and the initialisation.

Each is checked against an independent reference (math.exp, the numpy Algorithm 1, torch's
update formulas written out in numpy, torch's own initialisation in its baseline kernels),
and the machine code is checked for fused multiply-adds, which would make it CPU-dependent.
"""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from cpreplicate.engine import backprop, compiled
from cpreplicate.engine import update
from cpreplicate.engine import rows as rows_module


# ------------------------------------------------------------------ exp and the logistic
def test_exp_is_within_one_ulp_of_libm_and_handles_the_edges():
    xs = np.concatenate([np.random.default_rng(0).uniform(-740, 705, 20000), np.linspace(-1, 1, 2001)])
    ours = np.array([compiled.exp(x) for x in xs])
    ref = np.array([math.exp(x) for x in xs])
    ulps = np.abs(ours - ref) / np.spacing(ref)
    assert ulps.max() <= 1.0
    assert compiled.exp(0.0) == 1.0 and compiled.exp(-1e4) == 0.0 and compiled.exp(1e4) == math.inf
    assert math.isnan(compiled.exp(math.nan)) and compiled.exp(-math.inf) == 0.0


def test_logistic_is_symmetric_and_never_overflows():
    for x in (0.0, 1e-9, 0.5, 3.0, 40.0, 700.0, 1e6):
        assert compiled.sigmoid(x) + compiled.sigmoid(-x) == pytest.approx(1.0, abs=1e-15)
        assert 0.0 <= compiled.sigmoid(-x) <= 0.5 <= compiled.sigmoid(x) <= 1.0
    assert compiled.sigmoid(0.0) == 0.5


# ------------------------------------------------------------------ the gradient
def _episodes(n: int, t: int, seed: int, dtype):
    rng = np.random.default_rng(seed)
    params = backprop.init_params(n, seed=seed, dtype=dtype)
    obs = rng.normal(size=(n, t, 4)).astype(dtype)
    actions = rng.integers(0, 2, (n, t))
    returns = rng.normal(size=(n, t)).astype(dtype)
    lengths = rng.integers(1, t + 1, n)
    return params, obs, actions, returns, lengths


def test_gradient_equals_algorithm_1_by_numpy_in_float64():
    params, obs, actions, returns, lengths = _episodes(6, 40, 1, np.float64)
    mask = np.arange(40) < lengths[:, None]
    want = backprop.reinforce_gradient(params, obs, actions, returns, mask)
    got = compiled.gradient(params, obs, actions, returns, lengths)
    for k in want:
        assert np.max(np.abs(got[k] - want[k])) <= 1e-12 * np.max(np.abs(want[k])), k


def test_gradient_with_dropout_equals_autograd():
    params, obs, actions, returns, lengths = _episodes(3, 30, 2, np.float64)
    drop = (np.random.default_rng(3).random((3, 30, 128)) >= 0.3) / 0.7
    rows = rows_module.pack(params).astype(np.float64)
    mask = np.arange(30) < lengths[:, None]
    ep = update.Episodes(obs, actions, mask, drop, lengths)
    want = update.compute_gradient("torch", rows, ep, np.where(mask, returns, 0.0))
    got = update.compute_gradient("compiled", rows, ep, returns)
    assert np.allclose(got, want, rtol=0, atol=1e-12 * float(np.abs(want).max()))


def test_a_learners_gradient_ignores_padding_and_batch_mates():
    params, obs, actions, returns, lengths = _episodes(5, 50, 4, np.float32)
    full = compiled.gradient(params, obs, actions, returns, lengths)
    junk = obs.copy()
    junk[np.arange(50) >= lengths[:, None]] = np.nan  # steps past an episode's end are never read
    assert all(np.array_equal(a, b) for a, b in zip(full.values(), compiled.gradient(params, junk, actions, returns, lengths).values()))
    for n in range(5):
        alone = compiled.gradient({k: v[n : n + 1] for k, v in params.items()}, obs[n : n + 1, : lengths[n]],
                                  actions[n : n + 1], returns[n : n + 1], lengths[n : n + 1])
        for k in full:
            assert np.array_equal(alone[k][0], full[k][n]), (n, k)


# ------------------------------------------------------------------ the optimizers
def _torch_formulas(name: str, p, g, m, v, step: int, lr: float):
    """torch.optim's single-tensor Adam and SGD written out in numpy element-wise operations
    (each exactly rounded), with the scalars cast to the parameters' dtype as torch does."""
    dt = p.dtype.type
    if name == "sgd":
        return p + dt(-lr) * g, m, v
    m = m + dt(1 - 0.9) * (g - m)
    v = v * dt(0.999) + dt(1 - 0.999) * g * g
    bc1, bc2 = 1 - compiled.power(0.9, step), 1 - compiled.power(0.999, step)
    denom = np.sqrt(v) / dt(math.sqrt(bc2)) + dt(1e-8)
    return p + dt(-(lr / bc1)) * m / denom, m, v


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("name", ["adam", "sgd"])
def test_optimizer_is_torchs_update_formula_bit_for_bit(name, dtype):
    rng = np.random.default_rng(5)
    p = rng.normal(size=(3, rows_module.ROW)).astype(dtype)
    ref, m, v = p.copy(), np.zeros_like(p), np.zeros_like(p)
    opt = compiled.Optimizer(name, 1e-2, p.shape, dtype)
    torch_p = torch.from_numpy(p.copy())
    torch_opt = (torch.optim.Adam if name == "adam" else torch.optim.SGD)([torch_p], lr=1e-2, foreach=False)
    for step in range(1, 60):
        g = (rng.normal(size=p.shape) * 10.0 ** rng.integers(-5, 3)).astype(dtype)
        opt.step(p, g)
        ref, m, v = _torch_formulas(name, ref, g, m, v, step, 1e-2)
        assert np.array_equal(p, ref), step
        torch_p.grad = torch.from_numpy(g)
        torch_opt.step()
    # torch itself, whose sqrt and fused kernels round differently by CPU: close, not equal
    tol = 1e-5 if dtype == np.float32 else 1e-12
    assert np.allclose(p, torch_p.numpy(), rtol=tol, atol=tol)


def test_optimizer_state_round_trips_and_selects_rows():
    rng = np.random.default_rng(6)
    p = rng.normal(size=(4, rows_module.ROW)).astype(np.float32)
    opt = compiled.Optimizer("adam", 1e-2, p.shape, np.float32)
    for _ in range(3):
        opt.step(p, rng.normal(size=p.shape).astype(np.float32))
    back = compiled.Optimizer.restore("adam", 1e-2, opt.state())
    kept = opt.select([0, 2])
    g = rng.normal(size=p.shape).astype(np.float32)
    a, b, c = p.copy(), p.copy(), np.ascontiguousarray(p[[0, 2]])
    opt.step(a, g)
    back.step(b, g)
    kept.step(c, np.ascontiguousarray(g[[0, 2]]))
    assert np.array_equal(a, b) and np.array_equal(a[[0, 2]], c)
    with pytest.raises(ValueError, match="rmsprop"):
        compiled.Optimizer("rmsprop", 1e-2, p.shape, np.float32)


def test_power_is_repeated_multiplication():
    assert compiled.power(0.9, 0) == 1.0 and compiled.power(0.9, 1) == 0.9
    assert compiled.power(0.999, 10000) == pytest.approx(0.999**10000, rel=1e-12)


# ------------------------------------------------------------------ the initialisation
@pytest.mark.slow
def test_initialisation_is_torchs_in_its_baseline_kernels():
    """torch's own init, run with ATEN_CPU_CAPABILITY=default (its AVX2 kernels fuse the
    multiply-add and round otherwise), gives exactly compiled.initial_params' values."""
    code = textwrap.dedent("""
        import torch
        from torch import nn
        out = []
        for seed in (0, 1, 12345, 2**40 + 7, 2**64 - 1):
            torch.manual_seed(seed)
            net = nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2))
            out.append(torch.cat([v.flatten() for v in net.state_dict().values()]))
        torch.save(torch.stack(out), __import__("sys").argv[1])
    """)
    path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"cpreplicate-init-{os.getpid()}.pt")
    subprocess.run([sys.executable, "-c", code, path], check=True, env={**os.environ, "ATEN_CPU_CAPABILITY": "default"})
    want = torch.load(path, weights_only=True)
    os.unlink(path)
    for row, seed in zip(want, (0, 1, 12345, 2**40 + 7, 2**64 - 1)):
        got = np.concatenate([v.ravel() for v in compiled.initial_params(seed).values()])
        assert np.array_equal(got, row.numpy()), seed


# ------------------------------------------------------------------ no fused multiply-add
@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 mnemonics")
def test_kernels_contain_no_fused_multiply_add(tmp_path):
    """A fused multiply-add rounds once where a multiply and an add round twice; a kernel
    that had one would give other bits on a CPU without FMA. Compiled here for this CPU,
    in a fresh cache (cached code cannot be inspected)."""
    code = textwrap.dedent("""
        import re, numpy as np
        from cpreplicate.engine import compiled, trials as E
        from cpreplicate.engine import batch, streams, update
        from cpreplicate.engine import rows as rows_module
        from cpreplicate.engine.backprop import init_params
        for dt in (np.float32, np.float64):
            p = init_params(2, 0, dt)
            compiled.gradient(p, np.zeros((2, 3, 4), dt), np.zeros((2, 3), np.int64), np.ones((2, 3), dt), np.array([3, 2]))
            rows = rows_module.pack(p)
            update.rollout(rows, [streams.Streams.for_seed(s) for s in (0, 1)], 0.0, np.dtype(dt))
            opt = compiled.Optimizer("adam", 1e-2, rows.shape, dt); opt.step(rows, rows.copy())
            compiled.Optimizer("sgd", 1e-2, rows.shape, dt).step(rows, rows.copy())
        E.compiled_returns({k: v.astype(np.float64) for k, v in init_params(1, 0).items()}, [0], 2, "sample", 0)
        update.episode_returns(np.ones((2, 5), bool), 0.9, True, True)
        from cpreplicate.dataio.config import TrainParams
        for dtype in ("float32", "float64"):
            batch.warm_kernels(TrainParams(dtype=dtype))  # learn_block and the scalars of Adam
        n = 0
        for f in (compiled.gradient_rows, compiled.activations, compiled.returns_into, compiled._adam, compiled._sgd,
                  compiled._adam_scalars, compiled.play, compiled.learn_block, E._play_trials):
            for asm in f.inspect_asm().values():
                n += 1
                fused = re.findall(r"\\bv?f(?:n)?m(?:add|sub)\\w*", asm)
                assert not fused, (f.__name__, fused[:3])
        print(n)
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout.split()[-1]) >= 12  # every kernel, both dtypes where it has two, was inspected
