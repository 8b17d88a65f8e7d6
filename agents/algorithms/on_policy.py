"""The on-policy interaction loop: rollouts on a vector env, GAE, and what a run needs around it.

An on-policy agent (PPO, :mod:`agents.algorithms.ppo`) trains in iterations: collect a rollout
of ``num_steps`` steps on each of the ``num_envs`` sub-envs with the current stochastic policy,
compute advantages with GAE, update on that rollout, discard it. Checkpoints happen only between
iterations, where the state is the networks, the optimizer, the normalisers, the random streams,
the counters and the vector env (pickled: the current observations and every sub-env's state).
:class:`OnPolicyAgent` owns the loop; a subclass defines the policy (:meth:`_sample`), the value
of an observation batch (:meth:`values`) and the update.

Conventions (those of CleanRL's ``ppo_continuous_action.py`` and SB3's ``PPO``):

* the vector env autoresets in ``SAME_STEP`` mode; a sub-env's final observation is read from
  ``info["final_obs"]``, so that a time-limit truncation bootstraps from it:
  ``delta_t = r_t + gamma (1 - terminated_t) V(s'_t) - V(s_t)`` with ``s'_t`` the true next
  observation, and ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}`` (GAE, Schulman et al.
  2016), where ``done`` is the end of an episode, by termination or truncation;
* the agent acts in normalised units [-1, 1], mapped affinely onto the env's bounds when sent
  (as TD3's ``RescaleAction(-1, 1)``); the sampled Gaussian action is stored unclipped and sent
  clipped to [-1, 1];
* rewards can be scaled by the running standard deviation of the discounted return
  (``normalize_reward``: Gymnasium's ``NormalizeReward``, which CleanRL uses) and clipped to
  [-10, 10]; the episode records hold the env's own rewards;
* the smoothing methods' loss terms see the rollout as a batch with ``obs``, ``actions``,
  ``rewards``, ``terminated``, ``next_obs`` (the true next observation) and ``prev_obs``
  (``s_{t-1}``, ``s_t`` itself at an episode's first step), the raw observations.

Random draws: the numpy Generator ``rng`` gives the policy's noise in the rollouts (one draw per
step), the torch Generator ``gen`` the minibatch permutations and the methods' draws.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
import torch

from agents.algorithms.off_policy import (
    PENALTY_KEYS,
    DeterministicActing,
    pickle_env,
    scheduled_lr,
)
from smoothgym import validation

_A = TypeVar("_A", bound="OnPolicyAgent")

REWARD_CLIP = 10.0


@dataclass
class Rollout:
    """One iteration's data, flattened to ``(T * N, ...)`` float32 tensors (row ``t * N + i``:
    step ``t`` of sub-env ``i``); ``advantages`` and ``returns`` are filled by :func:`gae`."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    dones: torch.Tensor
    next_obs: torch.Tensor
    prev_obs: torch.Tensor
    advantages: torch.Tensor | None = None
    returns: torch.Tensor | None = None


@dataclass
class Batch:
    """A minibatch of a rollout, as the methods' loss hooks read it."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    next_obs: torch.Tensor
    prev_obs: torch.Tensor


def gae(rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor,
        terminated: torch.Tensor, dones: torch.Tensor, gamma: float, lam: float
        ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(advantages, returns)`` of ``(T, N)`` rollouts (module doc): bootstrapped from
    ``next_values`` except where ``terminated``, the recursion cut where ``dones``.
    (The backward recursion runs in NumPy: T small steps, cheaper than as tensor ops.)"""
    deltas = (rewards + gamma * (1.0 - terminated) * next_values - values).cpu().numpy()
    keep = (gamma * lam * (1.0 - dones)).cpu().numpy()
    advantages = np.empty_like(deltas)
    last = np.zeros_like(deltas[0])
    for t in range(deltas.shape[0] - 1, -1, -1):
        last = deltas[t] + keep[t] * last
        advantages[t] = last
    adv = torch.from_numpy(advantages).to(values.device)
    return adv, adv + values


def pickle_vector_env(envs: gym.vector.VectorEnv) -> bytes | None:
    """:func:`~agents.algorithms.off_policy.pickle_env` for a vector env: None also when a
    ``SyncVectorEnv``'s sub-env would unpickle by re-running its constructor (``EzPickle``)."""
    subs = getattr(envs.unwrapped, "envs", None) or ()
    if any(isinstance(e.unwrapped, gym.utils.EzPickle) for e in subs):
        return None
    return pickle_env(envs)


