"""SAC (Haarnoja et al. 2018) with a pluggable actor as the policy's mean, and smoothing methods.

The policy is a squashed Gaussian: ``a = tanh(u)``, ``u ~ N(mu(s), sigma(s)^2)``. Its mean action
``tanh(mu(s))`` is the registered actor network (:mod:`agents.networks.actors`: any of them,
LipsNet included, whose contract is an output in [-1, 1]); ``mu(s) = atanh(actor(s))``, and the
log standard deviation is a separate ReLU MLP of the observation (``log_std_hidden_sizes``;
``()`` makes it one state-independent parameter per action), clamped to [-20, 2] as in SB3.
The deterministic policy, the one evaluated and exported, is the actor itself: ``tanh(mu(s))``,
SB3's ``deterministic=True`` action. The smoothing methods' loss terms act on it (the policy
mean, :class:`agents.methods.base.UpdateContext`).

The update, read top to bottom in :meth:`SAC.update`, is the SAC paper's (and SB3's
``SAC.train``): the soft clipped double-Q target
``y = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s'))`` with
``a' ~ pi(.|s')``, the critic loss ``0.5 sum_j MSE(Q_j(s, a), y)``, the actor loss
``mean(alpha log pi(a~|s) - min_j Q_j(s, a~))`` with the reparameterised ``a~ = tanh(mu +
sigma eps)``, then the temperature loss ``-mean(log_alpha (log pi(a~|s) + H_target))`` with
``H_target = -act_dim`` (automatic entropy tuning, the second SAC paper, 2018b) and the Polyak
average of the critic targets. Autograd computes every gradient. The loop (uniformly random
actions for ``random_steps``, then draws of the policy; ``train_freq`` steps then
``gradient_steps`` updates) is :class:`agents.algorithms.off_policy.OffPolicyAgent`'s.

Defaults: SB3's ``SAC`` (the SAC paper's table 1 settings: Adam 3e-4, batch 256, tau 0.005,
gamma 0.99, one update per env step, ``ent_coef="auto"`` from 1.0, 100 warm-up steps), with
the critic's and the log-std network's widths those of TD3 here ((64, 64), as the actors').

Random draws: the numpy Generator ``rng`` gives the random actions and the exploration noise
``eps`` (one draw per step); the torch Generator ``gen`` the minibatches and the update's
``eps``, so a seed fixes the run and a checkpoint continues it exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.algorithms.actor_critic import ActorCriticAgent
from agents.algorithms.off_policy import OffPolicyConfig, pickle_env
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.methods.registry import method_records
from agents.networks.actors import ActorFactory
from agents.networks.critics import TwinCritic
from agents.utils import jsonable, polyak_update
from smoothgym import validation

__all__ = ["LOG_STD_MAX", "LOG_STD_MIN", "SAC", "SACConfig", "LogStd", "squashed_sample"]

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's clamp of the log standard deviation
_ATANH_LIMIT = 1.0 - 1e-6  # |actor(s)| is clamped here before atanh (|mu| <= 7.25)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass
class SACConfig(OffPolicyConfig):
    """Every SAC hyperparameter; the defaults are SB3's ``SAC`` (module doc)."""

    buffer_size: int = 1_000_000
    learning_starts: int = 100  # transitions before updates begin
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005  # target soft-update rate
    random_steps: int = 100  # initial uniformly random actions (SB3: until learning_starts)
    train_freq: int = 1  # env steps per iteration
    gradient_steps: int = 1  # updates per iteration
    actor_lr: float = 3e-4  # the mean network and the log-std network
    k_lr: float = 1e-5  # LipsNet's K(x) (ignored by actors without K)
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4  # the temperature's
    init_alpha: float = 1.0  # the temperature's initial value (SB3: ent_coef="auto" -> 1.0)
    autotune: bool = True  # learn alpha for the target entropy (False: alpha = init_alpha)
    target_entropy: float | None = None  # None: -act_dim
    target_update_interval: int = 1  # updates between Polyak averages of the critic targets
    critic_hidden_sizes: tuple[int, ...] = (64, 64)  # ReLU
    log_std_hidden_sizes: tuple[int, ...] = (64, 64)  # ReLU; () = state-independent

    #: the help of the fields no other algorithm has (``python -m agents.train --help``)
    FIELD_HELP: ClassVar[dict[str, str]] = {
        "alpha_lr": "SAC temperature learning rate", "init_alpha": "SAC initial temperature",
        "autotune": "learn SAC's temperature for --target-entropy (--no-autotune: fixed)",
        "target_entropy": "SAC target entropy (default: -act_dim)",
        "target_update_interval": "updates between Polyak averages of the critic targets",
        "log_std_hidden_sizes": "SAC log-std network widths (none: state-independent)",
    }
    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        "positive_int": ("buffer_size", "batch_size", "train_freq", "target_update_interval"),
        "nonnegative_int": ("learning_starts", "random_steps", "gradient_steps"),
        "unit_interval": ("gamma", "tau"),
        "positive_real": ("actor_lr", "k_lr", "critic_lr", "alpha_lr", "init_alpha"),
        "bool": ("autotune",),
        "sizes": ("critic_hidden_sizes", "log_std_hidden_sizes"),
    }

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self._check_fields()
        if self.target_entropy is not None:
            self.target_entropy = validation.finite_real(self.target_entropy, "target_entropy")
        self._validate_loop_fields()


