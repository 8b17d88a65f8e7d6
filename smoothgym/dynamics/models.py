"""Differentiable models of the SmoothGym envs on torch: what model-based methods roll out.

A model works on a batch of *model states*, a ``(B, state_dim)`` float tensor:

* double integrator: ``[x1, x2]``;
* vehicle tracking: the ground state and the reference time, ``[y, phi, v, omega, t]``.

and offers

* :meth:`observe` - the clean observation the env would return for a state (for the vehicle
  the tracking errors and the preview window ``y - y_ref(t + i dt)``, rebuilt from the
  reference trajectory on torch);
* :meth:`step` - one env step for env-unit actions ``(B, act_dim)``: the next state, the reward
  (from the state before the step and the clipped action, with the env's termination penalty),
  ``terminated`` (as 0/1 floats) and the safety constraint ``g`` of the state *before* the step
  (feasible where ``g <= 0``; ``None`` for envs without one);
* :meth:`state_from_env` - the clean model state of an env step from its observation and info
  (the vehicle's ``info["ground_state"]`` and ``info["t"]``; the double integrator's clean
  observation, ``info["clean_obs"]`` under observation noise).

Everything is the code of :mod:`smoothgym.dynamics` (shared with the envs), so a model and its
env agree to float precision; gradients flow from rewards and states to actions and states.
torch is imported only when a model is used. An env class names its model with a
``dynamics_model()`` method (this module knows no env); :func:`model_for_env` calls it on a
wrapped env, and any object with these methods (:class:`DynamicsModel`) can stand in for one.

    >>> import torch
    >>> from smoothgym.dynamics.models import DoubleIntegratorModel
    >>> m = DoubleIntegratorModel()
    >>> out = m.step(torch.tensor([[1.0, 0.0]]), torch.tensor([[2.0]]))
    >>> out.next_state.tolist(), out.reward.tolist()
    ([[1.0049999952316284, 0.10000000149011612]], [-6.0])
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np

from smoothgym.dynamics import double_integrator as di
from smoothgym.dynamics import vehicle as veh

__all__ = [
    "DoubleIntegratorModel",
    "DynamicsModel",
    "ModelStep",
    "VehicleTrackingModel",
    "model_for_env",
]


class ModelStep(NamedTuple):
    """One model step for a batch: tensors of shape ``(B, state_dim)`` and ``(B,)``."""

    next_state: Any
    reward: Any
    terminated: Any  # 1.0 where the step ends the episode, else 0.0
    constraint: Any  # g of the state before the step (<= 0 feasible), or None


class DynamicsModel(Protocol):
    """What model-based methods need of a model (:class:`DoubleIntegratorModel`, ...)."""

    state_dim: int
    obs_dim: int
    act_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    has_constraint: bool

    def observe(self, state: Any) -> Any: ...

    def step(self, state: Any, action: Any, clip: bool = True) -> ModelStep: ...

    def state_from_env(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray: ...


class DoubleIntegratorModel:
    """The paper's section 4.1 double integrator (see :mod:`smoothgym.dynamics.double_integrator`).

    State = observation = ``[x1, x2]``; actions in force units, clipped to ``[-5, 5]``.
    """

    state_dim = 2
    obs_dim = 2
    act_dim = 1
    action_low = (-di.ACTION_BOUND,)
    action_high = (di.ACTION_BOUND,)
    has_constraint = False

    def observe(self, state: Any) -> Any:
        """The clean observation: the state itself."""
        return state

    def step(self, state: Any, action: Any, clip: bool = True) -> ModelStep:
        """One step from ``state`` (B, 2) under ``action`` (B, 1) in force units, clipped to
        the bounds unless ``clip=False`` (the action then acts and is penalised as given)."""
        import torch

        x1, x2 = state[:, 0], state[:, 1]
        a = di.clip_action(action[:, 0]) if clip else action[:, 0]
        reward = di.reward(x1, x2, a)
        n1, n2 = di.step(x1, x2, a)
        terminated = di.terminated(n1, n2).to(state.dtype)
        reward = reward - di.TERMINATION_PENALTY * terminated
        return ModelStep(torch.stack((n1, n2), dim=1), reward, terminated, None)

    def state_from_env(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        """The clean state: ``info["clean_obs"]`` under observation noise, else ``obs``."""
        return np.asarray(info.get("clean_obs", obs), dtype=np.float64).reshape(2)

    def __repr__(self) -> str:
        return "DoubleIntegratorModel()"


class VehicleTrackingModel:
    """The paper's section 4.2 tracking task (see :mod:`smoothgym.dynamics.vehicle`).

    Model state ``[y, phi, v, omega, t]`` (ground frame and reference time); the observation is
    the env's: ``[delta_rho, delta_alpha, u, v, omega, y - y_ref(t + dt), ...,
    y - y_ref(t + preview dt)]``. Steering is clipped to ``[-0.4, 0.4]`` rad. The constraint is
    ``|delta_rho| - 0.1`` of the state before the step (the original model's convention).
    """

    state_dim = 5
    act_dim = 1
    has_constraint = True

    def __init__(
        self, reference: str = "sine", preview: int = 10, params: veh.VehicleParams = veh.PARAMS
    ) -> None:
        if reference not in veh.REFERENCES:
            raise ValueError(f"reference must be one of {veh.REFERENCES}, got {reference!r}")
        if isinstance(preview, bool) or not isinstance(preview, int) or preview < 0:
            raise ValueError(f"preview must be a non-negative integer, got {preview!r}")
        self.reference, self.preview, self.params = reference, preview, params
        self.obs_dim = 5 + preview
        self.action_low = (-params.max_steer,)
        self.action_high = (params.max_steer,)

    def observe(self, state: Any) -> Any:
        import torch

        y, phi, v, w, t = state.unbind(dim=1)
        drho, dalpha = veh.tracking_errors(y, phi, t, self.reference)
        parts = [drho, dalpha, torch.full_like(y, self.params.u), v, w]
        if self.preview:
            offsets = self.params.dt * torch.arange(1, self.preview + 1, dtype=state.dtype)
            ahead = veh.reference_y(t[:, None] + offsets, self.reference)
            return torch.cat((torch.stack(parts, dim=1), y[:, None] - ahead), dim=1)
        return torch.stack(parts, dim=1)

    def constraint(self, state: Any) -> Any:
        """``g = |delta_rho| - 0.1`` of each state, shape (B,) (feasible where <= 0)."""
        drho, _ = veh.tracking_errors(state[:, 0], state[:, 1], state[:, 4], self.reference)
        return veh.constraint(drho)

    def step(self, state: Any, action: Any, clip: bool = True) -> ModelStep:
        """One step from ``state`` (B, 5) under the steering ``action`` (B, 1) in radians,
        clipped to the bounds unless ``clip=False`` (as the original's published model, which
        applies and penalises the steering as given)."""
        import torch

        p = self.params
        y, phi, v, w, t = state.unbind(dim=1)
        delta = veh.clip_steer(action[:, 0], p) if clip else action[:, 0]
        drho, dalpha = veh.tracking_errors(y, phi, t, self.reference)
        reward = veh.reward(drho, dalpha, v, w, delta)
        g = veh.constraint(drho)
        y1, phi1, v1, w1 = veh.step(y, phi, v, w, delta, p)
        t1 = t + p.dt
        drho1, dalpha1 = veh.tracking_errors(y1, phi1, t1, self.reference)
        terminated = veh.terminated(drho1, dalpha1).to(state.dtype)
        reward = reward - veh.TERMINATION_PENALTY * terminated
        return ModelStep(torch.stack((y1, phi1, v1, w1, t1), dim=1), reward, terminated, g)

    def state_from_env(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        """``[*info["ground_state"], info["t"]]`` (clean whatever the observation noise)."""
        try:
            ground, t = info["ground_state"], info["t"]
        except KeyError as exc:
            raise ValueError(f"the vehicle model needs info[{exc}] from the env") from None
        return np.append(np.asarray(ground, dtype=np.float64).reshape(4), float(t))

    def __repr__(self) -> str:
        return f"VehicleTrackingModel(reference={self.reference!r}, preview={self.preview})"


def model_for_env(env: Any) -> DynamicsModel:
    """The differentiable model of a (wrapped) env: its class's ``dynamics_model()``.

    SmoothGym's double integrator and vehicle envs (single and native vector) name their model
    that way; a ValueError for an env without one.
    """
    base = getattr(env, "unwrapped", env)
    make_model = getattr(base, "dynamics_model", None)
    if not callable(make_model):
        raise ValueError(
            f"no differentiable model for {type(base).__name__} (its class defines no "
            "dynamics_model()); model-based agents run on SmoothGym/DoubleIntegrator-v0, "
            "SmoothGym/VehicleSine-v0 and SmoothGym/VehicleDoubleLine-v0"
        )
    return make_model()
