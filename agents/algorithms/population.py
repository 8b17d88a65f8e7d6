"""Populations: N TD3 agents trained together, one batched forward and backward per network.

A grid of seeds (and of learning rates or noise levels) is N independent runs. At the paper's
network sizes (two [64, 64] layers, batch 100) an update is mostly fixed per-call overhead, so N
members stacked into one batched computation cost little more than one. :class:`TD3Population`
holds N ordinary :class:`~agents.algorithms.td3.TD3` agents, the *members*, each built exactly
as a single run builds it (its env, replay buffer, random streams, networks initialised from
its seed), and trains them in lockstep:

* acting: one forward pass of the stacked actor for all members per step; each member adds its
  own exploration noise and steps its own env;
* updates: every member's minibatch rows and target noise are drawn from its own generator, in
  the order a single run draws them; the critic and actor losses of all members are computed at
  once and **summed** (never averaged), so each member's gradient is its own loss's; Adam runs on
  the stacked parameters (Adam is elementwise, so this is N independent Adams; learning rates
  may differ per member); the targets move by one Polyak step for all;
* the smoothing methods' loss hooks see a member dimension (:class:`agents.methods.UpdateContext`)
  and return one term per member; LipsNet's Lipschitz penalty (added by a gradient hook in a
  single run) is added to the actor loss explicitly, for every actor call with a gradient, as
  the hook does.

The stacked tensors are the members' parameters: each member's own parameters are views into
them, so a member is a complete TD3 agent at all times (its ``state_dict`` is a single run's
checkpoint once :meth:`sync_members` has written the optimizer state into it). A population
of one is the single run bit for bit (the batched kernels with one member round as the single
run's do); a member's results do not depend on the other members (their seeds, rates or noise
levels), bit for bit: each entry of a batched product is its own computation, and the rates
are applied the same way whatever the others' (:class:`MemberAdam`). With several members the
batched kernels round differently from the single run's kernels (about 1e-7 relative per
step), which TD3's training amplifies: a member of a larger population is a run of the same
distribution as the single run, not its digits (tests/test_population.py checks each claim).

The actor is evaluated with ``torch.func.functional_call`` under ``torch.func.vmap`` (the
actor's own code, mapped over members), except the plain MLP actor, whose N copies are one
batched matrix product per layer (the same function without ``vmap``'s per-call dispatch,
which at these sizes costs as much as the arithmetic); the twin critic, already a batch of two
heads, becomes a batch of 2N heads (:func:`agents.networks.critics.stacked_twin_q`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, vmap
from torch.nn.utils import parametrize

from agents.algorithms.td3 import TD3, td_target
from agents.methods.base import UpdateContext
from agents.networks.critics import stacked_q1, stacked_twin_q
from agents.utils import polyak_update

__all__ = ["MEMBER_FIELDS", "PopulationError", "Stacked", "TD3Population", "collect_in_lockstep",
           "stack_adam_states", "unstack_adam_states"]

#: TD3Config fields that may differ between the members of one population (everything else,
#: the env, the actor and its options and the methods must be the same).
MEMBER_FIELDS = frozenset({"actor_lr", "k_lr", "critic_lr", "exploration_noise",
                           "target_noise", "target_noise_clip"})


class PopulationError(ValueError):
    """Members that cannot be trained as one population (the message names why)."""


class Stacked:
    """N modules of one architecture as stacked tensors with a leading member dimension.

    ``params[name]`` is the ``(N, ...)`` stack of every member's parameter ``name`` (a leaf
    that requires grad); each member's own parameter becomes a view of its slice, so updating
    the stack updates the members. ``buffers`` likewise (floating-point buffers only).
    """

    def __init__(self, modules: Sequence[nn.Module]) -> None:
        self.names = [n for n, _ in modules[0].named_parameters()]
        for m in modules[1:]:
            if [n for n, _ in m.named_parameters()] != self.names:
                raise PopulationError("the members' networks differ in structure")
        self.params: dict[str, torch.Tensor] = {}
        for name in self.names:
            parts = [dict(m.named_parameters())[name] for m in modules]
            stack = torch.stack([p.detach() for p in parts]).requires_grad_(
                parts[0].requires_grad)
            for i, p in enumerate(parts):
                p.data = stack.data[i]  # the member's parameter is now a view of the stack
            self.params[name] = stack
        self.buffers: dict[str, torch.Tensor] = {}
        for name, buf in modules[0].named_buffers():
            parts = [dict(m.named_buffers())[name] for m in modules]
            stack = torch.stack([b.detach() for b in parts])
            if buf.is_floating_point():
                for i, b in enumerate(parts):
                    b.data = stack.data[i]
            self.buffers[name] = stack

    @property
    def n(self) -> int:
        """The number of members."""
        return next(iter(self.params.values())).shape[0]

    def tensors(self) -> list[torch.Tensor]:
        """The stacked parameters, in the members' parameter order."""
        return [self.params[n] for n in self.names]

    def float_buffers(self) -> list[torch.Tensor]:
        return [b for b in self.buffers.values() if b.is_floating_point()]


