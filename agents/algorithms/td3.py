"""TD3 (Fujimoto, van Hoof and Meger 2018) with a pluggable actor and smoothing methods.

Read top to bottom: the configuration (defaults = the LipsNet paper's table 13), the TD target,
then the agent. Its interaction loop (uniform random actions for ``random_steps``, then the
actor plus Gaussian exploration noise; episode bookkeeping; ``iteration`` / ``learn``) is
:class:`agents.algorithms.off_policy.OffPolicyAgent`'s, shared with the model-based agents; here
are what
a step stores (the transition with the methods' fields) and the update, written as in
CleanRL's ``td3_continuous_action.py`` and
SB3's ``TD3.train``: the clipped double-Q target with target policy smoothing, the critic loss
``MSE(Q1, y) + MSE(Q2, y)`` and its ``backward()`` / ``step()``, then every ``policy_delay``
updates the actor loss ``-mean Q1(s, pi(s))`` and its ``backward()`` / ``step()`` and the Polyak
averaging of the targets. Autograd computes every gradient.

Conventions:

* The agent works in normalised action units ``[-1, 1]``; the env is wrapped with Gymnasium's
  ``RescaleAction`` onto its own bounds. Exploration noise (0.1), target noise (0.2) and its
  clip (0.5) are therefore fractions of the half-range, as in CleanRL and SB3.
* Only ``terminated`` stops bootstrapping: a time-limit truncation still bootstraps from the
  observation it ended on, ``y = r + gamma * (1 - terminated) * min(Q1', Q2')``.
* The loop alternates ``train_freq`` env steps and ``gradient_steps`` updates (50 / 50 in the
  paper). Checkpoints happen only between iterations, where the whole state is known.
* Smoothing methods (:mod:`agents.methods`) are called at fixed points and never
  special-cased: ``wrap_env`` on the env, ``make_actor`` before the optimizers,
  ``buffer_fields`` for the replay buffer, ``critic_loss`` / ``actor_loss`` added to the losses.

Where the speed comes from (CPU, small networks, where Python overhead dominates): one batched
twin-critic module (one bmm per layer for both Q's), the iteration's minibatches and target
noise drawn up front in one call each, a frozen critic during the actor's backward (no critic
weight gradients that nobody uses), fused Adam, and one ``_foreach_lerp_`` for all targets.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import torch

from agents.algorithms.actor_critic import ActorCriticAgent
from agents.algorithms.off_policy import (  # noqa: F401  (resolve_device: part of this API)
    OffPolicyConfig,
    pickle_env,
    resolve_device,
)
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import method_records
from agents.networks.actors import ActorFactory
from agents.networks.critics import TwinCritic
from agents.utils import jsonable, polyak_update


@dataclass
class TD3Config(OffPolicyConfig):
    """Every TD3 hyperparameter; the defaults are the paper's table 13 (appendix H)."""

    buffer_size: int = 1_000_000  # replay buffer capacity
    learning_starts: int = 1000  # "buffer warm-up size": transitions before updates begin
    batch_size: int = 100
    gamma: float = 0.99
    tau: float = 0.005  # target soft-update rate
    target_noise: float = 0.2  # target policy smoothing std (normalised action units)
    target_noise_clip: float = 0.5
    exploration_noise: float = 0.1  # Gaussian exploration std (normalised action units)
    policy_delay: int = 2  # critic updates per actor / target update
    random_steps: int = 25_000  # initial uniformly random interaction steps
    train_freq: int = 50  # env steps per iteration
    gradient_steps: int = 50  # updates per iteration
    actor_lr: float = 1e-3  # eta_f
    k_lr: float = 1e-5  # eta_k, LipsNet's K(x) (ignored by actors without K)
    critic_lr: float = 1e-3
    critic_hidden_sizes: tuple[int, ...] = (64, 64)  # ReLU

    def __post_init__(self) -> None:
        self.validate()

    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        "positive_int": ("buffer_size", "batch_size", "policy_delay", "train_freq"),
        "nonnegative_int": ("learning_starts", "random_steps", "gradient_steps"),
        "unit_interval": ("gamma", "tau"),
        "nonnegative_real": ("target_noise", "target_noise_clip", "exploration_noise"),
        "positive_real": ("actor_lr", "k_lr", "critic_lr"),
        "sizes": ("critic_hidden_sizes",),
    }

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self._check_fields()
        self._validate_loop_fields()


