"""Validation and helpers shared by the single-env and vector wrappers (one implementation each)."""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from smoothgym.metrics import ALL_SCORES, ragged_scores

#: Spawn key that separates the observation-noise stream from an env's own stream seeded with
#: the same integer (Gymnasium seeds ``np_random`` from ``SeedSequence(seed)`` too).
NOISE_STREAM_KEY = 0x5EED_0B5


def noise_generator(seed: int | list[int] | None) -> np.random.Generator:
    """A PCG64 Generator for observation noise, independent of an env seeded with ``seed``.

    ``seed`` may be a list of ints (a vector env's per-env seeds): they are the entropy.
    """
    if isinstance(seed, (list, tuple)):
        seed = [int(s) for s in seed if s is not None] or None
    elif seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise TypeError(f"seed must be an int or None, got {seed!r}")
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM_KEY,)))
    )


def check_window(window: int | None) -> int | None:
    if window is None:
        return None
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be a positive integer (steps) or None, got {window!r}")
    return int(window)


def check_buffer_length(buffer_length: int) -> int:
    if (
        isinstance(buffer_length, bool)
        or not isinstance(buffer_length, (int, np.integer))
        or buffer_length < 1
    ):
        raise ValueError(f"buffer_length must be a positive integer, got {buffer_length!r}")
    return int(buffer_length)


def env_attr(env: Any, name: str) -> Any:
    """``env.unwrapped.<name>``, or (vector envs of wrapped sub-envs) the first sub-env's."""
    value = getattr(env.unwrapped, name, None)
    if value is None and isinstance(env, gym.vector.VectorEnv):
        try:
            values = env.get_attr(name)
        except (AttributeError, NotImplementedError, TypeError):
            values = None
        if values:
            value = values[0]
    return value


def _env_dt(env: Any) -> float | None:
    dt = env_attr(env, "dt")
    return None if dt is None else float(dt)


def resolve_dt(env: Any, dt: float | None, *, required: bool) -> float | None:
    """The sampling period: the ``dt`` argument, else the env's ``dt`` (None if neither).

    Only the high-frequency energy needs it (its cut-off is in Hz; Sm with FFT-bin frequencies
    does not depend on dt). With ``required`` and no dt, a clear ValueError: there is no silent
    fallback (``1/metadata["render_fps"]`` is a display rate, e.g. 30 Hz for Pendulum whose
    control period is 0.05 s).
    """
    source = "dt"
    if dt is None:
        dt = _env_dt(env)
        source = "env.unwrapped.dt"
        if dt is None:
            if required:
                raise ValueError(
                    f"{type(env.unwrapped).__name__} has no `dt` attribute: pass dt=<control "
                    "period in seconds> (e.g. dt=0.02 for CartPole) for the hf_cutoff score"
                )
            return None
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)):
        raise TypeError(f"{source} must be a positive number of seconds, got {dt!r}")
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"{source} must be a positive finite number of seconds, got {dt}")
    return float(dt)


def action_recorder_spec(
    space: spaces.Space,
) -> tuple[tuple[int, ...], Any, int | None, int]:
    """(per-step shape, buffer dtype, number of discrete actions or None, first index)."""
    if isinstance(space, spaces.Box):
        dtype = space.dtype if np.issubdtype(space.dtype, np.floating) else np.float64
        return space.shape, dtype, None, 0
    if isinstance(space, spaces.Discrete):
        return (), np.int64, int(space.n), int(space.start)
    raise TypeError(f"RecordActionFluctuation supports Box and Discrete action spaces, got {space}")


SCORE_KEYS = ALL_SCORES
#: Episodes scored per NumPy call: keeps the temporaries (differences, spectra) cache-sized;
#: scoring 4096 x 200 actions in one call measured about 2x slower than in chunks of 256.
SCORE_CHUNK = 256


def check_scores(scores: Any) -> tuple[str, ...]:
    """Validate the ``scores`` argument of RecordActionFluctuation."""
    if isinstance(scores, str) or not all(isinstance(k, str) for k in scores):
        raise TypeError(f"scores must be a sequence of names, got {scores!r}")
    scores = tuple(scores)
    unknown = [k for k in scores if k not in SCORE_KEYS]
    if unknown or "fluctuation" not in scores:
        raise ValueError(
            f"scores must include 'fluctuation' and be taken from {SCORE_KEYS}, got {scores!r}"
        )
    return tuple(k for k in SCORE_KEYS if k in scores)


