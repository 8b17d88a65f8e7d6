"""Building the environments the agent trains and evaluates on, from Gymnasium wrappers only.

The wrapper stack, innermost first::

    gym.make(env_id)                       # the env, in its own action units
    FlattenObservation                     # only for Dict observations (DeepMind Control)
    DtypeObservation(float32)              # what the networks and the replay buffer hold
    ObservationNoise(sigma)                # only for a non-zero noise level (or "paper")
    RecordActionFluctuation                # smoothness measured in the env's action units
    method.wrap_env(...)                   # each smoothing method's wrappers (apply_methods)
    RescaleAction(-1, 1)                   # added by TD3 (training only): the agent's units

Fluctuation is recorded *inside* the rescaling so that it is reported in the env's units, the
way the paper reports it (e.g. the double integrator's actions in [-5, 5]).

:func:`make_vec_env` builds the same stack on ``num_envs`` envs for the on-policy agents: the
env's native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``, all
SmoothGym control tasks) with SmoothGym's vector wrappers, or a ``SyncVectorEnv`` of
:func:`make_env` stacks; always with ``AutoresetMode.SAME_STEP`` (the final observation of an
episode is in ``info["final_obs"]``, so that truncated episodes bootstrap from it).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import DtypeObservation, FlattenObservation, RescaleAction

from smoothgym.noise import NoiseLike, NoiseSpec


def _import_env_packages(env_id: str) -> None:
    """Register SmoothGym (always) and Shimmy's DeepMind Control ids (when asked for)."""
    import smoothgym  # noqa: F401  (registers SmoothGym/* ids)

    if env_id.startswith("dm_control/"):
        try:
            import shimmy  # noqa: F401  (registers dm_control/* ids)
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise ValueError(
                f"env {env_id!r} needs Shimmy: pip install 'smoothgym[dmc]'"
            ) from exc


def make_env(
    env_id: str, obs_noise: NoiseLike = None, *, record_fluctuation: bool = True,
    make_kwargs: dict[str, Any] | None = None, score_all_steps: bool = False,
) -> gym.Env:
    """``gym.make(env_id)`` plus the observation / noise / smoothness wrappers (see module doc).

    The fluctuation is scored over the setup's window (:func:`scoring_window`: the first 500
    steps of the cartpole and reacher setups, as the paper scored them) unless
    ``score_all_steps``. Raises a ValueError for an unknown id, a non-Box action space or a bad
    noise spec.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env id must be a non-empty string, got {env_id!r}")
    noise = NoiseSpec(obs_noise, "obs_noise")
    _import_env_packages(env_id)
    try:
        env = gym.make(env_id, **dict(make_kwargs or {}))
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, NamespaceNotFound, ...
        from smoothgym import registered_ids

        raise ValueError(
            f"unknown env id {env_id!r} ({exc}); SmoothGym ids: {', '.join(registered_ids())}"
        ) from None
    check_action_space(env, env_id)
    env = float_observations(env)
    if not noise.is_zero:
        from smoothgym.wrappers import ObservationNoise

        env = ObservationNoise(env, noise)  # "paper": the env's paper_obs_noise
    if record_fluctuation:
        env = record_smoothness(env, None if score_all_steps else scoring_window(env_id))
    return env


def scoring_window(env_id: str) -> int | None:
    """Steps of each episode the paper scored for the fluctuation ratio, or None for all.

    The paper scored only the first 500 of 1000 steps on its cartpole and reacher setups
    (section 4.3, table 4's note): :func:`smoothgym.setups.scoring_window`.
    """
    from smoothgym.setups import scoring_window as setup_window

    return setup_window(env_id)


def describe_scoring(env_id: str, score_all_steps: bool = False) -> str:
    """How the fluctuation is scored on ``env_id``, for the evaluation's output."""
    window = None if score_all_steps else scoring_window(env_id)
    if window is not None:
        return (f"fluctuation over the first {window} steps of each episode (paper section "
                f"4.3, table 4; --score-all-steps scores every step)")
    if score_all_steps:
        return "fluctuation over every step of each episode (--score-all-steps)"
    return "fluctuation over every step of each episode"


def record_smoothness(env: gym.Env, window: int | None = None) -> gym.Env:
    """``RecordActionFluctuation`` with the env's dt; dt = 1 step (with a warning) if it has none.

    ``window``: score only the first ``window`` steps of each episode (None: every step). The
    fluctuation ratio does not depend on dt; only the frequency score "sm" does.
    """
    from smoothgym.wrappers import RecordActionFluctuation

    dt = getattr(env.unwrapped, "dt", None)
    if dt is None:
        warnings.warn(
            f"{type(env.unwrapped).__name__} has no dt: smoothness 'sm' uses dt = 1 (per step)",
            stacklevel=2,
        )
        return RecordActionFluctuation(env, dt=1.0, window=window)
    return RecordActionFluctuation(env, window=window)


def check_action_space(env: gym.Env, name: str = "env") -> spaces.Box:
    """The env's action space, which must be a bounded 1-D Box (TD3 is for continuous control)."""
    space = env.action_space
    if not isinstance(space, spaces.Box):
        raise ValueError(
            f"TD3 needs a continuous (Box) action space; {name} has {type(space).__name__} "
            f"{space}. Use a discrete-action algorithm (e.g. DQN) for it."
        )
    if len(space.shape) != 1:
        raise ValueError(f"{name}: action space must be 1-D, got shape {space.shape}")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"{name}: action bounds must be finite, got {space.low}, {space.high}")
    return space


