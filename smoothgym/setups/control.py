"""Registration entry points of the control envs: build the env class, add ``obs_noise``.

``gym.make("SmoothGym/DoubleIntegrator-v0", obs_noise="paper")`` calls
:func:`make_double_integrator`, which builds ``DoubleIntegratorEnv`` and wraps it in
:class:`~smoothgym.wrappers.ObservationNoise` (U(-0.2, 0.2), the class's ``paper_obs_noise``).
``env.unwrapped`` stays the env class, so ``check_env(env.unwrapped)`` and attribute access work
as without noise. The ``*_vector`` functions do the same for
``gym.make_vec(..., vectorization_mode="vector_entry_point")`` with
:class:`smoothgym.wrappers.vector.ObservationNoise`; with ``"sync"``/``"async"`` each sub-env is
made (and noised) by the single-env function.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import load_env_creator

__all__ = [
    "make_double_integrator",
    "make_double_integrator_vector",
    "make_vehicle_tracking",
    "make_vehicle_tracking_vector",
    "with_obs_noise",
]


def with_obs_noise(env: Any, obs_noise: Any, distribution: str = "uniform") -> Any:
    """Wrap ``env`` in ObservationNoise unless ``obs_noise`` is None.

    ``obs_noise``: None (no wrapper), ``"paper"`` (the env class's ``paper_obs_noise``), a
    number or one number per observation dimension (the U(-sigma, sigma) half-width).
    """
    if obs_noise is None:
        return env
    from gymnasium.vector import VectorEnv

    if isinstance(env, VectorEnv):
        from smoothgym.wrappers.vector import ObservationNoise as VectorObservationNoise

        return VectorObservationNoise(env, obs_noise, distribution=distribution)
    from smoothgym.wrappers import ObservationNoise

    return ObservationNoise(env, obs_noise, distribution=distribution)


def _build(entry: str, obs_noise: Any, noise_distribution: str, kwargs: dict[str, Any]) -> Any:
    env = load_env_creator(entry)(**kwargs)
    return with_obs_noise(env, obs_noise, noise_distribution)


def make_double_integrator(
    obs_noise: Any = None, noise_distribution: str = "uniform", **kwargs: Any
) -> Any:
    """``DoubleIntegratorEnv(**kwargs)``, with observation noise when ``obs_noise`` is set."""
    return _build(
        "smoothgym.envs.double_integrator:DoubleIntegratorEnv",
        obs_noise,
        noise_distribution,
        kwargs,
    )


def make_double_integrator_vector(
    obs_noise: Any = None, noise_distribution: str = "uniform", **kwargs: Any
) -> Any:
    """``DoubleIntegratorVectorEnv(**kwargs)``, with observation noise when ``obs_noise`` is set."""
    return _build(
        "smoothgym.envs.double_integrator:DoubleIntegratorVectorEnv",
        obs_noise,
        noise_distribution,
        kwargs,
    )


def make_vehicle_tracking(
    obs_noise: Any = None, noise_distribution: str = "uniform", **kwargs: Any
) -> Any:
    """``VehicleTrackingEnv(**kwargs)``, with observation noise when ``obs_noise`` is set."""
    return _build(
        "smoothgym.envs.vehicle_tracking:VehicleTrackingEnv", obs_noise, noise_distribution, kwargs
    )


def make_vehicle_tracking_vector(
    obs_noise: Any = None, noise_distribution: str = "uniform", **kwargs: Any
) -> Any:
    """``VehicleTrackingVectorEnv(**kwargs)``, with observation noise when ``obs_noise`` is set."""
    return _build(
        "smoothgym.envs.vehicle_tracking:VehicleTrackingVectorEnv",
        obs_noise,
        noise_distribution,
        kwargs,
    )