class LogStd(nn.Module):
    """``log sigma(s)``: a ReLU MLP of the observation, or one parameter per action dimension
    (``hidden_sizes=()``, initialised at 0), clamped to ``[LOG_STD_MIN, LOG_STD_MAX]``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        if hidden_sizes:
            sizes = (obs_dim, *hidden_sizes, act_dim)
            layers: list[nn.Module] = []
            for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
                layers.append(nn.Linear(a, b))
                if i < len(sizes) - 2:
                    layers.append(nn.ReLU())
            self.net: nn.Module | None = nn.Sequential(*layers)
            self.log_std = None
        else:
            self.net = None
            self.log_std = nn.Parameter(torch.zeros(act_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(obs) if self.net is not None else self.log_std.expand(obs.shape[0], -1)
        return out.clamp(LOG_STD_MIN, LOG_STD_MAX)


def squashed_sample(mean_action: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(a, log pi(a|s))`` of ``a = tanh(atanh(mean_action) + exp(log_std) * eps)``, shapes
    ``(B, act_dim)`` and ``(B, 1)``.

    ``log pi = sum_j [log N(u_j; mu_j, sigma_j) - log(1 - tanh(u_j)^2)]`` with
    ``log N = -eps^2 / 2 - log sigma - log(2 pi) / 2`` and the change of variables written
    stably as ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))``.
    """
    mu = torch.atanh(mean_action.clamp(-_ATANH_LIMIT, _ATANH_LIMIT))
    u = mu + log_std.exp() * eps
    log_n = -0.5 * eps.square() - log_std - _HALF_LOG_2PI
    log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
    return torch.tanh(u), (log_n - log_det).sum(dim=-1, keepdim=True)


