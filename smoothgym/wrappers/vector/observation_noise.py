"""Vector ObservationNoise: one batched noise draw per step for all sub-envs."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import VectorEnv, VectorWrapper

from smoothgym import validation
from smoothgym.noise import NoiseLike, NoiseSpec
from smoothgym.wrappers.noise_source import NoiseSource

__all__ = ["ObservationNoise"]


class ObservationNoise(VectorWrapper, RecordConstructorArgs):
    """Add U(-sigma, sigma) (or N(0, sigma^2)) noise to each sub-env's observation.

    Same arguments and semantics as :class:`smoothgym.wrappers.ObservationNoise` (sigma is
    checked against ``single_observation_space``; ``"paper"`` reads the env's
    ``paper_obs_noise``, through its wrappers or from its first sub-env). The noise of all
    sub-envs is drawn in one call from one Generator, re-seeded by ``reset(seed=s)`` (an int,
    or the list of per-env seeds as entropy): the same seed gives the same noise, but the
    stream is not the one a single env seeded ``s + i`` would use (the distribution is the
    same). ``info["clean_obs"]`` holds the clean batch, with its
    mask ``info["_clean_obs"]`` (all True). With ``SAME_STEP`` autoreset the final
    observations in ``info["final_obs"]`` get noise too (the agent's view of the last state, as
    in the single env) and their clean values go to ``info["clean_final_obs"]`` (mask
    ``"_clean_final_obs"``, that of ``"_final_obs"``).
    """

    def __init__(
        self,
        env: VectorEnv,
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
        VectorWrapper.__init__(self, env)
        #: The noise of all sub-envs: sigma, distribution, clipping bounds and the Generator.
        self.noise = NoiseSource(
            sigma, env, env.single_observation_space, distribution, clip, batch=self.num_envs
        )
        self._all = np.ones(self.num_envs, dtype=bool)

    @property
    def sigma(self) -> np.ndarray:
        """The per-dimension noise scale, shape of a single observation (read-only)."""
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
        noise = self.noise
        noisy = noise.add(obs, noise.sample())
        if "clean_obs" not in info:
            info["clean_obs"] = obs
            info["_clean_obs"] = self._all.copy()
        final = info.get("final_obs")
        if final is not None and "clean_final_obs" not in info:
            mask = np.asarray(info.get("_final_obs", self._all), dtype=bool)
            rows = np.flatnonzero(mask)
            if rows.size:
                extra = noise.sample(rows.size)
                noisy_final = final.copy()
                for j, i in enumerate(rows):
                    noisy_final[i] = noise.add(np.asarray(final[i]), extra[j])
                info["clean_final_obs"] = final
                info["_clean_final_obs"] = mask.copy()
                info["final_obs"] = noisy_final
        return noisy

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env (and, given a seed, the noise stream); return noisy observations.

        A bad seed is rejected before the env or the noise stream changes.
        """
        seed = validation.vector_seed(seed, self.num_envs)
        rng = None if seed is None else self.noise.generator(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        if rng is not None:
            self.noise.rng = rng
        return self._noisy(obs, info), info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the env and return noisy observations (clean ones in info["clean_obs"])."""
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._noisy(obs, infos), rewards, terminations, truncations, infos