def float_observations(env: gym.Env) -> gym.Env:
    """Flatten Dict observations and cast to float32 (no-op when already a float32 Box)."""
    space = env.observation_space
    if isinstance(space, spaces.Dict):
        env = FlattenObservation(env)
        space = env.observation_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"observations must be a 1-D Box (or a Dict of them), got {space}")
    if space.dtype != np.float32:
        env = DtypeObservation(env, np.float32)
    return env


def normalised_actions(env: gym.Env) -> gym.Env:
    """Wrap with ``RescaleAction(-1, 1)`` unless the bounds already are [-1, 1]."""
    space = check_action_space(env)
    if np.all(space.low == -1.0) and np.all(space.high == 1.0):
        return env
    return RescaleAction(env, np.full(space.shape, -1.0, space.dtype),
                         np.full(space.shape, 1.0, space.dtype))


def apply_methods(env: gym.Env, methods: Sequence[Any], *, training: bool) -> gym.Env:
    """Wrap ``env`` with each smoothing method's ``wrap_env``, in order (outermost last).

    Called by TD3 and SAC on their training env, by PPO on its vector env (``training=True``),
    and by the evaluation on every
    evaluation env (``training=False``), outside ``RecordActionFluctuation``: an action filter
    placed here makes the recorder score the executed actions.
    """
    for method in methods:
        env = method.wrap_env(env, training=training)
        if not isinstance(env, (gym.Env, gym.vector.VectorEnv)):
            raise TypeError(f"method {method.name!r}: wrap_env returned "
                            f"{type(env).__name__}, not a gymnasium.Env")
    return env


def check_single_env(env: Any, algo: str = "TD3") -> None:
    """TypeError for anything but one ``gymnasium.Env`` (e.g. a vector env)."""
    if isinstance(env, gym.vector.VectorEnv) or hasattr(env, "num_envs"):
        raise TypeError(
            f"{algo} trains on a single gymnasium.Env; got a vector env "
            f"({type(env).__name__}, num_envs={getattr(env, 'num_envs', '?')}). Pass "
            f"agents.make_env(env_id) or gym.make(env_id) instead")
    if not isinstance(env, gym.Env):
        raise TypeError(f"{algo} needs a gymnasium.Env, got {type(env).__name__}")


def make_vec_env(
    env_id: str, num_envs: int, obs_noise: NoiseLike = None, *,
    record_fluctuation: bool = True, make_kwargs: dict[str, Any] | None = None,
    score_all_steps: bool = False, native: bool = True,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of :func:`make_env`'s stack as one ``SAME_STEP`` vector env.

    With ``native`` (default) and an env registered with a ``vector_entry_point``, its batched
    vector env wrapped with the vector ``ObservationNoise`` and ``RecordActionFluctuation``
    (each agrees episode by episode with its single-env twin); otherwise a ``SyncVectorEnv``.
    Sub-env ``i`` of ``reset(seed=s)`` starts as the single env seeded ``s + i``.
    """
    from gymnasium.vector import AutoresetMode

    from smoothgym import validation

    num_envs = validation.positive_int(num_envs, "num_envs")
    noise = NoiseSpec(obs_noise, "obs_noise")
    make_kwargs = dict(make_kwargs or {})
    make_env(env_id, record_fluctuation=False, make_kwargs=make_kwargs).close()  # checks
    spec = gym.spec(env_id)
    same_step = AutoresetMode.SAME_STEP
    if not (native and spec.vector_entry_point is not None):
        def one() -> gym.Env:
            return make_env(env_id, noise.value, record_fluctuation=record_fluctuation,
                            make_kwargs=make_kwargs, score_all_steps=score_all_steps)

        return gym.vector.SyncVectorEnv([one] * num_envs, autoreset_mode=same_step)
    from gymnasium.wrappers.vector import DtypeObservation

    from smoothgym.wrappers import vector as vw

    envs = gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=same_step, **make_kwargs)
    space = envs.single_observation_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"observations must be a 1-D Box, got {space}")
    if space.dtype != np.float32:
        envs = DtypeObservation(envs, np.float32)
    if not noise.is_zero:
        envs = vw.ObservationNoise(envs, noise)
    if record_fluctuation:
        envs = vw.RecordActionFluctuation(
            envs, window=None if score_all_steps else scoring_window(env_id))
    return envs
