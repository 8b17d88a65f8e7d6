"""Shared pieces of the model-based agents (INFADP, SPIL): config, buffer, value net, rollouts.

The LipsNet paper trained the double integrator with INFADP (section 4.1, table 9) and the
vehicles with SPIL (section 4.2, table 10). Both differentiate returns through an exact model of
the env (:mod:`smoothgym.dynamics.models`), so both need the same machinery, gathered here:

* :class:`ModelBasedConfig` - the hyperparameters common to both, validated;
* :class:`StateBuffer` - a replay buffer of ``(observation, clean model state)`` pairs: the
  observation the policy saw (noisy under observation noise) beside the true state;
* :func:`value_network` - the state-value MLP V (table 9: [64, 64] ReLU);
* :class:`ModelBasedAgent` - on the interaction loop of
:class:`agents.algorithms.off_policy.OffPolicyAgent`
  (shared with TD3): what a step stores (``(observation, clean state)``), Gaussian exploration
  noise in the env's action units, model rollouts under the policy, soft target updates,
  ``state_dict`` / ``load_state_dict`` for exact resume. Subclasses add the losses;
* the paper-fidelity actors ``lipsnet-g-env`` and ``lipsnet-l-env`` (:class:`EnvUnitLipsNet`):
  LipsNet whose output is in the env's action units, clipped to the bounds instead of squashed
  by tanh, with the original code's weight initialisation as an option.

Learning rates: constant by default (the paper's tables 9 and 10). ``lr_schedule="linear"``
decays every rate of the actor and value optimizers (f and K alike) linearly from its
configured value to ``lr_final_fraction`` (default 0.02, i.e. 1/50) of it at the last update
of the :meth:`~agents.algorithms.off_policy.OffPolicyAgent.learn` call, with ``progress =
global_step /
total_steps`` (SB3's linear schedule; see :mod:`agents.algorithms.off_policy`). A resumed run has
the
rates of the uninterrupted one.

What the policy sees inside a rollout (``rollout_obs``): the original implementation feeds the
first model step the observation stored in the buffer (the noisy one, under observation noise)
and every later step the model's own, noise-free, prediction. ``"stored"`` (default) does the
same; ``"clean"`` feeds the clean observation of the stored state at the first step too.
Rollouts always start from the clean state, and V is a function of the clean observation.

Clipping inside a rollout (``rollout_clip``): by default the model clips the policy's action to
the bounds, as the env does, so a rollout is what the env would do. Where an actor's output can
leave the bounds (the ``-env`` LipsNets, whose output is clipped rather than squashed), a
clipped action passes no gradient, and an actor that starts saturated never learns.
``rollout_clip=False`` lets the actor's unclipped output drive the model and its reward (the
steering or force penalty then pulls it back inside), as in the original's published vehicle
model, which applies the steering unclipped; the env still clips what the actor does. For
squashed actors (tanh) the two are the same.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.algorithms.envs import check_action_space, float_observations, normalised_actions
from agents.algorithms.off_policy import LR_SCHEDULES, OffPolicyAgent, OffPolicyConfig, pickle_env
from agents.networks.actors import ActorFactory, make_actor, register_actor, resolve_actor_options
from agents.utils import jsonable, polyak_update
from smoothgym import validation

ROLLOUT_OBS = ("stored", "clean")


# -- configuration ------------------------------------------------------------------------------


@dataclass
class ModelBasedConfig(OffPolicyConfig):
    """Hyperparameters shared by INFADP and SPIL; the defaults are paper table 9 (INFADP)."""

    buffer_size: int = 100_000  # replay buffer capacity
    learning_starts: int = 1000  # buffer warm-up size
    batch_size: int = 64
    gamma: float = 0.99
    tau: float = 0.2  # soft-update rate of the target value network
    random_steps: int = 0  # initial uniformly random interaction steps
    train_freq: int = 8  # interaction steps per iteration
    gradient_steps: int = 1  # network updates per iteration
    prediction_steps: int = 1  # model rollout length n
    exploration_noise: float = 0.0  # Gaussian std in the env's action units (table 9: 0)
    actor_lr: float = 3e-5  # eta_f
    k_lr: float = 1e-5  # eta_K (LipsNet's K; ignored by actors without K)
    critic_lr: float = 8e-5
    critic_hidden_sizes: tuple[int, ...] = (64, 64)  # ReLU
    rollout_obs: str = "stored"  # what the policy sees at the first rollout step (module doc)
    rollout_clip: bool = True  # clip the action inside model rollouts (module doc)
    lr_schedule: str = "constant"  # or "linear": every rate decays over the run (module doc)
    lr_final_fraction: float = 0.02  # "linear": the final rate as a fraction of the first

    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {
        "positive_int": ("buffer_size", "batch_size", "train_freq", "prediction_steps"),
        "nonnegative_int": ("learning_starts", "random_steps", "gradient_steps"),
        "unit_interval": ("gamma", "tau", "lr_final_fraction"),
        "positive_real": ("actor_lr", "k_lr", "critic_lr"),
        "nonnegative_real": ("exploration_noise",),
        "bool": ("rollout_clip",),  # subclasses add theirs
        "sizes": ("critic_hidden_sizes",),
    }

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self._check_fields()
        self._validate_loop_fields()
        if self.rollout_obs not in ROLLOUT_OBS:
            raise ValueError(f"rollout_obs must be one of {ROLLOUT_OBS}, got "
                             f"{self.rollout_obs!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got "
                             f"{self.lr_schedule!r}")


# -- replay buffer ------------------------------------------------------------------------------


class StateBuffer:
    """Ring buffer of ``[observation | clean model state]`` rows (float32, FIFO once full).

    Model-based updates need only where a rollout starts: the stored observation (what the
    policy saw, noisy under observation noise) and the true state the model propagates.
    """

    def __init__(self, capacity: int, obs_dim: int, state_dim: int) -> None:
        if int(capacity) <= 0:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.capacity, self.obs_dim, self.state_dim = int(capacity), int(obs_dim), int(state_dim)
        self.data = torch.zeros((self.capacity, self.obs_dim + self.state_dim))
        self._np = self.data.numpy()
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, state: np.ndarray) -> None:
        row = self._np[self.pos]
        row[: self.obs_dim] = obs
        row[self.obs_dim :] = state
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(obs, state)`` of ``batch_size`` rows drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        idx = torch.randint(self.size, (batch_size,), generator=generator)
        rows = self.data.index_select(0, idx)
        return rows[:, : self.obs_dim], rows[:, self.obs_dim :]

    def state_dict(self) -> dict[str, Any]:
        return {"capacity": self.capacity, "obs_dim": self.obs_dim, "state_dim": self.state_dim,
                "pos": self.pos, "size": self.size, "data": self.data[: self.size].clone()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        shape = (state.get("capacity"), state.get("obs_dim"), state.get("state_dim"))
        if shape != (self.capacity, self.obs_dim, self.state_dim):
            raise ValueError(f"buffer mismatch: checkpoint has (capacity, obs_dim, state_dim)="
                             f"{shape}, expected {(self.capacity, self.obs_dim, self.state_dim)}")
        size = int(state["size"])
        self.data[:size].copy_(state["data"])
        self.size, self.pos = size, int(state["pos"])


# -- networks -----------------------------------------------------------------------------------


def value_network(obs_dim: int, hidden_sizes: Sequence[int]) -> nn.Sequential:
    """State value V(o): an MLP with ReLU hidden layers and one linear output."""
    sizes = (obs_dim, *hidden_sizes, 1)
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def original_init_(module: nn.Sequential) -> None:
    """The original LipsNet code's initialisation of an MLP's weights, in place: kaiming-normal
    for a Linear followed by a ReLU, xavier-normal for every other Linear; biases untouched."""
    layers = list(module)
    for i, layer in enumerate(layers):
        if isinstance(layer, nn.Linear):
            nxt = layers[i + 1] if i + 1 < len(layers) else None
            if isinstance(nxt, nn.ReLU):
                nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
            elif isinstance(nxt, nn.LeakyReLU):
                nn.init.kaiming_normal_(layer.weight, nonlinearity="leaky_relu")
            else:
                nn.init.xavier_normal_(layer.weight)


class EnvUnitLipsNet(nn.Module):
    """LipsNet with its MGN output in the env's action units, clipped to the bounds.

    ``a_env = clip(K(x) f(x) / (||J_f(x)|| + eps), low, high)``, returned in the actors'
    normalised units ``(a_env - mid) / half``. Clipping is 1-Lipschitz, so K bounds the action
    in the env's units, and K_init, K's learning rate and lambda mean what they mean in the
    paper (whose code ran LipsNet with ``squash_action=False``; its published vehicle model
    applies that output unclipped: ``rollout_clip``). The
    bounds are buffers (saved with the weights): the agents set them from the env with
    :meth:`set_action_bounds`; the default ``[-1, 1]`` is the normalised range.
    """

    def __init__(self, net: nn.Module, act_dim: int) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("action_low", -torch.ones(act_dim))
        self.register_buffer("action_high", torch.ones(act_dim))

    def set_action_bounds(self, low: Any, high: Any) -> None:
        low_t = torch.as_tensor(np.asarray(low, dtype=np.float32)).reshape(-1)
        high_t = torch.as_tensor(np.asarray(high, dtype=np.float32)).reshape(-1)
        if low_t.shape != self.action_low.shape or not bool((high_t > low_t).all()):
            raise ValueError(f"action bounds must have shape {tuple(self.action_low.shape)} "
                             f"with high > low, got {low_t.tolist()}, {high_t.tolist()}")
        self.action_low.copy_(low_t)
        self.action_high.copy_(high_t)

    def env_action(self, x: torch.Tensor, clip: bool = True) -> torch.Tensor:
        """The action in the env's units, clipped to the bounds unless ``clip=False``."""
        out = self.net(x)
        return torch.clamp(out, self.action_low, self.action_high) if clip else out

    def _normalised(self, env_action: torch.Tensor) -> torch.Tensor:
        half = (self.action_high - self.action_low) / 2
        return (env_action - (self.action_high + self.action_low) / 2) / half

    def forward(self, x: torch.Tensor, clip: bool = True) -> torch.Tensor:
        """The action in normalised units (``[-1, 1]`` at the bounds; beyond if not clipped)."""
        return self._normalised(self.env_action(x, clip))

    def forward_and_penalty(self, x: torch.Tensor, clip: bool = True
                            ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(forward(x, clip), term)``: LipsNet's penalty as a loss term instead of its
        gradient hook (:meth:`lipsnet.LipsNet.forward_and_penalty`), for ``torch.func.vmap``
        over stacked actors (:mod:`agents.algorithms.model_based_population`)."""
        out, term = self.net.forward_and_penalty(x)
        if clip:
            out = torch.clamp(out, self.action_low, self.action_high)
        return self._normalised(out), term

    def lipschitz(self, x: torch.Tensor) -> torch.Tensor:
        """K(x), the bound in the env's action units."""
        return self.net.lipschitz(x)

    def param_groups(self, lr_f: float, lr_k: float) -> list[dict[str, Any]]:
        return self.net.param_groups(lr_f, lr_k)


def _softplus(x: float) -> float:
    return max(x, 0.0) + math.log1p(math.exp(-abs(x)))


def _env_lipsnet(obs_dim: int, act_dim: int, *, local: bool, init: str, **kwargs: Any
                 ) -> EnvUnitLipsNet:
    from lipsnet import LipsNet

    if init not in ("default", "original"):
        raise ValueError(f"init must be 'default' or 'original', got {init!r}")
    net = LipsNet(obs_dim, act_dim, local=local, squash=False, **kwargs)
    if init == "original":
        original_init_(net.f)
        if local:
            original_init_(net.k_net)  # weights only: the K_init added to the last bias stays
    return EnvUnitLipsNet(net, act_dim)


def lipsnet_g_env_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64), k_init: float = 1.0,
    k_init_softplus: bool = False, penalty: float = 0.1, eps: float = 1e-4, norm: str = "fro",
    init: str = "default",
) -> nn.Module:
    """LipsNet-G in env action units (clipped, not squashed).

    ``k_init_softplus=True`` starts K at softplus(k_init), as the original code did (its raw
    parameter was k_init); False starts at exactly k_init. ``init="original"``: kaiming / xavier
    normal weights (:func:`original_init_`).
    """
    k0 = _softplus(float(k_init)) if k_init_softplus else k_init
    return _env_lipsnet(obs_dim, act_dim, local=False, init=init,
                        hidden_sizes=tuple(hidden_sizes), k_init=k0, penalty=penalty, eps=eps,
                        norm=norm)


