"""Populations of the model-based agents: N INFADP (or N SPIL) runs trained as one computation.

The model-based counterpart of :mod:`agents.algorithms.population` (whose module doc says why
populations pay at the paper's network sizes). The paper trained the double integrator with
INFADP (section 4.1, table 9) and the vehicles with SPIL (section 4.2, table 10), and every
answer is a grid of seeds of them. :class:`INFADPPopulation` / :class:`SPILPopulation` hold N
ordinary :class:`~agents.algorithms.infadp.INFADP` / :class:`~agents.algorithms.spil.SPIL`
agents, the *members*, each built exactly as a single run builds it (its env, state buffer,
random streams, networks initialised from its seed), and train them in lockstep:

* acting: one forward pass of the stacked actors for all members per env step; each member
  adds its own exploration noise (in the env's units, from its own generator) and steps its
  own env;
* updates: each member samples its batch from its own buffer with its own generator, in the
  order a single run does. The model is one function of (state, action), so the members'
  batches are folded into one and rolled out once, through the single run's own
  :meth:`~agents.algorithms.model_based.ModelBasedAgent.rollout` (the rewards, the done mask
  and the constraints are that code's); the actor inside it is the stacked actor under
  ``torch.func.vmap`` (:class:`~agents.algorithms.population.StackedActor`, LipsNet's penalty
  as a loss term per actor call, as its hook adds one per call in a single run; the ``mlp``
  actor as one batched matrix product per layer); V and V' are stacked the same way (plain
  MLPs: batched matrix products). Each loss is computed per member and the members' losses
  are **summed** (never averaged), so each member's gradient is its own loss's; Adam on the
  stacks is N independent Adams with each member's own rates
  (:class:`~agents.algorithms.population.MemberAdam`), which follow each member's
  learning-rate schedule; V' moves by one Polyak step for all;
* SPIL: each member measures its own ``p_hat`` and steps its own multiplier
  (:class:`~agents.algorithms.spil.SeparatedPIMultiplier`), whose weights enter that member's
  policy loss only.

As for TD3: the members' parameters are views into the stacks, so a member is a complete
agent at all times (its ``state_dict`` is a single run's checkpoint once :meth:`sync_members`
has written the optimizer state into it). A population of one is the single run bit for bit;
a member does not depend on the other members (their seeds, rates, noise levels, multiplier
gains), bit for bit; with several members the batched kernels round differently from the
single run's, so a member is a run of the single run's distribution, not its digits
(tests/test_population_model_based.py checks each claim).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np
import torch

from agents.algorithms.infadp import INFADP
from agents.algorithms.model_based import EnvUnitLipsNet, ModelBasedAgent, Rollout
from agents.algorithms.population import (
    MemberAdam,
    PopulationError,
    Stacked,
    StackedActor,
    collect_in_lockstep,
    stack_adam_states,
    unstack_adam_states,
)
from agents.algorithms.spil import SPIL, smooth_indicator
from agents.utils import polyak_update

__all__ = ["INFADPPopulation", "ModelBasedPopulation", "SPILPopulation"]

#: Config fields of INFADP and SPIL that may differ between the members of one population: the
#: rates and their schedule, and the exploration noise (everything else must be the same).
MODEL_BASED_MEMBER_FIELDS = frozenset({"actor_lr", "k_lr", "critic_lr", "lr_schedule",
                                       "lr_final_fraction", "exploration_noise"})
#: SPIL's also: the multiplier's settings (each member steps its own multiplier).
SPIL_MEMBER_FIELDS = MODEL_BASED_MEMBER_FIELDS | {
    "chance_threshold", "kp", "ki", "kd", "separation_low", "separation_scale",
    "separation_high", "integral_max", "multiplier_max"}

Tensor = torch.Tensor


class _Unclipped(EnvUnitLipsNet):
    """An ``-env`` LipsNet that does not clip (``rollout_clip=False``): what a single run's
    rollout calls with ``clip=False``, as a module of one argument for :class:`StackedActor`
    (same parameter and buffer names: the stacks fill them)."""

    def forward(self, x: Tensor, clip: bool = False) -> Tensor:
        return super().forward(x, clip=False)

    def forward_and_penalty(self, x: Tensor, clip: bool = False
                            ) -> tuple[Tensor, Tensor | None]:
        return super().forward_and_penalty(x, clip=False)


def _folded(fn: Callable[[Tensor], Tensor], n: int) -> Callable[[Tensor], Tensor]:
    """``fn`` of ``(N, B, ...)`` as a function of the folded ``(N * B, ...)``: the shape in
    which the model and the single run's rollout see the members' batches."""

    def call(x: Tensor) -> Tensor:
        out = fn(x.reshape(n, -1, *x.shape[1:]))
        return out.reshape(-1, *out.shape[2:])

    return call


def _set_rates(opt: MemberAdam, group: int, lrs: Sequence[float]) -> None:
    """Set the members' rates of one param group of ``opt`` (a learning-rate schedule)."""
    if opt.rates[group] is None:  # one member: the group's own rate, as a single run's Adam
        opt.opt.param_groups[group]["lr"] = float(lrs[0])
    else:
        opt.rates[group] = torch.tensor([float(v) for v in lrs])


