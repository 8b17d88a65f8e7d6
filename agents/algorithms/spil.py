"""SPIL: model-based chance-constrained RL with a separated proportional-integral Lagrangian.

The algorithm the LipsNet paper trained its vehicle tracking tasks with (section 4.2, appendix
F, table 10; Peng et al. 2021, "Model-Based Chance-Constrained Reinforcement Learning via
Separated Proportional-Integral Lagrangian"). Read top to bottom: the configuration, the
smooth indicator, the multiplier, the losses, the update.

The chance constraint asks that a rollout satisfy ``g(x_k) = |delta_rho| - 0.1 <= 0`` at every
step with probability at least ``p* = 0.97``. Each update, on one batch of stored states:

1. value step (as INFADP, no gradient): ``target = sum_{k<n} gamma^k r_k + gamma^n V'(x_n)``
   from an n = 10 step rollout under pi; the same rollout gives ``p_hat``, the share of
   rollouts whose constraint holds at every step;
2. multiplier: ``delta_p = p* - p_hat``; integral separation (``|delta_p| > 0.1``: integrate
   0.7 delta_p, ``> 0.2``: integrate nothing), ``I = clip(I + delta_p_sep, 0, 99999)``,
   ``lambda = clip(Ki I + Kp delta_p + Kd max(p_prev - p_hat, 0), 0, 3333)`` with Kp = 60,
   Ki = 0.02, Kd = 0;
3. policy step, gradient through pi and the model: maximise
   ``mean(w_r sum_{k<n} gamma^k r_k + w_c prod_{k<n} Phi(g(x_k)))`` with
   ``w_r = 1 / (1 + lambda)``, ``w_c = lambda / (1 + lambda)`` and the smooth indicator
   ``Phi(y) = (1 + tau m1) / (1 + m2 tau exp(clip(y / tau, -10, 5)))`` (m1 = 1,
   m2 = 0.9 m1 / (1 + m1), tau = 0.07): a differentiable stand-in for "the constraint holds".

All constants are the original implementation's. As there, ``g`` is taken at the states
before each step (x_0 .. x_{n-1}) and the policy objective has no terminal value
(``policy_bootstrap=True`` adds ``w_r gamma^n V'(x_n)``). Exploration: Gaussian noise of std
0.2 in the env's action units (radians), clipped to the bounds (table 10).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from agents.algorithms.model_based import ModelBasedAgent, ModelBasedConfig, Rollout


@dataclass
class SPILConfig(ModelBasedConfig):
    """SPIL hyperparameters; the defaults are paper table 10 and the original's constants."""

    tau: float = 0.005
    prediction_steps: int = 10
    exploration_noise: float = 0.2  # std in rad (env units)
    actor_lr: float = 3e-4
    k_lr: float = 1e-4
    critic_lr: float = 3e-4
    chance_threshold: float = 0.97  # p*: required probability of a fully safe rollout
    kp: float = 60.0
    ki: float = 0.02
    kd: float = 0.0
    separation_low: float = 0.1  # |delta_p| above: integrate separation_scale * delta_p
    separation_scale: float = 0.7
    separation_high: float = 0.2  # |delta_p| above: integrate nothing
    integral_max: float = 99999.0
    multiplier_max: float = 3333.0
    indicator_m1: float = 1.0
    indicator_m2_factor: float = 0.9  # m2 = factor * m1 / (1 + m1)
    indicator_tau: float = 0.07
    policy_bootstrap: bool = False  # add w_r gamma^n V'(x_n) to the policy objective

    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        **ModelBasedConfig.FIELD_CHECKS,
        "unit_interval": (*ModelBasedConfig.FIELD_CHECKS["unit_interval"], "chance_threshold"),
        "nonnegative_real": (*ModelBasedConfig.FIELD_CHECKS["nonnegative_real"], "kp", "ki",
                             "kd", "separation_low", "separation_scale", "separation_high",
                             "integral_max", "multiplier_max", "indicator_m1",
                             "indicator_m2_factor"),
        "positive_real": (*ModelBasedConfig.FIELD_CHECKS["positive_real"], "indicator_tau"),
        "bool": (*ModelBasedConfig.FIELD_CHECKS["bool"], "policy_bootstrap")}

    def validate(self) -> None:
        super().validate()
        if self.separation_low > self.separation_high:
            raise ValueError(f"separation_low ({self.separation_low}) must not exceed "
                             f"separation_high ({self.separation_high})")


def smooth_indicator(g: torch.Tensor, m1: float = 1.0, m2_factor: float = 0.9,
                     tau: float = 0.07) -> torch.Tensor:
    """``Phi(g) = (1 + tau m1) / (1 + m2 tau exp(clip(g / tau, -10, 5)))``, m2 = f m1/(1+m1).

    About 1.07 deep inside the feasible set (g << 0), 1.04 on the boundary, 0.19 far outside:
    decreasing in g, so raising the product of Phi over a rollout pushes states inside.
    """
    m2 = m2_factor * m1 / (1.0 + m1)
    return (1.0 + tau * m1) / (1.0 + m2 * tau * torch.exp(torch.clamp(g / tau, -10.0, 5.0)))


