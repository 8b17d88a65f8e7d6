"""The registration entry point of the control envs, and the wrapping every setup shares.

``gym.make("SmoothGym/DoubleIntegrator-v0", obs_noise="paper")`` calls :func:`make_control`
with ``task="double_integrator"``: it builds ``DoubleIntegratorEnv`` and wraps it in
:class:`~smoothgym.wrappers.ObservationNoise` (U(-0.2, 0.2), the class's ``paper_obs_noise``).
``env.unwrapped`` stays the env class, so ``check_env(env.unwrapped)`` and attribute access work
as without noise. ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` calls the same
function with ``num_envs``: it builds the native vector env and wraps it in
:class:`smoothgym.wrappers.vector.ObservationNoise`; with ``"sync"``/``"async"`` each sub-env is
made (and noised) as a single env.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import load_env_creator

from smoothgym.noise import NoiseLike, NoiseSpec

__all__ = ["TASKS", "make_control", "with_obs_noise"]

#: task -> (single-env class, native vector-env class), as entry-point strings.
TASKS: dict[str, tuple[str, str]] = {
    "double_integrator": (
        "smoothgym.envs.double_integrator:DoubleIntegratorEnv",
        "smoothgym.envs.double_integrator:DoubleIntegratorVectorEnv",
    ),
    "vehicle_tracking": (
        "smoothgym.envs.vehicle_tracking:VehicleTrackingEnv",
        "smoothgym.envs.vehicle_tracking:VehicleTrackingVectorEnv",
    ),
}


def with_obs_noise(
    env: Any, obs_noise: NoiseLike = None, noise_distribution: str = "uniform"
) -> Any:
    """Wrap ``env`` (a single or a vector env) in ObservationNoise unless it adds no noise.

    ``obs_noise``: None (no wrapper), ``"paper"`` (the env's ``paper_obs_noise``; no wrapper
    where that is 0, as on the Humanoid setup), a number or one number per observation
    dimension (the U(-sigma, sigma) half-width), or a :class:`~smoothgym.noise.NoiseSpec`;
    ``noise_distribution``: ``"uniform"`` or ``"gaussian"`` (see ObservationNoise).
    """
    if obs_noise is None:
        return env
    spec = NoiseSpec(obs_noise, "obs_noise")
    if spec.is_paper and spec.resolve(env, "obs_noise").is_zero:
        return env
    from gymnasium.vector import VectorEnv

    if isinstance(env, VectorEnv):
        from smoothgym.wrappers.vector import ObservationNoise as VectorObservationNoise

        return VectorObservationNoise(env, obs_noise, distribution=noise_distribution)
    from smoothgym.wrappers import ObservationNoise

    return ObservationNoise(env, obs_noise, distribution=noise_distribution)


def make_control(
    task: str,
    obs_noise: Any = None,
    noise_distribution: str = "uniform",
    num_envs: int | None = None,
    **kwargs: Any,
) -> Any:
    """The env class of ``task`` (its native vector env given ``num_envs``), with observation
    noise when ``obs_noise`` is set (:func:`with_obs_noise`); ``kwargs`` go to the env class.

    The entry point and vector entry point of ``SmoothGym/DoubleIntegrator-v0``,
    ``SmoothGym/VehicleSine-v0`` and ``SmoothGym/VehicleDoubleLine-v0``.
    """
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    single, vector = TASKS[task]
    if num_envs is None:
        env = load_env_creator(single)(**kwargs)
    else:
        env = load_env_creator(vector)(num_envs=num_envs, **kwargs)
    return with_obs_noise(env, obs_noise, noise_distribution)