def lipsnet_l_env_actor(
    obs_dim: int, act_dim: int, *, hidden_sizes: Sequence[int] = (64, 64),
    k_hidden_sizes: Sequence[int] = (32,), k_init: float = 1.0, penalty: float = 0.1,
    eps: float = 1e-4, norm: str = "fro", init: str = "default",
) -> nn.Module:
    """LipsNet-L in env action units (clipped, not squashed); K(x) = Softplus(MLP(x)) with
    k_init added to its last bias. ``init="original"``: kaiming / xavier normal weights."""
    return _env_lipsnet(obs_dim, act_dim, local=True, init=init,
                        hidden_sizes=tuple(hidden_sizes), k_hidden_sizes=tuple(k_hidden_sizes),
                        k_init=k_init, penalty=penalty, eps=eps, norm=norm)


register_actor("lipsnet-g-env", lipsnet_g_env_actor, overwrite=True,
               description="LipsNet-G, output in env action units, clipped (paper's code)")
register_actor("lipsnet-l-env", lipsnet_l_env_actor, overwrite=True,
               description="LipsNet-L, output in env action units, clipped (paper's code)")


# -- rollouts -----------------------------------------------------------------------------------


class Rollout(NamedTuple):
    """An n-step model rollout from a batch of states (tensors with batch dimension B)."""

    returns: torch.Tensor  # sum_k gamma^k r_k over the steps before termination, (B,)
    alive: torch.Tensor  # 1.0 where no step terminated, (B,)
    final_state: torch.Tensor  # x_n, (B, state_dim)
    constraints: torch.Tensor | None  # g(x_k) for k < n, (n, B); None without a constraint


