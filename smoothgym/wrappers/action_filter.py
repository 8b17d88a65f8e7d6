"""A first-order low-pass filter (exponential moving average) on the executed action."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import ActType, ObsType
from gymnasium.utils import RecordConstructorArgs

from smoothgym import validation

__all__ = ["LowPassFilterAction"]


def filter_spaces(
    observation_space: spaces.Space, action_space: spaces.Space, initial: Any, observe: bool
) -> tuple[np.ndarray, spaces.Space]:
    """Validate the spaces and ``initial``; return (initial filter state, observation space
    with the state). Shared with the vector version."""
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise TypeError(f"LowPassFilterAction needs a 1-D Box action space, got {action_space}")
    if isinstance(initial, str):
        if initial != "center":
            raise ValueError(f"initial must be 'center' or an action, got {initial!r}")
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        finite = np.isfinite(low) & np.isfinite(high)
        state = (np.where(finite, low, 0.0) + np.where(finite, high, 0.0)) / 2
    else:  # a copy: the caller's array is not made read-only below
        state = validation.finite_array(initial, "initial", action_space.shape).copy()
    state.setflags(write=False)
    if not observe:
        return state, observation_space
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise TypeError(
            "LowPassFilterAction(observe=True) appends the filter state to a 1-D Box "
            f"observation, got {observation_space}: flatten it first "
            "(gymnasium.wrappers.FlattenObservation) or pass observe=False"
        )
    dtype = observation_space.dtype
    space = spaces.Box(
        low=np.concatenate([observation_space.low, action_space.low]).astype(dtype),
        high=np.concatenate([observation_space.high, action_space.high]).astype(dtype),
        dtype=dtype,
    )
    return state, space


class LowPassFilterAction(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], RecordConstructorArgs
):
    """Execute ``a_exec_t = beta * a_t + (1 - beta) * a_exec_{t-1}`` instead of the agent's action.

    A first-order low-pass filter (an exponential moving average) between the agent and the
    env, the classic way to smooth a controller's output. ``beta = 1`` executes the agent's
    action; smaller ``beta`` is a lower cut-off (time constant ``dt * (1 - beta) / beta``).
    The filter restarts from ``initial`` (the centre of the action bounds by default) at
    every ``reset``.

    A filter makes the next executed action depend on the previous one, so the env the agent
    sees is no longer Markov in its observation (Mysore et al., 2021 and the LipsNet paper's
    introduction make that point). With ``observe=True`` (default) the filter state
    ``a_exec_{t-1}`` is appended to the observation, which restores the Markov property:
    observation ``[obs, a_exec]`` (the state after this step's action); the observation
    space's bounds are extended by the action bounds.

    The executed action is in ``info["executed_action"]``. Wrappers *inside* this one (for
    example :class:`smoothgym.wrappers.RecordActionFluctuation`) see, and so score, the
    executed action. The filter is linear with weights summing to 1, so it commutes with
    ``RescaleAction``: it gives the same executed actions whether put inside or outside it.
    An action of the wrong shape, complex or not finite raises ValueError before the env steps,
    and the filter state only advances on a step that happened.

    Examples:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import smoothgym
        >>> from smoothgym.wrappers import LowPassFilterAction
        >>> env = LowPassFilterAction(gym.make("SmoothGym/DoubleIntegrator-v0"), beta=0.5)
        >>> obs, _ = env.reset(seed=0)
        >>> obs.shape, float(obs[-1])  # [x1, x2, filter state]; starts at the centre, 0
        ((3,), 0.0)
        >>> obs, *_, info = env.step(np.array([4.0], dtype=np.float32))
        >>> info["executed_action"], float(obs[-1])
        (array([2.], dtype=float32), 2.0)
        >>> obs, *_, info = env.step(np.array([4.0], dtype=np.float32))
        >>> info["executed_action"]
        array([3.], dtype=float32)

    Args:
        env: an env with a 1-D Box action space (and, with ``observe``, a 1-D Box observation
            space).
        beta: the weight of the new action, in (0, 1].
        initial: the filter state after ``reset``: ``"center"`` (the middle of the action
            bounds; 0 for unbounded dimensions) or an action.
        observe: append the filter state to the observation.
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        beta: float = 0.5,
        initial: Any = "center",
        observe: bool = True,
    ) -> None:
        recorded = initial.tolist() if isinstance(initial, np.ndarray) else initial
        RecordConstructorArgs.__init__(self, beta=beta, initial=recorded, observe=observe)
        gym.Wrapper.__init__(self, env)
        self.beta = validation.real_in_half_open_interval(beta, "beta", 0.0, 1.0)
        self.observe = bool(observe)
        self.initial, self.observation_space = filter_spaces(
            env.observation_space, env.action_space, initial, self.observe
        )
        self._dtype = env.action_space.dtype
        self.state = self.initial.copy()

    def _observation(self, obs: Any) -> Any:
        if not self.observe:
            return obs
        dtype = self.observation_space.dtype
        return np.concatenate([np.asarray(obs, dtype=dtype), self.state.astype(dtype)])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset the env and the filter state (to ``initial``)."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.state = self.initial.copy()
        return self._observation(obs), info

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Filter the action, execute it, and return the observation with the new state.

        A bad action raises ValueError before the env steps; the state is kept if it raises.
        """
        a = validation.check_action(action, self.initial.shape)
        state = self.beta * a + (1.0 - self.beta) * self.state
        executed = state.astype(self._dtype)
        obs, reward, terminated, truncated, info = self.env.step(executed)  # type: ignore[arg-type]
        self.state = state
        info["executed_action"] = executed
        return self._observation(obs), reward, terminated, truncated, info
