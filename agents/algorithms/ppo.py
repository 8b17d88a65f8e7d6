"""PPO (Schulman et al. 2017) with a pluggable actor as the Gaussian policy's mean, and smoothing
methods.

The policy is ``N(actor(norm(s)), diag(exp(log_std))^2)``: its mean is the registered actor
network (:mod:`agents.networks.actors`, any of them; an output in [-1, 1]) after the
observation normaliser (:class:`agents.networks.normalizer.ObservationNormalizer`), its log
standard deviation a state-independent parameter initialised at 0 (CleanRL, SB3). The
deterministic policy, the one evaluated and exported, is the mean ``actor(norm(s))`` (SB3's
``deterministic=True``); the smoothing methods' loss terms act on it. The value function is a
separate tanh MLP with orthogonal initialisation (gains sqrt(2), output 1), on the normalised
observation.

The update, read top to bottom in :meth:`PPO.update`: ``update_epochs`` passes over the rollout
in ``num_minibatches`` shuffled minibatches; on each, the clipped surrogate
``-mean min(r A, clip(r, 1 - eps, 1 + eps) A)`` with ``r = pi(a|s) / pi_old(a|s)`` and the
minibatch's advantages normalised, the clipped value loss
``0.5 mean max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2)``, the entropy bonus, the
methods' terms, ``loss = pg - ent_coef H + actor terms + vf_coef (v_loss + critic terms)``, one
``backward()``, the gradient clipped to norm ``max_grad_norm``, one Adam step; optionally
stopped early past ``target_kl``. Advantages are GAE's on the true next observations
(:mod:`agents.algorithms.on_policy`). Autograd computes every gradient.

Defaults: CleanRL's ``ppo_continuous_action.py`` (= SB3's ``PPO`` but for the normalisation):
2048 steps per rollout, 32 minibatches, 10 epochs, Adam 3e-4 (eps 1e-5) annealed linearly to 0,
gamma 0.99, lambda 0.95, clip 0.2 (value clipping too), no entropy bonus, vf_coef 0.5, gradient
norm 0.5, observations normalised and clipped to [-10, 10], rewards scaled by the running std
of the discounted return and clipped to [-10, 10]. The observation statistics are updated after
each iteration's update with that rollout's observations, so that the policy that collected a
rollout is exactly the one its ratios start from (CleanRL updates them at every step, inside
the env).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

from agents.algorithms.envs import apply_methods, make_env, make_vec_env
from agents.algorithms.off_policy import LR_SCHEDULES, OffPolicyConfig
from agents.algorithms.on_policy import Batch, OnPolicyAgent, Rollout
from agents.methods.base import SmoothingMethod, UpdateContext
from agents.networks.actors import ActorFactory, build_actor
from agents.networks.normalizer import NormalizedActor, ObservationNormalizer
from smoothgym import validation

__all__ = ["PPO", "PPOConfig", "ValueNetwork", "gaussian_log_prob"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass
class PPOConfig(OffPolicyConfig):
    """Every PPO hyperparameter; the defaults are CleanRL's ``ppo_continuous_action.py``.

    (The base class gives ``to_dict`` / ``from_dict`` and the field checks.)
    """

    num_envs: int = 1  # sub-envs collected in lockstep
    num_steps: int = 2048  # steps of each sub-env per rollout
    num_minibatches: int = 32
    update_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_coef: float = 0.2  # the surrogate's (and with clip_vloss the value's) clip
    clip_vloss: bool = True
    norm_adv: bool = True  # normalise the advantages per minibatch
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None  # stop the epochs once the approximate KL exceeds it
    actor_lr: float = 3e-4  # every network's (CleanRL: one rate)
    k_lr: float = 1e-5  # LipsNet's K(x) (ignored by actors without K)
    lr_schedule: str = "linear"  # CleanRL's anneal_lr
    lr_final_fraction: float = 0.0
    normalize_obs: bool = True
    normalize_reward: bool = True
    log_std_init: float = 0.0
    critic_hidden_sizes: tuple[int, ...] = (64, 64)  # tanh

    #: the help of the fields no other algorithm has (``python -m agents.train --help``)
    FIELD_HELP: ClassVar[dict[str, str]] = {
        "num_envs": "PPO sub-envs collected in lockstep (native vector envs where they exist)",
        "num_steps": "PPO steps of each sub-env per rollout",
        "num_minibatches": "PPO minibatches per epoch", "update_epochs": "PPO epochs per rollout",
        "gae_lambda": "GAE lambda", "clip_coef": "PPO surrogate (and value) clip",
        "clip_vloss": "clip the PPO value loss", "norm_adv": "normalise advantages per minibatch",
        "ent_coef": "PPO entropy bonus", "vf_coef": "PPO value-loss weight",
        "max_grad_norm": "PPO gradient-norm clip",
        "target_kl": "stop PPO's epochs past this approximate KL (default: none)",
        "normalize_obs": "PPO observation normalisation (the statistics are part of the policy)",
        "normalize_reward": "PPO reward scaling by the running std of the discounted return",
        "log_std_init": "PPO initial log std of the Gaussian policy",
    }
    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        "positive_int": ("num_envs", "num_steps", "num_minibatches", "update_epochs"),
        "unit_interval": ("gamma", "gae_lambda", "lr_final_fraction"),
        "nonnegative_real": ("clip_coef", "ent_coef", "vf_coef"),
        "positive_real": ("max_grad_norm", "actor_lr", "k_lr"),
        "bool": ("clip_vloss", "norm_adv", "normalize_obs", "normalize_reward"),
        "sizes": ("critic_hidden_sizes",),
    }

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self._check_fields()
        if self.target_kl is not None:
            self.target_kl = validation.positive_real(self.target_kl, "target_kl")
        self.log_std_init = validation.finite_real(self.log_std_init, "log_std_init")
        self.lr_schedule = validation.one_of(self.lr_schedule, "lr_schedule", LR_SCHEDULES)
        if not self.critic_hidden_sizes:
            raise ValueError("critic_hidden_sizes must be positive, got ()")
        if self.num_steps * self.num_envs < self.num_minibatches:
            raise ValueError(f"num_steps * num_envs ({self.num_steps * self.num_envs}) must be "
                             f">= num_minibatches ({self.num_minibatches})")


class ValueNetwork(nn.Module):
    """``V(s)``: a tanh MLP, orthogonal initialisation (hidden gain sqrt(2), output gain 1, zero
    biases), as CleanRL's and SB3's PPO critics. ``forward(obs) -> (B, 1)``."""

    def __init__(self, obs_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        sizes = (obs_dim, *hidden_sizes, 1)
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layer = nn.Linear(a, b)
            last = i == len(sizes) - 2
            nn.init.orthogonal_(layer.weight, 1.0 if last else math.sqrt(2.0))
            nn.init.zeros_(layer.bias)
            layers += [layer] if last else [layer, nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
                      ) -> torch.Tensor:
    """``sum_j log N(a_j; mean_j, exp(log_std_j)^2)``, shape ``(B,)``."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - _HALF_LOG_2PI).sum(dim=-1)


