"""Stable-Baselines3 kit: LipsNet policies, a smoothness logger, a vector-env adapter.

``pip install "smoothgym[sb3]"``. Everything SB3-, torch- or LipsNet-related is imported on first
use of a name from this module (``import smoothgym`` stays gymnasium + numpy)::

    from stable_baselines3 import TD3
    from smoothgym.integrations.sb3 import LipsNetTD3Policy, SmoothnessCallback

    model = TD3(LipsNetTD3Policy, env, policy_kwargs={"k_learning_rate": 1e-5})
    model.learn(10_000, callback=SmoothnessCallback())

* :class:`LipsNetTD3Policy` / :class:`LipsNetSACPolicy`: SB3's TD3 / SAC policy with the actor's
  deterministic output computed by :class:`lipsnet.LipsNet` (TD3: the action before SB3's
  rescaling, ``LipsNet(squash=True)``; SAC: the mean of the squashed Gaussian, whose tanh keeps
  the bound, paper theorem 3.2). The actor optimizer has two parameter groups, f (and the rest
  of the actor) at SB3's ``learning_rate`` and K at ``k_learning_rate``; the ratio of the two is
  restored before every actor (and critic) optimizer step, so SB3's ``_update_learning_rate``
  (which writes one rate into every group at each ``train`` call) cannot reset K's rate, neither
  for the steps nor for the value read between ``learn`` calls. With a learning-rate
  schedule K follows the same schedule scaled: ``k_learning_rate * lr(progress) / lr(1)``.
  LipsNet adds the gradient of ``lambda * mean(K(x)^2)`` inside the backward pass of SB3's actor
  loss (``lipsnet.penalty``), so it is present at SB3's optimizer step whatever SB3 calls
  ``zero_grad`` before or after the forward pass.
* :class:`SmoothnessCallback`: logs the means of the episode scores that
  :class:`smoothgym.wrappers.RecordActionFluctuation` puts in ``info["smoothness"]``
  (``rollout/ep_fluctuation_mean``, ``rollout/ep_sm_mean``, ...) beside SB3's
  ``rollout/ep_rew_mean``.
* :class:`SmoothTD3`, :class:`SmoothSAC`, :class:`SmoothPPO` with :class:`CAPSLoss`,
  :class:`L2C2Loss`, :class:`LCPLoss`: SB3's algorithms with smoothing loss terms on the policy
  mean (``SmoothSAC("MlpPolicy", env, smoothing=[CAPSLoss()])``;
  :mod:`smoothgym.integrations.sb3_smoothing`).
* :func:`to_sb3_vec_env`: a Gymnasium ``VectorEnv`` (SmoothGym's native ones from
  ``gym.make_vec(..., vectorization_mode="vector_entry_point")``, ``SyncVectorEnv``,
  ``AsyncVectorEnv``, with any vector wrappers) as an SB3 ``VecEnv``, usable under
  ``VecNormalize``.

See docs/sb3.md for complete examples.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

__all__ = [
    "CAPSLoss",  # noqa: F822 - defined on first use (module __getattr__)
    "L2C2Loss",  # noqa: F822 - defined on first use (module __getattr__)
    "LCPLoss",  # noqa: F822 - defined on first use (module __getattr__)
    "SmoothPPO",  # noqa: F822 - defined on first use (module __getattr__)
    "SmoothSAC",  # noqa: F822 - defined on first use (module __getattr__)
    "SmoothTD3",  # noqa: F822 - defined on first use (module __getattr__)
    "SmoothingLoss",  # noqa: F822 - defined on first use (module __getattr__)
    "GymnasiumVecEnv",  # noqa: F822 - defined on first use (module __getattr__)
    "LipsNetSACPolicy",  # noqa: F822 - defined on first use (module __getattr__)
    "LipsNetTD3Policy",  # noqa: F822 - defined on first use (module __getattr__)
    "SmoothnessCallback",  # noqa: F822 - defined on first use (module __getattr__)
    "restore_learning_rate_ratios",
    "split_vector_info",
    "to_sb3_vec_env",
]

#: Names defined on first use (they subclass SB3 classes).
_LAZY = ("GymnasiumVecEnv", "LipsNetSACPolicy", "LipsNetTD3Policy", "SmoothnessCallback",
         "LipsNetTD3Actor", "LipsNetSACActor")

#: LipsNet options a policy takes in ``lipsnet_kwargs`` (the output squashing is the policy's).
LIPSNET_OPTIONS = ("local", "hidden_sizes", "activation", "k_hidden_sizes", "k_activation",
                   "k_init", "penalty", "eps", "norm", "jacobian", "fused_backward",
                   "auto_penalty")

_FINAL_KEYS = ("final_obs", "_final_obs", "final_info", "_final_info")

_built = False


#: The smoothing loss terms on SB3's algorithms (:mod:`smoothgym.integrations.sb3_smoothing`).
_SMOOTHING = ("CAPSLoss", "L2C2Loss", "LCPLoss", "SmoothingLoss", "SmoothPPO", "SmoothSAC",
              "SmoothTD3", "SmoothingReplayBuffer", "SmoothingRolloutBuffer")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        _build()
        return globals()[name]
    if name in _SMOOTHING:
        from smoothgym.integrations import sb3_smoothing

        if name in sb3_smoothing._LAZY:
            _require_sb3()
        return getattr(sb3_smoothing, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _require_sb3() -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            "smoothgym.integrations.sb3 needs Stable-Baselines3: "
            'pip install "smoothgym[sb3]"') from exc


# -- helpers that need neither SB3 nor torch ------------------------------------------------------


def split_vector_info(info: Mapping[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """A Gymnasium vector ``info`` (arrays with ``_key`` masks) as one dict per sub-env.

    An entry with a mask ``info["_" + key]`` goes to the sub-envs where the mask is True; an
    array of length ``num_envs`` without a mask goes to every sub-env (its row); anything else
    is shared as is. Nested dicts (``info["smoothness"]``, ``info["episode"]``) are split the
    same way. NumPy scalars become Python numbers.
    """
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_") and key[1:] in info:
            continue  # a mask
        mask = info.get("_" + key)
        rows = range(num_envs) if mask is None else np.flatnonzero(np.asarray(mask)).tolist()
        if isinstance(value, Mapping):
            sub = split_vector_info(value, num_envs)
            for i in rows:
                out[i][key] = sub[i]
        elif isinstance(value, np.ndarray) and value.ndim >= 1 and len(value) == num_envs:
            for i in rows:
                out[i][key] = _python(value[i])
        else:
            for i in rows:
                out[i][key] = value
    return out


def _python(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _autoreset_mode(env: gym.vector.VectorEnv) -> AutoresetMode:
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    return mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)


def _check_k_learning_rate(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"k_learning_rate must be a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"k_learning_rate must be finite and > 0, got {value!r}")
    return float(value)


def _check_lipsnet_kwargs(value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise TypeError(f"lipsnet_kwargs must be a dict, got {type(value).__name__}")
    unknown = sorted(set(value) - set(LIPSNET_OPTIONS))
    if unknown:
        raise ValueError(f"lipsnet_kwargs: unknown option(s) {unknown}; valid: "
                         f"{list(LIPSNET_OPTIONS)} (the policy sets squash and the bounds)")
    return dict(value)


def restore_learning_rate_ratios(optimizer: Any) -> None:
    """Set every group with an ``lr_scale`` to ``lr_scale`` x the first group's rate.

    SB3's ``update_learning_rate`` writes the scheduled rate into every group; this restores
    K's rate from f's (idempotent: derived from the first group only).
    """
    base = optimizer.param_groups[0]["lr"]
    for group in optimizer.param_groups[1:]:
        if "lr_scale" in group:
            group["lr"] = group["lr_scale"] * base


def _restore_hook(optimizer: Any, args: Any, kwargs: Any) -> None:
    restore_learning_rate_ratios(optimizer)


class _RestoreOther:
    """A step pre-hook of one optimizer that restores the ratios of another."""

    def __init__(self, optimizer: Any) -> None:
        self.optimizer = optimizer

    def __call__(self, optimizer: Any, args: Any, kwargs: Any) -> None:
        restore_learning_rate_ratios(self.optimizer)


def _lipsnet_optimizer(actor: Any, optimizer_class: Any, optimizer_kwargs: Mapping[str, Any],
                       lr: float, k_lr: float) -> Any:
    """The actor optimizer: group "f" (all but K) at ``lr``, group "k" at ``k_lr``."""
    if not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"learning_rate must be > 0 for the LipsNet policies, got {lr!r}")
    k_params = actor.mu.k_parameters()
    k_ids = {id(p) for p in k_params}
    f_params = [p for p in actor.parameters() if id(p) not in k_ids]
    groups = [{"params": f_params, "name": "f"},
              {"params": k_params, "lr": k_lr, "name": "k", "lr_scale": k_lr / lr}]
    optimizer = optimizer_class(groups, lr=lr, **optimizer_kwargs)
    optimizer.register_step_pre_hook(_restore_hook)
    return optimizer


def _lipsnet(in_features: int, out_features: int, net_arch: list[int], activation_fn: Any,
             options: Mapping[str, Any], *, squash: bool) -> Any:
    from lipsnet import LipsNet

    opts = dict(options)
    opts.setdefault("hidden_sizes", tuple(net_arch) if net_arch else (64, 64))
    opts.setdefault("activation", activation_fn)
    return LipsNet(in_features, out_features, squash=squash, **opts)


# -- SB3 classes (built on first use) ------------------------------------------------------------


def _build() -> None:
    """Define the SB3 subclasses (imports SB3, torch and lipsnet)."""
    global _built
    if _built:
        return
    _require_sb3()
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import is_wrapped
    from stable_baselines3.common.preprocessing import get_action_dim
    from stable_baselines3.common.vec_env import VecEnv
    from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, SACPolicy
    from stable_baselines3.sac.policies import Actor as SACActor
    from stable_baselines3.td3.policies import Actor as TD3Actor
    from stable_baselines3.td3.policies import TD3Policy

    class LipsNetTD3Actor(TD3Actor):
        """SB3's TD3 actor with ``mu = LipsNet(features, actions, squash=True)``."""

        def __init__(self, *args: Any, lipsnet_kwargs: Mapping[str, Any] | None = None,
                     **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.lipsnet_kwargs = _check_lipsnet_kwargs(lipsnet_kwargs)
            self.mu = _lipsnet(self.features_dim, get_action_dim(self.action_space),
                               self.net_arch, self.activation_fn, self.lipsnet_kwargs,
                               squash=True)

        def _get_constructor_parameters(self) -> dict[str, Any]:
            return {**super()._get_constructor_parameters(),
                    "lipsnet_kwargs": self.lipsnet_kwargs}

    class LipsNetSACActor(SACActor):
        """SB3's SAC actor whose Gaussian mean is ``LipsNet(features, actions)``.

        The log-std keeps SB3's head (``latent_pi`` MLP, then a Linear); the mean no longer
        reads ``latent_pi``. The sampled action is squashed by tanh as in SAC, so the
        deterministic action ``tanh(mean)`` is K-Lipschitz (paper theorem 3.2).
        """

        def __init__(self, *args: Any, lipsnet_kwargs: Mapping[str, Any] | None = None,
                     **kwargs: Any) -> None:
            if kwargs.get("use_sde"):
                raise ValueError("LipsNetSACPolicy does not support use_sde=True (gSDE's noise "
                                 "reads the latent features of SB3's mean network)")
            super().__init__(*args, **kwargs)
            self.lipsnet_kwargs = _check_lipsnet_kwargs(lipsnet_kwargs)
            self.mu = _lipsnet(self.features_dim, get_action_dim(self.action_space),
                               self.net_arch, self.activation_fn, self.lipsnet_kwargs,
                               squash=False)

        def get_action_dist_params(self, obs: Any) -> tuple[th.Tensor, th.Tensor, dict]:
            features = self.extract_features(obs, self.features_extractor)
            mean_actions = self.mu(features)
            log_std = th.clamp(self.log_std(self.latent_pi(features)), LOG_STD_MIN, LOG_STD_MAX)
            return mean_actions, log_std, {}

        def _get_constructor_parameters(self) -> dict[str, Any]:
            return {**super()._get_constructor_parameters(),
                    "lipsnet_kwargs": self.lipsnet_kwargs}

    class _LipsNetPolicyMixin:
        """make_actor with LipsNet, and the two-group actor optimizer."""

        _actor_class: type

        def _init_lipsnet(self, lipsnet_kwargs: Any, k_learning_rate: Any) -> None:
            self.lipsnet_kwargs = _check_lipsnet_kwargs(lipsnet_kwargs)
            self.k_learning_rate = _check_k_learning_rate(k_learning_rate)

        def make_actor(self, features_extractor: Any = None) -> Any:
            actor_kwargs = self._update_features_extractor(  # type: ignore[attr-defined]
                self.actor_kwargs, features_extractor)  # type: ignore[attr-defined]
            return self._actor_class(**actor_kwargs, lipsnet_kwargs=self.lipsnet_kwargs).to(
                self.device)  # type: ignore[attr-defined]

        def _build(self, lr_schedule: Any) -> None:
            super()._build(lr_schedule)  # type: ignore[misc]
            self.actor.optimizer = _lipsnet_optimizer(  # type: ignore[attr-defined]
                self.actor, self.optimizer_class,  # type: ignore[attr-defined]
                self.optimizer_kwargs, float(lr_schedule(1)),  # type: ignore[attr-defined]
                self.k_learning_rate)
            # TD3 and SAC step the critic in every gradient step, right after SB3's schedule
            # update: restoring K's rate there too keeps the value read between training calls
            # right (the actor's own hook guarantees it at every actor step).
            self.critic.optimizer.register_step_pre_hook(  # type: ignore[attr-defined]
                _RestoreOther(self.actor.optimizer))  # type: ignore[attr-defined]

        def _get_constructor_parameters(self) -> dict[str, Any]:
            return {**super()._get_constructor_parameters(),  # type: ignore[misc]
                    "lipsnet_kwargs": self.lipsnet_kwargs,
                    "k_learning_rate": self.k_learning_rate}

    class LipsNetTD3Policy(_LipsNetPolicyMixin, TD3Policy):
        """SB3 ``TD3Policy`` with a LipsNet actor (and target actor).

        Extra ``policy_kwargs``:
            lipsnet_kwargs: options of :class:`lipsnet.LipsNet` (``local``, ``k_init``,
                ``penalty``, ``k_hidden_sizes``, ``eps``, ``norm``, ...); f's hidden sizes
                default to the actor's ``net_arch`` and its activation to ``activation_fn``.
            k_learning_rate: K's learning rate (default 1e-5, with SB3's ``learning_rate``
                1e-3 the paper's ratio); scaled with SB3's schedule, never reset by it.
        """

        _actor_class = LipsNetTD3Actor

        def __init__(self, *args: Any, lipsnet_kwargs: Mapping[str, Any] | None = None,
                     k_learning_rate: float = 1e-5, **kwargs: Any) -> None:
            self._init_lipsnet(lipsnet_kwargs, k_learning_rate)
            super().__init__(*args, **kwargs)

    class LipsNetSACPolicy(_LipsNetPolicyMixin, SACPolicy):
        """SB3 ``SACPolicy`` whose actor mean is a LipsNet (options as :class:`LipsNetTD3Policy`).

        ``use_sde=True`` is not supported.
        """

        _actor_class = LipsNetSACActor

        def __init__(self, *args: Any, lipsnet_kwargs: Mapping[str, Any] | None = None,
                     k_learning_rate: float = 1e-5, **kwargs: Any) -> None:
            self._init_lipsnet(lipsnet_kwargs, k_learning_rate)
            super().__init__(*args, **kwargs)

    class SmoothnessCallback(BaseCallback):
        """Log the mean smoothness scores of the last episodes to SB3's logger.

        Reads ``info[info_key]`` (put there at each episode's last step by
        :class:`smoothgym.wrappers.RecordActionFluctuation`, or by its vector version behind
        :func:`to_sb3_vec_env`) and records ``{prefix}{score}_mean`` over the last
        ``stats_window_size`` episodes for every score (``fluctuation``, ``sm``, and ``tv``,
        ``d2``, ``hf`` when computed; not ``l``, the length SB3 logs as ``ep_len_mean``).
        Values are recorded when episodes end and at each rollout's end, so they appear in the
        next log dump of both off- and on-policy algorithms. Warns once when episodes end
        without scores (the wrapper is missing).
        """

        def __init__(self, info_key: str = "smoothness", stats_window_size: int = 100,
                     prefix: str = "rollout/ep_", verbose: int = 0) -> None:
            super().__init__(verbose)
            if isinstance(stats_window_size, bool) or not isinstance(stats_window_size, int) \
                    or stats_window_size < 1:
                raise ValueError(f"stats_window_size must be a positive int, got "
                                 f"{stats_window_size!r}")
            if not isinstance(info_key, str) or not info_key:
                raise ValueError(f"info_key must be a non-empty string, got {info_key!r}")
            self.info_key, self.prefix = info_key, prefix
            self.stats_window_size = stats_window_size
            #: score name -> the last ``stats_window_size`` episodes' values
            self.buffers: dict[str, deque[float]] = {}
            self.episodes = 0
            self._warned = False

        def _on_step(self) -> bool:
            infos = self.locals.get("infos") or ()
            dones = self.locals.get("dones")
            new = False
            for i, info in enumerate(infos):
                scores = info.get(self.info_key)
                if isinstance(scores, Mapping):
                    for key, value in scores.items():
                        if key == "l":
                            continue
                        self.buffers.setdefault(
                            key, deque(maxlen=self.stats_window_size)).append(float(value))
                    self.episodes += 1
                    new = True
                elif dones is not None and bool(dones[i]) and not self._warned:
                    self._warned = True
                    warnings.warn(
                        f"SmoothnessCallback: an episode ended without info[{self.info_key!r}]; "
                        "wrap the env in smoothgym.wrappers.RecordActionFluctuation (vector "
                        "envs: smoothgym.wrappers.vector.RecordActionFluctuation)",
                        stacklevel=2)
            if new:
                self._record()
            return True

        def _on_rollout_end(self) -> None:
            self._record()

        def _record(self) -> None:
            for key, values in self.buffers.items():
                if values:
                    self.logger.record(f"{self.prefix}{key}_mean", float(np.mean(values)))

    class GymnasiumVecEnv(VecEnv):
        """A Gymnasium ``VectorEnv`` seen through SB3's ``VecEnv`` interface.

        SB3 expects an ended sub-env to be reset on the same step, its last observation in
        ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` set for
        time-limit ends. That is Gymnasium's ``SAME_STEP`` autoreset (``info["final_obs"]``
        becomes ``terminal_observation``, ``info["final_info"]`` is merged into the sub-env's
        info) and ``DISABLED`` (ended sub-envs are reset here with
        ``reset(options={"reset_mask": dones})``). ``NEXT_STEP`` envs are refused: they reset
        one step later, ignoring that step's action, which SB3 would store as a transition.
        Per-sub-env infos are split from the vector info with :func:`split_vector_info`.
        """

        def __init__(self, vector_env: gym.vector.VectorEnv) -> None:
            if not isinstance(vector_env, gym.vector.VectorEnv):
                raise TypeError(f"vector_env must be a gymnasium.vector.VectorEnv, got "
                                f"{type(vector_env).__name__} (single envs: SB3's DummyVecEnv)")
            mode = _autoreset_mode(vector_env)
            if mode == AutoresetMode.NEXT_STEP:
                raise ValueError(
                    "vector_env uses AutoresetMode.NEXT_STEP (Gymnasium's default): its reset "
                    "step would reach SB3 as a transition. Make it with SAME_STEP (or DISABLED) "
                    "autoreset: gym.make_vec(env_id, n, vectorization_mode='vector_entry_point', "
                    "autoreset_mode=gym.vector.AutoresetMode.SAME_STEP) for SmoothGym's native "
                    "envs, vector_kwargs={'autoreset_mode': gym.vector.AutoresetMode.SAME_STEP} "
                    "for 'sync' / 'async'")
            self.venv = vector_env
            self.autoreset_mode = mode
            n = vector_env.num_envs
            super().__init__(n, vector_env.single_observation_space,
                             vector_env.single_action_space)
            self.reset_infos: list[dict[str, Any]] = [{} for _ in range(n)]
            self._actions: Any = None

        # -- stepping
        def reset(self) -> Any:
            seeds, n = self._seeds, self.num_envs
            seed: int | list[int | None] | None
            if all(s is None for s in seeds):
                seed = None
            elif all(s is not None for s in seeds) and \
                    list(seeds) == [seeds[0] + i for i in range(n)]:  # type: ignore[operator]
                seed = int(seeds[0])  # type: ignore[arg-type]  # Gymnasium seeds env i with s + i
            else:
                seed = list(seeds)
            options = next((o for o in self._options if o), None)
            obs, info = self.venv.reset(seed=seed, options=options)
            self.reset_infos = split_vector_info(info, n)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self) -> Any:
            n = self.num_envs
            obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
            terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
            dones = terminated | truncated
            infos = split_vector_info({k: v for k, v in info.items() if k not in _FINAL_KEYS},
                                      n)
            rows = np.flatnonzero(dones)
            if rows.size:
                if self.autoreset_mode == AutoresetMode.SAME_STEP:
                    final_obs = info["final_obs"]
                    final_infos = split_vector_info(info.get("final_info", {}), n)
                    terminal = {int(i): final_obs[i] for i in rows}
                    for i in rows:
                        self.reset_infos[i] = dict(infos[i])
                        infos[i].update(final_infos[i])
                else:  # DISABLED: reset the ended sub-envs here
                    terminal = {int(i): _row(obs, i) for i in rows}
                    obs, reset_info = self.venv.reset(options={"reset_mask": dones})
                    reset_infos = split_vector_info(reset_info, n)
                    for i in rows:
                        self.reset_infos[i] = reset_infos[i]
                for i in rows:
                    infos[i]["terminal_observation"] = terminal[int(i)]
            for i in range(n):  # as SB3's DummyVecEnv: on every step
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs, np.asarray(rewards, dtype=np.float32), dones, infos

        def close(self) -> None:
            self.venv.close()

        # -- attributes and methods
        def _target(self) -> Any:
            return self.venv.unwrapped

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            idx = list(self._get_indices(indices))
            target = self._target()
            if hasattr(target, "get_attr"):  # Sync / Async: one value per sub-env
                values = target.get_attr(attr_name)
                return [values[i] for i in idx]
            value = getattr(self.venv, attr_name) if hasattr(self.venv, attr_name) \
                else getattr(target, attr_name)
            return [value for _ in idx]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            idx = list(self._get_indices(indices))
            target = self._target()
            if hasattr(target, "set_attr"):
                if idx == list(range(self.num_envs)):
                    target.set_attr(attr_name, value)
                    return
                if hasattr(target, "envs"):
                    for i in idx:
                        setattr(target.envs[i], attr_name, value)
                    return
            elif idx == list(range(self.num_envs)):
                setattr(target, attr_name, value)
                return
            raise NotImplementedError(f"set_attr on some sub-envs of {type(target).__name__}")

        def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                       **method_kwargs: Any) -> list[Any]:
            idx = list(self._get_indices(indices))
            target = self._target()
            if hasattr(target, "call"):
                values = target.call(method_name, *method_args, **method_kwargs)
                return [values[i] for i in idx]
            if idx != list(range(self.num_envs)):
                raise NotImplementedError(
                    f"{type(target).__name__} is one batched env: env_method on some sub-envs")
            result = getattr(target, method_name)(*method_args, **method_kwargs)
            return [result for _ in idx]

        def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None
                           ) -> list[bool]:
            idx = list(self._get_indices(indices))
            envs = getattr(self._target(), "envs", None)
            if envs is None:  # a batched env has no per-sub-env gym.Wrapper
                return [False for _ in idx]
            return [is_wrapped(envs[i], wrapper_class) for i in idx]

        def get_images(self) -> list[Any]:
            frames = self.venv.render()
            if frames is None:
                return [None] * self.num_envs
            return list(frames)

    def _row(obs: Any, i: int) -> Any:
        if isinstance(obs, dict):
            return {k: np.array(v[i]) for k, v in obs.items()}
        if isinstance(obs, tuple):
            return tuple(np.array(v[i]) for v in obs)
        return np.array(obs[i])

    for cls in (LipsNetTD3Actor, LipsNetSACActor, LipsNetTD3Policy, LipsNetSACPolicy,
                SmoothnessCallback, GymnasiumVecEnv):
        cls.__module__ = __name__
        cls.__qualname__ = cls.__name__
    globals().update(LipsNetTD3Actor=LipsNetTD3Actor, LipsNetSACActor=LipsNetSACActor,
                     LipsNetTD3Policy=LipsNetTD3Policy, LipsNetSACPolicy=LipsNetSACPolicy,
                     SmoothnessCallback=SmoothnessCallback, GymnasiumVecEnv=GymnasiumVecEnv)
    _built = True


def to_sb3_vec_env(vector_env: gym.vector.VectorEnv) -> Any:
    """``vector_env`` as an SB3 ``VecEnv`` (see :class:`GymnasiumVecEnv`).

    The vector env must use ``SAME_STEP`` or ``DISABLED`` autoreset (ValueError naming the fix
    otherwise). Wrap it with Gymnasium's vector ``RecordEpisodeStatistics`` for SB3's
    ``ep_rew_mean`` and SmoothGym's vector ``RecordActionFluctuation`` for
    :class:`SmoothnessCallback`, before adapting.
    """
    _build()
    return globals()["GymnasiumVecEnv"](vector_env)
