"""The wrapper that makes another library's env one of the paper's setups."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym import validation
from smoothgym.noise import NoiseLike, NoiseSpec

__all__ = ["PaperSetup"]


class PaperSetup(gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs):
    """The paper's settings of an env that SmoothGym does not define, as SmoothGym's envs have.

    SmoothGym's own env classes declare the paper's observation-noise level
    (``paper_obs_noise``) and the steps the paper scored per episode (``scoring_window``) as
    class attributes. The DMControl setups (Shimmy's envs, paper section 4.3) and the Humanoid
    setup (Gymnasium's, section 4.4) carry them on this wrapper instead, so nothing is set on
    the other library's env; ``ObservationNoise(env, "paper")`` and
    ``RecordActionFluctuation(env)`` (``window="auto"``) find them through the wrappers
    (:func:`smoothgym.attributes.env_attr`, like ``env.get_wrapper_attr``).

    It also checks every Box action as SmoothGym's envs do
    (:func:`smoothgym.validation.check_action`): NaN, an infinite value, None or a wrong shape
    raise ValueError before the env below sees the action (physics engines accept NaN
    silently or fail after corrupting their state). Valid actions are passed on unchanged.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> from smoothgym.setups import PaperSetup
        >>> env = PaperSetup(gym.make("Pendulum-v1"), paper_obs_noise=[0.01, 0.01, 0.1])
        >>> env.paper_obs_noise, env.scoring_window
        ((0.01, 0.01, 0.1), None)
        >>> _ = env.reset(seed=0)
        >>> env.step(np.array([np.nan], np.float32))
        Traceback (most recent call last):
        ...
        ValueError: action must be finite, got [nan]

    Args:
        env: the env (a floating-point Box observation space when ``paper_obs_noise`` has one
            value per dimension).
        paper_obs_noise: the paper's sigma of U(-sigma, sigma) observation noise: one number or
            one per observation dimension (0 where the paper added none).
        scoring_window: the steps of each episode the paper scored for the fluctuation ratio
            (None: every step).
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        paper_obs_noise: NoiseLike,
        scoring_window: int | None = None,
    ) -> None:
        noise = NoiseSpec(paper_obs_noise, "paper_obs_noise")
        if noise.is_paper:
            raise ValueError("paper_obs_noise must be the paper's level itself, got 'paper'")
        RecordConstructorArgs.__init__(
            self, paper_obs_noise=noise.value, scoring_window=scoring_window
        )
        gym.Wrapper.__init__(self, env)
        sigma = noise.value
        value: float | tuple[float, ...]
        if isinstance(sigma, list):  # one value per dimension: check the count now
            noise.per_dimension(env.observation_space.shape, "paper_obs_noise")
            value = tuple(np.ravel(sigma).tolist())
        else:
            value = float(sigma)  # type: ignore[arg-type]
        #: The paper's observation-noise level: a float or one float per dimension.
        self.paper_obs_noise = value
        #: The steps of each episode the paper scored (None: every step).
        self.scoring_window = validation.optional_positive_int(scoring_window, "scoring_window")
        box = env.action_space if isinstance(env.action_space, spaces.Box) else None
        self._action_shape = None if box is None else box.shape

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Check ``action`` (Box action spaces) and step the env with it, unchanged."""
        if self._action_shape is not None:
            validation.check_action(action, self._action_shape)
        return self.env.step(action)
