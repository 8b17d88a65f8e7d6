"""A second-order (jerk) loss on the policy's actions along the trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.methods._checks import arg
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class Jerk(SmoothingMethod):
    """The squared second difference of the policy's actions at three consecutive states:

        lambda_j * mean_b ||pi(s_{t+1}) - 2 pi(s_t) + pi(s_{t-1})||_2^2

    on the policy mean, gradients through all three actions. CAPS's temporal term (Mysore et
    al. 2021) penalises the first difference, so it also slows a wanted steady ramp; the second
    difference is zero along any ramp and penalises only zigzags. This is Grad-CAPS's second
    difference (Lee et al. 2024) without its displacement normalisation, so that it pairs with
    the reward form (``jerk-penalty``, :class:`smoothgym.wrappers.ActionJerkPenalty`).

    Needs ``s_{t-1}`` (``buffer_fields`` = ``{"prev_obs"}``). At an episode's first step
    ``prev_obs`` is ``s_t``, so the term becomes the first difference ``pi(s_{t+1}) -
    pi(s_t)``: nothing is taken across an episode start.

    Args:
        lambda_j: the weight (1.0).
    """

    name = "jerk"
    paper = (
        "second-order action smoothness loss; Lee et al., Gradient-based regularization for "
        "action smoothness in robotic control with reinforcement learning, arXiv:2407.04315, "
        "2024 (without the displacement normalisation)"
    )

    lambda_j: float = 1.0

    def validate(self) -> None:
        self.lambda_j = validation.nonnegative_real(self.lambda_j, arg(self.name, "lambda_j"))

    def buffer_fields(self) -> frozenset[str]:
        return frozenset({"prev_obs"})

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        if self.lambda_j == 0:
            return None
        batch, a_t = ctx.batch, ctx.actions
        assert a_t is not None
        if getattr(batch, "prev_obs", None) is None:
            raise ValueError("method 'jerk' needs batch.prev_obs (s_{t-1}): the agent must "
                             "store the fields of buffer_fields()")
        a_prev, a_next = ctx.actor(torch.cat([batch.prev_obs, batch.next_obs], dim=-2)).chunk(
            2, dim=-2)
        return self.lambda_j * (a_next - 2.0 * a_t + a_prev).square().sum(dim=-1).mean(dim=-1)
