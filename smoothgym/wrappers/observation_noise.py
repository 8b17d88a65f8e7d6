"""Additive observation noise for robustness studies (Gymnasium has no state-noise wrapper)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym.noise import NoiseLike, NoiseSpec
from smoothgym.wrappers.noise_source import NoiseSource

__all__ = ["ObservationNoise"]


class ObservationNoise(gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs):
    """Add U(-sigma, sigma) (or N(0, sigma^2)) noise to every observation, reproducibly.

    Each observation returned by :meth:`reset` and :meth:`step` becomes ``obs + noise`` with
    independent noise per dimension and per step; the clean observation is in
    ``info["clean_obs"]`` (if an inner ObservationNoise already set it, it is kept: it is the
    observation before any noise). Observation space and dtype are unchanged; with ``clip=True``
    (default) a noisy observation is clipped to the finite bounds of the space so it stays inside
    it (unbounded dimensions, the usual case, are not touched).

    The noise comes from the wrapper's own ``numpy.random.Generator`` (:attr:`noise_rng`),
    re-seeded by ``reset(seed=s)`` from ``SeedSequence(s, spawn_key=(NOISE_STREAM_KEY,))``: the
    same seed gives the same noise, and the stream is independent of the env's own
    ``np_random`` (seeded from the same ``s``; for Shimmy's envs a legacy RandomState).
    ``reset()`` without a seed continues the stream.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import ObservationNoise
        >>> env = ObservationNoise(gym.make("SmoothGym/DoubleIntegrator-v0"), sigma=0.2)
        >>> obs, info = env.reset(seed=0)
        >>> bool(np.all(np.abs(obs - info["clean_obs"]) <= 0.2)), obs.dtype
        (True, dtype('float32'))
        >>> again, _ = env.reset(seed=0)  # same seed, same noise
        >>> bool(np.array_equal(obs, again))
        True

    Args:
        env: an env with a floating-point Box observation space (flatten a Dict first with
            ``gymnasium.wrappers.FlattenObservation``).
        sigma: the noise scale, a :class:`~smoothgym.noise.NoiseSpec` or what it takes: a
            number, one number per observation dimension, or ``"paper"`` for the env's
            ``paper_obs_noise`` (the paper's level: a class attribute of SmoothGym's envs, an
            attribute of :class:`~smoothgym.setups.PaperSetup` for the DMControl and Humanoid
            setups; found through the wrappers).
        distribution: ``"uniform"`` (U(-sigma, sigma), the paper's) or ``"gaussian"``
            (N(0, sigma^2): sigma is the standard deviation).
        clip: clip noisy observations to the space's finite bounds.
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        sigma: NoiseLike,
        distribution: str = "uniform",
        clip: bool = True,
    ) -> None:
        # Arrays (and NoiseSpecs) are recorded as lists, floats or "paper", so specs compare
        # cleanly when gym.make re-creates the env.
        recorded = sigma.tolist() if isinstance(sigma, np.ndarray) else sigma
        if isinstance(recorded, NoiseSpec):
            recorded = recorded.value
        RecordConstructorArgs.__init__(self, sigma=recorded, distribution=distribution, clip=clip)
        gym.Wrapper.__init__(self, env)
        #: The noise: sigma, distribution, clipping bounds and the Generator.
        self.noise = NoiseSource(sigma, env, env.observation_space, distribution, clip)

    @property
    def sigma(self) -> np.ndarray:
        """The per-dimension noise scale, shape of the observation (read-only)."""
        return self.noise.sigma

    @property
    def noise_spec(self) -> NoiseSpec:
        """The noise level as given (``"paper"`` not resolved: :attr:`sigma` is its value)."""
        return self.noise.spec

    @property
    def distribution(self) -> str:
        """``"uniform"`` or ``"gaussian"``."""
        return self.noise.distribution

    @property
    def noise_rng(self) -> np.random.Generator:
        """The Generator the noise is drawn from (replaced by ``reset(seed=...)``)."""
        return self.noise.rng

    @noise_rng.setter
    def noise_rng(self, rng: np.random.Generator) -> None:
        self.noise.rng = rng

    def _noisy(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        noisy = self.noise.add(obs, self.noise.sample())
        info.setdefault("clean_obs", obs)
        return noisy

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env (and, given a seed, the noise stream); return the noisy observation.

        A bad seed is rejected before the env or the noise stream changes.
        """
        rng = None if seed is None else self.noise.generator(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        if rng is not None:
            self.noise.rng = rng
        return self._noisy(obs, info), info  # type: ignore[return-value]

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and return the noisy observation (clean one in info["clean_obs"])."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._noisy(obs, info), reward, terminated, truncated, info  # type: ignore[return-value]
