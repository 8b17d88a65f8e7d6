"""The one extension point for smoothing methods.

A smoothing method is a small dataclass: a ``name``, its hyperparameters as fields with the
defaults of its paper, and up to five hooks that the agent calls at fixed points. The agent never
special-cases a method; every hook has a do-nothing default, so a method overrides only what it
changes:

=====================  =====================================================================
hook                   called by the agent
=====================  =====================================================================
``wrap_env``           on the training env (``training=True``) and on every evaluation env
                       (``training=False``), outermost, after the smoothness recorder: an
                       action filter wraps there so that the recorder scores executed actions
``make_actor``         once, before the optimizers exist: return a replacement actor or None
``buffer_fields``      once: extra replay fields the losses need (``"prev_obs"``: s_{t-1}, equal
                       to s_t at an episode's first step)
``actor_loss``         in every policy update, after ``ctx.actions = ctx.actor(batch.obs)``: a
                       scalar added to the policy loss (TD3: ``-mean Q1(s, pi(s))``, SAC:
                       ``mean(alpha log pi - min Q)``, PPO: the clipped surrogate)
``critic_loss``        in every critic update: a scalar added to the critic's loss (TD3, SAC:
                       the TD loss; PPO: the value loss)
=====================  =====================================================================

Several methods combine by summing their terms (``--actor lipsnet-l --method caps``). A method
whose ``make_actor`` builds the actor network itself names that network in ``network`` (the
LipsNet++ method, the actor methods): a run records it as the network it trains, and refuses
it beside a non-default ``--actor`` or another such method
(:func:`~agents.methods.registry.trained_network`). A method that wraps the evaluation env
returns the torch counterpart of its wrappers from ``export_stage``
(:mod:`agents.methods.stages`), so that an exported policy is the whole controller the
evaluation scored.

Every algorithm calls the hooks with the same :class:`UpdateContext`, whatever its policy: the
loss hooks see the *deterministic policy* (TD3's actor; the mean action of SAC's squashed
Gaussian and of PPO's Gaussian, the action the trained policy executes), so a method written
once works on every algorithm (CAPS, L2C2 and Grad-CAPS act on the policy mean for the
stochastic policies, as their papers do). A method declares the algorithms it fits in
``algorithms``; :func:`agents.methods.registry.check_algorithm` rejects any other pair
before anything is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import gymnasium as gym
import torch
from torch import nn

#: The algorithms whose update calls the loss hooks with an :class:`UpdateContext`.
GRADIENT_ALGORITHMS = frozenset({"td3", "sac", "ppo"})


@dataclass
class UpdateContext:
    """What a loss hook may read during one update.

    Tensors are float32 ``(B, ...)`` for one agent and ``(N, B, ...)`` for a population of
    ``N`` agents trained together (:mod:`agents.algorithms.population`): a hook works on the
    trailing dimensions (the batch is dim ``-2`` of ``(B, D)`` fields), reduces over the batch
    only, and returns one term per agent: a scalar, or shape ``(N,)`` for a population (the
    agent sums the terms; each member's gradient is then its own term's). Random numbers come
    from :meth:`randn` / :meth:`rand`, which draw from each agent's own stream, so that runs are
    reproducible and resumable.

    The same fields on every algorithm (module doc), so that no method needs to know which
    algorithm calls it.

    Attributes:
        actor: the deterministic policy, in train mode: raw observations -> normalised actions
            in [-1, 1] (TD3: the actor; SAC: the squashed Gaussian's mean action; PPO: the
            Gaussian's mean, after the observation normaliser). Differentiable in its input
            and its parameters; a population's maps ``(N, B, obs_dim)`` to
            ``(N, B, act_dim)``.
        critic: ``critic(obs, actions) -> (H, B, 1)``: what the critic loss fits (TD3, SAC: the
            H = 2 Q heads; PPO: the state value, H = 1, ``actions`` ignored); ``(N, H, B, 1)``
            for a population.
        batch: the minibatch (``obs``, ``actions``, ``rewards``, ``terminated``, ``next_obs``
            and the fields asked for by ``buffer_fields``, e.g. ``prev_obs``); observations
            raw, as the env gave them.
        actions: ``actor(batch.obs)`` with its graph (actor hooks), or None (critic hooks).
        generator: the agent's torch Generator (None for a population: use :meth:`randn`).
        noise: how :meth:`randn` / :meth:`rand` draw (set by a population); None draws from
            ``generator``.
        algo: the calling algorithm's name (for messages; a method must not branch on it).
    """

    actor: nn.Module | Callable[[torch.Tensor], torch.Tensor]
    critic: nn.Module | Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    batch: Any
    actions: torch.Tensor | None
    generator: torch.Generator | None
    noise: Callable[[str, torch.Size | tuple[int, ...], torch.dtype, torch.device],
                    torch.Tensor] | None = None
    algo: str = "td3"

    def randn(self, shape: torch.Size | tuple[int, ...], *, dtype: torch.dtype = torch.float32,
              device: torch.device | str = "cpu") -> torch.Tensor:
        """Standard normal draws of ``shape`` (a population's ``(N, ...)``: each member's
        slice from its own stream)."""
        return self._draw("randn", shape, dtype, torch.device(device))

    def rand(self, shape: torch.Size | tuple[int, ...], *, dtype: torch.dtype = torch.float32,
             device: torch.device | str = "cpu") -> torch.Tensor:
        """Uniform [0, 1) draws of ``shape``, like :meth:`randn`."""
        return self._draw("rand", shape, dtype, torch.device(device))

    def _draw(self, kind: str, shape: Any, dtype: torch.dtype,
              device: torch.device) -> torch.Tensor:
        if self.noise is not None:
            return self.noise(kind, tuple(shape), dtype, device)
        fn = torch.randn if kind == "randn" else torch.rand
        return fn(tuple(shape), generator=self.generator, dtype=dtype, device=device)


@dataclass
class SmoothingMethod:
    """Base class: subclass as a ``@dataclass`` with the method's hyperparameters as fields.

    Class attributes ``name`` (the CLI name) and ``paper`` (the citation) are required; the
    docstring says what the method does and which formula it implements.
    """

    name: ClassVar[str] = ""
    paper: ClassVar[str] = ""
    #: the ``--algo`` names the method works on (its hooks fit their updates)
    algorithms: ClassVar[frozenset[str]] = GRADIENT_ALGORITHMS
    #: whether ``wrap_env`` also takes a Gymnasium vector env (PPO's native vector envs);
    #: if not, an algorithm that collects on many envs vectorises the wrapped single envs
    vector_env: ClassVar[bool] = True
    #: The actor network ``make_actor`` builds in place of the agent's (None: it keeps or wraps
    #: the agent's actor). Recorded as the run's network
    #: (:func:`~agents.methods.registry.trained_network`).
    network: ClassVar[str | None] = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the bad hyperparameter (called at construction)."""

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        """Wrap the training (``training=True``) or an evaluation env; default: unchanged."""
        return env

    def make_actor(self, obs_dim: int, act_dim: int, actor: nn.Module) -> nn.Module | None:
        """Return a replacement for the agent's ``actor``, or None to keep it."""
        return None

    def buffer_fields(self) -> frozenset[str]:
        """Extra replay-buffer fields the loss hooks read (known: ``"prev_obs"``)."""
        return frozenset()

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        """A scalar added to the actor loss, or None."""
        return None

    def critic_loss(self, ctx: UpdateContext) -> torch.Tensor | None:
        """A scalar added to the critic loss, or None."""
        return None

    def export_stage(self, env: gym.Env) -> Any:
        """The torch counterpart of this method's evaluation wrappers, for an exported policy.

        ``env`` is what ``wrap_env(..., training=False)`` returned. Return a
        :class:`agents.methods.stages.ControllerStage` (the wrappers' observation and action
        transforms, their state as explicit inputs and outputs), or None when ``wrap_env``
        leaves the evaluation env unchanged (the default). ``agents.export`` refuses a method
        that wraps the evaluation env and returns None: the exported model would not be the
        controller ``agents.evaluate`` scores.
        """
        return None

    def options(self) -> dict[str, Any]:
        """The hyperparameters, as recorded in config.json and the evaluation JSON."""
        return asdict(self)

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

