"""Grad-CAPS: penalise the change of the action's change, normalised by its displacement."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.methods._checks import arg
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class GradCAPS(SmoothingMethod):
    """The second difference of the actions, with displacement normalisation (Lee et al. 2024):

        lambda_t * mean_{b, j} 0.5 * (2 a_t - a_{t+1} - a_{t-1})_j^2 * tanh(1 / (d_j + eps)^2),
        d_j = |a_{t+1} - a_{t-1}|_j  (detached)

    where ``a_k = pi(s_k)``. ``2 a_t - a_{t+1} - a_{t-1} = Delta a_t - Delta a_{t+1}`` is the
    change of the action's change; the weight ``tanh(1/d^2)`` is about 1 for small
    displacements and about ``1/d^2`` for large ones, so a large but straight change is not
    penalised as a zigzag (the paper's "displacement normalisation", which keeps the loss
    invariant to the action scale). The per-dimension form, the factor 0.5, ``eps`` and
    ``lambda_t = 1`` follow the public re-implementation in AIRLABkhu/ASAP (which adds ``eps``
    to the signed difference, singular at ``-eps``; here it is added to ``|d|``).

    Needs ``s_{t-1}`` from the replay buffer (``buffer_fields`` = ``{"prev_obs"}``). At an
    episode's first step ``prev_obs`` is ``s_t`` itself, so ``a_{t-1} = a_t`` and the term
    becomes the first difference ``a_t - a_{t+1}``: nothing is taken across an episode start.

    Args:
        lambda_t: the weight (1.0).
        eps: keeps the weight finite when ``a_{t+1} = a_{t-1}`` (1e-4).
    """

    name = "grad-caps"
    paper = (
        "Lee et al., Gradient-based regularization for action smoothness in robotic control "
        "with reinforcement learning, arXiv:2407.04315, 2024"
    )

    lambda_t: float = 1.0
    eps: float = 1e-4

    def validate(self) -> None:
        self.lambda_t = validation.nonnegative_real(self.lambda_t, arg(self.name, "lambda_t"))
        self.eps = validation.positive_real(self.eps, arg(self.name, "eps"))

    def buffer_fields(self) -> frozenset[str]:
        return frozenset({"prev_obs"})

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        if self.lambda_t == 0:
            return None
        batch, a_t = ctx.batch, ctx.actions
        assert a_t is not None
        if getattr(batch, "prev_obs", None) is None:
            raise ValueError(
                "method 'grad-caps' needs batch.prev_obs (s_{t-1}): the agent's replay buffer "
                "must store the fields of buffer_fields()"
            )
        a_prev, a_next = ctx.actor(torch.cat([batch.prev_obs, batch.next_obs], dim=-2)).chunk(
            2, dim=-2)
        second = 2.0 * a_t - a_next - a_prev
        weight = torch.tanh((a_next - a_prev).detach().abs().add(self.eps).reciprocal().square())
        return self.lambda_t * (0.5 * second.square() * weight).mean(dim=(-2, -1))
