"""LCP: a gradient penalty on the policy (Lipschitz-constrained policies, Chen et al. 2024)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.methods._checks import arg
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class LCP(SmoothingMethod):
    """The squared input gradient of the deterministic policy, averaged over the batch:

        lambda_gp * mean_b ||d pi(s_b) / ds||_F^2 = lambda_gp * mean_b sum_{i, j} (d pi_i / d s_j)^2

    on the policy mean (TD3: the actor; SAC, PPO: the mean action), with the derivative taken by
    autograd (``create_graph=True``, so the penalty's own gradient reaches the parameters: a
    double backward). Penalising the Jacobian's size bounds the policy's local Lipschitz
    constant softly, the "Lipschitz-constrained policy" of Chen et al., who add this term to
    PPO's loss for humanoid locomotion in place of a low-pass filter or smoothness rewards.
    ``lambda_gp = 0.002`` is their humanoid setting; the derivative is with respect to the
    observations the policy receives (raw ones here: PPO's normaliser is inside the policy).

    Args:
        lambda_gp: the penalty weight (0.002).
    """

    name = "lcp"
    paper = (
        "Chen et al., Learning smooth humanoid locomotion through Lipschitz-constrained "
        "policies, arXiv:2410.11825, 2024"
    )

    lambda_gp: float = 0.002

    def validate(self) -> None:
        self.lambda_gp = validation.nonnegative_real(self.lambda_gp, arg(self.name, "lambda_gp"))

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        if self.lambda_gp == 0:
            return None
        obs = ctx.batch.obs.detach().requires_grad_(True)
        actions = ctx.actor(obs)
        total = obs.new_zeros(obs.shape[:-1])  # (B,), a population's (N, B)
        for j in range(actions.shape[-1]):  # one row of the Jacobian per action dimension
            (row,) = torch.autograd.grad(actions[..., j].sum(), obs, create_graph=True)
            total = total + row.square().sum(dim=-1)
        return self.lambda_gp * total.mean(dim=-1)
