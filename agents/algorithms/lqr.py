"""The discounted LQR optimum of the double integrator (paper section 4.1, appendix E): the
reference every learned policy on that task is measured against.

The task is linear-quadratic: ``x' = A x + B a`` with the implicit-Euler matrices
``A = [[1, dt], [0, 1]]``, ``B = [[dt^2], [dt]]`` (:mod:`smoothgym.dynamics.double_integrator`),
reward ``-(x'Qx + a'Ra)`` with ``Q = diag(2, 1)``, ``R = 1``. With discount ``gamma`` the optimal
value is ``V*(x) = -x'Px`` for the ``P`` of the discounted Riccati equation, and the optimal
policy is ``a = -K x`` (about ``K = [1.1776, 1.6861]`` for ``gamma = 0.99``).

    >>> import numpy as np
    >>> np.round(lqr_gain(0.99), 4)
    array([[1.1776, 1.6861]])
    >>> LQR().act(np.array([1.0, 0.0]), {})  # doctest: +ELLIPSIS
    array([-1.1775...])
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smoothgym.dynamics import double_integrator as di

__all__ = ["LQR", "lqr_gain", "lqr_matrices", "lqr_value_matrix"]


def lqr_matrices(dt: float = di.DT) -> tuple[np.ndarray, ...]:
    """``(A, B, Q, R)`` of the double integrator discretised with step ``dt``."""
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[dt * dt], [dt]])
    return a, b, np.diag([di.Q1, di.Q2]), np.array([[di.R]])


def lqr_value_matrix(gamma: float = 0.99, dt: float = di.DT, tol: float = 1e-13,
                     max_iterations: int = 200_000) -> np.ndarray:
    """``P`` of the discounted LQR value ``V*(x) = -x'Px``, by Riccati value iteration
    ``P <- Q + g A'PA - g^2 A'PB (R + g B'PB)^-1 B'PA`` from ``P = 0`` to a fixed point."""
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma must be in (0, 1), got {gamma!r}")
    a, b, q, r = lqr_matrices(dt)
    p = np.zeros((2, 2))
    for _ in range(max_iterations):
        k = gamma * np.linalg.solve(r + gamma * b.T @ p @ b, b.T @ p @ a)
        p_next = q + gamma * a.T @ p @ a - gamma * a.T @ p @ b @ k
        if np.max(np.abs(p_next - p)) < tol * max(1.0, float(np.max(np.abs(p_next)))):
            return p_next
        p = p_next
    raise RuntimeError(f"the Riccati iteration did not converge in {max_iterations} steps")


def lqr_gain(gamma: float = 0.99, dt: float = di.DT) -> np.ndarray:
    """The discounted LQR gain ``K`` (shape ``(1, 2)``; the optimal policy is ``a = -K x``)."""
    a, b, _, r = lqr_matrices(dt)
    p = lqr_value_matrix(gamma, dt)
    return gamma * np.linalg.solve(r + gamma * b.T @ p @ b, b.T @ p @ a)


class LQR:
    """The LQR policy ``a = clip(-K x, -5, 5)`` as a controller of
    :func:`agents.runs.evaluate.evaluate_policy`; it acts on the observation it is given (a
    noisy one under observation noise, as the learned policies do). Batches work too."""

    def __init__(self, gamma: float = 0.99) -> None:
        self.gain = lqr_gain(gamma)

    def act(self, obs: np.ndarray, info: Any = None) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        return np.clip(-(x @ self.gain.T), -di.ACTION_BOUND, di.ACTION_BOUND)