# -- the agent base -----------------------------------------------------------------------------


class ModelBasedAgent(OffPolicyAgent):
    """Acting, rollouts, targets and checkpoints shared by INFADP and SPIL.

    Same shape as :class:`agents.TD3`: ``(env, actor, actor_options, config, seed)``, then
    ``learn`` / ``iteration`` / ``policy`` / ``predict`` / ``state_dict``. The actor works in
    normalised units ``[-1, 1]`` (the env is wrapped with ``RescaleAction``); the model gets the
    actions in the env's own units.
    """

    config_class: ClassVar[type[ModelBasedConfig]] = ModelBasedConfig
    algo: ClassVar[str] = "model-based"

    def __init__(
        self, env: gym.Env, actor: str | ActorFactory = "mlp",
        actor_options: Mapping[str, Any] | None = None,
        config: ModelBasedConfig | None = None, seed: int = 0, *, model: Any = None,
        methods: Sequence[Any] = (), device: str = "cpu",
    ) -> None:
        if methods:
            names = ", ".join(getattr(m, "name", type(m).__name__) for m in methods)
            raise ValueError(f"--method {names}: smoothing methods are not supported by "
                             f"--algo {self.algo} yet (they train with td3)")
        if device not in ("auto", "cpu"):
            raise ValueError(f"--device {device!r}: the model-based agents (--algo "
                             f"{self.algo}) run on the CPU for now; use cpu or auto")
        self.methods: list[Any] = []  # the smoothing methods (none: see above)
        self.device = torch.device("cpu")
        self.config = config if config is not None else self.config_class()
        if not isinstance(self.config, self.config_class):
            raise TypeError(f"config must be a {self.config_class.__name__}, got "
                            f"{type(self.config).__name__}")
        seed = validation.nonnegative_int(seed, "seed")
        self.action_space = check_action_space(env, getattr(env.spec, "id", "env"))
        if model is None:
            from smoothgym.dynamics.models import model_for_env

            model = model_for_env(env)
        self.model = model
        self._base_env = float_observations(env)
        self.env = normalised_actions(self._base_env)
        self.obs_dim = int(self.env.observation_space.shape[0])
        self.act_dim = int(self.env.action_space.shape[0])
        if (model.obs_dim, model.act_dim) != (self.obs_dim, self.act_dim):
            raise ValueError(f"model {model!r} has (obs_dim, act_dim) = "
                             f"{(model.obs_dim, model.act_dim)}, the env "
                             f"{(self.obs_dim, self.act_dim)}")
        low = np.asarray(self.action_space.low, dtype=np.float64)
        high = np.asarray(self.action_space.high, dtype=np.float64)
        if not (np.allclose(low, model.action_low) and np.allclose(high, model.action_high)):
            raise ValueError(f"the env's action bounds {low.tolist()}, {high.tolist()} differ "
                             f"from the model's {model.action_low}, {model.action_high}")
        self.seed = int(seed)
        self.actor_name = actor if isinstance(actor, str) else getattr(actor, "__name__", "custom")
        self.actor_options = (resolve_actor_options(actor, actor_options)
                              if isinstance(actor, str) else dict(actor_options or {}))
        cfg = self.config

        torch.manual_seed(self.seed)
        self.actor = make_actor(actor, self.obs_dim, self.act_dim, self.actor_options)
        if callable(getattr(self.actor, "set_action_bounds", None)):
            self.actor.set_action_bounds(low, high)
        self.value = value_network(self.obs_dim, cfg.critic_hidden_sizes)
        self.value_target = copy.deepcopy(self.value).requires_grad_(False)
        self._make_optimizers(self.value)
        self._value_params = list(self.value.parameters())
        self._target_params = list(self.value_target.parameters())

        self._mid = torch.as_tensor((high + low) / 2, dtype=torch.float32)
        self._half = torch.as_tensor((high - low) / 2, dtype=torch.float32)
        self._half_np = ((high - low) / 2).astype(np.float32)
        self.buffer = StateBuffer(cfg.buffer_size, self.obs_dim, model.state_dim)
        self.gen = torch.Generator().manual_seed(self.seed)  # batch sampling
        self.rng = np.random.default_rng(self.seed)  # random and exploration actions

        self._init_loop()
        self.state: np.ndarray | None = None  # the clean model state of obs

    # -- units --------------------------------------------------------------------------------

    def to_env_units(self, action: torch.Tensor) -> torch.Tensor:
        """Normalised actions -> the env's units, ``mid + half * a``."""
        return self._mid + self._half * action

    # -- the loop's hooks (agents.algorithms.off_policy) -------------------------------------------

    def _begin_episode(self, info: Mapping[str, Any]) -> None:
        self.state = self.model.state_from_env(self.obs, info)

    def _advance(self, next_obs: np.ndarray, info: Mapping[str, Any]) -> None:
        self.obs, self.state = next_obs, self.model.state_from_env(next_obs, info)

    def _store(self, action: np.ndarray, reward: float, terminated: bool,
               next_obs: np.ndarray) -> None:
        """Where the step started: the observation the policy saw and its clean state."""
        self.buffer.add(self.obs, self.state)

    def _exploration_noise(self) -> np.ndarray:
        """The std is in the env's action units: divided by the half-range to normalise."""
        return super()._exploration_noise() / self._half_np

    def _episode_state(self) -> dict[str, Any]:
        return {"state": None if self.state is None else np.asarray(self.state).tolist()}

    def _load_episode_state(self, state: Mapping[str, Any]) -> None:
        self.state = None if state["state"] is None else np.asarray(state["state"])

    # -- model rollouts -----------------------------------------------------------------------

    @property
    def reward_scale(self) -> float:
        """The factor of every model reward in a rollout's return (INFADP's option; 1 here)."""
        return 1.0

    def rollout(self, obs: torch.Tensor, state: torch.Tensor, n: int,
                policy: Callable[[torch.Tensor], torch.Tensor] | None = None) -> Rollout:
        """Roll the model ``n`` steps under the policy from clean ``state``.

        Differentiable with respect to the actor's parameters when grad is enabled. The policy
        sees ``obs`` (the stored observation) at the first step when ``rollout_obs`` is
        ``"stored"``, the model's clean observation otherwise and at every later step. Rewards
        after a terminating step are masked out (the original's done mask), and each is
        multiplied by :attr:`reward_scale` (``returns`` is in those units). With
        ``rollout_clip=False`` neither the actor nor the model clips the action.

        ``policy``: observations -> normalised actions in place of this agent's actor (a
        population's stacked actors over its members' batches, folded into one).
        """
        policy = self._rollout_action if policy is None else policy
        gamma, scale = self.config.gamma, self.reward_scale
        returns = torch.zeros(state.shape[0])
        alive = torch.ones(state.shape[0])
        constraints = []
        x = state
        for k in range(n):
            seen = obs if (k == 0 and self.config.rollout_obs == "stored") else \
                self.model.observe(x)
            out = self.model.step(x, self.to_env_units(policy(seen)),
                                  clip=self.config.rollout_clip)
            returns = returns + (scale * gamma**k) * alive * out.reward
            if out.constraint is not None:
                constraints.append(out.constraint)
            alive = alive * (1.0 - out.terminated)
            x = out.next_state
        return Rollout(returns, alive, x, torch.stack(constraints) if constraints else None)

    def _rollout_action(self, seen: torch.Tensor) -> torch.Tensor:
        """The policy's normalised action in a rollout (unclipped if ``rollout_clip`` is off)."""
        if not self.config.rollout_clip and isinstance(self.actor, EnvUnitLipsNet):
            return self.actor(seen, clip=False)
        return self.actor(seen)

    def bootstrap(self, ro: Rollout, n: int,
                  value_target: Callable[[torch.Tensor], torch.Tensor] | None = None
                  ) -> torch.Tensor:
        """``gamma^n * alive * V'(o(x_n))``, shape (B,) (V' frozen; gradient reaches x_n).

        ``value_target``: observations ``(B, obs_dim)`` -> ``(B, 1)`` in place of this agent's
        V' (a population's stacked V')."""
        value_target = self.value_target if value_target is None else value_target
        v_next = value_target(self.model.observe(ro.final_state)).squeeze(-1)
        return (self.config.gamma**n) * ro.alive * v_next

    def value_loss(self, obs: torch.Tensor, state: torch.Tensor, rollout: Rollout | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """``mean (V(o(x)) - target)^2`` and the target ``sum_k gamma^k r_k + gamma^n V'(x_n)``
        from an n-step rollout under the policy, without gradient through the rollout.

        ``rollout``: a rollout of the current policy from this batch, reused (the updates pass
        the one the policy step then differentiates, so the model is rolled once per update);
        by default the model is rolled here without a graph.
        """
        n = self.config.prediction_steps
        with torch.no_grad():
            ro = self.rollout(obs, state, n) if rollout is None else rollout
            target = ro.returns + self.bootstrap(ro, n)
        v = self.value(self.model.observe(state)).squeeze(-1)
        return (v - target).square().mean(), target

    def soft_update(self) -> None:
        """``V' <- (1 - tau) V' + tau V``."""
        polyak_update(self._target_params, self._value_params, self.config.tau)

    def critic_step(self, loss: torch.Tensor) -> None:
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.soft_update()

    def actor_step(self, loss: torch.Tensor) -> None:
        """One policy step. LipsNet's lambda * mean(K^2) gradient is added by its own backward
        hook during ``loss.backward()`` (once per actor call in the rollout, as the original's
        accumulated penalty), so zeroing before the backward cannot lose it."""
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()

    # -- state --------------------------------------------------------------------------------

    def extra_state(self) -> dict[str, Any]:
        """Algorithm-specific state (SPIL's multiplier); {} by default."""
        return {}

    def load_extra_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`extra_state`."""

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (the env pickled when it can be)."""
        return {
            "algo": self.algo,
            "config": self.config.to_dict(),
            "actor_name": self.actor_name,
            "actor_options": jsonable(self.actor_options),
            "seed": self.seed,
            "dims": (self.obs_dim, self.act_dim),
            "actor": self.actor.state_dict(),
            "value": self.value.state_dict(),
            "value_target": self.value_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state_dict(),
            **self._loop_state(),
            "extra": self.extra_state(),
            "env": pickle_env(self._base_env),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError when it belongs to a different setup."""
        self._check_identity(state, {
            "algo": self.algo, "config": self.config.to_dict(), "actor_name": self.actor_name,
            "actor_options": jsonable(self.actor_options), "dims": (self.obs_dim, self.act_dim)})
        self._load_networks(state, ("actor", "value", "value_target"))
        self.buffer.load_state_dict(state["buffer"])
        self.load_extra_state(state.get("extra", {}))
        self._load_loop_state(state)
