"""The second-order (jerk) reward penalty: the reward form of the ``jerk`` loss."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from agents.methods._checks import arg, is_vector
from agents.methods.base import SmoothingMethod
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class JerkPenalty(SmoothingMethod):
    """Train on ``r - alpha * ||a_t - 2 a_{t-1} + a_{t-2}||_2``
    (:class:`smoothgym.wrappers.ActionJerkPenalty`; vector envs: its vector twin).

    The second-order counterpart of ``action-penalty`` (the LipsNet paper's appendix I
    baseline): a steady ramp of the action is free, a zigzag is paid for. Applied to the
    training env only (evaluation reports the true return); the distance is in the units of
    the actions the wrapper receives (docs/methods.md says where the agent puts it).

    Args:
        alpha: the penalty coefficient (0.1).
    """

    name = "jerk-penalty"
    paper = ("second-order action-smoothness reward; the action-rate penalty of Song et al., "
             "LipsNet, ICML 2023, appendix I, on the second difference")

    alpha: float = 0.1

    def validate(self) -> None:
        self.alpha = validation.nonnegative_real(self.alpha, arg(self.name, "alpha"))

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        if not training:
            return env
        if is_vector(env):
            from smoothgym.wrappers.vector import ActionJerkPenalty as VectorActionJerkPenalty

            return VectorActionJerkPenalty(env, alpha=self.alpha)
        from smoothgym.wrappers import ActionJerkPenalty

        return ActionJerkPenalty(env, alpha=self.alpha)
