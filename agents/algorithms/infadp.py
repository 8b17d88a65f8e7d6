"""INFADP: infinite-horizon approximate dynamic programming through an exact model.

The algorithm the LipsNet paper trained its double integrator with (section 4.1, appendix E,
table 9; Li 2023, "Reinforcement Learning for Sequential Decision and Optimal Control").
Read top to bottom: the configuration, then the two losses, then the update.

Each iteration takes ``train_freq`` (8) env steps with the deterministic policy (table 9: no
exploration noise), stores ``(observation, clean state)``, then makes ``gradient_steps`` (1)
updates, each one value step and one policy step on the same batch of 64 stored states:

* value (policy evaluation), no gradient through the rollout: roll the model n steps under pi
  from the clean states, ``target = sum_{k<n} gamma^k r_k + gamma^n V'(x_n)``, and minimise
  ``mean (V(x) - target)^2``; then soft-update ``V' <- (1 - tau) V' + tau V`` (tau 0.2);
* policy (policy improvement), gradient through pi **and the model**, V' frozen: maximise
  ``mean(sum_{k<n} gamma^k r_k + gamma^n V'(x_n))``. A LipsNet actor adds its
  ``lambda * mean(K(x)^2)`` gradient in the same backward pass (order-proof).

Two settings table 9 does not state, with the original implementation's values in the double
integrator's hyperparameter table (``agents/hyperparams/infadp.toml``, what ``agents.train`` and
the sweeps use) and the neutral ones as this class's defaults:

* ``alternate_updates``: the original alternated the two steps (value on even, policy on odd
  update counts; table 9's "1 update per iteration" is one of the two); False does both on
  every update;
* ``reward_scale``: the original multiplied every model reward by 0.1 inside both losses
  (V is learned in those units). The returns the env reports are unscaled; what the scale
  changes is the weight of LipsNet's ``lambda * mean(K^2)`` against the return, 10x at 0.1.

Termination inside a rollout masks
later rewards and the bootstrap (the model includes the env's -100 penalty). What the policy
sees at the first rollout step follows the original (``rollout_obs``; see
:mod:`agents.algorithms.model_based`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from agents.algorithms.model_based import ModelBasedAgent, ModelBasedConfig, Rollout


@dataclass
class INFADPConfig(ModelBasedConfig):
    """INFADP hyperparameters; the defaults are paper table 9 (double integrator)."""

    alternate_updates: bool = False  # the original: value and policy steps on alternate updates
    reward_scale: float = 1.0  # model rewards times this in both losses (the original: 0.1)

    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        **ModelBasedConfig.FIELD_CHECKS,
        "bool": (*ModelBasedConfig.FIELD_CHECKS["bool"], "alternate_updates"),
        "positive_real": (*ModelBasedConfig.FIELD_CHECKS["positive_real"], "reward_scale")}


class INFADP(ModelBasedAgent):
    """INFADP on a SmoothGym env with a differentiable model (``smoothgym.dynamics.models``).

    Args:
        env: the training env (``agents.algorithms.envs.make_env`` builds the standard stack).
        actor: a registered actor name (``mlp``, ``mlp-sn``, ``lipsnet-g``, ``lipsnet-l``,
            ``lipsnet-g-env``, ``lipsnet-l-env``, ...) or a factory.
        actor_options: options for the actor.
        config: INFADP hyperparameters (default: paper table 9).
        seed: seeds network init, batch sampling, exploration and the env's first reset.
        model: the env's model (default: :func:`smoothgym.dynamics.models.model_for_env`).
    """

    config_class: ClassVar[type[ModelBasedConfig]] = INFADPConfig
    algo: ClassVar[str] = "infadp"
    config: INFADPConfig

    @property
    def reward_scale(self) -> float:
        """The factor of every model reward in the losses (``config.reward_scale``)."""
        return self.config.reward_scale

    def policy_loss(self, obs: torch.Tensor, state: torch.Tensor,
                    rollout: Rollout | None = None) -> torch.Tensor:
        """``-mean(sum_{k<n} gamma^k c r_k + gamma^n V'(x_n))`` through the policy and the model
        (``c``: ``reward_scale``).

        ``rollout``: a differentiable rollout of the policy from this batch, reused (V' is read
        now, after the value step); by default the model is rolled here.
        """
        n = self.config.prediction_steps
        ro = self.rollout(obs, state, n) if rollout is None else rollout
        return -(ro.returns + self.bootstrap(ro, n)).mean()

    def update(self, n_updates: int) -> None:
        """``n_updates`` updates, each a value step then a policy step on one sampled batch."""
        cfg = self.config
        for _ in range(n_updates):
            obs, state = self.buffer.sample(cfg.batch_size, self.gen)
            do_value = not cfg.alternate_updates or self.n_updates % 2 == 0
            do_policy = not cfg.alternate_updates or self.n_updates % 2 == 1
            # One model rollout serves both steps: the value step reads its numbers (the policy
            # is not changed by it), the policy step its graph.
            ro = self.rollout(obs, state, cfg.prediction_steps) if do_policy else None
            if do_value:
                loss_v, _ = self.value_loss(obs, state, ro)
                self.critic_step(loss_v)
                self.last_losses["critic"] = loss_v.detach()
            if do_policy:
                loss_pi = self.policy_loss(obs, state, ro)
                self.actor_step(loss_pi)
                self.last_losses["actor"] = loss_pi.detach()
                self._last_obs_batch = obs
            self.n_updates += 1
