"""L2C2: locally Lipschitz continuous constraint (Kobayashi, IROS 2022)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from agents.methods._checks import arg
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class L2C2(SmoothingMethod):
    """Smooth the policy and the critic in the local space spanned by each transition.

    For a sampled transition ``(s, s')`` a point between them is drawn uniformly,

        s_bar = s + scale * (s' - s) * u,    u ~ U(0, 1)^n  (per dimension),

    and the closer ``s_bar`` lies to ``s`` the larger the weight (a local Lipschitz
    constraint: the allowed change shrinks with the distance):

        w(u) = lambda_max * e / (||u||_inf^p + e),   e = lambda_min / (lambda_max - lambda_min),
        p = n * (1 - lambda_max * e / sqrt(lambda_min * lambda_max))

    so ``w = lambda_max`` at ``s_bar = s`` and ``w = lambda_min`` at the far corner. Two terms:

        actor:  mean_b w * ||pi(s) - pi(s_bar)||_2^2
        critic: critic_gain * mean_b w * mean_heads (Q(s, a) - Q(s_bar, a))^2

    (the policy's divergence for a deterministic policy is the squared distance of the
    actions: the KL divergence of two equal-variance Gaussians up to a constant; ``a`` is the
    replayed action). The weight schedule and its defaults ``(1e-5, 1e-3)`` and ``scale = 1``
    are those of the author's public code (prinlab/rsl_rl_l2c2, whose later version draws
    ``u`` from U(-1, 1), a neighbourhood on both sides of ``s``; here ``s_bar`` lies between
    ``s`` and ``s'``). They were set for PPO losses of order 1, so with TD3's critic values of
    the order of the return the terms are small: scale ``lambda_min``/``lambda_max`` with the
    return. ``critic_gain = 1`` regularises the critic with the same weights as the policy.

    Args:
        lambda_min: the weight at the far end of the local space (1e-5).
        lambda_max: the weight at ``s`` (1e-3); ``lambda_max / lambda_min`` must exceed
            2.618 (below it the power ``p`` is not positive).
        scale: size of the local space relative to the transition (1.0).
        critic_gain: multiplier of the critic term (1.0; 0 turns it off).
    """

    name = "l2c2"
    paper = (
        "Kobayashi, L2C2: locally Lipschitz continuous constraint towards stable and smooth "
        "reinforcement learning, IROS 2022"
    )

    lambda_min: float = 1e-5
    lambda_max: float = 1e-3
    scale: float = 1.0
    critic_gain: float = 1.0

    def validate(self) -> None:
        self.lambda_min = validation.positive_real(self.lambda_min, arg(self.name, "lambda_min"))
        self.lambda_max = validation.positive_real(self.lambda_max, arg(self.name, "lambda_max"))
        if self.lambda_max <= self.lambda_min:
            raise ValueError(
                f"method 'l2c2': lambda_max ({self.lambda_max}) must be > lambda_min "
                f"({self.lambda_min})"
            )
        if self.lambda_max * self.lambda_min >= (self.lambda_max - self.lambda_min) ** 2:
            # then the power p is <= 0 and the weight would grow with the distance
            raise ValueError(
                "method 'l2c2': lambda_max / lambda_min must exceed (3 + sqrt(5)) / 2 = 2.618 "
                f"for the weight to decrease with the distance, got {self.lambda_max} / "
                f"{self.lambda_min}"
            )
        self.scale = validation.positive_real(self.scale, arg(self.name, "scale"))
        self.critic_gain = validation.nonnegative_real(
            self.critic_gain, arg(self.name, "critic_gain")
        )

    def weight(self, u: torch.Tensor) -> torch.Tensor:
        """``w(u)`` per sample for draws ``u`` of shape ``(B, n)``: ``(B,)``."""
        e = self.lambda_min / (self.lambda_max - self.lambda_min)
        middle = math.sqrt(self.lambda_min * self.lambda_max)
        power = u.shape[-1] * (1.0 - self.lambda_max * e / middle)
        return self.lambda_max * e / (u.amax(dim=-1).pow(power) + e)

    def _local(self, ctx: UpdateContext) -> tuple[torch.Tensor, torch.Tensor]:
        """(s_bar, w) for the batch, from the agent's generator."""
        s, s_next = ctx.batch.obs, ctx.batch.next_obs
        u = ctx.rand(s.shape, dtype=s.dtype, device=s.device)
        return s + self.scale * (s_next - s) * u, self.weight(u)

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        assert ctx.actions is not None
        s_bar, w = self._local(ctx)
        gap = (ctx.actions - ctx.actor(s_bar)).square().sum(dim=-1)
        return (w * gap).mean(dim=-1)

    def critic_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        if self.critic_gain == 0:
            return None
        s_bar, w = self._local(ctx)
        a = ctx.batch.actions
        q = ctx.critic(torch.cat([ctx.batch.obs, s_bar], dim=-2),
                       torch.cat([a, a], dim=-2))  # (2, 2B, 1), a population's (N, 2, 2B, 1)
        q_s, q_bar = q.squeeze(-1).chunk(2, dim=-1)
        return self.critic_gain * (w * (q_s - q_bar).square().mean(dim=-2)).mean(dim=-1)
