"""Vector ObservationNoise: one batched noise draw per step for all sub-envs."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import VectorEnv, VectorWrapper

from smoothgym.wrappers._common import (
    check_distribution,
    clip_bounds,
    fill_noise,
    noise_dtype,
    noise_generator,
    resolve_sigma,
)

__all__ = ["ObservationNoise"]


class ObservationNoise(VectorWrapper, RecordConstructorArgs):
    """Add U(-sigma, sigma) (or N(0, sigma^2)) noise to each sub-env's observation.

    Same arguments and semantics as :class:`smoothgym.wrappers.ObservationNoise` (sigma is
    checked against ``single_observation_space``; ``"paper"`` reads the env's
    ``paper_obs_noise``). The noise of all sub-envs is drawn in one call from one Generator,
    re-seeded by ``reset(seed=s)`` (an int, or the list of per-env seeds as entropy): the same
    seed gives the same noise, but the stream is not the one a single env seeded ``s + i`` would
    use (the distribution is the same). ``info["clean_obs"]`` holds the clean batch. With
    ``SAME_STEP`` autoreset the final observations in ``info["final_obs"]`` get noise too (the
    agent's view of the last state, as in the single env) and their clean values go to
    ``info["clean_final_obs"]``.
    """

    def __init__(
        self,
        env: VectorEnv,
        sigma: float | Any,
        distribution: str = "uniform",
        clip: bool = True,
    ) -> None:
        # Arrays are recorded as lists so specs compare cleanly when gym.make re-creates them.
        recorded = sigma.tolist() if isinstance(sigma, np.ndarray) else sigma
        RecordConstructorArgs.__init__(self, sigma=recorded, distribution=distribution, clip=clip)
        VectorWrapper.__init__(self, env)
        single = env.single_observation_space
        self.sigma, _ = resolve_sigma(sigma, env, single)
        self.distribution = check_distribution(distribution)
        self._dtype = single.dtype
        dtype = noise_dtype(single.dtype)
        self._noise = np.zeros((self.num_envs, *single.shape), dtype=dtype)
        self._sigma = self.sigma.astype(dtype)
        self._bounds = clip_bounds(single) if clip else None
        self.noise_rng = noise_generator(None)

    def _add(self, clean: np.ndarray, noise: np.ndarray) -> np.ndarray:
        noisy = np.add(clean, noise, dtype=self._dtype)
        if self._bounds is not None:
            np.clip(noisy, self._bounds[0], self._bounds[1], out=noisy)
        return noisy

    def _noisy(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        clean = np.asarray(obs)
        fill_noise(self.noise_rng, self._noise, self._sigma, self.distribution)
        noisy = self._add(clean, self._noise)
        info.setdefault("clean_obs", obs)
        final = info.get("final_obs")
        if final is not None and "clean_final_obs" not in info:
            mask = np.asarray(info.get("_final_obs", np.ones(self.num_envs, dtype=bool)))
            rows = np.flatnonzero(mask)
            if rows.size:
                noise = np.empty((rows.size, *self._sigma.shape), dtype=self._noise.dtype)
                fill_noise(self.noise_rng, noise, self._sigma, self.distribution)
                noisy_final = final.copy()
                for j, i in enumerate(rows):
                    noisy_final[i] = self._add(np.asarray(final[i]), noise[j])
                info["clean_final_obs"] = final
                info["final_obs"] = noisy_final
        return noisy

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env (and, given a seed, the noise stream); return noisy observations."""
        if seed is not None:
            self.noise_rng = noise_generator(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        return self._noisy(obs, info), info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the env and return noisy observations (clean ones in info["clean_obs"])."""
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._noisy(obs, infos), rewards, terminations, truncations, infos
