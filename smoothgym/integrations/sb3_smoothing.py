"""Smoothing loss terms (CAPS, L2C2, LCP) on Stable-Baselines3's TD3, SAC and PPO.

Imported through :mod:`smoothgym.integrations.sb3` (``from smoothgym.integrations.sb3 import
SmoothSAC, CAPSLoss``); needs Stable-Baselines3 and torch::

    from smoothgym.integrations.sb3 import CAPSLoss, LCPLoss, SmoothSAC

    model = SmoothSAC("MlpPolicy", env, smoothing=[CAPSLoss(sigma=0.05), LCPLoss()])
    model.learn(10_000)

:class:`SmoothTD3`, :class:`SmoothSAC` and :class:`SmoothPPO` are SB3's classes, unchanged but
for one loss hook: a step pre-hook on the optimizer of the actor (PPO: of the whole policy)
adds the gradient of every term's ``actor_term`` on the minibatch SB3 just used, and one on the
critic's optimizer (PPO: the same optimizer) that of ``critic_term``. Adding a term's gradient
just before the step is adding the term to SB3's loss, with one difference on PPO: SB3 clips
the gradient norm before the step, so the smoothing gradient is not clipped. The minibatch is
recorded by the buffer (:class:`SmoothingReplayBuffer`, :class:`SmoothingRolloutBuffer`,
installed by the subclasses), so SB3's ``train`` is not touched.

The terms act on the *policy mean*, as the papers apply them to stochastic policies: TD3's
actor, SAC's ``tanh(mean)`` (``actor(obs, deterministic=True)``), PPO's Gaussian mean
(``get_distribution(obs).mode()``), in the units SB3 gives them; the critic is TD3's and SAC's
Q heads, PPO's value function. The formulas are those of this project's ``agents.methods``
(``caps``, ``l2c2``, ``lcp``), whose tests check the two against each other on the same batch:

* :class:`CAPSLoss`: ``lambda_t mean ||pi(s) - pi(s')|| + lambda_s mean ||pi(s) - pi(s~)||``,
  ``s~ ~ N(s, sigma^2)`` (Mysore et al. 2021);
* :class:`L2C2Loss`: ``mean w(u) ||pi(s) - pi(s_bar)||^2`` on the policy and, with
  ``critic_gain``, ``critic_gain mean w(u) mean_heads (Q(s, a) - Q(s_bar, a))^2`` on the
  critic, ``s_bar = s + scale (s' - s) u``, ``u ~ U(0, 1)`` (Kobayashi 2022);
* :class:`LCPLoss`: ``lambda_gp mean ||d pi(s) / ds||_F^2`` (Chen et al. 2024).

PPO's rollout buffer has no next observations: :class:`SmoothingRolloutBuffer` takes
``s'_t = s_{t+1}`` of the same sub-env, and ``s_t`` itself where an episode ends or the
rollout does (those rows add no temporal difference).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from smoothgym import validation

if TYPE_CHECKING:
    import torch as th

__all__ = [  # noqa: F822 - the SB3 subclasses are defined on first use (module __getattr__)
    "CAPSLoss", "L2C2Loss", "LCPLoss", "SmoothPPO", "SmoothSAC", "SmoothTD3", "SmoothingLoss",
    "SmoothingReplayBuffer", "SmoothingRolloutBuffer",
]

#: Names defined on first use (they subclass SB3 classes; torch and SB3 are imported then).
_LAZY = ("SmoothPPO", "SmoothSAC", "SmoothTD3", "SmoothingReplayBuffer",
         "SmoothingRolloutBuffer")

Policy = Callable[["th.Tensor"], "th.Tensor"]
Critic = Callable[["th.Tensor", "th.Tensor"], "th.Tensor"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        _build()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class SmoothingLoss:
    """Base class of a loss term: ``actor_term`` and ``critic_term`` return a scalar or None.

    Both get the minibatch's ``obs``, ``next_obs`` and ``actions``, the policy mean ``policy``
    (observations -> actions, differentiable), the ``critic`` (``(obs, actions) -> (H, B, 1)``)
    and a torch ``generator`` for the term's random draws.
    """

    def actor_term(self, policy: Policy, critic: Critic, obs: th.Tensor, next_obs: th.Tensor,
                   actions: th.Tensor, generator: th.Generator) -> th.Tensor | None:
        return None

    def critic_term(self, policy: Policy, critic: Critic, obs: th.Tensor, next_obs: th.Tensor,
                    actions: th.Tensor, generator: th.Generator) -> th.Tensor | None:
        return None


@dataclass
class CAPSLoss(SmoothingLoss):
    """CAPS's temporal and spatial terms on the policy mean (module doc; defaults as
    ``agents.methods.caps``)."""

    lambda_t: float = 0.1
    lambda_s: float = 0.5
    sigma: float = 0.2

    def __post_init__(self) -> None:
        for key in ("lambda_t", "lambda_s", "sigma"):
            setattr(self, key, validation.nonnegative_real(getattr(self, key), key))

    def actor_term(self, policy, critic, obs, next_obs, actions, generator):
        import torch as th

        if self.lambda_t == 0 and self.lambda_s == 0:
            return None
        a = policy(obs)
        total = a.new_zeros(())
        if self.lambda_t > 0:
            total = total + self.lambda_t * th.linalg.vector_norm(
                a - policy(next_obs), dim=-1).mean()
        if self.lambda_s > 0:
            noise = th.randn(obs.shape, generator=generator, dtype=obs.dtype,
                             device=obs.device)
            total = total + self.lambda_s * th.linalg.vector_norm(
                a - policy(obs + self.sigma * noise), dim=-1).mean()
        return total


@dataclass
class L2C2Loss(SmoothingLoss):
    """L2C2's locally Lipschitz terms on the policy mean and the critic (module doc; defaults
    and the weight ``w(u)`` as ``agents.methods.l2c2``)."""

    lambda_min: float = 1e-5
    lambda_max: float = 1e-3
    scale: float = 1.0
    critic_gain: float = 1.0

    def __post_init__(self) -> None:
        self.lambda_min = validation.positive_real(self.lambda_min, "lambda_min")
        self.lambda_max = validation.positive_real(self.lambda_max, "lambda_max")
        if self.lambda_max * self.lambda_min >= (self.lambda_max - self.lambda_min) ** 2:
            raise ValueError("lambda_max / lambda_min must exceed (3 + sqrt(5)) / 2")
        self.scale = validation.positive_real(self.scale, "scale")
        self.critic_gain = validation.nonnegative_real(self.critic_gain, "critic_gain")

    def _local(self, obs, next_obs, generator):
        import torch as th

        u = th.rand(obs.shape, generator=generator, dtype=obs.dtype, device=obs.device)
        e = self.lambda_min / (self.lambda_max - self.lambda_min)
        power = u.shape[-1] * (1.0 - self.lambda_max * e
                               / math.sqrt(self.lambda_min * self.lambda_max))
        w = self.lambda_max * e / (u.amax(dim=-1).pow(power) + e)
        return obs + self.scale * (next_obs - obs) * u, w

    def actor_term(self, policy, critic, obs, next_obs, actions, generator):
        s_bar, w = self._local(obs, next_obs, generator)
        return (w * (policy(obs) - policy(s_bar)).square().sum(dim=-1)).mean()

    def critic_term(self, policy, critic, obs, next_obs, actions, generator):
        if self.critic_gain == 0:
            return None
        s_bar, w = self._local(obs, next_obs, generator)
        q_s, q_bar = critic(obs, actions).squeeze(-1), critic(s_bar, actions).squeeze(-1)
        return self.critic_gain * (w * (q_s - q_bar).square().mean(dim=0)).mean()


@dataclass
class LCPLoss(SmoothingLoss):
    """LCP's gradient penalty on the policy mean (module doc; default as ``agents.methods.lcp``)."""

    lambda_gp: float = 0.002

    def __post_init__(self) -> None:
        self.lambda_gp = validation.nonnegative_real(self.lambda_gp, "lambda_gp")

    def actor_term(self, policy, critic, obs, next_obs, actions, generator):
        import torch as th

        if self.lambda_gp == 0:
            return None
        x = obs.detach().requires_grad_(True)
        a = policy(x)
        total = x.new_zeros(x.shape[0])
        for j in range(a.shape[-1]):
            (row,) = th.autograd.grad(a[:, j].sum(), x, create_graph=True)
            total = total + row.square().sum(dim=-1)
        return self.lambda_gp * total.mean()


