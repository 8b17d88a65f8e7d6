"""The action-rate reward penalty (the LipsNet paper's appendix I / table 16 baseline)."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from agents.methods._checks import arg, is_vector
from agents.methods.base import SmoothingMethod
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class ActionPenalty(SmoothingMethod):
    """Train on ``r - alpha * ||a_t - a_{t-1}||_2`` (:class:`smoothgym.wrappers.ActionRatePenalty`).

    The paper's table 16 compares alpha 0.01, 0.1 and 1 on DMControl cartpole (actions in
    [-1, 1]). The wrapper is applied to the training env only: evaluation reports the true
    return. The distance is in the units of the actions the wrapper receives (see
    docs/methods.md for where the agent puts it).

    Args:
        alpha: the penalty coefficient (0.1).
    """

    name = "action-penalty"
    paper = "Song et al., LipsNet, ICML 2023, appendix I (reward penalty, table 16)"

    alpha: float = 0.1

    def validate(self) -> None:
        self.alpha = validation.nonnegative_real(self.alpha, arg(self.name, "alpha"))

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        if not training:
            return env
        if is_vector(env):
            from smoothgym.wrappers.vector import ActionRatePenalty as VectorActionRatePenalty

            return VectorActionRatePenalty(env, alpha=self.alpha)
        from smoothgym.wrappers import ActionRatePenalty

        return ActionRatePenalty(env, alpha=self.alpha)
