"""The off-policy interaction loop, written once for TD3, SAC and the model-based agents.

TD3 (:mod:`agents.algorithms.td3`), SAC (:mod:`agents.algorithms.sac`) and INFADP / SPIL
(:mod:`agents.algorithms.model_based`) train the same way:
take ``train_freq`` env steps, store what each step saw in a replay buffer, then make a batch
of updates from it; checkpoints happen only between such iterations, where the whole state is
known. :class:`OffPolicyAgent` owns that loop and everything around it:

* acting: ``random_steps`` uniformly random actions in ``[-1, 1]``, then the deterministic
  actor plus Gaussian exploration noise (when ``exploration_noise > 0``), clipped to
  ``[-1, 1]`` (the env is wrapped with ``RescaleAction`` onto its own bounds);
* episode bookkeeping (return, length, count) and one record per finished episode, with the
  ``smoothness`` scores the fluctuation wrapper puts in the last ``info``. The record's
  ``return`` is the env's own: a reward penalty that reports what it subtracted in
  ``info`` (:data:`PENALTY_KEYS`: :class:`smoothgym.wrappers.ActionRatePenalty` and
  :class:`~smoothgym.wrappers.ActionJerkPenalty`, the ``action-penalty`` and ``jerk-penalty``
  methods) is added back, and its sum is the record's ``penalty`` (the agent learns from the
  penalised reward, ``return - penalty``);
* ``iteration`` / ``learn``, the learning-rate schedule, and the loop's part of
  ``state_dict`` / ``load_state_dict`` (counters, current observation, random streams, env).

The algorithms differ only at these points, which subclasses override:

* :meth:`~OffPolicyAgent._begin_episode` and :meth:`~OffPolicyAgent._advance`: what the agent
  keeps beside the current observation (TD3: the previous observation, for the methods'
  buffer fields; the model-based agents: the clean model state);
* :meth:`~OffPolicyAgent._store`: what a step stores (TD3: the transition with its methods'
  fields; the model-based agents: ``(observation, clean state)`` where the step started);
* :meth:`~OffPolicyAgent._exploration_noise`: the noise in normalised units (TD3's std is in
  normalised units, the model-based agents' in the env's units), and the action it is added
  to, :meth:`~OffPolicyAgent._behaviour_action` (SAC: a draw of its stochastic policy);
* :meth:`~OffPolicyAgent._gradient_steps`: how many updates follow ``n`` env steps, and
  :meth:`~OffPolicyAgent.update`, the updates themselves;
* :meth:`~OffPolicyAgent._episode_state` / :meth:`~OffPolicyAgent._load_episode_state`: the
  checkpoint of what ``_begin_episode`` keeps.

Random draws happen in one fixed order (the numpy Generator ``rng`` for random and exploration
actions, one draw per step; the torch Generator ``gen`` for the updates), so a seed fixes the
run and a checkpoint continues it exactly.

Learning-rate schedule (``config.lr_schedule``, when the config has one): ``"constant"`` leaves
the optimizers' rates alone; ``"linear"`` sets every rate of the actor and critic optimizers,
before each iteration's updates, to ``initial * (1 - (1 - lr_final_fraction) * progress)`` with
``progress = global_step / total_steps`` of the :meth:`~OffPolicyAgent.learn` call (SB3's
``1 - progress_remaining``, linear schedule). The rate is a function of the step alone, so a
resumed run has the rates of the uninterrupted one.
"""

from __future__ import annotations

import contextlib
import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, fields
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.algorithms.envs import normalised_actions
from agents.methods.base import SmoothingMethod
from agents.methods.registry import check_algorithm, method_records
from agents.networks.actors import resolve_actor_options
from agents.utils import jsonable
from smoothgym import validation

LR_SCHEDULES = ("constant", "linear")
#: The info keys in which the reward penalties report what they subtracted from the env's
#: reward (a vector env's: the ``(num_envs,)`` arrays, with their ``_key`` masks).
PENALTY_KEYS = ("action_penalty", "action_jerk_penalty")


def reward_penalty(info: Mapping[str, Any]) -> float:
    """What the reward penalties subtracted from this step's reward (0.0 without one)."""
    return sum(float(info.get(key, 0.0)) for key in PENALTY_KEYS)

_C = TypeVar("_C", bound="OffPolicyConfig")
_A = TypeVar("_A", bound="OffPolicyAgent")