def score_keys(scores: tuple[str, ...], hf_cutoff: float | None) -> tuple[str, ...]:
    """The keys of info["smoothness"], in order."""
    return (*scores, *(("hf",) if hf_cutoff is not None else ()), "l")


class ScoreQueues:
    """What the single-env and vector RecordActionFluctuation share: their scoring settings
    (validated once, here) and the queues of recent episodes' scores."""

    def _init_scoring(
        self,
        env: Any,
        dt: float | None,
        window: int | None,
        buffer_length: int,
        info_key: str,
        hf_cutoff: float | None,
        scores: Any,
    ) -> None:
        self.window = check_window(window)
        if not isinstance(info_key, str) or not info_key:
            raise ValueError(f"info_key must be a non-empty string, got {info_key!r}")
        self.info_key = info_key
        if hf_cutoff is not None and (not np.isfinite(hf_cutoff) or hf_cutoff < 0):
            raise ValueError(f"hf_cutoff must be a frequency >= 0 in Hz or None, got {hf_cutoff!r}")
        self.hf_cutoff = hf_cutoff
        self.scores = check_scores(scores)
        #: Sampling period (s): the argument or env.unwrapped.dt; needed only for "hf".
        self.dt = resolve_dt(env, dt, required=hf_cutoff is not None)
        self.episode_count = 0
        maxlen = check_buffer_length(buffer_length)
        #: One deque per score key ("fluctuation", "sm", ..., "l") of the last episodes.
        self.score_queues: dict[str, deque[float]] = {
            key: deque(maxlen=maxlen) for key in score_keys(self.scores, hf_cutoff)
        }

    @property
    def smoothness_queue(self) -> list[dict[str, float]]:
        """The last ``buffer_length`` episodes' score dicts, oldest first."""
        keys = list(self.score_queues)
        columns = zip(*self.score_queues.values(), strict=True)
        return [dict(zip(keys, values, strict=True)) for values in columns]

    @property
    def fluctuation_queue(self) -> deque[float]:
        """The last ``buffer_length`` episodes' fluctuation ratios (like ``return_queue``)."""
        return self.score_queues["fluctuation"]


