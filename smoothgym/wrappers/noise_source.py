"""The noise of :class:`~smoothgym.wrappers.ObservationNoise` (single and vector): one object
that owns the validated sigma, the distribution and a seeded Generator."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from smoothgym import validation
from smoothgym.noise import NoiseLike, NoiseSpec

__all__ = ["NOISE_STREAM_KEY", "NoiseSource"]

#: Spawn key that separates the observation-noise stream from an env's own stream seeded with
#: the same integer (Gymnasium seeds ``np_random`` from ``SeedSequence(seed)`` too).
NOISE_STREAM_KEY = 0x5EED_0B5

_DISTRIBUTIONS = ("uniform", "gaussian")


class NoiseSource:
    """Additive U(-sigma, sigma) or N(0, sigma^2) noise for observations of one Box space.

    Draws ``(batch, *shape)`` noise (``batch=None``: ``shape``) into a preallocated buffer, in
    float32 for float32 (or smaller) observations, else float64, from its own PCG64
    :attr:`rng`; :meth:`generator` makes the Generator ``reset(seed=s)`` installs.

    Args:
        sigma: a :class:`~smoothgym.noise.NoiseSpec` or what it takes: a number, one number
            per dimension of ``space``, or ``"paper"`` for ``env``'s ``paper_obs_noise``.
        env: the env whose ``paper_obs_noise`` ``"paper"`` reads (through its wrappers, or a
            vector env's first sub-env: :func:`smoothgym.attributes.env_attr`).
        space: the (single) observation space: a floating-point Box.
        distribution: ``"uniform"`` or ``"gaussian"``.
        clip: clip noisy observations to the space's finite bounds.
        batch: the number of sub-envs of a vector env (None for a single env).
    """

    def __init__(
        self,
        sigma: NoiseLike,
        env: Any,
        space: spaces.Space,
        distribution: str = "uniform",
        clip: bool = True,
        batch: int | None = None,
    ) -> None:
        if distribution not in _DISTRIBUTIONS:
            raise ValueError(
                "distribution must be 'uniform' (U(-sigma, sigma)) or 'gaussian' "
                f"(N(0, sigma^2)), got {distribution!r}"
            )
        #: The noise level as given (``"paper"`` unresolved), a NoiseSpec.
        self.spec = NoiseSpec(sigma, "sigma")
        #: The per-dimension sigma, of the observation's shape (read-only float64).
        self.sigma = _resolve_sigma(self.spec, env, space)
        self.distribution = distribution
        self.dtype = space.dtype
        noise_dtype = np.float32 if np.dtype(space.dtype).itemsize <= 4 else np.float64
        self._sigma = self.sigma.astype(noise_dtype)
        shape = space.shape if batch is None else (batch, *space.shape)
        self._buffer = np.zeros(shape, noise_dtype)
        finite = not (np.isinf(space.low).all() and np.isinf(space.high).all())
        self._bounds = (space.low, space.high) if clip and finite else None
        self.rng = self.generator(None)

    @staticmethod
    def generator(seed: int | list[int | None] | None) -> np.random.Generator:
        """A new PCG64 Generator, independent of an env seeded with ``seed``.

        ``seed``: None (fresh entropy), a non-negative int, or a list of those (a vector env's
        per-env seeds, used together as the entropy). Validated before anything is created.
        """
        if isinstance(seed, (list, tuple)):
            seeds = [validation.seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
            entropy: int | list[int] | None = [s for s in seeds if s is not None] or None
        else:
            entropy = validation.seed(seed)
        return np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(NOISE_STREAM_KEY,)))
        )

    def sample(self, rows: int | None = None) -> np.ndarray:
        """Fresh noise: into the preallocated buffer (``rows=None``), else a new ``(rows, ...)``."""
        out = self._buffer if rows is None else np.empty(
            (rows, *self._sigma.shape), self._buffer.dtype
        )
        if self.distribution == "uniform":
            self.rng.random(dtype=out.dtype, out=out)
            out *= 2.0
            out -= 1.0
        else:
            self.rng.standard_normal(dtype=out.dtype, out=out)
        out *= self._sigma
        return out

    def add(self, clean: Any, noise: np.ndarray) -> np.ndarray:
        """``clean + noise`` in the observation dtype, clipped to the finite bounds if asked."""
        noisy = np.add(clean, noise, dtype=self.dtype)
        if self._bounds is not None:
            np.clip(noisy, self._bounds[0], self._bounds[1], out=noisy)
        return noisy


def _resolve_sigma(spec: NoiseSpec, env: Any, space: spaces.Space) -> np.ndarray:
    """``spec`` (``"paper"`` resolved from ``env``) checked against a Box observation space,
    as a read-only float64 array of its shape."""
    spec = spec.resolve(env, "sigma")
    if not isinstance(space, spaces.Box):
        raise TypeError(
            f"ObservationNoise needs a Box observation space, got {type(space).__name__}: "
            "wrap the env in gymnasium.wrappers.FlattenObservation first"
        )
    if not np.issubdtype(space.dtype, np.floating):
        raise TypeError(
            f"ObservationNoise needs a floating-point observation space, got dtype "
            f"{space.dtype}: cast it first (gymnasium.wrappers.DtypeObservation)"
        )
    sigma = spec.per_dimension(space.shape, "sigma")
    largest = float(np.finfo(space.dtype).max)
    if (sigma > largest).any():
        raise ValueError(
            f"sigma must be finite in the observations' dtype {space.dtype} (at most "
            f"{largest:.3g}), got {spec.value!r}"
        )
    return sigma