class ModelBasedPopulation:
    """N model-based members trained as one computation (module doc); subclasses add the
    update (:class:`INFADPPopulation`, :class:`SPILPopulation`).

    Args:
        members: agents of :attr:`agent_class` on equal envs, with the same actor (and
            options) and settings except :attr:`member_fields` (a :class:`PopulationError`
            names the first difference); fresh, or each loaded from its own checkpoint (the
            population continues them exactly: the stacks are built from their state).
    """

    agent_class: ClassVar[type[ModelBasedAgent]] = ModelBasedAgent
    #: the config fields that may differ between members
    member_fields: ClassVar[frozenset[str]] = MODEL_BASED_MEMBER_FIELDS

    def __init__(self, members: Sequence[ModelBasedAgent]) -> None:
        if not members:
            raise PopulationError("a population needs at least one member")
        self.members = list(members)
        self._check_compatible()
        first = self.first = self.members[0]
        self.config, self.n = first.config, len(self.members)
        self.actor_stack = Stacked([m.actor for m in self.members])
        self.value_stack = Stacked([m.value for m in self.members])
        self.value_target_stack = Stacked([m.value_target for m in self.members])
        self.actor = StackedActor(self.actor_stack, first.actor)
        # what the rollouts call: the same actors, unclipped where the single run's are
        self.rollout_actor = self.actor
        if not self.config.rollout_clip and isinstance(first.actor, EnvUnitLipsNet):
            unclipped = _Unclipped(first.actor.net, first.act_dim)  # (StackedActor copies it)
            self.rollout_actor = StackedActor(self.actor_stack, unclipped)
        # (StackedActor maps any network; a plain MLP such as V as batched matrix products)
        self.value = StackedActor(self.value_stack, first.value)
        self.value_target = StackedActor(self.value_target_stack, first.value_target)
        self.actor_opt = MemberAdam(self._groups("actor", "actor_opt", self.actor_stack))
        self.critic_opt = MemberAdam(self._groups("value", "critic_opt", self.value_stack))
        self._optimizers = ((self.actor_opt, [m.actor_opt for m in self.members]),
                            (self.critic_opt, [m.critic_opt for m in self.members]))
        for pop, member_opts in self._optimizers:
            stack_adam_states(pop, member_opts)
        self._policy = _folded(self.rollout_actor, self.n)
        self._v_target = _folded(self.value_target, self.n)

    def _check_compatible(self) -> None:
        """PopulationError naming the first setting the members do not share."""
        first, cls = self.members[0], type(self.members[0])
        if not isinstance(first, self.agent_class) or any(type(m) is not cls
                                                          for m in self.members):
            raise PopulationError(f"a {type(self).__name__}'s members must all be "
                                  f"{self.agent_class.__name__} agents")
        same = {"actor": lambda m: m.actor_name, "actor options": lambda m: m.actor_options,
                "dims": lambda m: (m.obs_dim, m.act_dim), "model": lambda m: repr(m.model),
                "global step": lambda m: m.global_step, "updates": lambda m: m.n_updates,
                "buffer sizes": lambda m: len(m.buffer)}
        for what, get in same.items():
            for m in self.members[1:]:
                if get(m) != get(first):
                    raise PopulationError(f"the members differ in their {what}: "
                                          f"{get(first)!r} and {get(m)!r}")
        fixed = {k: v for k, v in first.config.to_dict().items() if k not in self.member_fields}
        for m in self.members[1:]:
            other = m.config.to_dict()
            diff = sorted(k for k in fixed if fixed[k] != other.get(k))
            if diff:
                raise PopulationError(f"the members differ in {diff}: only "
                                      f"{sorted(self.member_fields)} may differ within a "
                                      f"population")

    def _groups(self, module: str, opt: str, stack: Stacked
                ) -> list[tuple[list[Tensor], list[float]]]:
        """The members' param groups of optimizer ``opt`` (LipsNet's actor: f at actor_lr, K
        at k_lr) as groups of ``stack``'s tensors, each with its members' rates."""
        names = {id(p): n for n, p in getattr(self.members[0], module).named_parameters()}
        per_member = [getattr(m, opt).param_groups for m in self.members]
        return [([stack.params[names[id(p)]] for p in group["params"]],
                 [groups[g]["lr"] for groups in per_member])
                for g, group in enumerate(per_member[0])]

    def sync_members(self) -> None:
        """Write the population's Adam state into each member's optimizer, so that a member's
        ``state_dict`` is the checkpoint of a single run at this point."""
        for pop, member_opts in self._optimizers:
            unstack_adam_states(pop, member_opts)

    # -- the loop --------------------------------------------------------------------------------

    @property
    def global_step(self) -> int:
        return self.first.global_step

    def _train_mode(self, mode: bool) -> None:
        for actor in {id(a): a for a in (self.actor, self.rollout_actor)}.values():
            if actor.base.training != mode:
                actor.train(mode)

    def _act(self) -> np.ndarray:
        """Every member's deterministic action, one forward pass: (N, act_dim). A population
        of one acts through its member's own actor (the single run's kernel, bit for bit)."""
        if self.n == 1:
            m = self.first
            return m._act(m.obs)[None]
        obs = torch.as_tensor(np.stack([m.obs for m in self.members]), dtype=torch.float32)
        self._train_mode(False)
        with torch.inference_mode():  # (no autograd bookkeeping: ~10 % off a mapped call)
            return self.actor(obs.unsqueeze(1))[:, 0].numpy()

    def collect(self, n_steps: int) -> list[list[dict[str, float]]]:
        """``n_steps`` env steps of every member; each member's finished episodes' records."""
        return collect_in_lockstep(self.members, n_steps, self._act, self.config.random_steps)

    def _apply_lr_schedule(self, total_steps: int) -> None:
        """Each member's scheduled rates (set on its own optimizers by its own code, then
        read into the population's), as a single run sets them before its updates."""
        if all(m.config.lr_schedule == "constant" for m in self.members):
            return
        for m in self.members:
            m._apply_lr_schedule(total_steps)
        for pop, member_opts in self._optimizers:
            for g in range(len(pop.opt.param_groups)):
                _set_rates(pop, g, [o.param_groups[g]["lr"] for o in member_opts])

    def iteration(self, total_steps: int) -> list[list[dict[str, float]]]:
        """One iteration of every member: up to ``train_freq`` env steps, then the updates."""
        cfg, first = self.config, self.first
        n = min(cfg.train_freq, total_steps - self.global_step)
        finished = self.collect(n)
        n_updates = first._gradient_steps(n)
        if len(first.buffer) >= max(cfg.learning_starts, 1) and n_updates > 0:
            self._apply_lr_schedule(total_steps)
            self._train_mode(True)
            self.update(n_updates)
        return finished

    def learn(self, total_steps: int,
              callback: Callable[[Any, list[list[dict[str, float]]]], bool | None] | None = None
              ) -> ModelBasedPopulation:
        """Train every member until ``global_step == total_steps`` (``callback`` as in
        :meth:`agents.algorithms.off_policy.OffPolicyAgent.learn`; ``total_steps`` is the
        horizon of the learning-rate schedules)."""
        while self.global_step < total_steps:
            finished = self.iteration(int(total_steps))
            if callback is not None and callback(self, finished) is False:
                break
        return self

    # -- the pieces of an update -----------------------------------------------------------------

    def update(self, n_updates: int) -> None:  # pragma: no cover - subclasses define it
        raise NotImplementedError

    def _sample(self) -> tuple[Tensor, Tensor]:
        """Every member's batch from its own buffer and generator: ``(N, B, obs_dim)`` and
        ``(N, B, state_dim)``."""
        size = self.config.batch_size
        obs, state = zip(*(m.buffer.sample(size, m.gen) for m in self.members), strict=True)
        return torch.stack(obs), torch.stack(state)

    def _rollout(self, obs: Tensor, state: Tensor) -> Rollout:
        """The single run's rollout of every member's batch at once (folded: ``(N * B,)``)."""
        return self.first.rollout(obs.flatten(0, 1), state.flatten(0, 1),
                                  self.config.prediction_steps, policy=self._policy)

    def _bootstrap(self, ro: Rollout) -> Tensor:
        """``gamma^n * alive * V'(o(x_n))`` of a folded rollout, ``(N, B)``."""
        return self.first.bootstrap(ro, self.config.prediction_steps,
                                    self._v_target).view(self.n, -1)

    def _value_step(self, state: Tensor, target: Tensor) -> Tensor:
        """One step of every member's ``mean (V(o(x)) - target)^2`` (``target`` ``(N, B)``),
        then V' <- (1 - tau) V' + tau V; the members' losses ``(N,)``."""
        seen = self.first.model.observe(state.flatten(0, 1)).view(self.n, target.shape[1], -1)
        loss = (self.value(seen).squeeze(-1) - target).square().mean(dim=1)
        self.critic_opt.zero_grad()
        loss.sum().backward()
        self.critic_opt.step()
        polyak_update(self.value_target_stack.tensors(), self.value_stack.tensors(),
                      self.config.tau)
        return loss.detach()

    def _policy_step(self, loss: Tensor) -> Tensor:
        """One step of every member's policy loss ``(N,)``, with LipsNet's penalty terms of
        the rollout's actor calls (the gradient its hook adds in a single run)."""
        penalty = self.rollout_actor.take_penalties()
        self.actor_opt.zero_grad()
        (loss if penalty is None else loss + penalty).sum().backward()
        self.actor_opt.step()
        return loss.detach()


