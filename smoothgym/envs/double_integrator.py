"""The double integrator of the LipsNet paper (section 4.1), single and native vector versions."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from smoothgym.dynamics import double_integrator as di
from smoothgym.dynamics.models import DoubleIntegratorModel
from smoothgym.envs._vector import NativeVectorEnv
from smoothgym.validation import check_bounds, check_options, finite_array, scalar_action


def _observation_space() -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)


def _action_space() -> spaces.Box:
    return spaces.Box(-di.ACTION_BOUND, di.ACTION_BOUND, shape=(1,), dtype=np.float32)


def _start_from_uniform(draws: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Map U[0, 1) draws ``(..., 2)`` to start states; shared by the single and vector env."""
    return low + (high - low) * draws


class DoubleIntegratorEnv(gym.Env[np.ndarray, np.ndarray]):
    """A particle on a line, pushed by a bounded force: the paper's linear-quadratic benchmark.

    ## Description
    The LipsNet paper's section 4.1 task (appendix E). A unit mass at position ``x1`` with speed
    ``x2`` is driven by a force ``a``; the goal is to bring it to rest at the origin at minimal
    quadratic cost. The continuous dynamics ``x' = A x + B a`` with ``A = [[0, 1], [0, 0]]`` and
    ``B = [[0], [1]]`` are discretised by implicit Euler with ``dt = 0.05`` s, which, ``A`` being
    nilpotent, is exactly ``x1' = x1 + 0.05 x2 + 0.0025 a``, ``x2' = x2 + 0.05 a``.
    The dynamics live in :mod:`smoothgym.dynamics.double_integrator` and are shared with
    :class:`DoubleIntegratorVectorEnv` and differentiable (torch) model-based methods.

    ## Action Space
    ``Box(-5, 5, (1,), float32)``: the force. Out-of-bound actions are clipped to ``[-5, 5]``
    (the reward uses the clipped force); NaN, infinite or wrongly shaped actions raise
    ``ValueError`` before the state changes.

    ## Observation Space
    ``Box(-inf, inf, (2,), float32)``: ``[x1, x2]``, position and velocity.

    ## Rewards
    ``r = -(2 x1^2 + x2^2 + a^2)`` from the state before the step and the clipped action
    (``Q = diag(2, 1)``, ``R = 1``); ``-100`` more on the step that terminates.

    ## Starting State
    ``[x1, x2] ~ U[init_low, init_high]^2``, by default ``U[-1, 1]^2`` (the paper's training
    distribution; it evaluated from ``U[-0.5, 0.5]^2``). ``reset(options={"state": [x1, x2]})``
    starts exactly at a given state.

    ## Episode End
    * Termination: ``|x1| > 20`` or ``|x2| > 20``.
    * Truncation: 200 steps (10 s), the registered ``max_episode_steps``.

    ## Arguments
    ```python
    gym.make("SmoothGym/DoubleIntegrator-v0", render_mode=None, init_low=-1.0, init_high=1.0)
    ```
    * ``render_mode``: ``None`` or ``"rgb_array"`` (the particle on its axis, its velocity and
      the applied force).
    * ``init_low``, ``init_high``: bounds of the uniform start distribution, scalars or one value
      per state component.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / di.DT))}
    #: The paper's observation noise level, U(-0.2, 0.2) per dimension (section 4.1).
    paper_obs_noise = 0.2
    #: The paper scored the fluctuation over every step of an episode.
    scoring_window: int | None = None
    dt = di.DT

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        init_low: float | Any = -1.0,
        init_high: float | Any = 1.0,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.init_low, self.init_high = check_bounds(init_low, init_high, 2, "init")
        self.observation_space = _observation_space()
        self.action_space = _action_space()
        self._x1 = self._x2 = 0.0
        self._last_action = 0.0
        self._has_state = False

    @property
    def state(self) -> np.ndarray:
        """The exact (float64) state ``[x1, x2]``; the observation is its float32 cast."""
        return np.array((self._x1, self._x2))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = check_options(options, ("state",))
        start = _start_from_uniform(self.np_random.random(2), self.init_low, self.init_high)
        if "state" in opts:
            start = finite_array(opts["state"], "options['state']", (2,))
        self._x1, self._x2 = float(start[0]), float(start[1])
        self._last_action = 0.0
        self._has_state = True
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._has_state:
            raise RuntimeError("call reset() before step()")
        a = di.clip_action(scalar_action(action))
        x1, x2 = self._x1, self._x2
        reward = di.reward(x1, x2, a)
        self._x1, self._x2 = di.step(x1, x2, a)
        terminated = bool(di.terminated(self._x1, self._x2))
        if terminated:
            reward -= di.TERMINATION_PENALTY
        self._last_action = a
        return self._obs(), float(reward), terminated, False, {}

    def _obs(self) -> np.ndarray:
        return np.array((self._x1, self._x2), dtype=np.float32)

    def dynamics_model(self) -> DoubleIntegratorModel:
        """The differentiable (torch) model of this env, for model-based methods."""
        return DoubleIntegratorModel()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from smoothgym.envs.rendering import render_double_integrator

        return render_double_integrator(self._x1, self._x2, self._last_action)


class DoubleIntegratorVectorEnv(NativeVectorEnv):
    """``num_envs`` double integrators stepped together on NumPy arrays.

    The same dynamics, reward and termination code as :class:`DoubleIntegratorEnv`; env ``i`` of
    ``reset(seed=s)`` reproduces ``DoubleIntegratorEnv`` seeded ``s + i``. Made by
    ``gym.make_vec("SmoothGym/DoubleIntegrator-v0", num_envs=N,
    vectorization_mode="vector_entry_point")``.
    ``reset(options={"state": ...})`` takes a ``(2,)`` state for every env or ``(num_envs, 2)``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    paper_obs_noise = DoubleIntegratorEnv.paper_obs_noise
    scoring_window = DoubleIntegratorEnv.scoring_window
    dt = di.DT
    reset_option_keys = ("state",)

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = 200,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        init_low: float | Any = -1.0,
        init_high: float | Any = 1.0,
    ) -> None:
        super().__init__(
            num_envs, _observation_space(), _action_space(), max_episode_steps,
            autoreset_mode, render_mode,
        )
        self.init_low, self.init_high = check_bounds(init_low, init_high, 2, "init")
        self._x1 = np.zeros(self.num_envs)
        self._x2 = np.zeros(self.num_envs)

    def _reset_rows(self, rows: np.ndarray, options: dict[str, Any]) -> None:
        draws = self._uniform_draws(rows, 2)
        start = _start_from_uniform(draws, self.init_low, self.init_high)
        self._x1[rows], self._x2[rows] = start[:, 0], start[:, 1]
        if "state" in options:
            state = finite_array(options["state"], "options['state']")
            if state.shape not in ((2,), (self.num_envs, 2)):
                raise ValueError(
                    f"options['state'] must have shape (2,) or ({self.num_envs}, 2), "
                    f"got {state.shape}"
                )
            state = np.broadcast_to(state, (self.num_envs, 2))
            self._x1[rows], self._x2[rows] = state[rows, 0], state[rows, 1]

    def _transition(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = di.clip_action(actions[:, 0])
        reward = di.reward(self._x1, self._x2, a)
        self._x1, self._x2 = di.step(self._x1, self._x2, a)
        terminated = di.terminated(self._x1, self._x2)
        reward -= di.TERMINATION_PENALTY * terminated
        return reward, terminated

    def _observe(self) -> np.ndarray:
        return np.stack((self._x1, self._x2), axis=1).astype(np.float32)

    def dynamics_model(self) -> DoubleIntegratorModel:
        """The differentiable (torch) model of every sub-env, for model-based methods."""
        return DoubleIntegratorModel()