class SeparatedPIMultiplier:
    """The SPIL Lagrange multiplier: PI control of ``p* - p_hat`` with integral separation."""

    def __init__(self, cfg: SPILConfig) -> None:
        self.cfg = cfg
        self.integral = 0.0
        self.p_prev = 0.0
        self.value = 0.0  # lambda

    def update(self, p_hat: float) -> tuple[float, float]:
        """Advance with the measured safe probability; returns ``(w_r, w_c)``."""
        c = self.cfg
        delta_p = c.chance_threshold - p_hat
        if abs(delta_p) > c.separation_high:
            separated = 0.0
        elif abs(delta_p) > c.separation_low:
            separated = c.separation_scale * delta_p
        else:
            separated = delta_p
        self.integral = min(max(self.integral + separated, 0.0), c.integral_max)
        delta_d = min(max(self.p_prev - p_hat, 0.0), c.multiplier_max)
        lam = c.ki * self.integral + c.kp * delta_p + c.kd * delta_d
        self.value = min(max(lam, 0.0), c.multiplier_max)
        self.p_prev = p_hat
        return self.weights()

    def weights(self) -> tuple[float, float]:
        """``(w_r, w_c) = (1 / (1 + lambda), lambda / (1 + lambda))`` at the current lambda."""
        return 1.0 / (1.0 + self.value), self.value / (1.0 + self.value)

    def state_dict(self) -> dict[str, float]:
        return {"integral": self.integral, "p_prev": self.p_prev, "value": self.value}

    def load_state_dict(self, state: Mapping[str, float]) -> None:
        self.integral = float(state["integral"])
        self.p_prev = float(state["p_prev"])
        self.value = float(state["value"])


class SPIL(ModelBasedAgent):
    """SPIL on the SmoothGym vehicle tasks (any env whose model reports a constraint).

    Same arguments as :class:`agents.INFADP`; the default config is paper table 10.
    """

    config_class: ClassVar[type[ModelBasedConfig]] = SPILConfig
    algo: ClassVar[str] = "spil"
    config: SPILConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not getattr(self.model, "has_constraint", False):
            raise ValueError(f"SPIL needs a model with a safety constraint; {self.model!r} has "
                             "none (use INFADP)")
        self.multiplier = SeparatedPIMultiplier(self.config)
        self.p_hat = 1.0

    def value_loss_and_safety(self, obs: torch.Tensor, state: torch.Tensor,
                              rollout: Rollout | None = None
                              ) -> tuple[torch.Tensor, torch.Tensor, float]:
        """The value loss and target (as INFADP's) and ``p_hat`` from the same rollout
        (``rollout`` as in :meth:`value_loss`)."""
        n = self.config.prediction_steps
        with torch.no_grad():
            ro = self.rollout(obs, state, n) if rollout is None else rollout
            p_hat = float((ro.constraints <= 0).all(dim=0).float().mean())
        loss, target = self.value_loss(obs, state, ro)
        return loss, target, p_hat

    def policy_loss(self, obs: torch.Tensor, state: torch.Tensor, w_r: float, w_c: float,
                    rollout: Rollout | None = None) -> torch.Tensor:
        """``-mean(w_r sum_k gamma^k r_k + w_c prod_k Phi(g(x_k)))`` through pi and the model
        (``rollout``: a differentiable rollout from this batch, reused)."""
        cfg = self.config
        n = cfg.prediction_steps
        ro = self.rollout(obs, state, n) if rollout is None else rollout
        phi = smooth_indicator(ro.constraints, cfg.indicator_m1, cfg.indicator_m2_factor,
                               cfg.indicator_tau).prod(dim=0)
        objective = w_r * ro.returns + w_c * phi
        if cfg.policy_bootstrap:
            objective = objective + w_r * self.bootstrap(ro, n)
        return -objective.mean()

    def update(self, n_updates: int) -> None:
        cfg = self.config
        for _ in range(n_updates):
            obs, state = self.buffer.sample(cfg.batch_size, self.gen)
            ro = self.rollout(obs, state, cfg.prediction_steps)  # serves both steps (INFADP's)
            loss_v, _, self.p_hat = self.value_loss_and_safety(obs, state, ro)
            self.critic_step(loss_v)
            w_r, w_c = self.multiplier.update(self.p_hat)
            loss_pi = self.policy_loss(obs, state, w_r, w_c, ro)
            self.actor_step(loss_pi)
            self.n_updates += 1
        self.last_losses["critic"] = loss_v.detach()
        self.last_losses["actor"] = loss_pi.detach()
        self._last_obs_batch = obs

    def training_scalars(self) -> dict[str, float]:
        """After the latest update: ``p_hat``, the multiplier lambda, its integral and the
        objective's weights (what the next policy step would use); {} before any update.

        A function of the checkpointed state, so a resumed run logs what the uninterrupted
        one did.
        """
        if self.n_updates == 0:
            return {}
        w_r, w_c = self.multiplier.weights()
        return {"p_hat": self.p_hat, "multiplier": self.multiplier.value,
                "multiplier_integral": self.multiplier.integral, "reward_weight": w_r,
                "constraint_weight": w_c}

    def extra_state(self) -> dict[str, Any]:
        return {"multiplier": self.multiplier.state_dict(), "p_hat": self.p_hat}

    def load_extra_state(self, state: Mapping[str, Any]) -> None:
        if "multiplier" not in state:
            raise ValueError("checkpoint mismatch: no SPIL multiplier state")
        self.multiplier.load_state_dict(state["multiplier"])
        self.p_hat = float(state["p_hat"])