class INFADPPopulation(ModelBasedPopulation):
    """N :class:`~agents.algorithms.infadp.INFADP` members trained as one (module doc)."""

    agent_class: ClassVar[type[ModelBasedAgent]] = INFADP

    def update(self, n_updates: int) -> None:
        """:meth:`agents.algorithms.infadp.INFADP.update` of every member, batched."""
        cfg, n = self.config, self.n
        for _ in range(n_updates):
            obs, state = self._sample()
            step = self.first.n_updates
            do_value = not cfg.alternate_updates or step % 2 == 0
            do_policy = not cfg.alternate_updates or step % 2 == 1
            ro = self._rollout(obs, state) if do_policy else None  # serves both, as there
            if do_value:
                with torch.no_grad():
                    ro_v = self._rollout(obs, state) if ro is None else ro
                    target = ro_v.returns.view(n, -1) + self._bootstrap(ro_v)
                loss_v = self._value_step(state, target)
                for i, m in enumerate(self.members):
                    m.last_losses["critic"] = loss_v[i]
            if do_policy:
                assert ro is not None
                loss_pi = self._policy_step(-(ro.returns.view(n, -1)
                                              + self._bootstrap(ro)).mean(dim=1))
                for i, m in enumerate(self.members):
                    m.last_losses["actor"] = loss_pi[i]
                    m._last_obs_batch = obs[i]
            for m in self.members:
                m.n_updates += 1