class SAC(ActorCriticAgent):
    """SAC on any Gymnasium env with a bounded Box action space.

    The arguments are :class:`agents.algorithms.td3.TD3`'s: ``env`` (wrapped by the methods'
    ``wrap_env(training=True)``, then ``RescaleAction(-1, 1)``), ``actor`` (a registered name or
    a factory: the policy's mean action), ``actor_options``, ``config`` (:class:`SACConfig`),
    ``seed``, ``methods``, ``device``.
    """

    algo = "sac"

    def __init__(
        self, env: gym.Env, actor: str | ActorFactory = "mlp",
        actor_options: Mapping[str, Any] | None = None, config: SACConfig | None = None,
        seed: int = 0, *, methods: Sequence[SmoothingMethod] = (),
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = config if config is not None else SACConfig()
        if not isinstance(self.config, SACConfig):
            raise TypeError(f"config must be a SACConfig, got {type(self.config).__name__}")
        self._setup(env, actor, actor_options, seed, methods, device)
        cfg = self.config
        self.log_std = LogStd(self.obs_dim, self.act_dim, cfg.log_std_hidden_sizes
                              ).to(self.device)
        self.critic = TwinCritic(self.obs_dim, self.act_dim, cfg.critic_hidden_sizes
                                 ).to(self.device)
        self.critic_target = TwinCritic(self.obs_dim, self.act_dim, cfg.critic_hidden_sizes
                                        ).to(self.device).requires_grad_(False)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self._make_optimizers(self.critic)
        self.actor_opt.add_param_group({"params": list(self.log_std.parameters()),
                                        "lr": cfg.actor_lr})
        self.target_entropy = float(-self.act_dim if cfg.target_entropy is None
                                    else cfg.target_entropy)
        self.log_alpha = torch.tensor([math.log(cfg.init_alpha)], device=self.device,
                                      requires_grad=cfg.autotune)
        if cfg.autotune:  # its own Adam group: the same arithmetic as its own optimizer
            self.actor_opt.add_param_group({"params": [self.log_alpha], "lr": cfg.alpha_lr})
        self._critic_params = list(self.critic.parameters())
        self._online = self._critic_params
        self._target = list(self.critic_target.parameters())
        self._make_buffer()

    # -- acting -------------------------------------------------------------------------------

    @torch.no_grad()
    def _behaviour_action(self, obs: np.ndarray) -> np.ndarray:
        """A draw of the policy: ``tanh(mu(s) + sigma(s) eps)``, ``eps`` from ``rng``."""
        self._obs_np[0] = obs
        x = self._obs_t.to(self.device)
        eps = torch.from_numpy(self.rng.standard_normal(self.act_dim).astype(np.float32))
        mu = torch.atanh(self.actor(x).clamp_(-_ATANH_LIMIT, _ATANH_LIMIT))
        return torch.tanh(mu + self.log_std(x).exp() * eps.to(self.device))[0].cpu().numpy()

    @property
    def alpha(self) -> float:
        """The current temperature."""
        return float(self.log_alpha.detach().exp())

    def training_scalars(self) -> dict[str, float]:
        return {"alpha": self.alpha}

    # -- learning -----------------------------------------------------------------------------

    def sample(self, obs: torch.Tensor, eps: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(mean action, a, log pi(a|s))`` for observations ``obs`` and draws ``eps``."""
        mean = self.actor(obs)
        a, logp = squashed_sample(mean, self.log_std(obs), eps)
        return mean, a, logp

    def update(self, n_updates: int) -> None:
        """``n_updates`` gradient steps: critic, actor and temperature, then the targets.

        The iteration's minibatches and the draws ``eps`` of the actor's and the target's
        actions are taken up front, one random call each (the buffer does not change during
        the updates: the same distribution as drawing them one by one). With LipsNet, its
        penalty's mean K(x)^2 runs over both s and s' (the states of the one policy call).
        """
        if n_updates <= 0:
            return
        cfg, buf = self.config, self.buffer
        if not self.actor.training:
            self.actor.train()
        all_rows = buf.sample_rows(n_updates, cfg.batch_size, self.gen).to(self.device)
        b = cfg.batch_size
        all_eps = torch.randn((n_updates, 2 * b, self.act_dim), generator=self.gen
                              ).to(self.device)
        for i in range(n_updates):
            batch = buf.split(all_rows[i])
            alpha = self.log_alpha.detach().exp()
            ctx = UpdateContext(self.actor, self.critic, batch, None, self.gen, algo=self.algo)
            # The policy on s (the actor's loss) and on s' (the target) in one call: the actor
            # does not change before its own step, so these are the values of two calls.
            means, actions, logps = self.sample(torch.cat([batch.obs, batch.next_obs]),
                                                all_eps[i])
            ctx.actions, a_pi, logp = means[:b], actions[:b], logps[:b]

            # critic: 0.5 sum_j MSE(Q_j(s, a), y), y the soft clipped double-Q target
            with torch.no_grad():
                next_a, next_logp = actions[b:], logps[b:]
                next_q = self.critic_target(batch.next_obs, next_a).amin(dim=0)
                target = batch.rewards + cfg.gamma * (1.0 - batch.terminated) * (
                    next_q - alpha * next_logp)
            q = self.critic(batch.obs, batch.actions)  # (2, B, 1)
            critic_loss = 0.5 * (q - target).square().mean(dim=(1, 2)).sum()
            for term in self._method_terms("critic_loss", ctx):
                critic_loss = critic_loss + term
            self.critic_opt.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic_opt.step()
            self.n_updates += 1

            # actor: mean(alpha log pi - min_j Q_j(s, a~)), the critic frozen meanwhile; and
            # the temperature: -mean(log_alpha (log pi + H_target)). The two losses share no
            # parameter (alpha enters the actor's detached, log pi the temperature's), so one
            # backward of their sum and one step of the optimizer holding both (log_alpha is
            # its last param group) give each its own update.
            for p in self._critic_params:
                p.requires_grad_(False)
            try:
                q_pi = self.critic(batch.obs, a_pi).amin(dim=0)
                actor_loss = (alpha * logp - q_pi).mean()
                for term in self._method_terms("actor_loss", ctx):
                    actor_loss = actor_loss + term
                loss = actor_loss
                if cfg.autotune:
                    alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)
                                   ).mean()
                    loss = loss + alpha_loss
                    self.last_losses["alpha"] = alpha_loss.detach()
                self.actor_opt.zero_grad(set_to_none=True)
                loss.backward()
                self.actor_opt.step()  # the mean, the log-std and the temperature
            finally:
                for p in self._critic_params:
                    p.requires_grad_(True)

            if self.n_updates % cfg.target_update_interval == 0:
                polyak_update(self._target, self._online, cfg.tau)
        self.last_losses["critic"] = critic_loss.detach()
        self.last_losses["actor"] = actor_loss.detach()
        self._last_obs_batch = batch.obs

    # -- state --------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (the env pickled when it can be)."""
        return {
            "config": self.config.to_dict(), "actor_name": self.actor_name,
            "actor_options": jsonable(self.actor_options),
            "methods": method_records(self.methods), "seed": self.seed,
            "dims": (self.obs_dim, self.act_dim),
            "actor": self.actor.state_dict(), "log_std": self.log_std.state_dict(),
            "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state_dict(), "torch_rng": torch.get_rng_state(),
            **self._loop_state(), "env": pickle_env(self._base_env),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError when it belongs to a different setup."""
        self._check_identity(state, self._identity())
        if "alpha_opt" in state:
            state = _merge_alpha_optimizer(state)
        self._load_networks(state, ("actor", "log_std", "critic", "critic_target"))
        try:
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
        except (RuntimeError, KeyError) as exc:
            raise ValueError(f"checkpoint mismatch: cannot load the temperature ({exc})") \
                from None
        self.buffer.load_state_dict(state["buffer"])
        torch.set_rng_state(state["torch_rng"])
        self._load_loop_state(state)


def _merge_alpha_optimizer(state: Mapping[str, Any]) -> dict[str, Any]:
    """A checkpoint of the earlier layout, where the temperature had its own Adam
    (``state["alpha_opt"]``), in today's: its group and moments appended to ``actor_opt`` as
    the last group (dropped when the run did not tune alpha, whose optimizer never stepped)."""
    state = dict(state)
    alpha_opt = state.pop("alpha_opt")
    if not state["config"].get("autotune", True):
        return state
    actor_opt = state["actor_opt"]
    n = sum(len(g["params"]) for g in actor_opt["param_groups"])
    (group,) = alpha_opt["param_groups"]
    moments = alpha_opt["state"]
    state["actor_opt"] = {
        "state": {**actor_opt["state"], **({n: moments[0]} if 0 in moments else {})},
        "param_groups": [*actor_opt["param_groups"], {**group, "params": [n]}]}
    return state
