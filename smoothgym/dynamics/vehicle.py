"""Vehicle trajectory tracking: the LipsNet paper's section 4.2 bicycle model and references.

A 2-DOF lateral dynamic bicycle model at constant longitudinal speed ``u``, discretised with the
numerically stable scheme of Ge et al. (2021). Ground-frame state ``[y, phi, v, w]``: lateral
position, heading, lateral speed, yaw rate. The longitudinal position is the reference's,
``x = u t``: the model is lateral only. One step with steering ``delta`` (already clipped)::

    y'   = y + dt (u sin(phi) + v cos(phi))
    phi' = wrap_to_pi(phi + dt w)
    v'   = (m u v + dt (l_f k_f - l_r k_r) w - dt k_f delta u - dt m u^2 w) / (m u - dt (k_f + k_r))
    w'   = (I_z u w + dt (l_f k_f - l_r k_r) v - dt l_f k_f delta u)
           / (I_z u - dt (l_f^2 k_f + l_r^2 k_r))

References are functions of time (``x_ref = u t``): a sine, ``y_ref = 1.5 sin(2 pi t / 10)``, and
a double lane change (0 until 5 s, linear up to 3.5 m by 9 s, held until 14 s, linear back to 0
by 18 s). The reference heading is computed analytically, ``phi_ref = atan2(dy_ref/dt, u)``, with
the right derivative at the double lane's kinks (as the reference code's forward difference).

Every function works on Python floats, NumPy arrays (any batch shape) and torch tensors alike,
so the single env, the vector env and differentiable model-based methods share this code.

>>> round(reference_y(2.5, "sine"), 12), reference_y(7.0, "double_line")
(1.5, 1.75)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from smoothgym.dynamics._backend import namespace, wrap_to_pi

REFERENCES = ("sine", "double_line")

#: Sine reference: amplitude (m) and period (s).
SINE_AMPLITUDE, SINE_PERIOD = 1.5, 10.0
#: Double lane change: lane offset (m) and the four knot times (s).
LANE_OFFSET = 3.5
LANE_KNOTS = (5.0, 9.0, 14.0, 18.0)
LANE_VALUES = (0.0, LANE_OFFSET, LANE_OFFSET, 0.0)

TRACKING_LIMIT = 2.0  # |delta_rho| beyond this ends the episode (m)
CONSTRAINT_LIMIT = 0.1  # the safety constraint |delta_rho| < 0.1 (m)
TERMINATION_PENALTY = 100.0


@dataclass(frozen=True)
class VehicleParams:
    """Constants of the paper's bicycle model (SI units; cornering stiffnesses negative)."""

    k_f: float = -128915.5  # front cornering stiffness (N/rad)
    k_r: float = -85943.6  # rear cornering stiffness (N/rad)
    l_f: float = 1.06  # CG to front axle (m)
    l_r: float = 1.85  # CG to rear axle (m)
    m: float = 1412.0  # mass (kg)
    I_z: float = 1536.7  # yaw moment of inertia (kg m^2)
    u: float = 5.0  # constant longitudinal speed (m/s)
    dt: float = 0.1  # time step (s)
    max_steer: float = 0.4  # steering bound (rad)

    @cached_property
    def lateral_map(self) -> tuple[float, float, float, float, float, float]:
        """Coefficients of the (linear) speed update, ``v' = a_vv v + a_vw w + b_v delta`` and
        ``w' = a_wv v + a_ww w + b_w delta``, expanded from the Ge et al. (2021) formula."""
        u, dt = self.u, self.dt
        coupling = self.l_f * self.k_f - self.l_r * self.k_r
        den_v = self.m * u - dt * (self.k_f + self.k_r)
        den_w = self.I_z * u - dt * (self.l_f**2 * self.k_f + self.l_r**2 * self.k_r)
        return (
            self.m * u / den_v,  # a_vv
            dt * (coupling - self.m * u * u) / den_v,  # a_vw
            -dt * self.k_f * u / den_v,  # b_v
            dt * coupling / den_w,  # a_wv
            self.I_z * u / den_w,  # a_ww
            -dt * self.l_f * self.k_f * u / den_w,  # b_w
        )


PARAMS = VehicleParams()


