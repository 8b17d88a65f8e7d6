"""Vector ActionRatePenalty: the action-rate reward penalty per sub-env, any autoreset mode."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from smoothgym import validation
from smoothgym.wrappers.action_penalty import check_box
from smoothgym.wrappers.vector.utils import autoreset_mode

__all__ = ["ActionRatePenalty"]


class ActionRatePenalty(VectorWrapper, RecordConstructorArgs):
    """Subtract ``alpha * ||a_t - a_{t-1}||_2`` from each sub-env's reward within its episodes.

    The vector counterpart of :class:`smoothgym.wrappers.ActionRatePenalty`, episode by episode
    the same rewards:

    - the first step of an episode is not penalised (there is no previous action);
    - with ``AutoresetMode.NEXT_STEP`` (Gymnasium's default) the step after an episode's end is
      a reset step whose action the env ignores: it is neither penalised nor remembered, and
      the next episode starts after it;
    - with ``SAME_STEP`` the step after an end is already the next episode's first step;
    - with ``DISABLED``, ``reset(options={"reset_mask": m})`` starts over the masked sub-envs.

    ``info["action_penalty"]`` is the ``(num_envs,)`` array of amounts subtracted, with the
    mask ``info["_action_penalty"]`` (False on NEXT_STEP reset steps). Actions of the wrong
    shape, complex or not finite raise ValueError before the env steps.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from smoothgym.wrappers.vector import ActionRatePenalty
        >>> envs = ActionRatePenalty(gym.make_vec("Pendulum-v1", num_envs=2), alpha=1.0)
        >>> _ = envs.reset(seed=0)
        >>> _ = envs.step(np.zeros((2, 1), dtype=np.float32))
        >>> _, _, _, _, info = envs.step(np.array([[1.0], [-0.5]], dtype=np.float32))
        >>> info["action_penalty"]
        array([1. , 0.5])
    """

    def __init__(self, env: VectorEnv, alpha: float = 0.1) -> None:
        RecordConstructorArgs.__init__(self, alpha=alpha)
        VectorWrapper.__init__(self, env)
        self.alpha = validation.nonnegative_real(alpha, "alpha")
        space = check_box(env.single_action_space, "ActionRatePenalty")
        self._next_step = autoreset_mode(env) == AutoresetMode.NEXT_STEP
        n = self.num_envs
        self._shape = (n, *space.shape)
        self._prev = np.zeros((n, int(np.prod(space.shape))), dtype=np.float64)
        self._has_prev = np.zeros(n, dtype=bool)
        self._prev_done = np.zeros(n, dtype=bool)

    def reset(
        self, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset; with ``options["reset_mask"]`` only the masked sub-envs forget their action."""
        mask = None if options is None else options.get("reset_mask")  # read before the env
        obs, info = self.env.reset(seed=seed, options=options)
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self._has_prev[rows] = False
        self._prev_done[rows] = False
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step all sub-envs and subtract each one's penalty on its change of action.

        Bad actions raise ValueError before the env steps; the previous actions are kept.
        """
        current = validation.check_action(actions, self._shape).reshape(self.num_envs, -1)
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        used = ~self._prev_done  # NEXT_STEP reset steps: the action was ignored
        penalty = self.alpha * np.linalg.norm(current - self._prev, axis=1)
        penalty[~(used & self._has_prev)] = 0.0
        self._prev[used] = current[used]
        self._has_prev = used.copy()
        done = np.logical_or(terminations, truncations)
        if self._next_step:
            self._prev_done = done
        else:
            self._has_prev[done] = False
        infos["action_penalty"] = penalty
        infos["_action_penalty"] = used
        rewards = np.asarray(rewards)
        return obs, (rewards - penalty).astype(rewards.dtype), terminations, truncations, infos