def _build() -> None:
    """Define the SB3 subclasses (imports SB3 and torch) as module attributes."""
    if "SmoothTD3" in globals():
        return
    import torch as th
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer

    # -- the buffers that record SB3's minibatch ---------------------------------------


    class SmoothingReplayBuffer(ReplayBuffer):
        """SB3's ``ReplayBuffer``; ``last`` is the latest sample (what TD3 / SAC update on)."""

        last: Any = None

        def sample(self, batch_size: int, env: Any = None) -> Any:
            self.last = super().sample(batch_size, env)
            return self.last


    class SmoothingRolloutBuffer(RolloutBuffer):
        """SB3's ``RolloutBuffer`` with next observations (module doc); ``last`` is the latest
        minibatch and ``last_next_obs`` its next observations."""

        last: Any = None
        last_next_obs: th.Tensor | None = None

        def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
            super().compute_returns_and_advantage(last_values, dones)
            obs = self.observations
            nxt = obs.copy()
            nxt[:-1] = obs[1:]  # s_{t+1} of the same sub-env
            ends = np.concatenate([self.episode_starts[1:], np.ones_like(self.episode_starts[:1])])
            nxt[ends.astype(bool)] = obs[ends.astype(bool)]  # an episode's or the rollout's end
            self.next_observations = self.swap_and_flatten(nxt)

        def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> Any:
            self.last = super()._get_samples(batch_inds, env)
            self.last_next_obs = self.to_torch(self.next_observations[batch_inds])
            return self.last


    # -- the algorithms ---------------------------------------------------------------


    def _terms(losses: Sequence[SmoothingLoss], hook: str, args: tuple) -> th.Tensor | None:
        total = None
        for loss in losses:
            term = getattr(loss, hook)(*args)
            if term is not None:
                total = term if total is None else total + term
        return total


    class _Smoothing:
        """The loss hook shared by the three subclasses (module doc)."""

        smoothing: list[SmoothingLoss]
        policy: Any

        def _init_smoothing(self, smoothing: Sequence[SmoothingLoss] | None) -> None:
            self.smoothing = list(smoothing or [])
            for loss in self.smoothing:
                if not isinstance(loss, SmoothingLoss):
                    raise TypeError(f"smoothing must hold SmoothingLoss terms, got {loss!r}")

        def _install_hooks(self, actor_opt: th.optim.Optimizer, critic_opt: th.optim.Optimizer,
                           critic_scale: float = 1.0) -> None:
            seed = getattr(self, "seed", None)
            self._smoothing_gen = th.Generator(device=self.device).manual_seed(
                0 if seed is None else int(seed))

            def add(hook: str, scale: float) -> Callable[..., None]:
                def pre_step(optimizer: Any, args: Any, kwargs: Any) -> None:
                    batch = self._smoothing_batch()
                    if batch is None or not self.smoothing:
                        return
                    term = _terms(self.smoothing, hook, (self._policy_mean, self._critic_values,
                                                         *batch, self._smoothing_gen))
                    if term is not None:
                        (scale * term).backward()
                return pre_step

            actor_opt.register_step_pre_hook(add("actor_term", 1.0))
            critic_opt.register_step_pre_hook(add("critic_term", critic_scale))


        def _excluded_save_params(self) -> list[str]:
            return [*super()._excluded_save_params(), "_smoothing_gen"]  # rebuilt on load


    def _q_heads(critic: Any) -> Critic:
        return lambda obs, actions: th.stack(critic(obs, actions))


    class _OffPolicySmoothing(_Smoothing):
        """What SmoothTD3 and SmoothSAC share: the recording replay buffer, the hooks on the
        actor's and critic's optimizers, the twin Q heads and the recorded minibatch."""

        def __init__(self, *args: Any, smoothing: Sequence[SmoothingLoss] | None = None,
                     **kwargs: Any) -> None:
            self._init_smoothing(smoothing)
            kwargs.setdefault("replay_buffer_class", SmoothingReplayBuffer)
            super().__init__(*args, **kwargs)

        def _setup_model(self) -> None:
            super()._setup_model()
            self._install_hooks(self.actor.optimizer, self.critic.optimizer)

        def _critic_values(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
            return _q_heads(self.critic)(obs, actions)

        def _smoothing_batch(self) -> tuple | None:
            last = getattr(self.replay_buffer, "last", None)
            return None if last is None else (last.observations, last.next_observations,
                                              last.actions)


    class SmoothTD3(_OffPolicySmoothing, TD3):
        """SB3's TD3 with the ``smoothing`` loss terms (module doc); other arguments are TD3's."""

        def _policy_mean(self, obs: th.Tensor) -> th.Tensor:
            return self.actor(obs)


    class SmoothSAC(_OffPolicySmoothing, SAC):
        """SB3's SAC with the ``smoothing`` loss terms on its mean action ``tanh(mu(s))``."""

        def _policy_mean(self, obs: th.Tensor) -> th.Tensor:
            return self.actor(obs, deterministic=True)


    class SmoothPPO(_Smoothing, PPO):
        """SB3's PPO with the ``smoothing`` loss terms on its Gaussian mean; the critic terms are
        weighted by ``vf_coef``, as the value loss is."""

        def __init__(self, *args: Any, smoothing: Sequence[SmoothingLoss] | None = None,
                     **kwargs: Any) -> None:
            self._init_smoothing(smoothing)
            kwargs.setdefault("rollout_buffer_class", SmoothingRolloutBuffer)
            super().__init__(*args, **kwargs)

        def _setup_model(self) -> None:
            super()._setup_model()
            self._install_hooks(self.policy.optimizer, self.policy.optimizer, self.vf_coef)

        def _policy_mean(self, obs: th.Tensor) -> th.Tensor:
            return self.policy.get_distribution(obs).mode()

        def _critic_values(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
            return self.policy.predict_values(obs).unsqueeze(0)

        def _smoothing_batch(self) -> tuple | None:
            buf = self.rollout_buffer
            last = getattr(buf, "last", None)
            return None if last is None else (last.observations, buf.last_next_obs, last.actions)

    for cls in (SmoothingReplayBuffer, SmoothingRolloutBuffer, SmoothTD3, SmoothSAC,
                SmoothPPO):
        cls.__module__, cls.__qualname__ = __name__, cls.__name__  # pickled by reference
        globals()[cls.__name__] = cls
