"""A reward penalty on the second difference of the actions (a jerk penalty)."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym import validation
from smoothgym.wrappers.action_penalty import check_box

__all__ = ["ActionJerkPenalty"]


class ActionJerkPenalty(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs
):
    """Subtract ``alpha * ||a_t - 2 a_{t-1} + a_{t-2}||_2`` from every reward from an episode's
    third step on.

    The second-order twin of :class:`smoothgym.wrappers.ActionRatePenalty`: where the
    action-rate penalty pays for every change of action, this one pays only for changes of the
    change (``Delta a_t - Delta a_{t-1}``, the discrete second derivative, the actuator's jerk
    for a force command), so a steady ramp is free and a zigzag is not, as in the
    second-order action-smoothness rewards of legged-locomotion training (and Grad-CAPS's
    loss, Lee et al. 2024). The first two steps of an episode have no second difference and are
    not penalised; ``reset`` forgets the previous actions. ``info["action_jerk_penalty"]`` holds
    the amount subtracted (0.0 on the first two steps), so the true reward is
    ``reward + info["action_jerk_penalty"]``. Actions of the wrong shape, complex or not finite
    raise ValueError before the env steps. Distances are in the units of the actions this
    wrapper receives; the reward then depends on the last two actions, which the observation
    does not hold (as with the action-rate penalty).

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import ActionJerkPenalty
        >>> env = ActionJerkPenalty(gym.make("SmoothGym/DoubleIntegrator-v0"), alpha=0.1)
        >>> _ = env.reset(seed=0)
        >>> for a in (0.0, 1.0, 3.0):
        ...     *_, info = env.step(np.array([a], dtype=np.float32))
        >>> round(info["action_jerk_penalty"], 6)  # 0.1 * |3 - 2 * 1 + 0|
        0.1

    Args:
        env: an env with a Box action space.
        alpha: the penalty coefficient (>= 0; 0 leaves the rewards unchanged).
    """

    def __init__(self, env: gym.Env[ObsType, ActType], alpha: float = 0.1) -> None:
        RecordConstructorArgs.__init__(self, alpha=alpha)
        gym.Wrapper.__init__(self, env)
        self.alpha = validation.nonnegative_real(alpha, "alpha")
        check_box(env.action_space, "ActionJerkPenalty")
        self._history: list[np.ndarray] = []  # the last two actions, oldest first

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and forget the previous actions."""
        self._history = []
        return self.env.reset(seed=seed, options=options)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and subtract the penalty on the second difference of the actions."""
        current = validation.check_action(action, self.action_space.shape).reshape(-1)
        obs, reward, terminated, truncated, info = self.env.step(action)
        penalty = 0.0
        if len(self._history) == 2:
            second = current - 2.0 * self._history[1] + self._history[0]
            penalty = self.alpha * math.sqrt(float(second @ second))
        self._history = [*self._history[-1:], current]
        info["action_jerk_penalty"] = penalty
        return obs, float(reward) - penalty, terminated, truncated, info
