"""CAPS: conditioning for action policy smoothness (Mysore et al., ICRA 2021)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.methods._checks import arg
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class CAPS(SmoothingMethod):
    """Temporal and spatial smoothness terms on the actor (Mysore et al. 2021):

        L_pi + lambda_t * mean ||pi(s_t) - pi(s_{t+1})||_2 + lambda_s * mean ||pi(s_t) - pi(s~)||_2

    with ``s~ ~ N(s_t, sigma^2 I)`` drawn per sample and per update (from the agent's torch
    Generator). The distance ``D`` is the Euclidean distance of the (normalised) actions,
    averaged over the batch; gradients flow through all three actions. ``sigma`` is in the
    observation's units: on the double integrator (states of order 1, the paper's noise
    U(-0.2, 0.2)) the default 0.2 matches the noise level; scale it with the observation for
    other tasks (docs/methods.md lists each SmoothGym env's scale).

    Args:
        lambda_t: weight of the temporal term (0.1).
        lambda_s: weight of the spatial term (0.5).
        sigma: standard deviation of the spatial perturbation, in state units (0.2).
    """

    name = "caps"
    paper = "Mysore et al., Regularizing action policies for smooth control with RL, ICRA 2021"

    lambda_t: float = 0.1
    lambda_s: float = 0.5
    sigma: float = 0.2

    def validate(self) -> None:
        self.lambda_t = validation.nonnegative_real(self.lambda_t, arg(self.name, "lambda_t"))
        self.lambda_s = validation.nonnegative_real(self.lambda_s, arg(self.name, "lambda_s"))
        self.sigma = validation.nonnegative_real(self.sigma, arg(self.name, "sigma"))

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        obs, actions = ctx.batch.obs, ctx.actions
        assert actions is not None
        inputs, weights = [], []
        if self.lambda_t > 0:
            inputs.append(ctx.batch.next_obs)
            weights.append(self.lambda_t)
        if self.lambda_s > 0:
            noise = ctx.randn(obs.shape, dtype=obs.dtype, device=obs.device)
            inputs.append(obs + self.sigma * noise)
            weights.append(self.lambda_s)
        if not inputs:
            return None
        # One actor call for both perturbed inputs (stacked along the batch, dim -2).
        others = ctx.actor(torch.cat(inputs, dim=-2)).split(obs.shape[-2], dim=-2)
        return sum(
            w * torch.linalg.vector_norm(actions - a, dim=-1).mean(dim=-1)
            for w, a in zip(weights, others, strict=True)
        )