def step(
    y: Any, phi: Any, v: Any, w: Any, delta: Any, p: VehicleParams = PARAMS
) -> tuple[Any, Any, Any, Any]:
    """One step of the bicycle model; ``delta`` must already be clipped to ``p.max_steer``."""
    xp = namespace(phi)  # the only operand passed to a function; the rest is arithmetic
    a_vv, a_vw, b_v, a_wv, a_ww, b_w = p.lateral_map
    sin_phi, cos_phi = xp.sincos(phi)
    y_next = y + p.dt * (p.u * sin_phi + v * cos_phi)
    phi_next = wrap_to_pi(phi + p.dt * w)
    v_next = a_vv * v + a_vw * w + b_v * delta
    w_next = a_wv * v + a_ww * w + b_w * delta
    return y_next, phi_next, v_next, w_next


def clip_steer(delta: Any, p: VehicleParams = PARAMS) -> Any:
    """Clip the steering angle to ``[-max_steer, max_steer]``."""
    return namespace(delta).clip(delta, -p.max_steer, p.max_steer)


def _check_reference(reference: str) -> None:
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")


def reference_y(t: Any, reference: str) -> Any:
    """Reference lateral position ``y_ref(t)`` (m)."""
    xp = namespace(t)
    if reference == "sine":
        return SINE_AMPLITUDE * xp.sin((2.0 * math.pi / SINE_PERIOD) * t)
    _check_reference(reference)
    return xp.interp(t, LANE_KNOTS, LANE_VALUES)


def reference_dy(t: Any, reference: str) -> Any:
    """Reference lateral speed ``dy_ref/dt`` (m/s); the right derivative at the lane's kinks."""
    xp = namespace(t)
    if reference == "sine":
        omega = 2.0 * math.pi / SINE_PERIOD
        return SINE_AMPLITUDE * omega * xp.cos(omega * t)
    _check_reference(reference)
    t1, t2, t3, t4 = LANE_KNOTS
    rising = xp.indicator((t >= t1) & (t < t2), t)
    falling = xp.indicator((t >= t3) & (t < t4), t)
    return (LANE_OFFSET / (t2 - t1)) * rising - (LANE_OFFSET / (t4 - t3)) * falling


def reference_heading(t: Any, reference: str, p: VehicleParams = PARAMS) -> Any:
    """Reference heading ``phi_ref(t) = atan2(dy_ref/dt, dx_ref/dt)`` with ``dx_ref/dt = u``."""
    dy = reference_dy(t, reference)
    return namespace(dy).atan2(dy, p.u + 0.0 * dy)


def tracking_errors(
    y: Any, phi: Any, t: Any, reference: str, y_ref: Any = None
) -> tuple[Any, Any]:
    """``(delta_rho, delta_alpha)``: lateral offset ``y - y_ref(t)`` and wrapped heading error.

    ``y_ref`` may pass an already computed ``reference_y(t, reference)``.
    """
    if y_ref is None:
        y_ref = reference_y(t, reference)
    return y - y_ref, wrap_to_pi(phi - reference_heading(t, reference))


def ground_state(
    delta_rho: Any, delta_alpha: Any, t: Any, reference: str
) -> tuple[Any, Any]:
    """Inverse of :func:`tracking_errors`: ground-frame ``(y, phi)`` for given errors at ``t``."""
    return (
        reference_y(t, reference) + delta_rho,
        wrap_to_pi(reference_heading(t, reference) + delta_alpha),
    )


def reward(delta_rho: Any, delta_alpha: Any, v: Any, w: Any, delta: Any) -> Any:
    """``-0.01 (4 drho^2 + 2 dalpha^2 + v^2 + w^2 + delta^2)``, before the step, clipped steer."""
    return -0.01 * (
        4.0 * delta_rho * delta_rho
        + 2.0 * delta_alpha * delta_alpha
        + v * v
        + w * w
        + delta * delta
    )


def terminated(delta_rho: Any, delta_alpha: Any) -> Any:
    """True where ``|delta_rho| > 2`` m or ``|delta_alpha| > pi``."""
    return (abs(delta_rho) > TRACKING_LIMIT) | (abs(delta_alpha) > math.pi)


def constraint(delta_rho: Any) -> Any:
    """Safety constraint ``g = |delta_rho| - 0.1``; feasible where ``g <= 0``."""
    return abs(delta_rho) - CONSTRAINT_LIMIT