def td_target(
    rewards: torch.Tensor, terminated: torch.Tensor, next_q: torch.Tensor, gamma: float
) -> torch.Tensor:
    """``r + gamma * (1 - terminated) * next_q``: truncated transitions keep bootstrapping."""
    return rewards + gamma * (1.0 - terminated) * next_q


# -- the agent --------------------------------------------------------------------------------


class TD3(ActorCriticAgent):
    """TD3 on any Gymnasium env with a bounded Box action space.

    Args:
        env: the training env (``agents.algorithms.envs.make_env`` builds the standard stack). It is
            wrapped here by each method's ``wrap_env(training=True)``, then with
            ``RescaleAction(-1, 1)`` (and float32 observations if needed).
        actor: a registered actor name (``mlp``, ``mlp-sn``, ``lipsnet-g``, ``lipsnet-l``, ...)
            or a factory ``(obs_dim, act_dim, **options) -> nn.Module`` (see
            agents.networks.actors).
        actor_options: options for the actor (e.g. ``penalty``, ``k_init``, ``layer_norms``).
        config: TD3 hyperparameters (default: paper table 13).
        seed: seeds network init (torch), sampling and target noise (a torch Generator),
            random and exploration actions (a numpy Generator) and the env's first reset.
        methods: smoothing methods (``agents.methods.make_methods(["caps", ...])``); their
            loss terms are summed.
        device: where the networks train (``"cpu"``, ``"cuda"``, ``"auto"`` = CUDA when
            available). The replay buffer and the random streams stay on the CPU, so a seed
            gives the same batches and noise on every device.
    """

    algo = "td3"

    def __init__(
        self, env: gym.Env, actor: str | ActorFactory = "mlp",
        actor_options: Mapping[str, Any] | None = None, config: TD3Config | None = None,
        seed: int = 0, *, methods: Sequence[SmoothingMethod] = (),
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = config if config is not None else TD3Config()
        if not isinstance(self.config, TD3Config):
            raise TypeError(f"config must be a TD3Config, got {type(self.config).__name__}")
        self._setup(env, actor, actor_options, seed, methods, device)
        cfg = self.config
        self.actor_target = copy.deepcopy(self.actor).eval().requires_grad_(False)
        self.critic = TwinCritic(self.obs_dim, self.act_dim, cfg.critic_hidden_sizes
                                 ).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self._make_optimizers(self.critic)
        # Flat lists for the Polyak update (one _foreach_lerp_ over actor and critic) and for
        # freezing the critic during the actor's backward.
        self._critic_params = list(self.critic.parameters())
        self._online = list(self.actor.parameters()) + self._critic_params
        self._target = list(self.actor_target.parameters()) + list(
            self.critic_target.parameters())
        self._online_buffers = [b for b in self.actor.buffers() if b.is_floating_point()]
        self._target_buffers = [b for b in self.actor_target.buffers() if b.is_floating_point()]
        self._make_buffer()

    # -- learning ---------------------------------------------------------------------------

    @torch.no_grad()
    def compute_target(self, rewards: torch.Tensor, terminated: torch.Tensor,
                       next_obs: torch.Tensor, noise: torch.Tensor | None = None
                       ) -> torch.Tensor:
        """Clipped double-Q target with target policy smoothing, shape (B, 1).

        ``noise`` is the already scaled and clipped smoothing noise (B, act_dim); drawn here
        from the agent's generator when not given.
        """
        cfg = self.config
        next_a = self.actor_target(next_obs)
        if noise is None and cfg.target_noise > 0:
            noise = self._target_noise(next_a.shape).to(self.device)
        if noise is not None:
            next_a = (next_a + noise).clamp_(-1.0, 1.0)
        next_q = self.critic_target(next_obs, next_a).amin(dim=0)
        return td_target(rewards, terminated, next_q, cfg.gamma)

    def _target_noise(self, shape: tuple[int, ...] | torch.Size) -> torch.Tensor:
        cfg = self.config
        noise = torch.randn(shape, generator=self.gen).mul_(cfg.target_noise)
        return noise.clamp_(-cfg.target_noise_clip, cfg.target_noise_clip)

    def update(self, n_updates: int) -> None:
        """``n_updates`` gradient steps (critic every step, actor and targets every delay).

        The iteration's batches and target-smoothing noise are drawn up front (one random call
        each); the buffer does not change during the updates, so this is the same distribution
        as drawing them one by one.
        """
        if n_updates <= 0:
            return
        cfg, buf = self.config, self.buffer
        self.actor.train()
        all_rows = buf.sample_rows(n_updates, cfg.batch_size, self.gen).to(self.device)
        all_noise = (self._target_noise((n_updates, cfg.batch_size, self.act_dim)
                                        ).to(self.device) if cfg.target_noise > 0 else None)
        for i in range(n_updates):
            batch = buf.split(all_rows[i])
            ctx = UpdateContext(self.actor, self.critic, batch, None, self.gen, algo=self.algo)

            # critic: MSE(Q1, y) + MSE(Q2, y), plus the methods' critic terms
            target = self.compute_target(batch.rewards, batch.terminated, batch.next_obs,
                                         None if all_noise is None else all_noise[i])
            q = self.critic(batch.obs, batch.actions)  # (2, B, 1)
            critic_loss = (q - target).square().mean(dim=(1, 2)).sum()
            for term in self._method_terms("critic_loss", ctx):
                critic_loss = critic_loss + term
            self.critic_opt.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic_opt.step()
            self.n_updates += 1

            if self.n_updates % cfg.policy_delay == 0:
                # actor: -mean Q1(s, pi(s)), plus the methods' actor terms. The critic is
                # frozen meanwhile: autograd computes dQ1/da but no critic weight gradients.
                for p in self._critic_params:
                    p.requires_grad_(False)
                try:
                    ctx.actions = self.actor(batch.obs)
                    actor_loss = -self.critic.q1(batch.obs, ctx.actions).mean()
                    for term in self._method_terms("actor_loss", ctx):
                        actor_loss = actor_loss + term
                    self.actor_opt.zero_grad(set_to_none=True)
                    actor_loss.backward()  # LipsNet's penalty gradient joins here
                    self.actor_opt.step()
                finally:
                    for p in self._critic_params:
                        p.requires_grad_(True)

                # targets: theta' <- (1 - tau) theta' + tau theta
                polyak_update(self._target, self._online, cfg.tau,
                              buffers=(self._target_buffers, self._online_buffers))
                self.last_losses["actor"] = actor_loss.detach()
                self._last_obs_batch = batch.obs
        self.last_losses["critic"] = critic_loss.detach()

    # -- state ------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (the env pickled when it can be)."""
        env_bytes = pickle_env(self._base_env)
        return {
            "config": self.config.to_dict(),
            "actor_name": self.actor_name,
            "actor_options": jsonable(self.actor_options),
            "methods": method_records(self.methods),
            "seed": self.seed,
            "dims": (self.obs_dim, self.act_dim),
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            **self._loop_state(),
            "env": env_bytes,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError when it belongs to a different setup."""
        self._check_identity(state, self._identity())
        self._load_networks(state, ("actor", "actor_target", "critic", "critic_target"))
        self.buffer.load_state_dict(state["buffer"])
        torch.set_rng_state(state["torch_rng"])
        self._load_loop_state(state)