class OnPolicyAgent(DeterministicActing):
    """The rollout loop of an on-policy agent (module doc).

    A subclass's ``__init__`` sets ``config`` (with ``num_envs``, ``num_steps``, ``gamma``,
    ``gae_lambda``), ``env`` (the vector env), ``obs_dim`` / ``act_dim``, ``action_space``
    (the env's own bounds), ``device``, ``actor``, ``rng``, ``gen``, ``seed``, then calls
    :meth:`_init_loop`; it defines :meth:`_sample`, :meth:`values`, :meth:`update` and
    :meth:`_scheduled_optimizers`.
    """

    config: Any
    env: gym.vector.VectorEnv
    rng: np.random.Generator
    gen: torch.Generator
    seed: int
    obs_dim: int
    act_dim: int

    def _init_loop(self) -> None:
        n = self.config.num_envs
        space = self.action_space  # the env's own bounds: the agent acts in [-1, 1]
        self._action_low = np.asarray(space.low, dtype=np.float64)
        self._action_half = (np.asarray(space.high, dtype=np.float64) - self._action_low) / 2
        self.obs: np.ndarray | None = None  # (N, obs_dim), None before the first reset
        self.prev_obs: np.ndarray | None = None
        self.global_step = 0
        self.n_updates = 0
        self.episodes = 0
        self.ep_return = np.zeros(n)  # the env's own return (reward penalties added back)
        self.ep_penalty = np.zeros(n)  # the reward penalties subtracted in this episode
        self.ep_length = np.zeros(n, dtype=np.int64)
        self.return_acc = np.zeros(n)  # the discounted return NormalizeReward tracks
        self.return_stats = np.array([0.0, 1.0, 1e-4])  # its running mean, var, count
        self.last_losses: dict[str, torch.Tensor] = {}
        self._last_obs_batch: torch.Tensor | None = None
        self._initial_lrs = [[float(g["lr"]) for g in opt.param_groups]
                             for opt in self._scheduled_optimizers()]

    # -- what the algorithm defines -----------------------------------------------------------

    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(actions, log_probs)`` for observations ``(N, obs_dim)`` (no grad)."""
        raise NotImplementedError  # pragma: no cover - agents define it

    def values(self, obs: torch.Tensor) -> torch.Tensor:
        """``V(obs)``, shape ``(B,)`` (no grad)."""
        raise NotImplementedError  # pragma: no cover - agents define it

    def update(self, rollout: Rollout) -> None:
        raise NotImplementedError  # pragma: no cover - agents define it

    def _scheduled_optimizers(self) -> list[torch.optim.Optimizer]:
        raise NotImplementedError  # pragma: no cover - agents define it

    def _end_of_iteration(self, rollout: Rollout) -> None:
        """After the update (e.g. fold the rollout into the observation statistics)."""

    # -- collecting ---------------------------------------------------------------------------

    def _reset(self, seed: int | None) -> None:
        self.obs, _ = self.env.reset(seed=seed)
        self.prev_obs = self.obs.copy()

    def _scale_rewards(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """Gymnasium's ``NormalizeReward`` then clip (only with ``normalize_reward``)."""
        if not getattr(self.config, "normalize_reward", False):
            return rewards
        self.return_acc = self.return_acc * self.config.gamma + rewards
        mean, var, count = self.return_stats
        x = self.return_acc
        b_mean, b_var, n = x.mean(), x.var(), x.size
        total = count + n
        delta = b_mean - mean
        var = (var * count + b_var * n + delta * delta * count * n / total) / total
        self.return_stats = np.array([mean + delta * n / total, var, total])
        self.return_acc[dones] = 0.0
        return np.clip(rewards / np.sqrt(var + 1e-8), -REWARD_CLIP, REWARD_CLIP)

    def collect(self, n_steps: int) -> tuple[Rollout, list[dict[str, float]]]:
        """``n_steps`` steps of every sub-env; returns the rollout and the finished episodes.

        The values of the rollout's observations are computed after it, in one batch (the
        networks do not change during a rollout).
        """
        if self.obs is None:
            self._reset(seed=self.seed)
        n, env = self.config.num_envs, self.env
        obs_dim, act_dim = self.obs_dim, self.act_dim
        buf = {key: np.empty((n_steps, n, width), dtype=np.float32) for key, width in (
            ("obs", obs_dim), ("next_obs", obs_dim), ("prev_obs", obs_dim),
            ("actions", act_dim))}
        flat = {key: np.empty((n_steps, n), dtype=np.float32) for key in (
            "log_probs", "rewards", "terminated", "dones")}
        low, half = self._action_low, self._action_half
        finished: list[dict[str, float]] = []
        self.actor.eval()
        for t in range(n_steps):
            buf["obs"][t], buf["prev_obs"][t] = self.obs, self.prev_obs
            actions, log_probs = self._sample(torch.from_numpy(buf["obs"][t]).to(self.device))
            buf["actions"][t] = actions.cpu().numpy()
            flat["log_probs"][t] = log_probs.cpu().numpy()
            # [-1, 1] onto the env's bounds, as RescaleAction(-1, 1) (clipped first)
            sent = low + (np.clip(buf["actions"][t], -1.0, 1.0) + 1.0) * half
            next_obs, rewards, terminated, truncated, info = env.step(
                sent.astype(self.action_space.dtype))
            rewards = np.asarray(rewards, dtype=np.float64)
            dones = np.logical_or(terminated, truncated)
            buf["next_obs"][t] = next_obs
            if dones.any():
                for i in np.flatnonzero(dones):
                    buf["next_obs"][t, i] = info["final_obs"][i]
            flat["rewards"][t] = self._scale_rewards(rewards, dones)
            flat["terminated"][t], flat["dones"][t] = terminated, dones
            self.global_step += n
            penalty = _reward_penalties(info, n)
            self.ep_return += rewards + penalty
            self.ep_penalty += penalty
            self.ep_length += 1
            for i in np.flatnonzero(dones):
                finished.append(self._episode_record(info, i, bool(terminated[i])))
            self.ep_return[dones], self.ep_penalty[dones], self.ep_length[dones] = 0.0, 0.0, 0
            next_obs = np.asarray(next_obs, dtype=np.float32)
            self.prev_obs = np.where(dones[:, None], next_obs, self.obs)
            self.obs = next_obs
        size = n_steps * n
        t_ = {k: torch.from_numpy(v.reshape(size, -1)).to(self.device) for k, v in buf.items()}
        f_ = {k: torch.from_numpy(v.reshape(size)).to(self.device) for k, v in flat.items()}
        rollout = Rollout(obs=t_["obs"], actions=t_["actions"], log_probs=f_["log_probs"],
                          values=self.values(t_["obs"]), rewards=f_["rewards"],
                          terminated=f_["terminated"], dones=f_["dones"],
                          next_obs=t_["next_obs"], prev_obs=t_["prev_obs"])
        return rollout, finished

    def _episode_record(self, info: Mapping[str, Any], i: int, terminated: bool
                        ) -> dict[str, float]:
        self.episodes += 1
        rec = {"step": self.global_step, "episode": self.episodes,
               "return": float(self.ep_return[i]), "length": int(self.ep_length[i]),
               "terminated": float(terminated)}
        if self.ep_penalty[i]:
            rec["penalty"] = float(self.ep_penalty[i])
        smooth, mask = info.get("smoothness"), info.get("_smoothness")
        if isinstance(smooth, Mapping) and mask is not None and mask[i]:
            for key in ("fluctuation", "sm"):
                if key in smooth:
                    rec[key] = float(smooth[key][i])
        return rec

    def advantages(self, rollout: Rollout, n_steps: int) -> None:
        """Fill ``rollout.advantages`` and ``returns`` (GAE on the true next observations)."""
        n, cfg = self.config.num_envs, self.config
        next_values = self.values(rollout.next_obs).reshape(n_steps, n)
        adv, ret = gae(rollout.rewards.reshape(n_steps, n), rollout.values.reshape(n_steps, n),
                       next_values, rollout.terminated.reshape(n_steps, n),
                       rollout.dones.reshape(n_steps, n), cfg.gamma, cfg.gae_lambda)
        rollout.advantages, rollout.returns = adv.reshape(-1), ret.reshape(-1)

    # -- the loop -----------------------------------------------------------------------------

    def iteration(self, total_steps: int) -> list[dict[str, float]]:
        """Collect up to ``num_steps`` steps of each sub-env, then update on them."""
        cfg = self.config
        remaining = total_steps - self.global_step
        n_steps = min(cfg.num_steps, -(-remaining // cfg.num_envs))
        self._apply_lr_schedule(total_steps)
        rollout, finished = self.collect(n_steps)
        self.advantages(rollout, n_steps)
        self.actor.train()
        self.update(rollout)
        self._end_of_iteration(rollout)
        return finished

    def learn(self: _A, total_steps: int,
              callback: Callable[[_A, list[dict[str, float]]], bool | None] | None = None
              ) -> _A:
        """Train until ``global_step >= total_steps`` (a last rollout may take up to
        ``num_envs - 1`` steps more); ``callback`` returning False stops early."""
        total_steps = validation.nonnegative_int(total_steps, "total_steps")
        while self.global_step < total_steps:
            finished = self.iteration(int(total_steps))
            if callback is not None and callback(self, finished) is False:
                break
        return self

    def extension_changes(self, old_total: int, new_total: int) -> list[str]:
        """What continuing this agent, trained toward ``old_total`` steps and now at
        ``global_step``, to ``new_total`` changes against training ``new_total`` in one go
        (empty: the extension is exact): a last rollout cut short at the old total, and a
        ``"linear"`` learning-rate schedule (PPO's default) that decayed toward it."""
        cfg, step = self.config, self.global_step
        changes = []
        cut = step % (cfg.num_steps * cfg.num_envs)
        if cut and step >= old_total:
            changes.append(f"the rollout that ended at step {step} was cut to {cut} env steps "
                           f"(num_steps {cfg.num_steps} x num_envs {cfg.num_envs}) at the old "
                           f"total")
        if cfg.lr_schedule != "constant" and step > 0:
            changes.append(f"the {cfg.lr_schedule} learning-rate schedule decayed toward step "
                           f"{old_total} until step {step}, and toward {new_total} after it")
        return changes

    def _apply_lr_schedule(self, total_steps: int) -> None:
        """``"linear"``: every rate at ``initial * (1 - (1 - final) * progress)`` before the
        iteration (CleanRL's ``anneal_lr`` with ``lr_final_fraction = 0``)."""
        cfg = self.config
        progress = self.global_step / total_steps if total_steps > 0 else 1.0
        for opt, lrs in zip(self._scheduled_optimizers(), self._initial_lrs, strict=True):
            for group, lr in zip(opt.param_groups, lrs, strict=True):
                group["lr"] = scheduled_lr(lr, cfg.lr_schedule, cfg.lr_final_fraction, progress)

    # -- state --------------------------------------------------------------------------------

    def _loop_state(self) -> dict[str, Any]:
        return {
            "gen_rng": self.gen.get_state(), "np_rng": self.rng.bit_generator.state,
            "counters": {"global_step": self.global_step, "n_updates": self.n_updates,
                         "episodes": self.episodes},
            "ep_return": self.ep_return.tolist(), "ep_penalty": self.ep_penalty.tolist(),
            "ep_length": self.ep_length.tolist(),
            "return_acc": self.return_acc.tolist(), "return_stats": self.return_stats.tolist(),
            "obs": None if self.obs is None else self.obs.tolist(),
            "prev_obs": None if self.prev_obs is None else self.prev_obs.tolist(),
            "env": pickle_vector_env(self.env),
        }

    def _load_loop_state(self, state: Mapping[str, Any]) -> None:
        self.gen.set_state(state["gen_rng"])
        self.rng.bit_generator.state = state["np_rng"]
        c = state["counters"]
        self.global_step, self.n_updates = int(c["global_step"]), int(c["n_updates"])
        self.episodes = int(c["episodes"])
        self.return_acc = np.asarray(state["return_acc"], dtype=np.float64)
        self.return_stats = np.asarray(state["return_stats"], dtype=np.float64)
        if state.get("env") is not None:
            self.env = pickle.loads(state["env"])
            self.ep_return = np.asarray(state["ep_return"], dtype=np.float64)
            # absent in older checkpoints
            self.ep_penalty = np.asarray(state.get("ep_penalty", np.zeros_like(self.ep_return)),
                                         dtype=np.float64)
            self.ep_length = np.asarray(state["ep_length"], dtype=np.int64)
            self.obs = None if state["obs"] is None else np.asarray(state["obs"], np.float32)
            prev = state.get("prev_obs")
            self.prev_obs = None if prev is None else np.asarray(prev, np.float32)
        else:
            # Not picklable: new episodes from a seed fixed by the step count (deterministic,
            # but not the uninterrupted run).
            self._reset(seed=self.seed + self.global_step)
            self.ep_return[:], self.ep_penalty[:], self.ep_length[:] = 0.0, 0.0, 0


def _reward_penalties(info: Mapping[str, Any], n: int) -> np.ndarray:
    """What the reward penalties subtracted from each sub-env's reward this step, ``(n,)``
    (zero where a penalty's ``_key`` mask is off, and without a penalty)."""
    total = np.zeros(n)
    for key in PENALTY_KEYS:
        if key in info:
            mask = info.get(f"_{key}", np.ones(n, dtype=bool))
            total += np.where(mask, np.asarray(info[key], dtype=np.float64), 0.0)
    return total
