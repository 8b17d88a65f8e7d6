"""Let the agent act in [-1, 1]^n whatever the env's action bounds are."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ObsType
from gymnasium.utils import RecordConstructorArgs
from gymnasium.wrappers import RescaleAction
from gymnasium.wrappers.utils import rescale_box

from smoothgym import validation

__all__ = ["ActionBounds", "check_action_bounds_args"]


def check_action_bounds_args(action_space: spaces.Space, mode: str, tanh_saturation: float) -> None:
    """Validate ActionBounds's arguments (shared with the vector version)."""
    if mode not in ("clip", "tanh"):
        raise ValueError(f"mode must be 'clip' or 'tanh', got {mode!r}")
    if not isinstance(action_space, spaces.Box):
        raise TypeError(f"ActionBounds needs a Box action space, got {action_space}")
    if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
        raise ValueError(
            f"ActionBounds needs finite action bounds, got low={action_space.low}, "
            f"high={action_space.high}"
        )
    if not np.issubdtype(action_space.dtype, np.floating):
        raise TypeError(f"ActionBounds needs a floating-point Box, got dtype {action_space.dtype}")
    validation.real_in_open_interval(tanh_saturation, "tanh_saturation", 0.0, 1.0)


class ActionBounds(gym.Wrapper[ObsType, np.ndarray, ObsType, np.ndarray], RecordConstructorArgs):
    """The agent acts in [-1, 1]^n; the env receives the affine image in its own bounds.

    Built on Gymnasium's :class:`~gymnasium.wrappers.RescaleAction` (which maps [-1, 1] onto the
    env's ``[low, high]``); this wrapper decides what happens to out-of-range input first:

    - ``mode="clip"``: ``a = clip(a, -1, 1)`` (as :class:`~gymnasium.wrappers.ClipAction`);
      a step is *saturated* when some component was outside [-1, 1] (it got clipped).
    - ``mode="tanh"``: ``a = tanh(a)`` (squashing; any real input is valid); a step is
      saturated when some ``|tanh(a_i)| > tanh_saturation`` (default 0.99, ``|a_i| > 2.65``).

    ``info["action_saturated"]`` (bool, this step) and ``info["saturated_steps"]`` (int, this
    episode so far) report saturation. The action space is ``Box(-1, 1, shape, dtype)``.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import ActionBounds
        >>> env = ActionBounds(gym.make("SmoothGym/DoubleIntegrator-v0"))  # env force in [-5, 5]
        >>> env.action_space
        Box(-1.0, 1.0, (1,), float32)
        >>> _ = env.reset(seed=0)
        >>> *_, info = env.step(np.array([1.5], np.float32))  # clipped to 1, i.e. a force of 5
        >>> info["action_saturated"], info["saturated_steps"]
        (True, 1)
    """

    def __init__(
        self, env: gym.Env[ObsType, Any], mode: str = "clip", tanh_saturation: float = 0.99
    ) -> None:
        RecordConstructorArgs.__init__(self, mode=mode, tanh_saturation=tanh_saturation)
        check_action_bounds_args(env.action_space, mode, tanh_saturation)
        # Scalars of the space's dtype: no precision warning, and the recorded kwargs compare
        # cleanly when gym.make re-creates the env from its spec (arrays would not).
        one = np.dtype(env.action_space.dtype).type(1.0)
        gym.Wrapper.__init__(self, RescaleAction(env, -one, one))
        unit = np.ones(env.action_space.shape, dtype=env.action_space.dtype)
        self._unit_to_env = rescale_box(env.action_space, -unit, unit)[2]
        self.mode = mode
        self.tanh_saturation = float(tanh_saturation)
        self.saturated_steps = 0

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        """The env's actions for agent actions ``(..., *shape)``: clipped or squashed, rescaled.

        What :meth:`step` sends to the env, for many steps at once (RecordActionFluctuation
        scores episodes in the env's units with it).
        """
        a = np.clip(actions, -1.0, 1.0) if self.mode == "clip" else np.tanh(actions)
        return self._unit_to_env(a)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and the episode's saturation count."""
        obs_info = self.env.reset(seed=seed, options=options)
        self.saturated_steps = 0
        return obs_info

    def step(self, action: np.ndarray) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Squash or clip ``action`` into [-1, 1], rescale it to the env's bounds and step."""
        a = validation.real_array(action, "action", self.action_space.dtype)
        if self.mode == "clip":
            saturated = bool(np.any(np.abs(a) > 1.0))
            a = np.clip(a, -1.0, 1.0)
        else:
            a = np.tanh(a)
            saturated = bool(np.any(np.abs(a) > self.tanh_saturation))
        obs, reward, terminated, truncated, info = self.env.step(a)
        self.saturated_steps += saturated  # only for a step that happened
        info["action_saturated"] = saturated
        info["saturated_steps"] = self.saturated_steps
        return obs, reward, terminated, truncated, info