class _StateValue(nn.Module):
    """The value function as the methods' ``critic(obs, actions) -> (1, B, 1)``."""

    def __init__(self, normalizer: nn.Module, value: nn.Module) -> None:
        super().__init__()
        self.normalizer, self.value = normalizer, value

    def forward(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        return self.value(self.normalizer(obs)).unsqueeze(0)


class PPO(OnPolicyAgent):
    """PPO on a vector env with a bounded Box action space.

    Args:
        env: a ``gymnasium.vector.VectorEnv`` with ``config.num_envs`` sub-envs in
            ``AutoresetMode.SAME_STEP`` (:func:`agents.algorithms.envs.make_vec_env` builds the
            standard stack on the native vector envs), wrapped here by each method's vector
            ``wrap_env(training=True)``; or a factory ``() -> gym.Env`` of the single training
            env (e.g. ``lambda: make_env(env_id)``), vectorised here with ``SyncVectorEnv``
            after each method's single-env ``wrap_env`` (needed by methods that wrap single envs
            only, e.g. LipsNet++'s frame stack). The agent acts in [-1, 1], mapped affinely onto
            the env's bounds when sent (as ``RescaleAction(-1, 1)``).
        actor, actor_options, seed, methods, device: as :class:`agents.algorithms.td3.TD3`'s;
            the actor is the policy's mean.
        config: PPO hyperparameters (:class:`PPOConfig`).
    """

    algo = "ppo"

    def __init__(
        self, env: gym.vector.VectorEnv | Callable[[], gym.Env], actor: str | ActorFactory = "mlp",
        actor_options: Mapping[str, Any] | None = None, config: PPOConfig | None = None,
        seed: int = 0, *, methods: Sequence[SmoothingMethod] = (),
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = cfg = config if config is not None else PPOConfig()
        if not isinstance(cfg, PPOConfig):
            raise TypeError(f"config must be a PPOConfig, got {type(cfg).__name__}")
        self._init_common(actor, actor_options, seed, methods, device)
        envs = self._vectorise(env)
        #: the env's own action space (the agent acts in [-1, 1], mapped onto it when sent)
        self.action_space = _check_box(envs)
        self.env = envs
        self.obs_dim = int(self.env.single_observation_space.shape[0])
        self.act_dim = int(self.env.single_action_space.shape[0])

        torch.manual_seed(self.seed)
        self.actor = build_actor(actor, self.obs_dim, self.act_dim, self.actor_options,
                                 self.methods).to(self.device)
        self.obs_normalizer = ObservationNormalizer(self.obs_dim).to(self.device)
        self._identity_norm = nn.Identity()
        norm = self.obs_normalizer if cfg.normalize_obs else self._identity_norm
        #: the deterministic policy on raw observations: what the methods and evaluation see
        self.policy_net = NormalizedActor(norm, self.actor) if cfg.normalize_obs else self.actor
        self.value = ValueNetwork(self.obs_dim, cfg.critic_hidden_sizes).to(self.device)
        self.critic = _StateValue(norm, self.value)
        self.log_std = nn.Parameter(torch.full((self.act_dim,), float(cfg.log_std_init),
                                               device=self.device))
        groups_fn = getattr(self.actor, "param_groups", None)
        groups = (groups_fn(cfg.actor_lr, cfg.k_lr) if callable(groups_fn)
                  else [{"params": list(self.actor.parameters()), "lr": cfg.actor_lr}])
        groups += [{"params": [self.log_std], "lr": cfg.actor_lr},
                   {"params": list(self.value.parameters()), "lr": cfg.actor_lr}]
        self.optimizer = torch.optim.Adam(groups, lr=cfg.actor_lr, eps=1e-5, fused=True)
        self._params = [p for g in self.optimizer.param_groups for p in g["params"]]
        self.gen = torch.Generator().manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self._init_loop()

    # -- envs ---------------------------------------------------------------------------------

    def _vectorise(self, env: Any) -> gym.vector.VectorEnv:
        """The training vector env with the methods' wrappers (class doc)."""
        n = self.config.num_envs
        if isinstance(env, gym.vector.VectorEnv):
            if env.num_envs != n:
                raise ValueError(f"the vector env has {env.num_envs} sub-envs, config.num_envs "
                                 f"is {n}")
            if env.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
                raise ValueError(
                    "PPO needs a vector env with autoreset_mode=AutoresetMode.SAME_STEP (the "
                    "final observations bootstrap truncated episodes), got "
                    f"{env.metadata.get('autoreset_mode')!r}; agents.algorithms.envs."
                    "make_vec_env builds one")
            return apply_methods(env, self.methods, training=True)
        if isinstance(env, gym.Env) or not callable(env):
            raise TypeError(f"PPO trains on a gymnasium.vector.VectorEnv or a factory of the "
                            f"single env, got {type(env).__name__}")
        methods = self.methods

        def one() -> gym.Env:
            return apply_methods(env(), methods, training=True)

        return gym.vector.SyncVectorEnv([one] * n, autoreset_mode=AutoresetMode.SAME_STEP)

    @staticmethod
    def training_env(env_id: str, obs_noise: Any, config: PPOConfig,
                     methods: Sequence[SmoothingMethod], *, score_all_steps: bool = False,
                     make_kwargs: Mapping[str, Any] | None = None
                     ) -> gym.vector.VectorEnv | Callable[[], gym.Env]:
        """What the run API trains on: the native vector env stack when every method wraps
        vector envs, else the single-env factory (vectorised with the methods inside)."""
        kwargs = dict(make_kwargs or {})
        if all(m.vector_env for m in methods):
            return make_vec_env(env_id, config.num_envs, obs_noise, make_kwargs=kwargs,
                                score_all_steps=score_all_steps)
        make_env(env_id, obs_noise, make_kwargs=kwargs).close()  # bad id / noise: fail now

        def factory() -> gym.Env:
            return make_env(env_id, obs_noise, make_kwargs=kwargs,
                            score_all_steps=score_all_steps)

        return factory

    # -- acting -------------------------------------------------------------------------------

    @torch.no_grad()
    def _act(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        return self.policy_net(x[None])[0].cpu().numpy()

    @torch.no_grad()
    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``a = mean + std * eps``, ``eps`` from ``rng``; ``log pi(a) = sum_j (-eps_j^2 / 2
        - log std_j) - act_dim log(2 pi) / 2`` (:func:`gaussian_log_prob` at ``a``)."""
        mean = self.policy_net(obs)
        eps = torch.from_numpy(self.rng.standard_normal(mean.shape).astype(np.float32))
        eps = eps.to(self.device)
        actions = mean + self.log_std.exp() * eps
        log_probs = (-0.5 * eps.square() - self.log_std - _HALF_LOG_2PI).sum(dim=-1)
        return actions, log_probs

    @torch.no_grad()
    def values(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs)[0, :, 0]

    def training_scalars(self) -> dict[str, float]:
        return {"std": float(self.log_std.detach().exp().mean())}

    # -- learning -----------------------------------------------------------------------------

    def _scheduled_optimizers(self) -> list[torch.optim.Optimizer]:
        return [self.optimizer]

    def update(self, rollout: Rollout) -> None:
        """``update_epochs`` passes of clipped-surrogate minibatch updates (module doc).

        The rollout's columns are gathered into one ``(T * N, F)`` table, so that a minibatch
        is one indexing (the methods' columns only when there are methods).
        """
        cfg = self.config
        size = rollout.obs.shape[0]
        mb = max(size // cfg.num_minibatches, 1)
        cols = [rollout.obs, rollout.actions, rollout.log_probs[:, None],
                rollout.advantages[:, None], rollout.returns[:, None], rollout.values[:, None]]
        if self.methods:
            cols += [rollout.next_obs, rollout.prev_obs, rollout.rewards[:, None],
                     rollout.terminated[:, None]]
        table = torch.cat(cols, dim=1)
        widths = [c.shape[1] for c in cols]
        for _ in range(cfg.update_epochs):
            order = torch.randperm(size, generator=self.gen).to(self.device)
            approx_kl = torch.zeros(())
            for start in range(0, size - mb + 1, mb):
                obs, actions, old_logp, adv, ret, v_old, *extra = table[
                    order[start:start + mb]].split(widths, dim=1)
                mean = self.policy_net(obs)
                logp = gaussian_log_prob(actions, mean, self.log_std)
                log_ratio = logp - old_logp[:, 0]
                ratio = log_ratio.exp()
                adv = adv[:, 0]
                if cfg.norm_adv and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(
                    1.0 - cfg.clip_coef, 1.0 + cfg.clip_coef)).mean()

                v = self.critic(obs)[0, :, 0]
                ret, v_old = ret[:, 0], v_old[:, 0]
                v_loss = (v - ret).square()
                if cfg.clip_vloss:
                    v_clipped = v_old + (v - v_old).clamp(-cfg.clip_coef, cfg.clip_coef)
                    v_loss = torch.max(v_loss, (v_clipped - ret).square())
                critic_loss = v_loss = 0.5 * v_loss.mean()
                loss = pg_loss
                if cfg.ent_coef > 0:  # the Gaussian's entropy: sum_j log std_j + const
                    loss = loss - cfg.ent_coef * (self.log_std + 0.5 + _HALF_LOG_2PI).sum()
                if self.methods:
                    next_obs, prev_obs, rewards, terminated = extra
                    ctx = UpdateContext(self.policy_net, self.critic,
                                        Batch(obs, actions, rewards, terminated, next_obs,
                                              prev_obs), mean, self.gen, algo=self.algo)
                    for term in self._method_terms("critic_loss", ctx):
                        critic_loss = critic_loss + term
                    for term in self._method_terms("actor_loss", ctx):
                        loss = loss + term
                loss = loss + cfg.vf_coef * critic_loss
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm, foreach=True)
                self.optimizer.step()
                self.n_updates += 1
                with torch.no_grad():
                    approx_kl = ((ratio - 1.0) - log_ratio).mean()
            if cfg.target_kl is not None and float(approx_kl) > cfg.target_kl:
                break
        self.last_losses = {"policy": pg_loss.detach(), "value": v_loss.detach(),
                            "approx_kl": approx_kl.detach()}
        self._last_obs_batch = (self.obs_normalizer(obs) if cfg.normalize_obs
                                else obs).detach()

    def _end_of_iteration(self, rollout: Rollout) -> None:
        if self.config.normalize_obs:
            self.obs_normalizer.update(rollout.obs)

    # -- state --------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (the vector env pickled when it can be)."""
        return {**self._identity(), "seed": self.seed,
                "actor": self.actor.state_dict(), "value": self.value.state_dict(),
                "log_std": self.log_std.detach().clone(),
                "obs_normalizer": self.obs_normalizer.state_dict(),
                "optimizer": self.optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                **self._loop_state()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError when it belongs to a different setup."""
        self._check_identity(state, self._identity())
        try:
            self.actor.load_state_dict(state["actor"])
            self.value.load_state_dict(state["value"])
            self.obs_normalizer.load_state_dict(state["obs_normalizer"])
            with torch.no_grad():
                self.log_std.copy_(state["log_std"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise ValueError(f"checkpoint mismatch: cannot load networks ({exc})") from None
        torch.set_rng_state(state["torch_rng"])
        self._load_loop_state(state)

    def policy_record(self) -> dict[str, Any]:
        """What ``policy.pt`` needs beyond the actor: the observation statistics."""
        return ({"obs_normalizer": self.obs_normalizer.state_dict()}
                if self.config.normalize_obs else {})


def _check_box(envs: gym.vector.VectorEnv) -> Any:
    space = envs.single_action_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or not (
            np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"PPO needs a bounded 1-D Box action space, got {space}")
    return space
