"""The scoring of :class:`~smoothgym.wrappers.RecordActionFluctuation` (single and vector): one
object that owns the validated scoring settings and the queues of the last episodes' scores."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from smoothgym import validation
from smoothgym.attributes import SCORING_WINDOW, env_attr
from smoothgym.metrics import ALL_SCORES, ragged_scores

__all__ = ["EpisodeScorer", "env_units", "resolve_dt", "resolve_window"]

#: Episodes scored per NumPy call: keeps the temporaries (differences, spectra) cache-sized;
#: scoring 4096 x 200 actions in one call measured about 2x slower than in chunks of 256.
SCORE_CHUNK = 256


def resolve_window(window: int | str | None, env: Any) -> int | None:
    """The number of steps to score per episode: ``window``, or with ``"auto"`` the env's
    ``scoring_window`` (the paper's window, declared by the env class or a
    :class:`~smoothgym.setups.PaperSetup` wrapper and found through the wrappers by
    :func:`smoothgym.attributes.env_attr`; None, every step, for an env without one)."""
    if isinstance(window, str):
        if window != "auto":
            raise ValueError(
                f"window must be a positive integer, None (every step) or 'auto', got {window!r}"
            )
        return validation.optional_positive_int(
            env_attr(env, SCORING_WINDOW), f"the env's {SCORING_WINDOW}"
        )
    return validation.optional_positive_int(window, "window")


def resolve_dt(env: Any, dt: float | None, *, required: bool) -> float | None:
    """The sampling period: the ``dt`` argument, else the env's ``dt`` (None if neither; found
    through the wrappers: ``env.unwrapped.dt`` for SmoothGym's, Gymnasium's and Shimmy's envs).

    Only the high-frequency energy needs it (its cut-off is in Hz; Sm with FFT-bin frequencies
    does not depend on dt). With ``required`` and no dt, a clear ValueError: there is no silent
    fallback (``1/metadata["render_fps"]`` is a display rate, e.g. 30 Hz for Pendulum whose
    control period is 0.05 s).
    """
    if dt is not None:
        return validation.positive_real(dt, "dt", "seconds")
    env_dt = env_attr(env, "dt")
    if env_dt is None:
        if required:
            raise ValueError(
                f"{type(env.unwrapped).__name__} has no `dt` attribute: pass dt=<control "
                "period in seconds> (e.g. dt=0.02 for CartPole) for the hf_cutoff score"
            )
        return None
    return validation.positive_real(env_dt, "env.unwrapped.dt", "seconds")


def env_units(
    units: str, env: Any, bounds_type: type, wrapper_type: type, action_wrapper_type: type | None
) -> Callable[[np.ndarray], np.ndarray] | None:
    """With ``units="env"``, the ``to_env`` map of the ActionBounds (``bounds_type``) that
    ``env`` is (or wraps, through wrappers that do not change actions), else None.

    ``"agent"``: None, the actions are scored as this wrapper receives them.
    """
    if units not in ("env", "agent"):
        raise ValueError(f"units must be 'env' or 'agent', got {units!r}")
    if units == "agent":
        return None
    inner = env
    while isinstance(inner, wrapper_type):
        if isinstance(inner, bounds_type):
            return inner.to_env
        if action_wrapper_type is not None and isinstance(inner, action_wrapper_type):
            return None  # an action transform between: the env's units are not known here
        if inner.action_space != env.action_space:
            return None
        inner = inner.env
    return None


class EpisodeScorer:
    """Scores episodes of one action space from a time-major buffer; keeps the last ones' scores.

    Actions are stored time-major, ``(T, n, *action_shape)`` (``n`` episodes side by side): Box
    actions as they are, Discrete ones as their integer codes (one-hot encoded here, for Sm, TV
    and d2; "fluctuation" is then their change fraction). Scores are those of
    :func:`smoothgym.metrics.smoothness_scores`, computed by
    :func:`smoothgym.metrics.ragged_scores` on the first ``window`` steps of each episode.

    Args:
        action_space: a Box or Discrete space (one env's).
        dt: the sampling period in seconds (only "hf" needs it), or None.
        window: steps scored per episode (None: all).
        buffer_length: how many episodes :attr:`score_queues` keeps.
        hf_cutoff: with a frequency (Hz), "hf" is scored too (needs ``dt``).
        scores: from ("fluctuation", "sm", "tv", "d2"); "fluctuation" is required.
        to_env: maps recorded (agent) actions ``(T, n, *shape)`` to the env's units before
            scoring (an ActionBounds's ``to_env``), or None to score them as recorded.
    """

    def __init__(
        self,
        action_space: spaces.Space,
        *,
        dt: float | None,
        window: int | None,
        buffer_length: int,
        hf_cutoff: float | None,
        scores: Any,
        to_env: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if isinstance(action_space, spaces.Box):
            self.shape: tuple[int, ...] = action_space.shape
            floating = np.issubdtype(action_space.dtype, np.floating)
            self.dtype = np.dtype(action_space.dtype if floating else np.float64)
            self.n_discrete: int | None = None
            self.first_action = 0
        elif isinstance(action_space, spaces.Discrete):
            self.shape, self.dtype = (), np.dtype(np.int64)
            self.n_discrete, self.first_action = int(action_space.n), int(action_space.start)
        else:
            raise TypeError(
                "RecordActionFluctuation supports Box and Discrete action spaces, got "
                f"{action_space}"
            )
        self.window = validation.optional_positive_int(window, "window")
        self.hf_cutoff = (
            None if hf_cutoff is None else validation.nonnegative_real(hf_cutoff, "hf_cutoff", "Hz")
        )
        if isinstance(scores, str) or not all(isinstance(k, str) for k in scores):
            raise validation.ArgumentTypeError(
                f"scores must be a sequence of names, got {scores!r}"
            )
        unknown = [k for k in scores if k not in ALL_SCORES]
        if unknown or "fluctuation" not in scores:
            raise ValueError(
                f"scores must include 'fluctuation' and be taken from {ALL_SCORES}, got {scores!r}"
            )
        self.scores = tuple(k for k in ALL_SCORES if k in scores)
        self.dt = dt
        self.to_env = to_env
        maxlen = validation.positive_int(buffer_length, "buffer_length")
        #: The keys of a score dict, in order: ``scores``, "hf" with ``hf_cutoff``, "l".
        self.keys = (*self.scores, *(("hf",) if self.hf_cutoff is not None else ()), "l")
        #: One deque per key of the last ``buffer_length`` episodes' values.
        self.score_queues: dict[str, deque[float]] = {k: deque(maxlen=maxlen) for k in self.keys}
        self.episode_count = 0

    @property
    def smoothness_queue(self) -> list[dict[str, float]]:
        """The last ``buffer_length`` episodes' score dicts, oldest first."""
        columns = zip(*self.score_queues.values(), strict=True)
        return [dict(zip(self.keys, values, strict=True)) for values in columns]

    def check_action(self, action: Any) -> np.ndarray | int | float:
        """``action`` as the scorer stores it, or a ValueError naming what is wrong with it.

        The slow path of the wrappers' per-step recording, for anything their fast path does
        not take: it must fit the action space's shape, be real (Box) or one of the space's
        codes (Discrete).
        """
        if self.n_discrete is not None:
            value = np.asarray(action)
            lo, hi = self.first_action, self.first_action + self.n_discrete
            if value.shape != () or value.dtype.kind not in "iu" or not lo <= value < hi:
                raise ValueError(
                    f"action must be an integer in [{lo}, {hi}) (the Discrete action space's), "
                    f"got {action!r}"
                )
            return int(value)
        if np.iscomplexobj(action):
            raise ValueError(f"action must be real, got a complex action {action!r}")
        try:
            value = np.asarray(action, dtype=self.dtype)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"action must be numeric with shape {self.shape}, got {action!r}"
            ) from exc
        if value.shape != self.shape:
            raise ValueError(
                f"action must have shape {self.shape} (the action space's), got shape {value.shape}"
            )
        return value.item() if value.size == 1 else value

    def check_actions(self, actions: Any, num_envs: int) -> np.ndarray:
        """A vector env's ``(num_envs, *shape)`` actions checked as :meth:`check_action` does."""
        if self.n_discrete is not None:
            codes = np.asarray(actions)
            lo, hi = self.first_action, self.first_action + self.n_discrete
            if (
                codes.shape != (num_envs,)
                or codes.dtype.kind not in "iu"
                or (codes.size and (codes.min() < lo or codes.max() >= hi))
            ):
                raise ValueError(
                    f"actions must be {num_envs} integers in [{lo}, {hi}) (the Discrete action "
                    f"space's), got {actions!r}"
                )
            return codes
        if np.iscomplexobj(actions):
            raise ValueError(f"actions must be real, got complex actions {actions!r}")
        try:
            values = np.asarray(actions, dtype=self.dtype)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"actions must be numeric, got {actions!r}") from exc
        if values.shape != (num_envs, *self.shape):
            raise ValueError(
                f"actions must have shape {(num_envs, *self.shape)}, got shape {values.shape}"
            )
        return values

    def _encode(self, block: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Time-major actions ``(T, n, *shape)`` as ``(x (T, n, D), codes)`` for ragged_scores."""
        t, n = block.shape[:2]
        if self.n_discrete is None:
            if self.to_env is not None:
                block = self.to_env(block)
            return block.reshape(t, n, -1), None
        return np.eye(self.n_discrete)[block - self.first_action], block.reshape(t, n, 1)

    def score_whole(self, block: np.ndarray) -> dict[str, np.ndarray]:
        """Score equal-length episodes stored whole, ``(T, n, *shape)``: (n,) arrays, no "l".

        The common case (one episode, or every sub-env ending together); ``block`` holds at
        least the episodes' first ``window`` steps.
        """
        if self.window is not None:
            block = block[: self.window]
        x, codes = self._encode(block)
        return ragged_scores(
            x, self.dt or 1.0, codes=codes, hf_cutoff=self.hf_cutoff, which=self.scores
        )

    def score_ragged(
        self, buffer: np.ndarray, envs: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Score the episodes of columns ``envs`` of a time-major ``buffer`` (no "l").

        Episode ``j`` is the first ``min(lengths[j], window)`` rows from ``starts[j]`` of column
        ``envs[j]`` (which the buffer must hold). Chunks of :data:`SCORE_CHUNK` episodes are
        scored per call; an equal-start chunk is one slice, others use ragged_scores's masks.
        """
        scored = np.minimum(lengths, self.window) if self.window is not None else lengths
        every_column = envs.size == buffer.shape[1]
        parts: dict[str, list[np.ndarray]] = {}
        for c0 in range(0, envs.size, SCORE_CHUNK):
            c1 = min(c0 + SCORE_CHUNK, envs.size)
            st, sc = starts[c0:c1], scored[c0:c1]
            first = int(st.min())
            same_start = bool((st == first).all())
            end = int((st + sc).max())
            block = buffer[first:end, c0:c1] if every_column else buffer[first:end, envs[c0:c1]]
            x, codes = self._encode(block)
            whole = same_start and bool((sc == sc[0]).all())
            offset, length = (None, None) if whole else (st - first, sc)
            part = ragged_scores(
                x, self.dt or 1.0, offset, length, codes=codes, hf_cutoff=self.hf_cutoff,
                which=self.scores,
            )
            for key, value in part.items():
                parts.setdefault(key, []).append(value)
        return {key: np.concatenate(values) for key, values in parts.items()}

    def record(self, scores: dict[str, np.ndarray]) -> None:
        """Append finished episodes' scores ((n,) arrays, with "l") to :attr:`score_queues`."""
        for key in self.keys:
            self.score_queues[key].extend(np.asarray(scores[key]).tolist())
        self.episode_count += len(scores["l"])
