"""Hand-made cart-pole controllers: the paper's physics baseline and two stronger ones.

Each controller is a plain function ``obs -> action`` where ``obs`` is gymnasium's
observation ``(x, x_dot, theta, theta_dot)`` (shape (4,)) and the action is the int 0
(push left, F = -10 N) or 1 (push right, F = +10 N); see ``physics.force_for_action``.

* ``paper``: the paper's Section 3.1 rule. One Euler step of Eq. 21 for each force; do the
  one whose next angular velocity is smaller in magnitude.
* ``pole-and-cart``: the benchmark the paper's conclusion asks for: one Euler step of
  Eqs. 21 and 22 for each force, scored by a quadratic cost on the next pole angular
  velocity *and* the next cart velocity.
* ``lqr``: a linear-quadratic regulator on the dynamics linearised about upright, with
  its continuous force snapped to the nearer allowed force (+10 or -10 N).
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np

from cpreplicate.task import physics
from cpreplicate.dataio.config import CONTROLLER_NAMES
from cpreplicate.errors import BadInput

Controller = Callable[[np.ndarray], int]

_LEFT = -physics.FORCE_MAG
_RIGHT = physics.FORCE_MAG


def _next_velocities(obs: np.ndarray, force: float) -> tuple[float, float]:
    """(x_dot, theta_dot) after one Euler step of Eqs. 21-22 with ``force``."""
    x, x_dot, theta, theta_dot = (float(v) for v in obs)
    _, nx_dot, _, ntheta_dot = physics.euler_step(x, x_dot, theta, theta_dot, force)
    return float(nx_dot), float(ntheta_dot)


def paper(obs: np.ndarray) -> int:
    """The paper's physics baseline (Section 3.1; published 193.17 +- 12.90 on CartPole-v0).

    For F = -10 N (action 0) and F = +10 N (action 1), integrate Eq. 21 over one Euler step
    (``physics.euler_step``, tau = 0.02 s) and take the action whose next angular velocity
    has the smaller magnitude. Ties (equal magnitudes, which needs an exactly symmetric
    state) go to action 0 (push left)."""
    _, w_left = _next_velocities(obs, _LEFT)
    _, w_right = _next_velocities(obs, _RIGHT)
    return 1 if abs(w_right) < abs(w_left) else 0


# Weights of the pole-and-cart cost; see `pole_and_cart`'s docstring for the reason.
POLE_AND_CART_W_XDOT = 1.0 / physics.X_THRESHOLD**2
POLE_AND_CART_W_THETADOT = 1.0 / physics.THETA_THRESHOLD**2


def pole_and_cart(obs: np.ndarray) -> int:
    """One-step lookahead on Eqs. 21 and 22 minimising a cost on both velocities.

    For each force, one Euler step gives the next state s'; the cost is

        c(s') = x_dot'^2 / 2.4^2 + theta_dot'^2 / theta_max^2      (theta_max = 12 deg)

    and the cheaper action is taken (ties -> action 0, push left).

    Why these weights: each velocity is scaled by the rate that would carry its coordinate
    from 0 to its termination bound (|x| = 2.4 m, |theta| = 12 deg) in a common time T, i.e.
    weight 1 / (bound / T)^2. T multiplies both weights equally and so cannot change which
    action is cheaper; it is dropped. The result is a weight ratio theta_dot : x_dot of
    (2.4 / 0.2094)^2 ~ 131, fixed by the termination bounds alone (not tuned on any seeds).

    Angle and position are left out on purpose: with the explicit Euler step the next
    x' = x + tau x_dot and theta' = theta + tau theta_dot do not depend on the force, so
    any cost on them adds the same amount to both actions and never changes the choice."""
    v_left, w_left = _next_velocities(obs, _LEFT)
    v_right, w_right = _next_velocities(obs, _RIGHT)
    c_left = POLE_AND_CART_W_XDOT * v_left**2 + POLE_AND_CART_W_THETADOT * w_left**2
    c_right = POLE_AND_CART_W_XDOT * v_right**2 + POLE_AND_CART_W_THETADOT * w_right**2
    return 1 if c_right < c_left else 0


# --- LQR --------------------------------------------------------------------------------

# Bryson's rule: each state weight is 1 / (largest acceptable value)^2 and the input weight
# 1 / (largest force)^2. Positions use the termination bounds; velocities use the rate that
# covers that bound in LQR_VELOCITY_TIME seconds.
LQR_VELOCITY_TIME = 1.0
LQR_Q = np.diag(
    [
        1.0 / physics.X_THRESHOLD**2,
        1.0 / (physics.X_THRESHOLD / LQR_VELOCITY_TIME) ** 2,
        1.0 / physics.THETA_THRESHOLD**2,
        1.0 / (physics.THETA_THRESHOLD / LQR_VELOCITY_TIME) ** 2,
    ]
)
LQR_R = np.array([[1.0 / physics.FORCE_MAG**2]])


def _derivatives(s: np.ndarray, force: float) -> np.ndarray:
    """Continuous-time ds/dt = (x_dot, x_dd, theta_dot, theta_dd) from Eqs. 21-22."""
    x, x_dot, theta, theta_dot = s
    thetaacc, xacc = physics.accelerations(theta, theta_dot, force)
    return np.array([x_dot, xacc, theta_dot, thetaacc], dtype=np.float64)


def linearise(eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Continuous A (4x4), B (4x1) of Eqs. 21-22 about upright rest (s = 0, F = 0), by
    central differences of ``physics.accelerations`` (the model is smooth,
    so the O(eps^2) error is ~1e-12)."""
    s0 = np.zeros(4)
    A = np.zeros((4, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        A[:, j] = (_derivatives(s0 + d, 0.0) - _derivatives(s0 - d, 0.0)) / (2 * eps)
    B = ((_derivatives(s0, eps) - _derivatives(s0, -eps)) / (2 * eps)).reshape(4, 1)
    return A, B


def solve_dare(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-12, max_iter: int = 200_000
) -> np.ndarray:
    """Discrete algebraic Riccati equation by fixed-point (value) iteration, numpy only.

    From P = Q, repeat K = (R + B'PB)^-1 B'PA and the Joseph-form update

        P <- Q + K'RK + (A - BK)' P (A - BK),   symmetrised,

    until the largest change is below ``tol`` relative to max|P|. (Algebraically this is
    P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA, but that textbook form loses positive
    definiteness in floating point on this badly conditioned system and diverges; the
    Joseph form is a sum of positive semi-definite terms and converges, ~1000 iterations.)"""
    P = Q.copy()
    for _ in range(max_iter):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        A_cl = A - B @ K
        P_next = Q + K.T @ R @ K + A_cl.T @ P @ A_cl
        P_next = 0.5 * (P_next + P_next.T)
        if np.max(np.abs(P_next - P)) <= tol * max(1.0, np.max(np.abs(P_next))):
            return P_next
        P = P_next
    raise RuntimeError("discrete Riccati iteration did not converge")


@functools.lru_cache(maxsize=1)
def lqr_gain() -> np.ndarray:
    """The LQR gain K (shape (1, 4)); u = -K s is the optimal continuous force.

    Model: Eqs. 21-22 linearised about upright (``linearise``), discretised with the same
    explicit Euler step the environment takes: A_d = I + tau A, B_d = tau B (tau = 0.02 s).
    Weights (Bryson's rule, ``LQR_Q`` / ``LQR_R``): Q = diag(1/2.4^2, 1/2.4^2,
    1/theta_max^2, 1/theta_max^2) in SI units (positions at their termination bounds,
    velocities at the rate that reaches those bounds in 1 s), R = 1/10^2 (the largest
    force). They make every term dimensionless and of order one at the edge of the
    allowed region, so neither the cart nor the pole dominates by choice of units."""
    A, B = linearise()
    A_d = np.eye(4) + physics.TAU * A
    B_d = physics.TAU * B
    P = solve_dare(A_d, B_d, LQR_Q, LQR_R)
    return np.linalg.solve(LQR_R + B_d.T @ P @ B_d, B_d.T @ P @ A_d)


def lqr(obs: np.ndarray) -> int:
    """LQR (see ``lqr_gain``): u = -K s snapped to the nearer allowed force, i.e. push right
    (action 1) iff u > 0, else push left (u == 0 -> action 0)."""
    u = -float(lqr_gain()[0] @ np.asarray(obs, dtype=np.float64))
    return 1 if u > 0 else 0


CONTROLLERS: dict[str, Controller] = {
    "paper": paper,
    "pole-and-cart": pole_and_cart,
    "lqr": lqr,
}
assert tuple(CONTROLLERS) == CONTROLLER_NAMES


def get_controller(name: str) -> Controller:
    """The controller called ``name``; BadInput for an unknown name."""
    try:
        return CONTROLLERS[name]
    except (KeyError, TypeError):
        raise BadInput(f"unknown controller '{name}'; allowed: {', '.join(CONTROLLER_NAMES)}") from None
