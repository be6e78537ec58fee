"""physics.py against gymnasium's CartPoleEnv.step and against Eqs. 21/22 as printed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from hypothesis import given, settings
from hypothesis import strategies as st

from cpreplicate.task import physics

TOL = 1e-12

# Ranges well beyond anything an episode reaches (termination at |x| 2.4, |theta| 0.21).
xs = st.floats(-5.0, 5.0, allow_nan=False)
x_dots = st.floats(-10.0, 10.0, allow_nan=False)
thetas = st.floats(-math.pi, math.pi, allow_nan=False)
theta_dots = st.floats(-15.0, 15.0, allow_nan=False)
actions = st.sampled_from([0, 1])


@pytest.fixture(scope="module")
def env() -> CartPoleEnv:
    e = CartPoleEnv()
    e.reset(seed=0)
    return e


def gym_step(env: CartPoleEnv, state: np.ndarray, action: int) -> tuple[np.ndarray, bool]:
    env.reset(seed=0)  # clears steps_beyond_terminated
    env.state = np.array(state, dtype=np.float64)
    _, _, terminated, _, _ = env.step(action)
    return np.array(env.state, dtype=np.float64), terminated


def random_states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    high = np.array([5.0, 10.0, math.pi, 15.0])
    return rng.uniform(-high, high, size=(n, 4))


def test_constants_match_gymnasium() -> None:
    e = CartPoleEnv()
    assert physics.GRAVITY == e.gravity
    assert physics.MASS_CART == e.masscart
    assert physics.MASS_POLE == e.masspole
    assert physics.TOTAL_MASS == e.total_mass
    assert physics.LENGTH == e.length
    assert physics.POLEMASS_LENGTH == e.polemass_length
    assert physics.FORCE_MAG == e.force_mag
    assert physics.TAU == e.tau
    assert physics.X_THRESHOLD == e.x_threshold
    assert physics.THETA_THRESHOLD == e.theta_threshold_radians
    assert e.kinematics_integrator == "euler"


def test_force_for_action() -> None:
    assert physics.force_for_action(1) == 10.0
    assert physics.force_for_action(0) == -10.0
    np.testing.assert_array_equal(physics.force_for_action(np.array([0, 1, 1])), [-10.0, 10.0, 10.0])


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, database=None)
@given(x=xs, x_dot=x_dots, theta=thetas, theta_dot=theta_dots, action=actions)
def test_step_state_equals_gymnasium_property(env, x, x_dot, theta, theta_dot, action) -> None:
    state = np.array([x, x_dot, theta, theta_dot])
    expected, term = gym_step(env, state, action)
    got = physics.step_state(state, action)
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)
    got_tuple = physics.euler_step(x, x_dot, theta, theta_dot, physics.force_for_action(action))
    np.testing.assert_allclose(np.array(got_tuple, dtype=np.float64), expected, rtol=0, atol=TOL)
    assert bool(physics.terminated(got)) == term


@pytest.mark.parametrize("action", [0, 1])
def test_step_state_batch_equals_gymnasium_loop(env, action) -> None:
    states = random_states(3000, seed=100 + action)
    got = physics.step_state(states, action)  # one vectorised call
    assert got.shape == states.shape
    expected = np.empty_like(states)
    term = np.empty(len(states), dtype=bool)
    for k, s in enumerate(states):
        expected[k], term[k] = gym_step(env, s, action)
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)
    np.testing.assert_array_equal(physics.terminated(got), term)


def test_step_state_batch_mixed_actions(env) -> None:
    states = random_states(2000, seed=7)
    acts = np.random.default_rng(8).integers(0, 2, size=len(states))
    got = physics.step_state(states, acts)
    expected = np.array([gym_step(env, s, int(a))[0] for s, a in zip(states, acts)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)


def paper_eq21(theta, theta_dot, F):
    """Eq. 21 exactly as printed in the paper."""
    g, m_c, m_p, l = physics.GRAVITY, physics.MASS_CART, physics.MASS_POLE, physics.LENGTH
    return (g * np.sin(theta) + np.cos(theta) * ((-F - m_p * l * theta_dot**2 * np.sin(theta)) / (m_c + m_p))) / (
        l * (4.0 / 3.0 - m_p * np.cos(theta) ** 2 / (m_c + m_p))
    )


def paper_eq22(theta, theta_dot, F, theta_dd):
    """Eq. 22 exactly as printed in the paper."""
    m_c, m_p, l = physics.MASS_CART, physics.MASS_POLE, physics.LENGTH
    return (F + m_p * l * (theta_dot**2 * np.sin(theta) - theta_dd * np.cos(theta))) / (m_c + m_p)


@pytest.mark.parametrize("action", [0, 1])
def test_accelerations_match_paper_equations_as_printed(action) -> None:
    states = random_states(5000, seed=200 + action)
    theta, theta_dot = states[:, 2], states[:, 3]
    F = physics.force_for_action(action)  # the paper's F equals gymnasium's force
    th_dd = physics.theta_acc(theta, theta_dot, F)
    np.testing.assert_allclose(th_dd, paper_eq21(theta, theta_dot, F), rtol=TOL, atol=TOL)
    np.testing.assert_allclose(
        physics.x_acc(theta, theta_dot, F), paper_eq22(theta, theta_dot, F, paper_eq21(theta, theta_dot, F)),
        rtol=TOL, atol=TOL,
    )


@settings(max_examples=500, deadline=None, database=None)
@given(theta=thetas, theta_dot=theta_dots, action=actions)
def test_accelerations_match_paper_equations_property(theta, theta_dot, action) -> None:
    F = physics.force_for_action(action)
    th_dd = paper_eq21(theta, theta_dot, F)
    assert physics.theta_acc(theta, theta_dot, F) == pytest.approx(th_dd, rel=TOL, abs=TOL)
    assert physics.x_acc(theta, theta_dot, F) == pytest.approx(paper_eq22(theta, theta_dot, F, th_dd), rel=TOL, abs=TOL)


def test_push_right_accelerates_cart_right_and_pole_left() -> None:
    # Upright at rest: +10 N moves the cart towards +x and tips the pole towards -theta.
    assert physics.x_acc(0.0, 0.0, 10.0) > 0
    assert physics.theta_acc(0.0, 0.0, 10.0) < 0


def test_cartpole_task_constants_match_gymnasium_registry():
    import gymnasium

    from cpreplicate.task import cartpole

    spec = gymnasium.spec(cartpole.ENV_ID)
    assert spec.max_episode_steps == cartpole.MAX_STEPS
    assert spec.reward_threshold == cartpole.SOLVE_THRESHOLD
