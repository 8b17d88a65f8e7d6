"""Model predictive control on the SmoothGym torch models: the paper's section 4.2 reference.

At every step, from the true state (the paper's MPC saw no observation noise), solve

    min over delta_0..delta_{H-1} in [-0.4, 0.4]:
        - sum_{k<H} r(x_k, delta_k) + w * sum_{k=1..H} relu(g(x_k))^2

on the same differentiable model the learning agents use (:mod:`smoothgym.dynamics.models`),
with horizon H = 10 (the paper's "prediction step in MPC is 10"), and apply delta_0. The
constraint ``g = |delta_rho| - 0.1 <= 0`` enters as a quadratic penalty (weight ``w``). The
steering is parametrised as ``0.4 tanh(z)`` (inside the bounds by construction), and z is
found by L-BFGS with a strong-Wolfe line search, warm-started from the previous solution
shifted by one step. ``benchmarks/mpc_vehicle.py`` measures how close this gets to optimal
(against a much longer solve from several starts) and its constraint satisfaction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from smoothgym import validation


@dataclass
class MPCConfig:
    """MPC settings; ``horizon`` 10 is the paper's."""

    horizon: int = 10
    iterations: int = 30  # L-BFGS iterations per control step
    constraint_weight: float = 10.0  # w of the relu(g)^2 penalty (rewards are 0.01-scaled)
    warm_start: bool = True

    def __post_init__(self) -> None:
        self.horizon = validation.positive_int(self.horizon, "horizon")
        self.iterations = validation.positive_int(self.iterations, "iterations")
        self.constraint_weight = validation.nonnegative_real(self.constraint_weight,
                                                             "constraint_weight")
        self.warm_start = validation.boolean(self.warm_start, "warm_start")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class MPC:
    """Receding-horizon control of a model with one action dimension and a constraint.

    ``mpc.act(state)`` takes the clean model state (``model.state_from_env(obs, info)``) and
    returns the action in the env's units; ``mpc.reset()`` forgets the warm start.
    """

    def __init__(self, model: Any, config: MPCConfig | None = None) -> None:
        self.model = model
        self.config = config if config is not None else MPCConfig()
        if not isinstance(self.config, MPCConfig):
            raise TypeError(f"config must be an MPCConfig, got {type(self.config).__name__}")
        if not callable(getattr(model, "constraint", None)):
            raise ValueError(f"MPC needs a model with a constraint(state) method, got {model!r}")
        if model.act_dim != 1:
            raise ValueError(f"MPC here handles one action dimension, the model has "
                             f"{model.act_dim}")
        self.bound = float(model.action_high[0])
        self._z: torch.Tensor | None = None
        self.last_cost = float("nan")

    def reset(self) -> None:
        self._z = None

    def cost(self, state: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Horizon cost of plans ``z`` (B, H) from states (B, state_dim), summed over B.

        The problems are independent, so minimising the sum solves each of them.
        """
        w = self.config.constraint_weight
        x = state
        total = torch.zeros((), dtype=state.dtype)
        for k in range(z.shape[1]):
            out = self.model.step(x, (self.bound * torch.tanh(z[:, k])).unsqueeze(1))
            x = out.next_state
            total = total - out.reward.sum()
            if w > 0:  # the constraint of the state this step reaches
                total = total + w * torch.relu(self.model.constraint(x)).square().sum()
        return total

    def solve(self, state: torch.Tensor, z0: torch.Tensor, iterations: int) -> torch.Tensor:
        """Minimise :meth:`cost` over z from ``z0`` (B, H); returns the solution (detached)."""
        z = z0.clone().requires_grad_(True)
        opt = torch.optim.LBFGS([z], lr=1.0, max_iter=iterations,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-10,
                                tolerance_change=1e-14)

        def closure() -> torch.Tensor:
            opt.zero_grad()
            c = self.cost(state, z)
            c.backward()
            return c

        opt.step(closure)
        with torch.no_grad():
            self.last_cost = float(self.cost(state, z))
        return z.detach()

    def plan(self, states: np.ndarray) -> torch.Tensor:
        """Optimised plans z (B, H) for clean states (B, state_dim), warm-started."""
        h = self.config.horizon
        x = torch.as_tensor(np.asarray(states, dtype=np.float64)).reshape(-1,
                                                                          self.model.state_dim)
        if self.config.warm_start and self._z is not None and self._z.shape[0] == x.shape[0]:
            z0 = torch.cat((self._z[:, 1:], self._z[:, -1:]), dim=1)
        else:
            z0 = torch.zeros((x.shape[0], h), dtype=torch.float64)
        self._z = self.solve(x, z0, self.config.iterations)
        return self._z

    @property
    def last_plan(self) -> torch.Tensor | None:
        """The plans z (B, H) of the last :meth:`plan` (None after :meth:`reset`)."""
        return self._z

    def act(self, states: np.ndarray) -> np.ndarray:
        """First actions of the optimised plans in the env's units: (B, 1) for (B, state_dim)
        states, (1,) for one state."""
        states = np.asarray(states, dtype=np.float64)
        z = self.plan(states)
        a = self.bound * np.tanh(z[:, :1].numpy())
        return a[0] if states.ndim == 1 else a


class MPCController:
    """MPC on the true state as a controller of :func:`agents.runs.evaluate.evaluate_policy`.

    ``act(obs, info)`` reads the clean model state from the env's info
    (``model.state_from_env``: the paper's MPC saw no observation noise) and returns the first
    action of the optimised plan; with lockstep episodes (a batch of observations and a list of
    infos) it solves them as one batched problem. ``reset()`` forgets the warm start. The
    states of the last call are kept in ``last_states`` (the plans in ``mpc.last_plan``).
    """

    def __init__(self, model: Any, config: MPCConfig | None = None) -> None:
        self.model = model
        self.mpc = MPC(model, config)
        self.last_states: np.ndarray | None = None

    def reset(self) -> None:
        self.mpc.reset()

    def act(self, obs: np.ndarray, info: Any) -> np.ndarray:
        if isinstance(info, list):  # lockstep: one info per episode
            states = np.stack([self.model.state_from_env(o, i) for o, i in
                               zip(obs, info, strict=True)])
        else:
            states = np.asarray(self.model.state_from_env(obs, info))
        self.last_states = states
        return self.mpc.act(states)