class Diverged(ArithmeticError):
    """Training produced a non-finite loss, action or weight at ``step``: what follows would
    learn nothing, so the run stops (``what`` names the quantity and its value)."""

    def __init__(self, step: int, what: str) -> None:
        super().__init__(f"training diverged at step {step}: {what}")
        self.step, self.what = step, what


def pickle_env(env: gym.Env) -> bytes | None:
    """The env with its full state (cloudpickle: Gymnasium's wrappers hold lambdas), or None.

    None when it does not pickle, or when the base env is an ``EzPickle`` (MuJoCo, Box2D):
    those unpickle by re-running the constructor, which would silently drop the state.
    """
    if isinstance(env.unwrapped, gym.utils.EzPickle):
        return None
    try:
        import cloudpickle

        return cloudpickle.dumps(env)
    except Exception:  # noqa: BLE001 - whatever stops pickling means "not picklable"
        return None


class OffPolicyConfig:
    """What the off-policy agents' config dataclasses share: the checks of the fields the loop
    relies on, and ``to_dict`` / ``from_dict`` (config.json, checkpoints).

    Tuple fields become lists in ``to_dict`` (JSON has no tuples); ``from_dict`` rejects
    unknown keys with a ValueError naming them, and fills absent ones with their defaults.
    """

    buffer_size: int
    learning_starts: int
    critic_hidden_sizes: tuple[int, ...]

    #: check -> the fields it applies to (a subclass lists its own); each check is
    #: ``smoothgym.validation``'s, which names the field and returns the canonical value.
    FIELD_CHECKS: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: field -> its ``--help`` text, for fields the run options' own table does not describe
    FIELD_HELP: ClassVar[dict[str, str]] = {}
    _CHECKS: ClassVar[dict[str, Callable[[Any, str], Any]]] = {
        "positive_int": validation.positive_int,
        "nonnegative_int": validation.nonnegative_int,
        "unit_interval": lambda v, n: validation.real_in_closed_interval(v, n, 0.0, 1.0),
        "positive_real": validation.positive_real,
        "nonnegative_real": validation.nonnegative_real,
        "bool": validation.boolean,
        "sizes": validation.sizes,
    }

    def _check_fields(self) -> None:
        """Apply :attr:`FIELD_CHECKS` (ValueError naming the first bad field)."""
        for check, names in self.FIELD_CHECKS.items():
            for name in names:
                setattr(self, name, self._CHECKS[check](getattr(self, name), name))

    def _validate_loop_fields(self) -> None:
        """ValueError unless updates can start and the critic has a shape (after the
        per-field type checks of the subclass's ``validate``)."""
        if self.learning_starts > self.buffer_size:
            raise ValueError(f"learning_starts ({self.learning_starts}) must not exceed "
                             f"buffer_size ({self.buffer_size}): updates would never start")
        if not self.critic_hidden_sizes or any(s <= 0 for s in self.critic_hidden_sizes):
            raise ValueError(f"critic_hidden_sizes must be positive, got "
                             f"{self.critic_hidden_sizes}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)  # type: ignore[call-overload]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls: type[_C], d: Mapping[str, Any]) -> _C:
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; valid: {sorted(names)}")
        return cls(**dict(d))


def scheduled_lr(initial: float, schedule: str, final_fraction: float, progress: float
                 ) -> float:
    """The rate at ``progress`` in [0, 1] of a run: ``initial`` for ``"constant"``,
    ``initial * (1 - (1 - final_fraction) * progress)`` for ``"linear"``."""
    if schedule == "constant":
        return initial
    if schedule == "linear":
        return initial * (1.0 - (1.0 - final_fraction) * min(max(progress, 0.0), 1.0))
    raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")


class DeterministicActing:
    """``policy`` / ``predict`` for an agent with ``actor``, ``action_space`` and ``_act(obs)``,
    and what every agent shares around its policy: the common arguments, the methods' loss
    terms, the checkpoint identity, the logged K(x) statistics.

    Shared by TD3, SAC, PPO and the model-based agents: all act in normalised units [-1, 1] and
    map them affinely onto the env's bounds, as ``RescaleAction`` does.
    """

    actor: nn.Module
    action_space: Any
    config: Any
    methods: list[Any]
    global_step: int
    last_losses: dict[str, torch.Tensor]
    _last_obs_batch: torch.Tensor | None = None

    def _act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - agents define it
        raise NotImplementedError

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in normalised units [-1, 1] for one observation (eval mode)."""
        was_training = self.actor.training
        self.actor.eval()
        try:
            return self._act(np.asarray(obs, dtype=np.float32)).copy()
        finally:
            self.actor.train(was_training)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in the env's own units (what ``RescaleAction`` would send)."""
        space = self.action_space
        a = self.policy(np.asarray(obs, dtype=np.float32))
        return (space.low + (a + 1.0) * 0.5 * (space.high - space.low)).astype(space.dtype)

    def _init_common(self, actor: Any, actor_options: Mapping[str, Any] | None, seed: int,
                     methods: Sequence[Any], device: str | torch.device) -> None:
        """``seed``, ``methods`` (checked, and against the agent's ``algo``), ``device``,
        ``actor_name`` and the resolved ``actor_options`` (TD3, SAC, PPO)."""
        self.seed = validation.nonnegative_int(seed, "seed")
        self.methods = list(methods)
        for m in self.methods:
            if not isinstance(m, SmoothingMethod):
                raise TypeError(f"methods must be SmoothingMethod instances, got {m!r}")
        check_algorithm(self.methods, getattr(self, "algo", ""))
        self.device = resolve_device(device)
        self.actor_name = actor if isinstance(actor, str) else getattr(actor, "__name__", "custom")
        self.actor_options = (resolve_actor_options(actor, actor_options)
                              if isinstance(actor, str) else dict(actor_options or {}))

    def _identity(self) -> dict[str, Any]:
        """What a checkpoint must agree on to be loaded into this agent."""
        return {"config": self.config.to_dict(), "actor_name": self.actor_name,
                "actor_options": jsonable(self.actor_options),
                "methods": method_records(self.methods), "dims": (self.obs_dim, self.act_dim)}

    def _method_terms(self, hook: str, ctx: Any) -> list[torch.Tensor]:
        """The non-None results of every method's ``hook(ctx)`` (summed into the loss)."""
        terms = []
        for m in self.methods:
            term = getattr(m, hook)(ctx)
            if term is not None:
                terms.append(term)
        return terms

    def lipschitz_stats(self) -> dict[str, float]:
        """K(x) mean / std / min / max on the latest actor batch (LipsNet-style actors only)."""
        fn = getattr(self.actor, "lipschitz", None)
        if fn is None or self._last_obs_batch is None:
            return {}
        try:
            with torch.no_grad():
                k = fn(self._last_obs_batch).reshape(-1)
        except (AttributeError, NotImplementedError):
            return {}
        return {"k_mean": float(k.mean()), "k_std": float(k.std()) if k.numel() > 1 else 0.0,
                "k_min": float(k.min()), "k_max": float(k.max())}

    def training_scalars(self) -> dict[str, float]:
        """The algorithm's own training scalars beyond losses and K(x) (logged by
        ``agents.train`` to progress.csv and TensorBoard); none by default."""
        return {}

    def check_finite(self) -> None:
        """:class:`Diverged` unless every loss of the last update and every network weight is
        finite (one read of each parameter: for the moments before a checkpoint or an
        evaluation, not for every update)."""
        for name, loss in self.last_losses.items():
            value = float(loss)
            if not np.isfinite(value):
                raise Diverged(self.global_step, f"the {name} loss is {value}")
        for attr, module in vars(self).items():
            if isinstance(module, nn.Module):
                for pname, param in module.named_parameters():
                    if not bool(torch.isfinite(param).all()):
                        raise Diverged(self.global_step, f"{attr}.{pname} holds non-finite "
                                                         f"values")

    def _check_identity(self, state: Mapping[str, Any], mine: Mapping[str, Any]) -> None:
        """ValueError unless ``state`` has ``mine``'s values (the run's identity).

        The checkpoint's config is read back through the config class first, so that one
        written before a field existed compares equal with that field at its default.
        """
        for key, expected in mine.items():
            got = state.get(key, [] if key == "methods" else None)
            if key == "dims" and got is not None:
                got = tuple(got)
            if key == "config" and isinstance(got, Mapping):
                with contextlib.suppress(TypeError, ValueError):  # if so, compared as it is
                    got = type(self.config).from_dict(got).to_dict()
            if got != expected:
                raise ValueError(f"checkpoint mismatch in {key}: checkpoint has {got!r}, "
                                 f"this run has {expected!r}")


class OffPolicyAgent(DeterministicActing):
    """The interaction loop and episode bookkeeping of an off-policy agent (module doc).

    A subclass's ``__init__`` sets ``config`` (with ``random_steps``, ``exploration_noise``,
    ``train_freq``, ``gradient_steps``, ``learning_starts``, ``actor_lr``, ``k_lr``,
    ``critic_lr``), ``env`` / ``_base_env``, ``obs_dim`` / ``act_dim``, ``device`` and
    ``actor``, builds its critic and calls :meth:`_make_optimizers` with it, sets ``buffer``,
    ``rng`` (numpy), ``gen`` (torch) and ``seed``, then calls :meth:`_init_loop`.
    """

    config: Any
    env: gym.Env
    _base_env: gym.Env
    obs_dim: int
    act_dim: int
    buffer: Any
    rng: np.random.Generator
    gen: torch.Generator
    seed: int
    device: torch.device
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer

    def _make_optimizers(self, critic: nn.Module) -> None:
        """``actor_opt`` and ``critic_opt``: Adam at ``actor_lr`` (and ``k_lr`` for LipsNet's
        K(x), through the actor's ``param_groups``) and ``critic_lr``. Fused: torch's
        one-kernel CPU Adam (the same arithmetic, less per-step overhead)."""
        cfg = self.config
        groups_fn = getattr(self.actor, "param_groups", None)
        actor_groups = (groups_fn(cfg.actor_lr, cfg.k_lr) if callable(groups_fn)
                        else [{"params": list(self.actor.parameters()), "lr": cfg.actor_lr}])
        self.actor_opt = torch.optim.Adam(actor_groups, lr=cfg.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic_lr, fused=True)

    def _init_loop(self) -> None:
        """The acting state and counters of a new agent (after the optimizers exist)."""
        # a (1, obs_dim) CPU tensor whose numpy view receives each observation
        self._obs_t = torch.zeros((1, self.obs_dim))
        self._obs_np = self._obs_t.numpy()
        self.obs: np.ndarray | None = None  # current observation, None before the first reset
        self.global_step = 0
        self.n_updates = 0
        self.episodes = 0
        self.ep_return = 0.0  # the env's own return (a reward penalty added back)
        self.ep_penalty = 0.0  # the reward penalty subtracted in this episode
        self.ep_length = 0
        self.last_losses: dict[str, torch.Tensor] = {}
        self._last_obs_batch: torch.Tensor | None = None
        #: each optimizer's param-group rates as built (the schedule's starting points)
        self._initial_lrs = [[float(g["lr"]) for g in opt.param_groups]
                             for opt in self._scheduled_optimizers()]

    # -- what the algorithms define -------------------------------------------------------------

    def _begin_episode(self, info: Mapping[str, Any]) -> None:
        """After a reset (``self.obs`` is the first observation): set the companion state."""

    def _advance(self, next_obs: np.ndarray, info: Mapping[str, Any]) -> None:
        """After a step that did not end the episode: make ``next_obs`` the current one."""
        self.obs = next_obs

    def _store(self, action: np.ndarray, reward: float, terminated: bool,
               next_obs: np.ndarray) -> None:  # pragma: no cover - agents define it
        """Store the step just taken from ``self.obs`` (called before ``_advance``)."""
        raise NotImplementedError

    def _exploration_noise(self) -> np.ndarray:
        """One step's Gaussian exploration noise in normalised action units (float64)."""
        return self.rng.normal(0.0, self.config.exploration_noise, self.act_dim)

    def _behaviour_action(self, obs: np.ndarray) -> np.ndarray:
        """The action :meth:`explore` starts from after ``random_steps``: the deterministic
        action (SAC: a draw of its stochastic policy, to which no noise is added)."""
        return self._act(obs)

    def _gradient_steps(self, n_steps: int) -> int:
        """How many updates follow ``n_steps`` env steps (``gradient_steps`` per iteration)."""
        return self.config.gradient_steps if n_steps > 0 else 0

    def update(self, n_updates: int) -> None:  # pragma: no cover - agents define it
        raise NotImplementedError

    def _episode_state(self) -> dict[str, Any]:
        """The checkpoint of what :meth:`_begin_episode` / :meth:`_advance` keep."""
        return {}

    def _load_episode_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`_episode_state` (the checkpoint held a pickled env)."""

    # -- acting -------------------------------------------------------------------------------

    @torch.no_grad()
    def _act(self, obs: np.ndarray) -> np.ndarray:
        self._obs_np[0] = obs
        return self.actor(self._obs_t.to(self.device))[0].cpu().numpy()

    def _reset(self, seed: int | None = None) -> None:
        self.obs, info = self.env.reset(seed=seed)
        self._begin_episode(info)

    def collect(self, n_steps: int) -> list[dict[str, float]]:
        """Take ``n_steps`` env steps, storing each; returns the finished episodes' records."""
        self.begin_collect()
        finished: list[dict[str, float]] = []
        for _ in range(n_steps):
            acting = self.global_step >= self.config.random_steps
            action = self._behaviour_action(self.obs) if acting else None
            record = self.step_env(self.explore(action))
            if record is not None:
                finished.append(record)
        return finished

    def begin_collect(self) -> None:
        """Before a batch of steps: the first reset (seeded), and the actor in eval mode."""
        if self.obs is None:
            self._reset(seed=self.seed)
        if self.actor.training:  # (a module's train() / eval() walks all its submodules)
            self.actor.eval()

    def explore(self, action: np.ndarray | None) -> np.ndarray:
        """The action to send in normalised units: uniform in [-1, 1] during the
        ``random_steps`` (pass None), else the actor's ``action`` plus exploration noise,
        clipped (one draw of ``rng`` per step either way)."""
        if self.global_step < self.config.random_steps:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        assert action is not None
        if not np.isfinite(action).all():  # one check of act_dim numbers per step
            raise Diverged(self.global_step, f"the actor's action is {np.asarray(action).tolist()}")
        if getattr(self.config, "exploration_noise", 0.0) > 0:  # (SAC's draw is its noise)
            action = action + self._exploration_noise()
        return np.clip(action, -1.0, 1.0, dtype=np.float32)

    def step_env(self, action: np.ndarray) -> dict[str, float] | None:
        """Send ``action``, store the step, keep the episode's books; the finished episode's
        record when this step ended one (and the env was reset), else None."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self._store(action, float(reward), bool(terminated), next_obs)
        self.global_step += 1
        penalty = reward_penalty(info)
        self.ep_return += float(reward) + penalty
        self.ep_penalty += penalty
        self.ep_length += 1
        if terminated or truncated:
            record = self._episode_record(info, bool(terminated))
            self.episodes += 1
            self.ep_return, self.ep_penalty, self.ep_length = 0.0, 0.0, 0
            self._reset()
            return record
        self._advance(next_obs, info)
        return None

    def _episode_record(self, info: Mapping[str, Any], terminated: bool) -> dict[str, float]:
        rec = {"step": self.global_step, "episode": self.episodes + 1,
               "return": self.ep_return, "length": self.ep_length,
               "terminated": float(terminated)}
        if self.ep_penalty:
            rec["penalty"] = self.ep_penalty
        smooth = info.get("smoothness")
        if isinstance(smooth, Mapping):
            for key in ("fluctuation", "sm"):
                if key in smooth:
                    rec[key] = float(smooth[key])
        return rec

    # -- the loop -----------------------------------------------------------------------------

    def iteration(self, total_steps: int) -> list[dict[str, float]]:
        """One iteration: up to ``train_freq`` env steps, then the matching updates (once the
        buffer holds ``learning_starts`` entries, and at least one)."""
        cfg = self.config
        n = min(cfg.train_freq, total_steps - self.global_step)
        finished = self.collect(n)
        n_updates = self._gradient_steps(n)
        if len(self.buffer) >= max(cfg.learning_starts, 1) and n_updates > 0:
            self._apply_lr_schedule(total_steps)
            if not self.actor.training:
                self.actor.train()
            self.update(n_updates)
        return finished

    def learn(self: _A, total_steps: int,
              callback: Callable[[_A, list[dict[str, float]]], bool | None] | None = None
              ) -> _A:
        """Train until ``global_step == total_steps``; ``callback`` returning False stops early.

        The callback runs after every iteration (the only points where the state is complete).
        ``total_steps`` is also the horizon of the learning-rate schedule (progress =
        ``global_step / total_steps``): to stop for evaluations along one run, pass the run's
        total every time and pause with the callback, since ``learn(next_evaluation_step)``
        would decay a linear schedule to its final rate before every evaluation.
        """
        total_steps = validation.nonnegative_int(total_steps, "total_steps")
        while self.global_step < total_steps:
            finished = self.iteration(int(total_steps))
            if callback is not None and callback(self, finished) is False:
                break
        return self

    def extension_changes(self, old_total: int, new_total: int) -> list[str]:
        """What continuing this agent, trained toward ``old_total`` steps and now at
        ``global_step``, to ``new_total`` changes against training ``new_total`` in one go
        (empty: the extension is exact).

        Two things can differ. The iteration that reached ``old_total`` was cut short when
        ``train_freq`` does not divide it (fewer env steps, and its updates after them); and a
        ``"linear"`` learning-rate schedule decayed toward ``old_total``, its horizon then.
        """
        cfg, step = self.config, self.global_step
        changes = []
        cut = step % cfg.train_freq
        if cut and step >= old_total:
            changes.append(f"the iteration that ended at step {step} was cut to {cut} env "
                           f"steps (train_freq {cfg.train_freq}) and "
                           f"{self._gradient_steps(cut)} update(s) at the old total")
        if getattr(cfg, "lr_schedule", "constant") != "constant" and step > 0:
            changes.append(f"the {cfg.lr_schedule} learning-rate schedule decayed toward step "
                           f"{old_total} until step {step}, and toward {new_total} after it")
        return changes

    # -- learning rates -----------------------------------------------------------------------

    def _scheduled_optimizers(self) -> list[torch.optim.Optimizer]:
        """The optimizers whose rates the schedule sets: the actor's and the critic's."""
        return [self.actor_opt, self.critic_opt]

    def learning_rates(self, total_steps: int) -> list[list[float]]:
        """Each scheduled optimizer's param-group rates at ``global_step`` of ``total_steps``."""
        cfg = self.config
        schedule = getattr(cfg, "lr_schedule", "constant")
        final = float(getattr(cfg, "lr_final_fraction", 1.0))
        progress = self.global_step / total_steps if total_steps > 0 else 1.0
        return [[scheduled_lr(lr, schedule, final, progress) for lr in lrs]
                for lrs in self._initial_lrs]

    def _apply_lr_schedule(self, total_steps: int) -> None:
        """Set the rates of :meth:`learning_rates` (nothing to do for ``"constant"``)."""
        if getattr(self.config, "lr_schedule", "constant") == "constant":
            return
        for opt, lrs in zip(self._scheduled_optimizers(), self.learning_rates(total_steps),
                            strict=True):
            for group, lr in zip(opt.param_groups, lrs, strict=True):
                group["lr"] = lr

    # -- state --------------------------------------------------------------------------------

    def _load_networks(self, state: Mapping[str, Any], names: tuple[str, ...]) -> None:
        """Load the modules ``names`` and both optimizers; ValueError if they do not fit."""
        try:
            for name in names:
                getattr(self, name).load_state_dict(state[name])
            self.actor_opt.load_state_dict(state["actor_opt"])
            self.critic_opt.load_state_dict(state["critic_opt"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise ValueError(f"checkpoint mismatch: cannot load networks ({exc})") from None

    def _loop_state(self) -> dict[str, Any]:
        """The loop's part of ``state_dict``: random streams, counters, observations."""
        return {
            "gen_rng": self.gen.get_state(),
            "np_rng": self.rng.bit_generator.state,
            "counters": {"global_step": self.global_step, "n_updates": self.n_updates,
                         "episodes": self.episodes, "ep_return": self.ep_return,
                         "ep_penalty": self.ep_penalty,
                         "ep_length": self.ep_length},
            "obs": None if self.obs is None else np.asarray(self.obs).tolist(),
            **self._episode_state(),
        }

    def _load_loop_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`_loop_state` and the env (``state["env"]``, pickled when it could be)."""
        self.gen.set_state(state["gen_rng"])
        self.rng.bit_generator.state = state["np_rng"]
        c = state["counters"]
        self.global_step, self.n_updates = int(c["global_step"]), int(c["n_updates"])
        self.episodes = int(c["episodes"])
        self.ep_return, self.ep_length = float(c["ep_return"]), int(c["ep_length"])
        self.ep_penalty = float(c.get("ep_penalty", 0.0))  # absent in older checkpoints
        if state.get("env") is not None:
            # The one place a run's file is unpickled (it can run code): a checkpoint's env, on
            # resume of one's own run. Loading the file itself is weights-only.
            self._base_env = pickle.loads(state["env"])
            self.env = normalised_actions(self._base_env)
            self.obs = None if state["obs"] is None else np.asarray(state["obs"], np.float32)
            self._load_episode_state(state)
        else:
            # The env could not be pickled: abandon the in-progress episode and start a new one
            # from a seed fixed by the step count (deterministic, but not the uninterrupted run).
            self._reset(seed=self.seed + self.global_step)
            self.ep_return, self.ep_penalty, self.ep_length = 0.0, 0.0, 0


def resolve_device(device: str | torch.device) -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; ValueError for an unusable device."""
    if isinstance(device, str) and device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda', got {device!r}") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available (use --device cpu "
                         "or auto)")
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda', got {device!r}")
    return dev
