"""Vector RecordActionFluctuation: per-sub-env episode smoothness under every autoreset mode."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from smoothgym.wrappers._common import (
    ScoreQueues,
    action_recorder_spec,
    autoreset_mode,
    check_buffer_length,
    score_block,
)

__all__ = ["RecordActionFluctuation"]

_DEFAULT_CAPACITY = 256


class RecordActionFluctuation(VectorWrapper, RecordConstructorArgs, ScoreQueues):
    """Per-episode action-smoothness scores of every sub-env of a vector env.

    The vector counterpart of :class:`smoothgym.wrappers.RecordActionFluctuation`, modelled on
    gymnasium's vector ``RecordEpisodeStatistics``:

    - with ``AutoresetMode.NEXT_STEP`` the step after an episode's end is a reset step whose
      action the env ignores: it is not recorded, and the next episode starts after it;
    - with ``SAME_STEP`` (and ``DISABLED``, where ``reset(options={"reset_mask": m})`` restarts
      the masked sub-envs) the step after an end belongs to the next episode;

    so no difference is ever taken across an episode boundary, and each episode's scores equal
    the single-env wrapper's on the same actions. On a step where some sub-envs end,
    ``info[info_key]`` holds arrays of shape ``(num_envs,)`` (the keys of ``scores``, "hf" with
    hf_cutoff, and "l"), valid where ``info["_" + info_key]`` is True (0 elsewhere); each
    finished episode's scores are appended to :attr:`score_queues` in sub-env order. Arguments
    are those of the single-env wrapper.

    Per step the actions are copied as one row into a time-major buffer ``(capacity, num_envs,
    *action_shape)`` (one contiguous copy, no allocation); the episodes that end on a step are
    scored together from it (:func:`smoothgym.metrics.ragged_scores`: one pass for the
    difference scores, one FFT call per distinct episode length for "sm"). The buffer is
    compacted (or doubled) only when full; it starts with ``max_episode_steps + 2`` rows (from
    the spec or the env) or 256, so its memory is about ``capacity * num_envs * action_dim * 4``
    bytes for float32 actions.
    """

    def __init__(
        self,
        env: VectorEnv,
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
        VectorWrapper.__init__(self, env)
        self._init_scoring(env, dt, window, buffer_length, info_key, hf_cutoff, scores)
        self._next_step = autoreset_mode(env) == AutoresetMode.NEXT_STEP
        self._shape, dtype, self._n_discrete, self._start_index = action_recorder_spec(
            env.single_action_space
        )
        if initial_capacity is None:  # one episode (+ a reset step); grown when needed
            spec = getattr(env, "spec", None)
            steps = spec.max_episode_steps if spec is not None else None
            steps = steps or getattr(env.unwrapped, "max_episode_steps", None)
            initial_capacity = (int(steps) + 2) if steps else _DEFAULT_CAPACITY
        check_buffer_length(initial_capacity)
        n = self.num_envs
        self._buffer = np.zeros((int(initial_capacity), n, *self._shape), dtype=dtype)
        self._k = 0  # next row to write
        self._start = np.zeros(n, dtype=np.int64)  # first row of each sub-env's episode
        self._done = np.zeros(n, dtype=bool)
        self._prev_done = np.zeros(n, dtype=bool)
        self._any_prev_done = False

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset; with ``options["reset_mask"]`` only the masked sub-envs start a new record."""
        mask = None if options is None else options.get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        if mask is None:
            self._k = 0
            self._start[:] = 0
            self._prev_done[:] = False
        else:
            mask = np.asarray(mask, dtype=bool)
            self._start[mask] = self._k
            self._prev_done[mask] = False
        self._any_prev_done = bool(self._prev_done.any())
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step all sub-envs, record the actions and score the episodes that ended."""
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        k = self._k
        if k == self._buffer.shape[0]:
            self._compact()
            k = self._k
        self._buffer[k] = actions
        self._k = k + 1
        if self._any_prev_done:  # NEXT_STEP reset step: that action was ignored by the env
            self._start[self._prev_done] = k + 1
        # count_nonzero is the cheapest "did anything end?" test; the mask is built only then.
        any_done = bool(np.count_nonzero(terminations) or np.count_nonzero(truncations))
        if any_done:
            done = np.logical_or(terminations, truncations, out=self._done)
            if self.info_key in infos or f"_{self.info_key}" in infos:
                raise ValueError(
                    f"info already has the key {self.info_key!r}: pass another info_key"
                )
            infos[self.info_key] = self._finish(np.flatnonzero(done), k)
            infos[f"_{self.info_key}"] = done.copy()
            if self._next_step:
                self._done, self._prev_done = self._prev_done, self._done
            else:
                self._start[done] = k + 1
        self._any_prev_done = any_done and self._next_step
        return obs, rewards, terminations, truncations, infos

    def _compact(self) -> None:
        """Drop rows no running episode needs; double the buffer if that frees < half of it."""
        first = int(self._start.min())
        needed = self._k - first
        cap = self._buffer.shape[0]
        if needed > cap // 2:
            new = np.zeros((2 * cap, *self._buffer.shape[1:]), dtype=self._buffer.dtype)
            new[:needed] = self._buffer[first : self._k]
            self._buffer = new
        elif needed:
            self._buffer[:needed] = self._buffer[first : self._k].copy()
        self._start -= first
        self._k = needed

    def _finish(self, envs: np.ndarray, end: int) -> dict[str, np.ndarray]:
        """Score the episodes of ``envs`` (sub-env indices) that end at buffer row ``end``."""
        scores = score_block(
            self._buffer,
            envs,
            self._start[envs],
            end,
            dt=self.dt or 1.0,  # only "hf" uses it, and then it is set
            window=self.window,
            n_discrete=self._n_discrete,
            first_action=self._start_index,
            hf_cutoff=self.hf_cutoff,
            scores=self.scores,
        )
        out: dict[str, np.ndarray] = {}
        for key, values in scores.items():
            full = np.zeros(self.num_envs, dtype=np.int64 if key == "l" else np.float64)
            full[envs] = values
            out[key] = full
            self.score_queues[key].extend(values.tolist())
        self.episode_count += len(envs)
        return out
