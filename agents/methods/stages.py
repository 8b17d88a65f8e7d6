"""The smoothing methods' evaluation wrappers as torch modules: the stages of an exported
controller.

``agents.evaluate`` scores a run's actor inside its methods' evaluation wrappers
(``wrap_env(training=False)``): LipsNet++ stacks the last observations, the action filter
smooths the executed action and appends its state to the observation. An exported policy
(``agents.export``) must be that whole controller, so each such method returns a
:class:`ControllerStage` from ``export_stage``: the same observation and action transforms in
torch, with the wrapper's state as an explicit input and output.

A controller with stages ``s_1`` (innermost, the first method) ... ``s_n`` maps the env's
observation and the state after the previous step to the env's action and the next state::

    x = obs;     x, m_i = s_i.observe(x, state_i, first)    for i = 1 .. n   (inside out)
    a = actor(x) in env units, clipped to the bounds
    a, state_i' = s_i.act(a, m_i)                            for i = n .. 1   (outside in)

``first`` marks an episode's first step, where each stage starts from its wrapper's reset
state (the stacked copies of the first observation; the filter's initial state) whatever
``state`` holds.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

__all__ = ["ControllerStage", "FilterStage", "HistoryStage", "find_wrapper"]


def find_wrapper(env: gym.Env, cls: type) -> Any:
    """The outermost wrapper of type ``cls`` in ``env``'s wrapper chain; ValueError if none."""
    layer: Any = env
    while True:
        if isinstance(layer, cls):
            return layer
        inner = getattr(layer, "env", None)
        if inner is None or inner is layer:
            raise ValueError(f"{type(env).__name__} has no {cls.__name__} wrapper")
        layer = inner


class ControllerStage(nn.Module):
    """One method's evaluation wrappers as a torch module with explicit state.

    Attributes:
        obs_dim: the dimension of the observation the stage receives.
        out_dim: the dimension of the observation it passes on (to the next stage or the
            actor).
        state_dim: the size of its state (floats per batch row).
        wrapper: the Gymnasium wrapper class whose state :meth:`state_of` reads.
    """

    obs_dim: int
    out_dim: int
    state_dim: int
    wrapper: type

    def observe(self, obs: torch.Tensor, state: torch.Tensor, first: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, obs_dim)`` observations and ``(B, state_dim)`` states -> the observations
        passed on ``(B, out_dim)`` and what :meth:`act` needs; ``first`` is ``(B, 1)`` bool."""
        raise NotImplementedError

    def act(self, action: torch.Tensor, memory: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
        """The action from outside (env units) -> the action passed inwards and the next
        state ``(B, state_dim)``."""
        raise NotImplementedError

    def state_of(self, env: gym.Env) -> np.ndarray:
        """The state input that reproduces the live wrapper in ``env`` at a decision point
        (after a reset or a step, before the next action): for checking an export against
        the evaluation env step by step."""
        raise NotImplementedError


class HistoryStage(ControllerStage):
    """Gymnasium's ``FlattenObservation(FrameStackObservation(env, history,
    padding_type="reset"))``: the last ``history`` observations, oldest first, flattened.

    State: the ``history - 1`` observations before the current one. On an episode's first
    step the window is ``history`` copies of the first observation.
    """

    wrapper = gym.wrappers.FrameStackObservation

    def __init__(self, obs_dim: int, history: int) -> None:
        super().__init__()
        self.obs_dim, self.history = int(obs_dim), int(history)
        self.out_dim = self.obs_dim * self.history
        self.state_dim = self.obs_dim * (self.history - 1)

    def observe(self, obs: torch.Tensor, state: torch.Tensor, first: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        earlier = torch.where(first, obs.repeat(1, self.history - 1), state)
        window = torch.cat([earlier, obs], dim=1)
        return window, window[:, self.obs_dim:]

    def act(self, action: torch.Tensor, memory: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
        return action, memory

    def state_of(self, env: gym.Env) -> np.ndarray:
        queue = list(find_wrapper(env, self.wrapper).obs_queue)[:-1]
        return np.concatenate([np.asarray(o, np.float32).reshape(-1) for o in queue]) \
            if queue else np.zeros(0, np.float32)


class FilterStage(ControllerStage):
    """:class:`smoothgym.wrappers.LowPassFilterAction`: execute ``beta * a + (1 - beta) *
    a_exec_prev``; with ``observe``, append ``a_exec_prev`` to the observation.

    State: the previous executed action (the wrapper's ``initial`` on an episode's first
    step).
    """

    def __init__(self, obs_dim: int, beta: float, initial: np.ndarray, observe: bool) -> None:
        super().__init__()
        from smoothgym.wrappers import LowPassFilterAction

        self.wrapper = LowPassFilterAction
        initial = np.array(initial, np.float64).reshape(-1)  # a writable copy
        self.obs_dim, self.beta, self.observe_state = int(obs_dim), float(beta), bool(observe)
        self.state_dim = initial.shape[0]
        self.out_dim = self.obs_dim + (self.state_dim if observe else 0)
        self.register_buffer("initial", torch.as_tensor(initial, dtype=torch.float32)[None])

    def observe(self, obs: torch.Tensor, state: torch.Tensor, first: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        previous = torch.where(first, self.initial, state)
        seen = torch.cat([obs, previous], dim=1) if self.observe_state else obs
        return seen, previous

    def act(self, action: torch.Tensor, memory: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
        executed = self.beta * action + (1.0 - self.beta) * memory
        return executed, executed

    def state_of(self, env: gym.Env) -> np.ndarray:
        return np.asarray(find_wrapper(env, self.wrapper).state, np.float32).reshape(-1)
