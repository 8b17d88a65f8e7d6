"""A reward penalty on the change of action between consecutive steps (an action-rate penalty)."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym import validation

__all__ = ["ActionRatePenalty"]


def check_box(space: spaces.Space, who: str) -> spaces.Box:
    """``space`` itself, TypeError naming ``who`` unless it is a Box (shared with the vector
    version)."""
    if not isinstance(space, spaces.Box):
        raise TypeError(f"{who} needs a Box action space, got {type(space).__name__} {space}")
    return space


class ActionRatePenalty(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs
):
    """Subtract ``alpha * ||a_t - a_{t-1}||_2`` from every reward after an episode's first step.

    The reward-penalty baseline of the LipsNet paper (appendix I, table 16, alpha 0.01 / 0.1 /
    1): the agent is paid less for changing its action. The paper prints the penalty with a
    ``+``; a penalty is subtracted. The first step of an episode has no previous action and is
    not penalised; ``reset`` forgets the previous action, so no difference is ever taken across
    an episode boundary. ``info["action_penalty"]`` holds the amount subtracted on that step
    (0.0 on the first step) so that the true reward can be recovered as
    ``reward + info["action_penalty"]``. An action of the wrong shape, complex or not finite
    raises ValueError before the env steps (it would corrupt the penalty).

    The distance is measured in the units of the actions this wrapper receives: put it outside
    ``RescaleAction(-1, 1)`` for a penalty in normalised units, inside for the env's own units.
    Note that the penalty makes the reward depend on the previous action, which the observation
    does not contain: the task is no longer Markov in the observation (the paper's caveat).

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import ActionRatePenalty
        >>> env = ActionRatePenalty(gym.make("SmoothGym/DoubleIntegrator-v0"), alpha=0.1)
        >>> _ = env.reset(seed=0)
        >>> _, r0, *_, info0 = env.step(np.array([1.0], dtype=np.float32))
        >>> info0["action_penalty"]
        0.0
        >>> _, r1, *_, info1 = env.step(np.array([-2.0], dtype=np.float32))
        >>> round(info1["action_penalty"], 6)  # 0.1 * |-2 - 1|
        0.3

    Args:
        env: an env with a Box action space.
        alpha: the penalty coefficient (>= 0; 0 leaves the rewards unchanged).
    """

    def __init__(self, env: gym.Env[ObsType, ActType], alpha: float = 0.1) -> None:
        RecordConstructorArgs.__init__(self, alpha=alpha)
        gym.Wrapper.__init__(self, env)
        self.alpha = validation.nonnegative_real(alpha, "alpha")
        check_box(env.action_space, "ActionRatePenalty")
        self._prev: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and forget the previous action."""
        self._prev = None
        return self.env.reset(seed=seed, options=options)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and subtract the penalty on the change from the previous action.

        A bad action raises ValueError before the env steps; the previous action is kept.
        """
        current = validation.check_action(action, self.action_space.shape).reshape(-1)
        obs, reward, terminated, truncated, info = self.env.step(action)
        penalty = 0.0
        if self._prev is not None:
            diff = current - self._prev
            penalty = self.alpha * math.sqrt(float(diff @ diff))
        self._prev = current
        info["action_penalty"] = penalty
        return obs, float(reward) - penalty, terminated, truncated, info
