"""The cart-pole dynamics of the paper's Equations 21 and 22, and one explicit Euler step.

Every function is pure and works on Python floats or on numpy arrays of any shape
(broadcast element-wise), so the same code serves the controllers' one-step lookahead,
the batched training engine and the equivalence test against gymnasium.

Sign convention. The paper writes Eq. 21 with ``-F`` inside the bracket:

    theta_dd = (g sin(th) + cos(th) * (-F - m_p l th_d^2 sin(th)) / (m_c + m_p))
               / (l (4/3 - m_p cos^2(th) / (m_c + m_p)))

Gymnasium's ``CartPoleEnv.step`` computes ``temp = (force + m_p l th_d^2 sin) / M`` and
``theta_dd = (g sin - cos * temp) / (...)``. Expanding the paper's bracket shows the two
are the same expression when the paper's F equals gymnasium's ``force``: F = +10 N for
action 1 (push right, +x) and F = -10 N for action 0. So the mapping is the identity,
``F = force_for_action(a)``; the minus sign in Eq. 21 is part of the formula, not a
different convention (tests/task/test_physics.py checks this to 1e-12 against gymnasium).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# gymnasium.envs.classic_control.cartpole.CartPoleEnv's constants.
GRAVITY = 9.8
MASS_CART = 1.0
MASS_POLE = 0.1
TOTAL_MASS = MASS_CART + MASS_POLE
LENGTH = 0.5  # half the pole's length, as gymnasium (and the paper's l) use it
POLEMASS_LENGTH = MASS_POLE * LENGTH
FORCE_MAG = 10.0
TAU = 0.02
X_THRESHOLD = 2.4
THETA_THRESHOLD = 12 * 2 * math.pi / 360

ACTIONS = (0, 1)


def force_for_action(action: Any) -> Any:
    """Gymnasium's action -> the paper's F: action 1 pushes right (+10 N), 0 left (-10 N)."""
    return np.where(np.asarray(action) == 1, FORCE_MAG, -FORCE_MAG) if np.ndim(action) else (
        FORCE_MAG if action == 1 else -FORCE_MAG
    )


def accelerations(theta: Any, theta_dot: Any, force: Any) -> tuple[Any, Any]:
    """Equations 21 and 22: (theta_dd, x_dd), written in gymnasium's operation order so
    that the result is bit-for-bit what ``CartPoleEnv.step`` computes."""
    costheta = np.cos(theta)
    sintheta = np.sin(theta)
    temp = (force + POLEMASS_LENGTH * np.square(theta_dot) * sintheta) / TOTAL_MASS
    thetaacc = (GRAVITY * sintheta - costheta * temp) / (
        LENGTH * (4.0 / 3.0 - MASS_POLE * np.square(costheta) / TOTAL_MASS)
    )
    xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
    return thetaacc, xacc


def theta_acc(theta: Any, theta_dot: Any, force: Any) -> Any:
    """Equation 21: the pole's angular acceleration."""
    return accelerations(theta, theta_dot, force)[0]


def x_acc(theta: Any, theta_dot: Any, force: Any) -> Any:
    """Equation 22: the cart's acceleration (with Eq. 21's theta_dd substituted)."""
    return accelerations(theta, theta_dot, force)[1]


def euler_step(x: Any, x_dot: Any, theta: Any, theta_dot: Any, force: Any) -> tuple[Any, Any, Any, Any]:
    """One explicit Euler step of Eqs. 21-22 over tau = 0.02 s (gymnasium's "euler" mode)."""
    thetaacc, xacc = accelerations(theta, theta_dot, force)
    return (
        x + TAU * x_dot,
        x_dot + TAU * xacc,
        theta + TAU * theta_dot,
        theta_dot + TAU * thetaacc,
    )


def step_state(state: np.ndarray, action: Any) -> np.ndarray:
    """Next state for ``state`` of shape (..., 4) = (x, x_dot, theta, theta_dot)."""
    state = np.asarray(state, dtype=np.float64)
    nxt = euler_step(state[..., 0], state[..., 1], state[..., 2], state[..., 3], force_for_action(action))
    return np.stack(nxt, axis=-1)


def terminated(state: np.ndarray) -> Any:
    """Gymnasium's termination test: |x| > 2.4 or |theta| > 12 degrees."""
    state = np.asarray(state)
    x, theta = state[..., 0], state[..., 2]
    return (x < -X_THRESHOLD) | (x > X_THRESHOLD) | (theta < -THETA_THRESHOLD) | (theta > THETA_THRESHOLD)
