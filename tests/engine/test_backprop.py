"""Hand backpropagation (cpreplicate.engine.backprop) vs naive loops, torch autograd and itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from cpreplicate.engine import backprop
from cpreplicate.errors import BadInput
from cpreplicate.engine.gradcheck import format_table, run_gradcheck

ROOT = Path(__file__).resolve().parents[2]
KEYS = backprop.PARAM_KEYS


def _naive_returns(r: np.ndarray, gamma: float, length: int) -> np.ndarray:
    out = np.zeros(len(r))
    for t in range(length):
        out[t] = sum(gamma ** (tp - t) * r[tp] for tp in range(t, length))
    return out


def _episode_batch(lengths, t_pad, seed, dtype=np.float64):
    """Random obs/actions/rewards padded to t_pad with junk (not zeros) after each end."""
    rng = np.random.default_rng(seed)
    n = len(lengths)
    obs = rng.normal(size=(n, t_pad, 4)).astype(dtype)
    actions = rng.integers(0, 2, size=(n, t_pad))
    rewards = rng.uniform(0.5, 1.5, size=(n, t_pad))
    mask = np.arange(t_pad)[None, :] < np.asarray(lengths)[:, None]
    return obs, actions, rewards, mask


def _torch_grad(params: dict, obs, actions, returns, mask=None) -> dict:
    """Autograd of the written-out sum -sum_t m_t G_t log pi(a_t|s_t), one learner."""
    p = {k: torch.tensor(v, dtype=torch.float64, requires_grad=True) for k, v in params.items()}
    o = torch.tensor(obs, dtype=torch.float64)
    h = torch.relu(o @ p["0.weight"].T + p["0.bias"])
    logp = torch.log_softmax(h @ p["2.weight"].T + p["2.bias"], dim=-1)
    lp_a = logp[torch.arange(len(actions)), torch.as_tensor(actions)]
    w = torch.tensor(returns, dtype=torch.float64)
    if mask is not None:
        w = w * torch.tensor(mask, dtype=torch.float64)
    loss = -(lp_a * w).sum()
    loss.backward()
    return {k: v.grad.numpy() for k, v in p.items()}


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


# ---------------------------------------------------------------- Eq. 3 ----------------
@pytest.mark.parametrize("gamma", [1.0, 0.99, 0.5, 0.0])
def test_returns_match_naive_double_loop_with_masking(gamma):
    lengths = [7, 1, 12, 4]
    _, _, rewards, mask = _episode_batch(lengths, 12, seed=1)
    g = backprop.discounted_returns(rewards, gamma, mask)
    assert g.shape == rewards.shape and g.dtype == np.float64
    for i, n in enumerate(lengths):
        np.testing.assert_allclose(g[i], _naive_returns(rewards[i], gamma, n), rtol=1e-12, atol=0)
        assert np.all(g[i, n:] == 0)  # masked steps are zero ...
    # ... and the junk rewards after each end did not leak: same as each episode alone.
    for i, n in enumerate(lengths):
        alone = backprop.discounted_returns(rewards[i, :n], gamma)
        np.testing.assert_allclose(g[i, :n], alone, rtol=1e-12, atol=0)


def test_returns_1d_and_dtype():
    r = np.ones(200, dtype=np.float32)
    g = backprop.discounted_returns(r, 0.99)
    assert g.dtype == np.float32 and g.shape == (200,)
    np.testing.assert_allclose(g[0], (1 - 0.99**200) / (1 - 0.99), rtol=1e-5)
    np.testing.assert_array_equal(backprop.discounted_returns([1, 1, 1], 1.0), [3.0, 2.0, 1.0])
    with pytest.raises(BadInput, match="gamma"):
        backprop.discounted_returns(r, 1.5)


# ---------------------------------------------------------------- forward --------------
def test_forward_matches_torch_module():
    torch.manual_seed(3)
    net = torch.nn.Sequential(
        torch.nn.Linear(4, 128), torch.nn.ReLU(), torch.nn.Linear(128, 2)
    ).double()
    params = {k: v.numpy() for k, v in net.state_dict().items()}
    assert tuple(params) == KEYS
    obs = np.random.default_rng(0).normal(size=(50, 4))
    cache = backprop.forward(params, obs)
    with torch.no_grad():
        ref = torch.softmax(net(torch.from_numpy(obs)), -1).numpy()
    np.testing.assert_allclose(cache["probs"], ref, rtol=1e-13, atol=1e-15)
    assert cache["z1"].shape == (50, 128) and cache["z2"].shape == (50, 2)


# ---------------------------------------------------------------- gradients ------------
def test_single_learner_matches_autograd():
    params = backprop.init_params(seed=5)
    obs, actions, rewards, _ = _episode_batch([60], 60, seed=2)
    returns = backprop.discounted_returns(rewards[0], 0.99)
    hand = backprop.reinforce_gradient(params, obs[0], actions[0], returns)
    auto = _torch_grad(params, obs[0], actions[0], returns)
    for k in KEYS:
        assert hand[k].shape == params[k].shape and hand[k].dtype == np.float64
        assert _rel(hand[k], auto[k]) <= 1e-10, k


def test_batch_of_learners_with_different_lengths_matches_autograd():
    lengths = [30, 5, 47, 1]
    t_pad = 47
    params = backprop.init_params(n=len(lengths), seed=6)
    obs, actions, rewards, mask = _episode_batch(lengths, t_pad, seed=3)
    returns = backprop.discounted_returns(rewards, 0.95, mask)
    returns_junk = np.where(mask, returns, 123.0)  # padded values must not matter
    hand = backprop.reinforce_gradient(params, obs, actions, returns_junk, mask)
    for i, n in enumerate(lengths):
        p_i = {k: params[k][i] for k in KEYS}
        auto = _torch_grad(p_i, obs[i, :n], actions[i, :n], returns[i, :n])
        for k in KEYS:
            assert _rel(hand[k][i], auto[k]) <= 1e-10, (i, k)


def test_float32_follows_dtype_and_is_close():
    params = backprop.init_params(n=2, seed=7, dtype=np.float32)
    obs, actions, rewards, mask = _episode_batch([20, 9], 20, seed=4, dtype=np.float32)
    returns = backprop.discounted_returns(rewards.astype(np.float32), 0.99, mask)
    g32 = backprop.reinforce_gradient(params, obs, actions, returns, mask)
    p64 = {k: v.astype(np.float64) for k, v in params.items()}
    g64 = backprop.reinforce_gradient(p64, obs.astype(np.float64), actions, returns, mask)
    for k in KEYS:
        assert g32[k].dtype == np.float32
        assert _rel(g32[k], g64[k]) < 1e-5


def test_batch_independence_bitwise():
    lengths = [200, 13, 77, 200, 1, 150]
    t_pad = 200
    n = len(lengths)
    for dtype in (np.float32, np.float64):
        params = backprop.init_params(n=n, seed=8, dtype=dtype)
        obs, actions, rewards, mask = _episode_batch(lengths, t_pad, seed=5, dtype=dtype)
        returns = backprop.discounted_returns(rewards.astype(dtype), 0.99, mask)
        batch = backprop.reinforce_gradient(params, obs, actions, returns, mask)
        for i in range(n):
            sl = slice(i, i + 1)
            alone = backprop.reinforce_gradient(
                {k: params[k][sl] for k in KEYS}, obs[sl], actions[sl], returns[sl], mask[sl]
            )
            unbatched = backprop.reinforce_gradient(
                {k: params[k][i] for k in KEYS}, obs[i], actions[i], returns[i], mask[i]
            )
            for k in KEYS:
                assert np.array_equal(batch[k][i], alone[k][0]), (dtype, i, k)
                assert np.array_equal(batch[k][i], unbatched[k]), (dtype, i, k)


def test_shape_errors():
    params = backprop.init_params(seed=0)
    with pytest.raises(ValueError, match="obs"):
        backprop.reinforce_gradient(params, np.zeros((5, 3)), np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match="actions"):
        backprop.reinforce_gradient(params, np.zeros((5, 4)), np.zeros(4), np.zeros(5))


# ---------------------------------------------------------------- gradcheck ------------
def test_run_gradcheck_ok():
    res = run_gradcheck(episodes=2, seed=1)
    assert res["ok"] is True
    assert res["n_params"] == 898
    assert set(res["params"]) == set(KEYS)
    assert res["max_rel_err_autograd"] <= 1e-12 and res["max_rel_err_compiled"] <= 1e-12
    assert res["max_rel_err_compiled_float32"] <= 1e-4
    assert res["max_rel_err_finite_diff"] < 1e-5
    text = format_table(res)
    assert "OK" in text and "0.weight" in text and "compiled" in text


def test_gradcheck_fails_when_a_gradient_is_wrong(monkeypatch):
    from cpreplicate.engine import compiled

    real = compiled.gradient
    monkeypatch.setattr(compiled, "gradient", lambda *a, **k: {key: 1.001 * v for key, v in real(*a, **k).items()})
    res = run_gradcheck(episodes=1, seed=0)
    assert res["ok"] is False and res["max_rel_err_compiled"] > 1e-4
    assert "FAIL" in format_table(res)


@pytest.mark.parametrize("kw, word", [({"episodes": 0}, "episodes"), ({"seed": -1}, "seed")])
def test_run_gradcheck_bad_input(kw, word):
    with pytest.raises(BadInput, match=word) as ei:
        run_gradcheck(**kw)
    assert "\n" not in str(ei.value)


# ---------------------------------------------------------------- errata ---------------
def test_errata_yaml_items_have_four_keys():
    items = yaml.safe_load((ROOT / "paper" / "errata.yaml").read_text())
    assert isinstance(items, list) and len(items) >= 2
    for item in items:
        assert set(item) >= {"where", "printed", "corrected", "why"}, item
        for key in ("where", "printed", "corrected", "why"):
            assert isinstance(item[key], str) and item[key].strip(), (item, key)
        assert item["printed"] != item["corrected"]
    wheres = " ".join(i["where"] for i in items)
    assert "Eq. 20" in wheres and "Algorithm 1" in wheres