def _encode(
    block: np.ndarray, n_discrete: int | None, first_action: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """Time-major actions ``(T, n, *shape)`` as ``(x (T, n, D), codes)`` for ragged_scores:
    Box actions flattened (a view), Discrete ones one-hot encoded with their raw codes."""
    t, n = block.shape[:2]
    if n_discrete is None:
        return block.reshape(t, n, -1), None
    return np.eye(n_discrete)[block - first_action], block.reshape(t, n, 1)


def score_column(
    block: np.ndarray,
    *,
    dt: float,
    window: int | None,
    n_discrete: int | None,
    first_action: int,
    hf_cutoff: float | None,
    scores: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Score equal-length episodes stored time-major, ``(T, n, *action_shape)``, whole.

    The common case of both wrappers (one episode, or every sub-env ending together), with no
    bookkeeping beyond :func:`smoothgym.metrics.ragged_scores`.
    """
    if window is not None:
        block = block[:window]
    x, codes = _encode(block, n_discrete, first_action)
    return ragged_scores(x, dt, codes=codes, hf_cutoff=hf_cutoff, which=scores)


def score_block(
    buffer: np.ndarray,
    envs: np.ndarray,
    starts: np.ndarray,
    end: int,
    *,
    dt: float,
    window: int | None,
    n_discrete: int | None,
    first_action: int,
    hf_cutoff: float | None,
    scores: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Score the episodes of columns ``envs`` of a time-major action buffer, all ending at ``end``.

    ``buffer`` is ``(capacity, num_envs, *action_shape)``; episode ``j`` is rows ``starts[j] ..
    end`` of column ``envs[j]``. Returns (n,) arrays keyed by :func:`score_keys`, computed by
    :func:`smoothgym.metrics.ragged_scores` in chunks of :data:`SCORE_CHUNK` episodes
    (equal-start chunks are one slice; others use its masks).
    """
    length = end - starts + 1
    scored = np.minimum(length, window) if window is not None else length
    every_column = envs.size == buffer.shape[1]
    parts: dict[str, list[np.ndarray]] = {}
    for c0 in range(0, envs.size, SCORE_CHUNK):
        c1 = min(c0 + SCORE_CHUNK, envs.size)
        st, sc = starts[c0:c1], scored[c0:c1]
        first = int(st.min())
        same_start = bool((st == first).all())
        rows = slice(first, first + int(sc[0])) if same_start else slice(first, end + 1)
        block = buffer[rows, c0:c1] if every_column else buffer[rows, envs[c0:c1]]
        x, codes = _encode(block, n_discrete, first_action)
        offset, lengths = (None, None) if same_start else (st - first, sc)
        part = ragged_scores(x, dt, offset, lengths, codes=codes, hf_cutoff=hf_cutoff, which=scores)
        for key, value in part.items():
            parts.setdefault(key, []).append(value)
    out = {key: np.concatenate(values) for key, values in parts.items()}
    out["l"] = length
    return out


def resolve_sigma(
    sigma: Any, env: Any, observation_space: spaces.Space
) -> tuple[np.ndarray, str | float | list[float]]:
    """Validate ``sigma`` against a Box observation space; return (sigma array, original)."""
    if isinstance(sigma, str):
        if sigma != "paper":
            raise ValueError(f"sigma must be a number, a sequence or 'paper', got {sigma!r}")
        paper = env_attr(env, "paper_obs_noise")
        if paper is None:
            raise ValueError(
                f"sigma='paper' needs the env to define `paper_obs_noise`; "
                f"{type(env.unwrapped).__name__} does not: pass a number or a sequence"
            )
        sigma = paper
    if not isinstance(observation_space, spaces.Box):
        raise TypeError(
            "ObservationNoise needs a Box observation space, got "
            f"{type(observation_space).__name__}: wrap the env in "
            "gymnasium.wrappers.FlattenObservation first"
        )
    if not np.issubdtype(observation_space.dtype, np.floating):
        raise TypeError(
            f"ObservationNoise needs a floating-point observation space, got dtype "
            f"{observation_space.dtype}: cast it first (gymnasium.wrappers.DtypeObservation)"
        )
    try:
        arr = np.asarray(sigma, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"sigma must be a number or a sequence of numbers, got {sigma!r}") from e
    if not np.isfinite(arr).all():
        raise ValueError(f"sigma must be finite, got {sigma!r}")
    if (arr < 0).any():
        raise ValueError(f"sigma must be >= 0, got {sigma!r}")
    shape = observation_space.shape
    size = int(np.prod(shape))
    if arr.ndim == 0:
        full = np.full(shape, float(arr))
    elif arr.size == size and (arr.ndim == 1 or arr.shape == shape):
        full = arr.reshape(shape).copy()
    else:
        raise ValueError(
            f"sigma has {arr.size} values (shape {arr.shape}) but the observation has {size} "
            f"dimensions (shape {shape}): pass a scalar or one value per dimension"
        )
    full.setflags(write=False)
    return full, sigma


def autoreset_mode(env: Any) -> gym.vector.AutoresetMode:
    """The vector env's autoreset mode (NEXT_STEP with a warning when it does not say)."""
    mode = env.metadata.get("autoreset_mode")
    if mode is None:
        gym.logger.warn(
            f"{env} has no metadata['autoreset_mode']: assuming AutoresetMode.NEXT_STEP"
        )
        return gym.vector.AutoresetMode.NEXT_STEP
    if not isinstance(mode, gym.vector.AutoresetMode):
        raise TypeError(f"env.metadata['autoreset_mode'] must be an AutoresetMode, got {mode!r}")
    return mode


def check_distribution(distribution: str) -> str:
    if distribution not in ("uniform", "gaussian"):
        raise ValueError(
            f"distribution must be 'uniform' (U(-sigma, sigma)) or 'gaussian' (N(0, sigma^2)), "
            f"got {distribution!r}"
        )
    return distribution


def noise_dtype(obs_dtype: np.dtype) -> type[np.floating]:
    """Generate float32 noise for float32 (or smaller) observations, else float64."""
    return np.float32 if np.dtype(obs_dtype).itemsize <= 4 else np.float64


def fill_noise(
    rng: np.random.Generator, out: np.ndarray, sigma: np.ndarray, distribution: str
) -> np.ndarray:
    """Fill ``out`` in place with U(-sigma, sigma) or N(0, sigma^2) noise (no allocation)."""
    if distribution == "uniform":
        rng.random(dtype=out.dtype, out=out)
        out *= 2.0
        out -= 1.0
    else:
        rng.standard_normal(dtype=out.dtype, out=out)
    out *= sigma
    return out


def clip_bounds(space: spaces.Box) -> tuple[np.ndarray, np.ndarray] | None:
    """The finite bounds of a Box (None when it is unbounded, so clipping is skipped)."""
    if np.isinf(space.low).all() and np.isinf(space.high).all():
        return None
    return space.low, space.high