class SPILPopulation(ModelBasedPopulation):
    """N :class:`~agents.algorithms.spil.SPIL` members trained as one (module doc); each
    member's multiplier is its own."""

    agent_class: ClassVar[type[ModelBasedAgent]] = SPIL
    member_fields: ClassVar[frozenset[str]] = SPIL_MEMBER_FIELDS

    def update(self, n_updates: int) -> None:
        """:meth:`agents.algorithms.spil.SPIL.update` of every member, batched."""
        cfg, n = self.config, self.n
        for _ in range(n_updates):
            obs, state = self._sample()
            ro = self._rollout(obs, state)  # serves both steps, as in a single run
            assert ro.constraints is not None
            with torch.no_grad():
                target = ro.returns.view(n, -1) + self._bootstrap(ro)
                safe = (ro.constraints <= 0).all(dim=0).view(n, -1).float().mean(dim=1)
            loss_v = self._value_step(state, target)
            weights = []
            for m, p_hat in zip(self.members, safe.tolist(), strict=True):
                m.p_hat = p_hat
                weights.append(m.multiplier.update(p_hat))  # each member's own lambda
            w_r, w_c = torch.tensor(weights).T.unsqueeze(-1)  # (N, 1) each
            phi = smooth_indicator(ro.constraints, cfg.indicator_m1, cfg.indicator_m2_factor,
                                   cfg.indicator_tau).prod(dim=0).view(n, -1)
            objective = w_r * ro.returns.view(n, -1) + w_c * phi
            if cfg.policy_bootstrap:
                objective = objective + w_r * self._bootstrap(ro)
            loss_pi = self._policy_step(-objective.mean(dim=1))
            for m in self.members:
                m.n_updates += 1
        for i, m in enumerate(self.members):
            m.last_losses["critic"], m.last_losses["actor"] = loss_v[i], loss_pi[i]
            m._last_obs_batch = obs[i]
