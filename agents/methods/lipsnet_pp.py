"""LipsNet++ as a smoothing method: the history wrappers and the LipsNet++ actor."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
from torch import nn

from agents.methods._checks import arg, is_vector
from agents.methods.base import SmoothingMethod
from agents.methods.registry import register_method
from smoothgym import validation


@register_method
@dataclass
class LipsNetPP(SmoothingMethod):
    """A Fourier filter over the last ``history`` observations, then a Jacobian-penalised MLP.

    ``wrap_env`` stacks observations with Gymnasium's ``FrameStackObservation(history,
    padding_type="reset")`` (an episode starts with ``history`` copies of its first
    observation) and flattens the ``(history, obs_dim)`` window with ``FlattenObservation``,
    in training and evaluation, so the critic and the replay buffer hold the flat window.
    ``make_actor`` replaces the actor with :class:`lipsnet.LipsNetPlusPlus` on that window;
    its filter and Jacobian penalties reach the actor's gradient by themselves (they need no
    loss hook). Defaults from the authors' code (xjsong99/LipsNet_v2): history 20, lambda_t =
    0.1, kernel scale 0.02, 2-D FFT. Their constructor leaves the Jacobian penalty at 0 (off);
    here it is 1e-3, the Lipschitz penalty the LipsNet-L actor uses on the double integrator,
    so that the method has both of its terms; pass ``jacobian_penalty=0`` for theirs.

    Args:
        history: the number of stacked observations (20).
        hidden_sizes: the controller MLP's hidden layers ((64, 64)).
        activation: the controller's activation ("relu").
        filter_penalty: ``lambda_t`` on ``sum |W|^2`` (0.1).
        jacobian_penalty: ``lambda_k`` on ``mean ||J||_F`` (1e-3).
        kernel_scale: std of the kernel's initial imaginary part (0.02).
        fft: "2d" (time and observation axes, the authors') or "1d" (time only).
    """

    name = "lipsnet++"
    network = "lipsnet++"
    vector_env = False  # FrameStackObservation wraps single envs (PPO vectorises after it)
    paper = (
        "Song et al., LipsNet++: unifying filter and controller into a policy network, ICML 2025"
    )

    history: int = 20
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "relu"
    filter_penalty: float = 0.1
    jacobian_penalty: float = 1e-3
    kernel_scale: float = 0.02
    fft: str = "2d"

    def validate(self) -> None:
        from lipsnet import LipsNetPlusPlus
        from lipsnet import validation as lipsnet_validation

        self.history = validation.positive_int(self.history, arg(self.name, "history"))
        for key in ("filter_penalty", "jacobian_penalty", "kernel_scale"):
            setattr(self, key, validation.nonnegative_real(getattr(self, key), arg(self.name, key)))
        try:
            self.hidden_sizes = lipsnet_validation.sizes(self.hidden_sizes, "hidden_sizes")
            LipsNetPlusPlus(1, 1, **self._net_options())  # checks activation, fft, sizes
        except (TypeError, ValueError) as e:
            raise ValueError(f"method 'lipsnet++': {e}") from None

    def _net_options(self) -> dict:
        return {
            "history": self.history,
            "hidden_sizes": self.hidden_sizes,
            "activation": self.activation,
            "filter_penalty": self.filter_penalty,
            "jacobian_penalty": self.jacobian_penalty,
            "kernel_scale": self.kernel_scale,
            "fft": self.fft,
        }

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        if is_vector(env):
            raise TypeError(
                "method 'lipsnet++' stacks observations with gymnasium's FrameStackObservation, "
                "which wraps single envs: wrap each sub-env before vectorising"
            )
        from gymnasium.wrappers import FlattenObservation, FrameStackObservation

        return FlattenObservation(FrameStackObservation(env, self.history, padding_type="reset"))

    def export_stage(self, env: gym.Env) -> Any:
        """The window as :class:`agents.methods.stages.HistoryStage` (an exported policy
        takes the env's observation and keeps the window in its state)."""
        from agents.methods.stages import HistoryStage

        return HistoryStage(gym.spaces.flatdim(env.observation_space) // self.history,
                            self.history)

    def make_actor(self, obs_dim: int, act_dim: int, actor: nn.Module) -> nn.Module | None:
        from lipsnet import LipsNetPlusPlus

        if obs_dim % self.history:
            raise ValueError(
                f"method 'lipsnet++': the actor's input ({obs_dim}) is not a window of "
                f"{self.history} observations; build the actor on the env from wrap_env"
            )
        return LipsNetPlusPlus(obs_dim // self.history, act_dim, **self._net_options())
