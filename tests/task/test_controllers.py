"""The hand-made controllers: their decision rules, the LQR design, and how they play."""

from __future__ import annotations

import numpy as np
import pytest

from cpreplicate.task import controllers
from cpreplicate.task import physics
from cpreplicate.stages.baseline import derive_env_seed, run_episodes
from cpreplicate.dataio.config import CONTROLLER_NAMES
from cpreplicate.errors import BadInput


def random_obs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    high = np.array([2.4, 2.0, physics.THETA_THRESHOLD, 3.0])
    return rng.uniform(-high, high, size=(n, 4)).astype(np.float32)  # gymnasium's obs dtype


def next_state(obs: np.ndarray, action: int) -> np.ndarray:
    return physics.step_state(np.asarray(obs, dtype=np.float64), action)


def test_registry_order_and_lookup() -> None:
    assert tuple(controllers.CONTROLLERS) == CONTROLLER_NAMES == ("paper", "pole-and-cart", "lqr")
    for name, fn in controllers.CONTROLLERS.items():
        assert controllers.get_controller(name) is fn


@pytest.mark.parametrize("bad", ["", "Paper", "pid", "lqr "])
def test_get_controller_rejects_unknown(bad) -> None:
    with pytest.raises(BadInput) as exc:
        controllers.get_controller(bad)
    assert str(exc.value) == f"unknown controller '{bad}'; allowed: paper, pole-and-cart, lqr"


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_actions_are_plain_ints(name) -> None:
    act = controllers.get_controller(name)
    for obs in random_obs(200, seed=1):
        a = act(obs)
        assert type(a) is int and a in (0, 1)


def test_paper_minimises_next_angular_velocity_magnitude() -> None:
    for obs in random_obs(2000, seed=2):
        w = {a: abs(next_state(obs, a)[3]) for a in (0, 1)}
        expected = 1 if w[1] < w[0] else 0
        assert controllers.paper(obs) == expected


def test_paper_tie_and_direction() -> None:
    assert controllers.paper(np.zeros(4, dtype=np.float32)) == 0  # exact tie -> push left
    # Pole rotating right (theta_dot > 0): pushing right decelerates it.
    assert controllers.paper(np.array([0.0, 0.0, 0.0, 0.1], dtype=np.float32)) == 1
    assert controllers.paper(np.array([0.0, 0.0, 0.0, -0.1], dtype=np.float32)) == 0
    # The paper's rule ignores the cart entirely.
    assert controllers.paper(np.array([2.3, 1.5, 0.0, 0.1], dtype=np.float32)) == 1


def test_pole_and_cart_minimises_its_stated_cost() -> None:
    w_v = 1.0 / physics.X_THRESHOLD**2
    w_w = 1.0 / physics.THETA_THRESHOLD**2
    assert (controllers.POLE_AND_CART_W_XDOT, controllers.POLE_AND_CART_W_THETADOT) == (w_v, w_w)
    for obs in random_obs(2000, seed=3):
        cost = {a: w_v * next_state(obs, a)[1] ** 2 + w_w * next_state(obs, a)[3] ** 2 for a in (0, 1)}
        assert controllers.pole_and_cart(obs) == (1 if cost[1] < cost[0] else 0)


def test_pole_and_cart_also_slows_the_cart() -> None:
    # Pole upright and still, cart moving fast: only the cart term matters -> push against it.
    assert controllers.pole_and_cart(np.array([0.0, 1.5, 0.0, 0.0], dtype=np.float32)) == 0
    assert controllers.pole_and_cart(np.array([0.0, -1.5, 0.0, 0.0], dtype=np.float32)) == 1
    # ...which the paper's rule does not do (tie there -> 0 both ways).
    assert controllers.paper(np.array([0.0, -1.5, 0.0, 0.0], dtype=np.float32)) == 0
    # The pole dominates when it moves: weight ratio (2.4 / 0.2094)^2 ~ 131.
    assert controllers.pole_and_cart(np.array([0.0, 1.0, 0.0, 0.2], dtype=np.float32)) == 1
    obs = random_obs(2000, seed=4)
    disagree = sum(controllers.paper(o) != controllers.pole_and_cart(o) for o in obs)
    assert 0 < disagree < len(obs) // 2


def test_linearisation_matches_analytic_jacobian() -> None:
    A, B = controllers.linearise()
    g, m_p, l, M = physics.GRAVITY, physics.MASS_POLE, physics.LENGTH, physics.TOTAL_MASS
    denom = l * (4.0 / 3.0 - m_p / M)
    a_th = g / denom  # d theta_dd / d theta at upright
    b_th = -1.0 / (M * denom)  # d theta_dd / d F
    A_exact = np.array(
        [[0, 1, 0, 0], [0, 0, -m_p * l * a_th / M, 0], [0, 0, 0, 1], [0, 0, a_th, 0]], dtype=np.float64
    )
    B_exact = np.array([[0], [1.0 / M - m_p * l * b_th / M], [0], [b_th]])
    np.testing.assert_allclose(A, A_exact, atol=1e-8)
    np.testing.assert_allclose(B, B_exact, atol=1e-8)


def test_lqr_gain_solves_riccati_and_stabilises() -> None:
    A, B = controllers.linearise()
    A_d, B_d = np.eye(4) + physics.TAU * A, physics.TAU * B
    Q, R = controllers.LQR_Q, controllers.LQR_R
    P = controllers.solve_dare(A_d, B_d, Q, R)
    residual = Q + A_d.T @ P @ A_d - A_d.T @ P @ B_d @ np.linalg.solve(R + B_d.T @ P @ B_d, B_d.T @ P @ A_d) - P
    assert np.max(np.abs(residual)) < 1e-6 * np.max(np.abs(P))
    assert np.all(np.linalg.eigvalsh(P) > 0)
    K = controllers.lqr_gain()
    assert K.shape == (1, 4) and np.all(np.isfinite(K))
    np.testing.assert_allclose(K, np.linalg.solve(R + B_d.T @ P @ B_d, B_d.T @ P @ A_d))
    assert np.max(np.abs(np.linalg.eigvals(A_d - B_d @ K))) < 1.0
    # Tilted right -> push right; the cart-position gain has the same sign (non-minimum phase).
    assert K[0, 2] < 0 and K[0, 3] < 0 and K[0, 0] < 0
    assert controllers.lqr_gain() is K  # computed once


def test_lqr_action_is_sign_of_force() -> None:
    K = controllers.lqr_gain()[0]
    for obs in random_obs(500, seed=5):
        assert controllers.lqr(obs) == (1 if -K @ obs.astype(np.float64) > 0 else 0)
    assert controllers.lqr(np.zeros(4, dtype=np.float32)) == 0


def test_lqr_balances_full_episodes() -> None:
    seeds = [derive_env_seed(s, i) for s in range(5) for i in range(4)]
    assert run_episodes(controllers.lqr, seeds) == [200] * len(seeds)


def test_pole_and_cart_plays_like_a_physics_baseline() -> None:
    returns = run_episodes(controllers.pole_and_cart, [derive_env_seed(0, i) for i in range(30)])
    assert 150 <= np.mean(returns) < 200
    assert min(returns) >= 100