class _WithPenalty(nn.Module):
    """``forward(x) = net.forward_and_penalty(x)`` (a zero term for a net that has none), so that
    the penalty's gradient term comes out of the functional call with the action."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out, term = self.net.forward_and_penalty(x)
        return out, out.new_zeros(()) if term is None else term


#: The activations of a plain MLP actor, and their functions.
_ACTIVATIONS: dict[type[nn.Module], Callable[[torch.Tensor], torch.Tensor]] = {
    nn.ReLU: torch.relu, nn.Tanh: torch.tanh}


def _mlp_steps(module: nn.Module) -> list[str | Callable[[torch.Tensor], torch.Tensor]] | None:
    """A plain MLP (an ``nn.Sequential`` of ``nn.Linear`` layers and ReLU / tanh, the ``mlp``
    actor) as its steps: a Linear layer's parameter prefix, or an activation's function; None
    for any other network (those are mapped with ``vmap``)."""
    if type(module) is not nn.Sequential:
        return None
    steps: list[str | Callable[[torch.Tensor], torch.Tensor]] = []
    for name, layer in module.named_children():
        if type(layer) is nn.Linear and layer.bias is not None:
            steps.append(f"{name}.")
        elif type(layer) in _ACTIVATIONS:
            steps.append(_ACTIVATIONS[type(layer)])
        else:
            return None
    return steps


def _stacked_mlp(steps: Sequence[str | Callable[[torch.Tensor], torch.Tensor]],
                 params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """N MLPs at once on ``(N, B, in)``: one batched matrix product per layer, as
    :func:`agents.networks.critics.stacked_twin_q` does for the critics (the same function as
    mapping the MLP with ``vmap``, without its per-call dispatch)."""
    h = x
    for step in steps:
        if isinstance(step, str):
            w, b = params[step + "weight"], params[step + "bias"]
            h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
        else:
            h = step(h)
    return h


def _plain_copy(module: nn.Module) -> nn.Module:
    """A deep copy of ``module`` whose parametrised tensors are plain parameters (their values
    are never read: the stacked call passes its own).

    torch's ``remove_parametrizations`` edits the parametrised module's class, which a deep
    copy shares with the original: each copied module gets a class of its own first."""
    plain = copy.deepcopy(module).train(False)  # evaluation mode: no power-iteration step
    for sub in plain.modules():
        if parametrize.is_parametrized(sub):
            cls = type(sub)
            sub.__class__ = type(cls.__name__, cls.__bases__, dict(cls.__dict__))
            for name in list(sub.parametrizations):
                parametrize.remove_parametrizations(sub, name)
    return plain


class StackedActor:
    """The members' actors as one callable on ``(N, B, obs_dim)`` (``vmap`` of the actor).

    An actor that injects a penalty gradient with a hook (LipsNet, LipsNet++: hooks do not
    work under ``vmap``) is called through its ``forward_and_penalty``: every call with a
    gradient records the term with the same gradient, and :meth:`take_penalties` returns their
    sum per member for the loss.

    A parametrised weight (MLP-SN's spectral norm, whose power iteration updates its vectors
    in place in every training-mode call: ``vmap`` cannot map that) is computed member by
    member through the actor's own parametrisations, outside the mapped call, and the mapped
    call uses the results as plain weights (:meth:`_parametrised`): each member's power
    iteration is its single run's, bit for bit.
    """

    def __init__(self, stacked: Stacked, template: nn.Module) -> None:
        self.stacked = stacked
        self.base = copy.deepcopy(template)
        self.has_penalty = callable(getattr(self.base, "forward_and_penalty", None))
        # (name of the weight, its parametrisations, their tensors' prefix) per parametrised
        # weight; the mapped module is a copy of the actor with those weights made plain
        self._chains = [(f"{at}{weight}".lstrip("."), chain, f"{at}parametrizations.{weight}.")
                        for name, sub in self.base.named_modules()
                        if parametrize.is_parametrized(sub)
                        for weight, chain in sub.parametrizations.items()
                        for at in [f"{name}." if name else ""]]
        self._plain = _plain_copy(self.base) if self._chains else self.base
        module: nn.Module = _WithPenalty(self._plain) if self.has_penalty else self._plain
        prefix = "net." if self.has_penalty else ""

        def one(params: dict[str, torch.Tensor], buffers: dict[str, torch.Tensor],
                x: torch.Tensor) -> Any:
            named = {prefix + k: v for k, v in {**params, **buffers}.items()}
            return functional_call(module, named, (x,))

        self._forward = vmap(one)
        self._pending: list[torch.Tensor] = []
        self._mlp = _mlp_steps(self.base)

    def train(self, mode: bool = True) -> StackedActor:
        self.base.train(mode)
        self._plain.train(mode)
        return self

    def _parametrised(self) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """The mapped call's parameters and buffers: the stacks, with every parametrised
        weight computed per member (its slices through the actor's own parametrisations, in
        the actor's mode: spectral norm's training-mode power iteration writes each member's
        vectors in place, in their stacks) and stacked."""
        params, buffers = self.stacked.params, self.stacked.buffers
        if not self._chains:
            return params, buffers
        tensors = {**params, **buffers}
        params = {k: v for k, v in params.items() if ".parametrizations." not in
                  f".{k}"}
        buffers = {k: v for k, v in buffers.items() if ".parametrizations." not in f".{k}"}
        for name, chain, prefix in self._chains:
            own = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
            params[name] = torch.stack([functional_call(chain, {k: v[i] for k, v in own.items()},
                                                        ()) for i in range(self.stacked.n)])
        return params, buffers

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self._mlp is not None:
            return _stacked_mlp(self._mlp, self.stacked.params, x)
        out = self._forward(*self._parametrised(), x)
        if not self.has_penalty:
            return out
        out, term = out
        if self.base.training and torch.is_grad_enabled():
            self._pending.append(term)
        return out

    def take_penalties(self) -> torch.Tensor | None:
        """The recorded penalty terms summed per member ``(N,)`` (None if none), and forget
        them."""
        if not self._pending:
            return None
        total = self._pending[0]
        for term in self._pending[1:]:
            total = total + term
        self._pending = []
        return total


class StackedCritic:
    """The members' twin critics as one batch of 2N heads: ``(N, B, ...) -> (N, 2, B, 1)``."""

    def __init__(self, stacked: Stacked, n_layers: int) -> None:
        self.stacked = stacked
        self.layer_names = [(f"weights.{i}", f"biases.{i}") for i in range(n_layers)]

    def layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        p = self.stacked.params
        return [(p[w], p[b]) for w, b in self.layer_names]

    def __call__(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return stacked_twin_q(self.layers(), obs, action)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return stacked_q1(self.layers(), obs, action)


class MemberAdam:
    """Adam on stacked parameters with one learning rate per member and parameter group.

    Adam's update is elementwise, so one Adam over the stacks is N independent Adams. With one
    member the group has its rate (the single run's Adam, bit for bit); with several, every
    group steps with rate 1 and each member's slice of the step is scaled by its own rate
    (``p <- p_old + lr_i * (p_adam - p_old)``: Adam's step is proportional to its rate), the
    same arithmetic whatever the other members' rates, so that a member never depends on them.
    """

    def __init__(self, groups: Sequence[tuple[list[torch.Tensor], Sequence[float]]]) -> None:
        self.rates: list[torch.Tensor | None] = []
        param_groups = []
        for params, lrs in groups:
            lrs = [float(v) for v in lrs]
            one = len(lrs) == 1
            param_groups.append({"params": params, "lr": lrs[0] if one else 1.0})
            self.rates.append(None if one else torch.tensor(lrs))
        self.opt = torch.optim.Adam(param_groups, lr=param_groups[0]["lr"], fused=True)

    def zero_grad(self) -> None:
        self.opt.zero_grad(set_to_none=True)

    def step(self) -> None:
        old = [[p.detach().clone() for p in g["params"]] if r is not None else None
               for g, r in zip(self.opt.param_groups, self.rates, strict=True)]
        self.opt.step()
        with torch.no_grad():
            for g, r, before in zip(self.opt.param_groups, self.rates, old, strict=True):
                if r is None:
                    continue
                for p, p0 in zip(g["params"], before, strict=True):
                    w = r.view(-1, *([1] * (p.dim() - 1)))
                    p.copy_(p0 + w * (p - p0))


def collect_in_lockstep(members: Sequence[Any], n_steps: int, act: Callable[[], np.ndarray],
                        random_steps: int) -> list[list[dict[str, float]]]:
    """``n_steps`` env steps of every member, in lockstep; each member's finished episodes'
    records. ``act()`` gives every member's deterministic action ``(N, act_dim)`` in one call
    once the random steps are over; each member adds its own exploration noise (or draws its
    random action) and steps its own env, as its single run does."""
    for m in members:
        m.begin_collect()
    finished: list[list[dict[str, float]]] = [[] for _ in members]
    for _ in range(n_steps):
        acting = members[0].global_step >= random_steps
        actions = act() if acting else [None] * len(members)
        for i, m in enumerate(members):
            record = m.step_env(m.explore(actions[i]))
            if record is not None:
                finished[i].append(record)
    return finished


def stack_adam_states(pop: MemberAdam, member_opts: Sequence[torch.optim.Optimizer]) -> None:
    """Stack the members' Adam states into ``pop``'s (its group g, stack j is every member's
    group g, parameter j; fresh members have none yet)."""
    for g, group in enumerate(pop.opt.param_groups):
        for j, stack in enumerate(group["params"]):
            states = [o.state.get(o.param_groups[g]["params"][j], {}) for o in member_opts]
            if states[0]:
                pop.opt.state[stack] = {
                    "step": states[0]["step"].clone(),
                    "exp_avg": torch.stack([s["exp_avg"] for s in states]),
                    "exp_avg_sq": torch.stack([s["exp_avg_sq"] for s in states])}


def unstack_adam_states(pop: MemberAdam, member_opts: Sequence[torch.optim.Optimizer]) -> None:
    """Write ``pop``'s Adam state into each member's optimizer (the reverse of
    :func:`stack_adam_states`)."""
    for g, group in enumerate(pop.opt.param_groups):
        for j, stack in enumerate(group["params"]):
            state = pop.opt.state.get(stack)
            if not state:
                continue
            for i, o in enumerate(member_opts):
                o.state[o.param_groups[g]["params"][j]] = {
                    "step": state["step"].clone(), "exp_avg": state["exp_avg"][i].clone(),
                    "exp_avg_sq": state["exp_avg_sq"][i].clone()}


class TD3Population:
    """N :class:`~agents.algorithms.td3.TD3` members trained as one computation (module doc).

    Args:
        members: TD3 agents on equal envs, with the same actor (and options), methods and
            TD3 settings except :data:`MEMBER_FIELDS` (a :class:`PopulationError` names the
            first difference); usually fresh, or each loaded from its own checkpoint (the
            population continues them exactly: the stacks are built from their state).
    """

    def __init__(self, members: Sequence[TD3]) -> None:
        if not members:
            raise PopulationError("a population needs at least one member")
        self.members = list(members)
        _check_compatible(self.members)
        first = self.members[0]
        self.config = first.config
        self.device = first.device
        self.n = len(self.members)
        self.actor_stack = Stacked([m.actor for m in self.members])
        self.actor_target_stack = Stacked([m.actor_target for m in self.members])
        self.critic_stack = Stacked([m.critic for m in self.members])
        self.critic_target_stack = Stacked([m.critic_target for m in self.members])
        self.actor = StackedActor(self.actor_stack, first.actor)
        self.actor_target = StackedActor(self.actor_target_stack, first.actor_target)
        self.actor_target.train(False)
        n_layers = len(first.critic.weights)
        self.critic = StackedCritic(self.critic_stack, n_layers)
        self.critic_target = StackedCritic(self.critic_target_stack, n_layers)
        self.actor_opt = MemberAdam(self._actor_groups())
        self.critic_opt = MemberAdam([(self.critic_stack.tensors(),
                                       [m.config.critic_lr for m in self.members])])
        self._load_optimizer_states()
        self._online = self.actor_stack.tensors() + self.critic_stack.tensors()
        self._target = self.actor_target_stack.tensors() + self.critic_target_stack.tensors()
        self._online_buffers = self.actor_stack.float_buffers()
        self._target_buffers = self.actor_target_stack.float_buffers()

    # -- optimizer groups and state ------------------------------------------------------------

    def _actor_groups(self) -> list[tuple[list[torch.Tensor], list[float]]]:
        """The members' actor param groups (f at actor_lr, K(x) at k_lr for LipsNet) as
        groups of stacks, each with its members' rates."""
        per_member = [m.actor_opt.param_groups for m in self.members]
        names = {id(p): n for n, p in self.members[0].actor.named_parameters()}
        groups = []
        for g, group in enumerate(per_member[0]):
            stacks = [self.actor_stack.params[names[id(p)]] for p in group["params"]]
            groups.append((stacks, [pm[g]["lr"] for pm in per_member]))
        return groups

    def _load_optimizer_states(self) -> None:
        """Stack the members' Adam states into the population's (fresh members: none yet)."""
        stack_adam_states(self.actor_opt, [m.actor_opt for m in self.members])
        stack_adam_states(self.critic_opt, [m.critic_opt for m in self.members])

    def sync_members(self) -> None:
        """Write the population's Adam state into each member's optimizer, so that a member's
        ``state_dict`` is the checkpoint of a single run at this point."""
        unstack_adam_states(self.actor_opt, [m.actor_opt for m in self.members])
        unstack_adam_states(self.critic_opt, [m.critic_opt for m in self.members])

    # -- the loop --------------------------------------------------------------------------------

    @property
    def global_step(self) -> int:
        return self.members[0].global_step

    @torch.no_grad()
    def _act(self) -> np.ndarray:
        """Every member's deterministic action, one forward pass: (N, act_dim).

        A population of one acts through its member's own actor, whose single-observation
        kernel rounds differently from the mapped one: so that it is the single run, bit for
        bit (the updates already are).
        """
        if self.n == 1:
            m = self.members[0]
            return m._act(m.obs)[None]
        obs = torch.as_tensor(np.stack([m.obs for m in self.members]), dtype=torch.float32)
        self.actor.train(False)
        out = self.actor(obs.unsqueeze(1).to(self.device))[:, 0]
        return out.cpu().numpy()

    def collect(self, n_steps: int) -> list[list[dict[str, float]]]:
        """``n_steps`` env steps of every member; each member's finished episodes' records."""
        return collect_in_lockstep(self.members, n_steps, self._act, self.config.random_steps)

    def iteration(self, total_steps: int) -> list[list[dict[str, float]]]:
        """One iteration of every member: up to ``train_freq`` env steps, then the updates."""
        cfg = self.config
        n = min(cfg.train_freq, total_steps - self.global_step)
        finished = self.collect(n)
        n_updates = self.members[0]._gradient_steps(n)
        if len(self.members[0].buffer) >= max(cfg.learning_starts, 1) and n_updates > 0:
            self.update(n_updates)
        return finished

    def learn(self, total_steps: int,
              callback: Callable[[TD3Population, list[list[dict[str, float]]]],
                                 bool | None] | None = None) -> TD3Population:
        """Train every member until ``global_step == total_steps`` (``callback`` as in
        :meth:`agents.algorithms.off_policy.OffPolicyAgent.learn`)."""
        while self.global_step < total_steps:
            finished = self.iteration(int(total_steps))
            if callback is not None and callback(self, finished) is False:
                break
        return self

    # -- the update ------------------------------------------------------------------------------

    def _noise(self, kind: str, shape: tuple[int, ...], dtype: torch.dtype,
               device: torch.device) -> torch.Tensor:
        """A method's random draws: member i's slice from member i's generator."""
        fn = torch.randn if kind == "randn" else torch.rand
        return torch.stack([fn(shape[1:], generator=m.gen, dtype=dtype) for m in self.members]
                           ).to(device)

    def _method_terms(self, hook: str, ctx: UpdateContext) -> list[torch.Tensor]:
        terms = []
        for method in self.members[0].methods:
            term = getattr(method, hook)(ctx)
            if term is not None:
                terms.append(term)
        return terms

    def update(self, n_updates: int) -> None:
        """``n_updates`` gradient steps of every member (the single run's, batched)."""
        cfg, first = self.config, self.members[0]
        rows, noise = [], []
        for m in self.members:  # each member's draws, in a single run's order
            rows.append(m.buffer.sample_rows(n_updates, cfg.batch_size, m.gen))
            if m.config.target_noise > 0:
                noise.append(m._target_noise((n_updates, cfg.batch_size, m.act_dim)))
        all_rows = torch.stack(rows).to(self.device)  # (N, n, B, width)
        all_noise = torch.stack(noise).to(self.device) if noise else None
        self.actor.train(True)
        for i in range(n_updates):
            batch = first.buffer.split(all_rows[:, i])
            ctx = UpdateContext(self.actor, self.critic, batch, None, None, noise=self._noise)
            with torch.no_grad():
                next_a = self.actor_target(batch.next_obs)
                if all_noise is not None:
                    next_a = (next_a + all_noise[:, i]).clamp_(-1.0, 1.0)
                next_q = self.critic_target(batch.next_obs, next_a).amin(dim=1)
                target = td_target(batch.rewards, batch.terminated, next_q, cfg.gamma)
            q = self.critic(batch.obs, batch.actions)  # (N, 2, B, 1)
            critic_loss = (q - target.unsqueeze(1)).square().mean(dim=(2, 3)).sum(dim=1)
            for term in self._method_terms("critic_loss", ctx):
                critic_loss = critic_loss + term
            self.critic_opt.zero_grad()
            critic_loss.sum().backward()
            self.critic_opt.step()
            for m in self.members:
                m.n_updates += 1

            if first.n_updates % cfg.policy_delay == 0:
                critic_params = self.critic_stack.tensors()
                for p in critic_params:
                    p.requires_grad_(False)
                try:
                    ctx.actions = self.actor(batch.obs)
                    actor_loss = -self.critic.q1(batch.obs, ctx.actions).mean(dim=(1, 2))
                    for term in self._method_terms("actor_loss", ctx):
                        actor_loss = actor_loss + term
                    penalty = self.actor.take_penalties()
                    if penalty is not None:
                        actor_loss = actor_loss + penalty
                    self.actor_opt.zero_grad()
                    actor_loss.sum().backward()
                    self.actor_opt.step()
                finally:
                    for p in critic_params:
                        p.requires_grad_(True)
                polyak_update(self._target, self._online, cfg.tau,
                              buffers=(self._target_buffers, self._online_buffers))
                for j, m in enumerate(self.members):
                    m.last_losses["actor"] = actor_loss[j].detach()
                    m._last_obs_batch = batch.obs[j]
        for j, m in enumerate(self.members):
            m.last_losses["critic"] = critic_loss[j].detach()


def _check_compatible(members: Sequence[TD3]) -> None:
    """PopulationError naming the first setting the members do not share."""
    first = members[0]
    if not all(isinstance(m, TD3) for m in members):
        raise PopulationError("a TD3 population's members must all be TD3 agents")
    same = {"actor": lambda m: m.actor_name, "actor options": lambda m: m.actor_options,
            "methods": lambda m: [(x.name, x.options()) for x in m.methods],
            "dims": lambda m: (m.obs_dim, m.act_dim), "device": lambda m: m.device,
            "global step": lambda m: m.global_step}
    for what, get in same.items():
        for m in members[1:]:
            if get(m) != get(first):
                raise PopulationError(f"the members differ in their {what}: {get(first)!r} "
                                      f"and {get(m)!r}")
    fixed = {k: v for k, v in first.config.to_dict().items() if k not in MEMBER_FIELDS}
    for m in members[1:]:
        other = {k: v for k, v in m.config.to_dict().items() if k not in MEMBER_FIELDS}
        diff = sorted(k for k in fixed if fixed[k] != other.get(k))
        if diff:
            raise PopulationError(f"the members differ in {diff}: only "
                                  f"{sorted(MEMBER_FIELDS)} may differ within a population")
    if any(len(m.buffer) != len(first.buffer) for m in members):
        raise PopulationError("the members' replay buffers hold different numbers of steps")
