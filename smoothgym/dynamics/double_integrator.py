"""Double integrator: the LipsNet paper's section 4.1 linear-quadratic task.

State ``[x1, x2]`` (position, velocity), control ``a`` (force), ``dt = 0.05``.
Continuous dynamics ``x' = A x + B a`` with ``A = [[0, 1], [0, 0]]``, ``B = [[0], [1]]``,
discretised by implicit Euler, ``x_next = (I - A dt)^-1 (x + B a dt)``. ``A`` is nilpotent, so the
inverse is ``I + A dt`` and the update is exactly::

    x1_next = x1 + dt * x2 + dt**2 * a
    x2_next = x2 + dt * a

Every function takes the state components and action as separate arguments, each a Python float,
a NumPy array (batched over any leading shape) or a torch tensor, and returns the same kind, so the
single env, the vector env and model-based (differentiable) methods share this code.

>>> step(1.0, 0.0, 2.0)
(1.005, 0.1)
>>> reward(1.0, 0.0, 2.0)
-6.0
"""

from __future__ import annotations

from typing import Any

from smoothgym.dynamics._backend import namespace

DT = 0.05
ACTION_BOUND = 5.0
STATE_BOUND = 20.0
TERMINATION_PENALTY = 100.0
#: Weights of the quadratic cost: Q = diag(Q1, Q2), R.
Q1, Q2, R = 2.0, 1.0, 1.0


def step(x1: Any, x2: Any, action: Any, dt: float = DT) -> tuple[Any, Any]:
    """One implicit-Euler step; ``action`` must already be clipped (see :func:`clip_action`)."""
    return x1 + dt * x2 + dt * dt * action, x2 + dt * action


def clip_action(action: Any, bound: float = ACTION_BOUND) -> Any:
    """Clip the force to ``[-bound, bound]`` (the env does this before :func:`step`)."""
    return namespace(action).clip(action, -bound, bound)


def reward(x1: Any, x2: Any, action: Any) -> Any:
    """``-(2 x1^2 + x2^2 + a^2)`` from the state before the step and the clipped action."""
    return -(Q1 * x1 * x1 + Q2 * x2 * x2 + R * action * action)


def terminated(x1: Any, x2: Any, bound: float = STATE_BOUND) -> Any:
    """True where a state component has left ``[-bound, bound]``."""
    return (abs(x1) > bound) | (abs(x2) > bound)
