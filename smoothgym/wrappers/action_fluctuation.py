"""Record the actions of each episode and report its smoothness scores when it ends."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym.wrappers._common import (
    ScoreQueues,
    action_recorder_spec,
    check_buffer_length,
    score_column,
)

__all__ = ["RecordActionFluctuation"]

_DEFAULT_CAPACITY = 1024


class RecordActionFluctuation(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs, ScoreQueues
):
    """Score how smooth an episode's actions were, the way RecordEpisodeStatistics scores returns.

    Every action passed to :meth:`step` is copied into a preallocated buffer (grown by doubling
    when an episode outlasts it; no allocation per step). On the step that ends the episode
    (``terminated or truncated``) the scores of that episode are put in ``info[info_key]``
    (default ``"smoothness"``, which never collides with RecordEpisodeStatistics's
    ``"episode"``)::

        info["smoothness"] = {
            "fluctuation": ...,  # paper eq. 3 (Box), or the change fraction (Discrete)
            "sm": ...,           # CAPS Sm (independent of dt with FFT-bin frequencies)
            "tv": ...,           # only with "tv" in scores: total variation
            "d2": ...,           # only with "d2" in scores: mean second-difference norm
            "hf": ...,           # only with hf_cutoff: energy fraction above hf_cutoff Hz
            "l": ...,            # episode length (all steps, also beyond `window`)
        }

    and appended to :attr:`score_queues` (one deque per key, the last ``buffer_length``
    episodes; :attr:`smoothness_queue` lists them as dicts). Scores are those of
    :func:`smoothgym.metrics.smoothness_scores` on the recorded actions (float32 actions are
    differenced in float32, sums accumulate in float64). The actions
    scored are the ones this wrapper receives: put it outside ActionBounds to score the agent's
    [-1, 1] actions, inside to score the env's.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import RecordActionFluctuation
        >>> env = gym.make("SmoothGym/DoubleIntegrator-v0", max_episode_steps=4)
        >>> env = RecordActionFluctuation(env)
        >>> _ = env.reset(seed=0)
        >>> for a in (1.0, 0.5, 0.5, -1.0):
        ...     obs, reward, terminated, truncated, info = env.step(np.array([a], np.float32))
        >>> truncated, info["smoothness"]["fluctuation"], info["smoothness"]["l"]
        (True, 0.6666666666666666, 4)

    Args:
        env: the environment (Box or Discrete action space).
        dt: sampling period in seconds; default ``env.unwrapped.dt``. Only "hf" needs it (its
            cut-off is in Hz): with ``hf_cutoff`` and no dt this raises ValueError (no guess
            from ``render_fps``). "sm" uses FFT-bin frequencies, which makes it independent of
            dt, so any env works without one.
        window: score only the first ``window`` steps of each episode (None: all).
        buffer_length: length of :attr:`smoothness_queue`.
        info_key: the info key of the scores.
        hf_cutoff: when given, also report "hf", the energy fraction above this frequency (Hz).
        initial_capacity: first size of the action buffer (default: the spec's
            max_episode_steps, else 1024).
        scores: which scores to compute, from ("fluctuation", "sm", "tv", "d2");
            "fluctuation" is required. The default ("fluctuation", "sm") is the issue's minimum;
            each extra score costs time at every episode end.
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        dt: float | None = None,
        window: int | None = None,
        buffer_length: int = 100,
        info_key: str = "smoothness",
        hf_cutoff: float | None = None,
        initial_capacity: int | None = None,
        scores: tuple[str, ...] = ("fluctuation", "sm"),
    ) -> None:
        RecordConstructorArgs.__init__(
            self,
            dt=dt,
            window=window,
            buffer_length=buffer_length,
            info_key=info_key,
            hf_cutoff=hf_cutoff,
            initial_capacity=initial_capacity,
            scores=scores,
        )
        gym.Wrapper.__init__(self, env)
        self._init_scoring(env, dt, window, buffer_length, info_key, hf_cutoff, scores)
        self._shape, dtype, self._n_discrete, self._start = action_recorder_spec(env.action_space)
        if initial_capacity is None:
            spec_steps = env.spec.max_episode_steps if env.spec is not None else None
            initial_capacity = spec_steps or _DEFAULT_CAPACITY
        check_buffer_length(initial_capacity)
        # (capacity, 1, *shape): the layout of the vector wrapper's buffer with one column, so
        # both score episodes with the same code (smoothgym.wrappers._common.score_block).
        self._buffer = np.zeros((int(initial_capacity), 1, *self._shape), dtype=dtype)
        self._rows = self._buffer[:, 0]  # per-step writes index one axis only (faster)
        # One-number actions (Box (1,) or (), Discrete) are kept as Python numbers: appending
        # `action.item()` costs less than half a NumPy row write; they fill the buffer at the end.
        self._values: list[float] | None = [] if int(np.prod(self._shape)) == 1 else None
        self._t = 0

    @property
    def episode_actions(self) -> np.ndarray:
        """A copy of the actions recorded so far in the current episode, shape (t, *shape)."""
        return self._recorded()[:, 0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and start a new, empty action record."""
        self._t = 0
        if self._values is not None:
            self._values.clear()
        return self.env.reset(seed=seed, options=options)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env, record ``action`` and, at an episode's end, report its scores."""
        result = self.env.step(action)  # kept as one tuple: this runs on every step
        t = self._t
        if self._values is not None:
            try:
                self._values.append(action.item())  # a copy, as a Python number
            except AttributeError:  # a Python number or a list
                self._values.append(np.asarray(action).item())
        else:
            try:
                self._rows[t] = action  # the one copy per step
            except IndexError:  # the episode outlasts the buffer (no check on the fast path)
                self._grow()
                self._rows[t] = action
        self._t = t + 1
        if result[2] or result[3]:
            info = result[4]
            if self.info_key in info:
                raise ValueError(
                    f"info already has the key {self.info_key!r}: pass another info_key"
                )
            info[self.info_key] = self._finish()
        return result

    def _grow(self) -> None:
        kept = min(self._t, self._buffer.shape[0])
        new = np.zeros((2 * self._buffer.shape[0], 1, *self._shape), dtype=self._buffer.dtype)
        new[:kept] = self._buffer[:kept]
        self._buffer = new
        self._rows = new[:, 0]

    def _recorded(self) -> np.ndarray:
        """The current episode's actions, ``(t, 1, *shape)``."""
        if self._values is None:
            return self._buffer[: self._t]
        while self._t > self._buffer.shape[0]:
            self._grow()
        block = self._buffer[: self._t]
        block.reshape(-1)[:] = self._values
        return block

    def _finish(self) -> dict[str, float]:
        scores = score_column(
            self._recorded(),
            dt=self.dt or 1.0,  # only "hf" uses it, and then it is set
            window=self.window,
            n_discrete=self._n_discrete,
            first_action=self._start,
            hf_cutoff=self.hf_cutoff,
            scores=self.scores,
        )
        out = {key: float(value[0]) for key, value in scores.items()}
        out["l"] = self._t
        for key, value in out.items():
            self.score_queues[key].append(value)
        self.episode_count += 1
        self._t = 0  # a step after the end without reset starts a fresh record
        if self._values is not None:
            self._values.clear()
        return out
