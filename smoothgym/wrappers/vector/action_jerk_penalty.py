"""Vector ActionJerkPenalty: the second-difference reward penalty per sub-env, any autoreset
mode."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from smoothgym import validation
from smoothgym.wrappers.action_penalty import check_box
from smoothgym.wrappers.vector.utils import autoreset_mode

__all__ = ["ActionJerkPenalty"]


class ActionJerkPenalty(VectorWrapper, RecordConstructorArgs):
    """Subtract ``alpha * ||a_t - 2 a_{t-1} + a_{t-2}||_2`` from each sub-env's reward within its
    episodes.

    The vector counterpart of :class:`smoothgym.wrappers.ActionJerkPenalty`, episode by episode
    the same rewards: the first two steps of an episode are not penalised; with
    ``AutoresetMode.NEXT_STEP`` the reset step after an episode's end (whose action the env
    ignores) is neither penalised nor remembered; with ``SAME_STEP`` the step after an end is
    the next episode's first; with ``DISABLED``, ``reset(options={"reset_mask": m})`` starts
    over the masked sub-envs. ``info["action_jerk_penalty"]`` is the ``(num_envs,)`` array of
    amounts subtracted, with the mask ``info["_action_jerk_penalty"]`` (False on NEXT_STEP reset
    steps).

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from smoothgym.wrappers.vector import ActionJerkPenalty
        >>> envs = ActionJerkPenalty(gym.make_vec("Pendulum-v1", num_envs=2), alpha=1.0)
        >>> _ = envs.reset(seed=0)
        >>> for a in ([0.0, 0.0], [1.0, 0.5], [1.0, 1.5]):
        ...     *_, info = envs.step(np.array(a, dtype=np.float32)[:, None])
        >>> info["action_jerk_penalty"]  # |1 - 2 + 0| and |1.5 - 1 + 0|
        array([1. , 0.5])
    """

    def __init__(self, env: VectorEnv, alpha: float = 0.1) -> None:
        RecordConstructorArgs.__init__(self, alpha=alpha)
        VectorWrapper.__init__(self, env)
        self.alpha = validation.nonnegative_real(alpha, "alpha")
        space = check_box(env.single_action_space, "ActionJerkPenalty")
        self._next_step = autoreset_mode(env) == AutoresetMode.NEXT_STEP
        n, d = self.num_envs, int(np.prod(space.shape))
        self._shape = (n, *space.shape)
        self._prev = np.zeros((n, d))  # a_{t-1}
        self._prev2 = np.zeros((n, d))  # a_{t-2}
        self._count = np.zeros(n, dtype=np.int64)  # actions remembered this episode (<= 2)
        self._prev_done = np.zeros(n, dtype=bool)

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset; with ``options["reset_mask"]`` only the masked sub-envs forget their actions."""
        mask = None if options is None else options.get("reset_mask")  # read before the env
        obs, info = self.env.reset(seed=seed, options=options)
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self._count[rows] = 0
        self._prev_done[rows] = False
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step all sub-envs and subtract each one's penalty on its second difference."""
        current = validation.check_action(actions, self._shape).reshape(self.num_envs, -1)
        current = current.astype(np.float64)
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        used = ~self._prev_done  # NEXT_STEP reset steps: the action was ignored
        penalty = self.alpha * np.linalg.norm(current - 2.0 * self._prev + self._prev2, axis=1)
        penalty[~(used & (self._count >= 2))] = 0.0
        self._prev2[used] = self._prev[used]
        self._prev[used] = current[used]
        self._count = np.where(used, np.minimum(self._count + 1, 2), 0)
        done = np.logical_or(terminations, truncations)
        if self._next_step:
            self._prev_done = done
        else:
            self._count[done] = 0
        infos["action_jerk_penalty"] = penalty
        infos["_action_jerk_penalty"] = used
        rewards = np.asarray(rewards)
        return obs, (rewards - penalty).astype(rewards.dtype), terminations, truncations, infos
