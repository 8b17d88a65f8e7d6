"""Vector LowPassFilterAction: a first-order low-pass filter per sub-env, any autoreset mode."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from smoothgym import validation
from smoothgym.wrappers.action_filter import filter_spaces
from smoothgym.wrappers.vector.utils import autoreset_mode

__all__ = ["LowPassFilterAction"]


class LowPassFilterAction(VectorWrapper, RecordConstructorArgs):
    """Execute ``a_exec_t = beta * a_t + (1 - beta) * a_exec_{t-1}`` in every sub-env.

    The vector counterpart of :class:`smoothgym.wrappers.LowPassFilterAction` (same arguments;
    episode by episode the same executed actions and observations). Each sub-env's filter
    restarts from ``initial`` when its episode starts:

    - with ``AutoresetMode.NEXT_STEP`` the step after an episode's end is a reset step: the env
      ignores the action, the filter is reset and ``initial`` is sent;
    - with ``SAME_STEP`` the episode's last filter state is appended to its final observation
      in ``info["final_obs"]`` and the new episode's observation carries ``initial``;
    - with ``DISABLED``, ``reset(options={"reset_mask": m})`` resets the masked filters.

    ``info["executed_action"]`` holds the ``(num_envs, action_dim)`` executed actions (mask
    ``info["_executed_action"]``, False on NEXT_STEP reset steps). Actions of the wrong shape,
    complex or not finite raise ValueError before the env steps; the filter states only advance
    on a step that happened.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from smoothgym.wrappers.vector import LowPassFilterAction
        >>> envs = LowPassFilterAction(gym.make_vec("Pendulum-v1", num_envs=2), beta=0.5)
        >>> obs, _ = envs.reset(seed=0)
        >>> obs.shape  # cos, sin, angular velocity, filter state
        (2, 4)
        >>> _, _, _, _, info = envs.step(np.array([[2.0], [-1.0]], dtype=np.float32))
        >>> info["executed_action"]
        array([[ 1. ],
               [-0.5]], dtype=float32)
    """

    def __init__(
        self, env: VectorEnv, beta: float = 0.5, initial: Any = "center", observe: bool = True
    ) -> None:
        recorded = initial.tolist() if isinstance(initial, np.ndarray) else initial
        RecordConstructorArgs.__init__(self, beta=beta, initial=recorded, observe=observe)
        VectorWrapper.__init__(self, env)
        self.beta = validation.real_in_half_open_interval(beta, "beta", 0.0, 1.0)
        self.observe = bool(observe)
        self.initial, self.single_observation_space = filter_spaces(
            env.single_observation_space, env.single_action_space, initial, self.observe
        )
        if self.observe:
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._next_step = autoreset_mode(env) == AutoresetMode.NEXT_STEP
        self._dtype = env.single_action_space.dtype
        self.state = np.tile(self.initial, (self.num_envs, 1))
        self._prev_done = np.zeros(self.num_envs, dtype=bool)

    def _observation(self, obs: Any) -> Any:
        if not self.observe:
            return obs
        dtype = self.single_observation_space.dtype
        return np.concatenate([np.asarray(obs, dtype=dtype), self.state.astype(dtype)], axis=1)

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the filters (only the masked ones with ``options["reset_mask"]``)."""
        mask = None if options is None else options.get("reset_mask")  # read before the env
        obs, info = self.env.reset(seed=seed, options=options)
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.state[rows] = self.initial
        self._prev_done[rows] = False
        return self._observation(obs), info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter the actions, execute them, and return the observations with the new states.

        Bad actions raise ValueError before the env steps; the states are kept if it raises.
        """
        a = validation.check_action(actions, self.state.shape)
        state = self.beta * a + (1.0 - self.beta) * self.state
        used = ~self._prev_done
        state[~used] = self.initial  # NEXT_STEP reset step: the filter restarts
        executed = state.astype(self._dtype)
        obs, rewards, terminations, truncations, infos = self.env.step(executed)
        self.state = state
        done = np.logical_or(terminations, truncations)
        if self._next_step:
            self._prev_done = done
        elif done.any():
            final = infos.get("final_obs")
            if self.observe and final is not None:
                mask = np.asarray(infos.get("_final_obs", done), dtype=bool)
                dtype = self.single_observation_space.dtype
                appended = np.empty(self.num_envs, dtype=object)
                appended[:] = list(final)
                for i in np.flatnonzero(mask):
                    appended[i] = np.concatenate(
                        [np.asarray(final[i], dtype=dtype), self.state[i].astype(dtype)]
                    )
                infos["final_obs"] = appended
            self.state[done] = self.initial
        infos["executed_action"] = executed
        infos["_executed_action"] = used
        return self._observation(obs), rewards, terminations, truncations, infos
