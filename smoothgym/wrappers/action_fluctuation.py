"""Record the actions of each episode and report its smoothness scores when it ends."""

from __future__ import annotations

import sys
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym import validation
from smoothgym.wrappers.action_bounds import ActionBounds
from smoothgym.wrappers.episode_scorer import (
    EpisodeScorer,
    env_units,
    resolve_dt,
    resolve_window,
)

__all__ = ["RecordActionFluctuation"]

_DEFAULT_CAPACITY = 1024


class RecordActionFluctuation(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs
):
    """Score how smooth an episode's actions were, the way RecordEpisodeStatistics scores returns.

    Every action passed to :meth:`step` is checked against the action space (shape, a real
    value, a Discrete code in range: a ValueError before the env steps otherwise) and copied
    into a preallocated buffer (grown by doubling when an episode outlasts it; no allocation per
    step); a step that raises records nothing. On the step that ends the episode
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
    are scored in the env's units, as the paper reports them: outside an
    :class:`~smoothgym.wrappers.ActionBounds` (directly, or through wrappers that leave actions
    unchanged) they are mapped through it at the episode's end (clipped or squashed, rescaled:
    what the env received); ``units="agent"`` scores them as this wrapper receives them.

    Examples:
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
        window: score only the first ``window`` steps of each episode: ``"auto"`` (default)
            the env's ``scoring_window``, the paper's window (500 steps for
            ``SmoothGym/CartpoleSwingup-v0`` and ``SmoothGym/ReacherEasy-v0``, paper section
            4.3; carried by their :class:`~smoothgym.setups.PaperSetup` wrapper and found
            through the wrappers), every step for an env without one; None every step; an int
            that many. Only the scored steps are stored, so the memory of a
            record is bounded by ``window`` however long an episode runs (a continuing task).
        buffer_length: length of :attr:`smoothness_queue`.
        info_key: the info key of the scores.
        hf_cutoff: when given, also report "hf", the energy fraction above this frequency (Hz).
        initial_capacity: first size of the action buffer (default: the spec's
            max_episode_steps, else 1024).
        scores: which scores to compute, from ("fluctuation", "sm", "tv", "d2");
            "fluctuation" is required. The default ("fluctuation", "sm") is the paper's
            fluctuation ratio (eq. 3) and CAPS's Sm; each extra score costs time at every
            episode end.
        units: ``"env"`` (default): score the actions in the env's units, mapped through an
            ActionBounds below this wrapper if there is one; ``"agent"``: as received.
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        dt: float | None = None,
        window: int | str | None = "auto",
        buffer_length: int = 100,
        info_key: str = "smoothness",
        hf_cutoff: float | None = None,
        initial_capacity: int | None = None,
        scores: tuple[str, ...] = ("fluctuation", "sm"),
        units: str = "env",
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
            units=units,
        )
        gym.Wrapper.__init__(self, env)
        if not isinstance(info_key, str) or not info_key:
            raise ValueError(f"info_key must be a non-empty string, got {info_key!r}")
        initial_capacity = validation.optional_positive_int(initial_capacity, "initial_capacity")
        self.info_key = info_key
        #: Validated scoring settings and the queues of the last episodes' scores.
        self.scorer = EpisodeScorer(
            env.action_space,
            dt=resolve_dt(env, dt, required=hf_cutoff is not None),
            window=resolve_window(window, env),
            buffer_length=buffer_length,
            hf_cutoff=hf_cutoff,
            scores=scores,
            to_env=env_units(units, env, ActionBounds, gym.Wrapper, gym.ActionWrapper),
        )
        scorer = self.scorer
        if initial_capacity is None:
            spec_steps = env.spec.max_episode_steps if env.spec is not None else None
            initial_capacity = spec_steps or _DEFAULT_CAPACITY
            if scorer.window is not None:
                initial_capacity = min(initial_capacity, scorer.window)
        # (capacity, 1, *shape): the time-major layout of the vector wrapper's buffer with one
        # column, so that both are scored by the same EpisodeScorer.
        self._buffer = np.zeros((initial_capacity, 1, *scorer.shape), dtype=scorer.dtype)
        self._rows = self._buffer[:, 0]  # per-step writes index one axis only (faster)
        # One-number actions (Box (1,) or (), Discrete) are kept as Python numbers: appending
        # `action.item()` costs less than half a NumPy row write; they fill the buffer at the end.
        self._values: list[float] | None = [] if int(np.prod(scorer.shape)) == 1 else None
        # The fast path's test of a one-number action: its Python type, and a Discrete's codes.
        self._value_type = float if scorer.n_discrete is None else int
        self._codes = (
            None
            if scorer.n_discrete is None
            else range(scorer.first_action, scorer.first_action + scorer.n_discrete)
        )
        #: Steps recorded per episode: the scored ones (all of them without a window).
        self._limit = scorer.window if scorer.window is not None else sys.maxsize
        self._t = 0

    # The scoring settings and queues live in the scorer; these read them as attributes.
    @property
    def window(self) -> int | None:
        """Steps scored per episode (None: all)."""
        return self.scorer.window

    @property
    def dt(self) -> float | None:
        """Sampling period (s): the argument or env.unwrapped.dt; needed only for "hf"."""
        return self.scorer.dt

    @property
    def hf_cutoff(self) -> float | None:
        """Cut-off (Hz) of the "hf" score, or None."""
        return self.scorer.hf_cutoff

    @property
    def scores(self) -> tuple[str, ...]:
        """The scores computed, in canonical order."""
        return self.scorer.scores

    @property
    def episode_count(self) -> int:
        """Episodes scored so far."""
        return self.scorer.episode_count

    @property
    def score_queues(self) -> dict[str, Any]:
        """One deque per score key ("fluctuation", "sm", ..., "l") of the last episodes."""
        return self.scorer.score_queues

    @property
    def smoothness_queue(self) -> list[dict[str, float]]:
        """The last ``buffer_length`` episodes' score dicts, oldest first."""
        return self.scorer.smoothness_queue

    @property
    def fluctuation_queue(self) -> Any:
        """The last ``buffer_length`` episodes' fluctuation ratios (like ``return_queue``)."""
        return self.scorer.score_queues["fluctuation"]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and start a new, empty action record."""
        obs_info = self.env.reset(seed=seed, options=options)
        self._t = 0
        if self._values is not None:
            self._values.clear()
        return obs_info

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Check and record ``action``, step the env and, at an episode's end, report its scores.

        A bad action raises ValueError before the env steps; if the env's step raises, the
        action is not recorded.
        """
        t = self._t
        values = self._values
        record = t < self._limit  # past the window, actions are checked but not stored
        if values is not None:
            try:
                value = action.item()  # a copy, as a Python number
            except AttributeError:  # a Python number (or a list: checked below)
                value = action
            except ValueError:  # an array of the wrong size: checked below
                value = None
            if value.__class__ is not self._value_type or (
                self._codes is not None and value not in self._codes
            ):
                value = self.scorer.check_action(action)
            if record:
                values.append(value)
        else:
            row = action
            if row.__class__ is not np.ndarray or row.shape != self.scorer.shape or (
                row.dtype.kind == "c"
            ):
                row = self.scorer.check_action(row)
            if record:
                try:
                    self._rows[t] = row  # the one copy per step
                except IndexError:  # the episode outlasts the buffer (no check on the fast path)
                    self._grow()
                    self._rows[t] = row
        try:
            result = self.env.step(action)  # kept as one tuple: this runs on every step
        except BaseException:
            if record and values is not None:
                values.pop()
            raise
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
        new = np.zeros((2 * self._buffer.shape[0], *self._buffer.shape[1:]), self._buffer.dtype)
        new[: self._buffer.shape[0]] = self._buffer
        self._buffer = new
        self._rows = new[:, 0]

    def _finish(self) -> dict[str, float]:
        kept = int(min(self._t, self._limit))  # the recorded (scored) steps
        if self._values is not None:
            while kept > self._buffer.shape[0]:
                self._grow()
            self._buffer[:kept].reshape(-1)[:] = self._values
        scores = self.scorer.score_whole(self._buffer[:kept])
        out = {key: float(value[0]) for key, value in scores.items()}
        out["l"] = self._t
        self.scorer.record({key: [value] for key, value in out.items()})
        self._t = 0  # a step after the end without reset starts a fresh record
        if self._values is not None:
            self._values.clear()
        return out
