"""A first-order low-pass filter on the executed action, in training and evaluation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from agents.methods._checks import arg, is_vector
from agents.methods.base import SmoothingMethod
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class ActionFilter(SmoothingMethod):
    """Execute ``beta * a_t + (1 - beta) * a_exec_{t-1}`` instead of the policy's action.

    The filter is :class:`smoothgym.wrappers.LowPassFilterAction` (vector envs: its vector
    counterpart).

    The classic post-hoc smoother, applied in training and in evaluation (the filter is part
    of the deployed controller). The agent wraps it outermost, outside the smoothness
    recorder, so the fluctuation scores are those of the executed actions. With ``observe``
    (default) the filter state is appended to the observation so the task stays Markov; the
    actor and critic then see ``obs_dim + act_dim`` inputs.

    Args:
        beta: weight of the new action, in (0, 1] (0.5; 1 = no filtering).
        observe: append the filter state to the observation (True).
    """

    name = "action-filter"
    paper = "first-order low-pass (exponential moving average) action filter; Mysore et al. 2021"

    beta: float = 0.5
    observe: bool = True

    def validate(self) -> None:
        self.beta = validation.real_in_half_open_interval(self.beta, arg(self.name, "beta"), 0, 1)
        if not isinstance(self.observe, bool):
            raise ValueError(
                f"method 'action-filter': observe must be True or False, got {self.observe!r}"
            )

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        if is_vector(env):
            from smoothgym.wrappers.vector import LowPassFilterAction as VectorLowPassFilterAction

            return VectorLowPassFilterAction(env, beta=self.beta, observe=self.observe)
        from smoothgym.wrappers import LowPassFilterAction

        return LowPassFilterAction(env, beta=self.beta, observe=self.observe)

    def export_stage(self, env: gym.Env) -> Any:
        """The filter as :class:`agents.methods.stages.FilterStage` (its state, the previous
        executed action, becomes an input and an output of an exported policy)."""
        from agents.methods.stages import FilterStage

        inner = gym.spaces.flatdim(env.env.observation_space)
        return FilterStage(inner, env.beta, env.initial, env.observe)
