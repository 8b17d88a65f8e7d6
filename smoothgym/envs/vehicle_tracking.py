"""Vehicle trajectory tracking of the LipsNet paper (section 4.2): single and native vector envs."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from smoothgym import validation
from smoothgym.dynamics import vehicle as veh
from smoothgym.dynamics.models import VehicleTrackingModel
from smoothgym.envs._vector import NativeVectorEnv
from smoothgym.validation import check_bounds, check_options, finite_array, scalar_action

#: Half-widths of the default start errors [delta_rho, delta_alpha, v, w] (reference code).
DEFAULT_INIT_ERRORS = (1.0, math.pi / 6.0, 0.1, 0.1)
#: Default reference start times t0 ~ U(low, high): the sine's is the reference code's; the
#: double lane's keeps the whole lane change (5 s to 18 s) inside a 20 s episode.
DEFAULT_T0_RANGE = {"sine": (0.0, 20.0), "double_line": (0.0, 5.0)}
N_STATE_OBS = 5  # delta_rho, delta_alpha, u, v, omega


def _check_config(reference: str, preview: Any) -> int:
    if reference not in veh.REFERENCES:
        raise ValueError(f"reference must be one of {veh.REFERENCES}, got {reference!r}")
    return validation.nonnegative_int(preview, "preview")


def _spaces(preview: int) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-np.inf, np.inf, shape=(N_STATE_OBS + preview,), dtype=np.float32)
    act = spaces.Box(-veh.PARAMS.max_steer, veh.PARAMS.max_steer, shape=(1,), dtype=np.float32)
    return obs, act


def _start_sampler(
    reference: str, init_errors: Any, t0_range: tuple[float, float] | None
) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(error half-widths (4,), t0 bounds (2,))`` of the start distribution."""
    half = finite_array(init_errors, "init_errors", (4,))
    if (half < 0).any():
        raise ValueError(f"init_errors must be >= 0, got {half.tolist()}")
    t0_lo, t0_hi = check_bounds(*(t0_range or DEFAULT_T0_RANGE[reference]), 1, "t0_range")
    return half, np.array([t0_lo[0], t0_hi[0]])


N_START_DRAWS = 5  # four error components, then t0


def _start_from_uniform(
    draws: np.ndarray, half: np.ndarray, t0_bounds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Map U[0, 1) draws ``(..., 5)`` to start errors ``(..., 4)`` and times ``t0`` ``(...)``.

    The single env draws ``rng.random(5)`` per reset and the vector env the same per row, so a
    vector row reproduces the single env with the same seed; the mapping is shared.
    """
    errors = half * (2.0 * draws[..., :4] - 1.0)
    return errors, t0_bounds[0] + (t0_bounds[1] - t0_bounds[0]) * draws[..., 4]


def _check_start_options(opts: dict[str, Any], batch: int | None) -> dict[str, np.ndarray]:
    """Validate ``reset`` options ``t0`` and ``state`` (per env when ``batch`` is given)."""
    out = {}
    if "t0" in opts:
        t0 = finite_array(opts["t0"], "options['t0']")
        if t0.shape not in ((),) + (((batch,),) if batch else ()):
            raise ValueError(
                "options['t0'] must be a float" + (f" or shape ({batch},)" if batch else "")
                + f", got shape {t0.shape}"
            )
        out["t0"] = t0
    if "state" in opts:
        state = finite_array(opts["state"], "options['state'] ([delta_rho, delta_alpha, v, omega])")
        if state.shape not in ((4,),) + (((batch, 4),) if batch else ()):
            raise ValueError(
                "options['state'] must be [delta_rho, delta_alpha, v, omega], shape (4,)"
                + (f" or ({batch}, 4)" if batch else "") + f", got shape {state.shape}"
            )
        out["state"] = state
    return out


class ReferenceWindow:
    """The reference ahead of ``n`` envs: offset ``i`` holds ``y_ref(t0_j + (k_j + i) dt)``.

    Offsets ``i = 0..preview`` (0 is the current reference, 1.. the preview), one column per env,
    kept in a mirrored ring: ``2 (preview + 1)`` rows with row ``r + preview + 1`` a copy of row
    ``r``, so that the window is always one contiguous slice. A step overwrites the offset that
    fell behind with the new far end: the reference is evaluated once per env and step instead of
    ``preview + 1`` times, and nothing is shifted. Shared by the single env (``n = 1``, scalar
    times, evaluated with :mod:`math`) and the vector env (array times).
    """

    def __init__(self, reference: str, preview: int, n: int, dt: float) -> None:
        self.reference, self.preview, self.dt = reference, preview, dt
        self._size = preview + 1
        self._offsets = np.arange(self._size)[:, None]
        self._ring = np.zeros((2 * self._size, n))
        self._head = 0  # ring row of offset 0 (in 0..preview)

    def fill(self, t0: Any, cols: np.ndarray | None = None) -> None:
        """Start the window of envs ``cols`` (all if None) at reference time(s) ``t0``."""
        if cols is None:
            cols = np.arange(self._ring.shape[1])
        times = np.asarray(t0, dtype=np.float64) + self._offsets * self.dt  # (preview + 1, m)
        values = veh.reference_y(times, self.reference)
        rows = (self._head + np.arange(self._size)) % self._size  # ring row of each offset
        self._ring[rows[:, None], cols] = values
        self._ring[rows[:, None] + self._size, cols] = values

    def advance(self, t_far: Any) -> None:
        """One step on; ``t_far = t0 + (k + preview) dt`` is the new far end's time."""
        head = self._head
        self._ring[head] = self._ring[head + self._size] = veh.reference_y(t_far, self.reference)
        self._head = (head + 1) % self._size

    @property
    def current(self) -> np.ndarray:
        """``y_ref(t)`` of every env, shape ``(n,)`` (a view)."""
        return self._ring[self._head]

    @property
    def ahead(self) -> np.ndarray:
        """``y_ref(t + i dt)`` for ``i = 1..preview``, shape ``(preview, n)`` (a view)."""
        return self._ring[self._head + 1 : self._head + self._size]


class VehicleTrackingEnv(gym.Env[np.ndarray, np.ndarray]):
    """Steer a car at constant speed along a reference path: the paper's tracking benchmark.

    ## Description
    The LipsNet paper's section 4.2 task (appendix F). A 2-DOF lateral dynamic bicycle model
    (Ge et al. 2021, mass 1412 kg, speed ``u = 5`` m/s, ``dt = 0.1`` s) follows a reference
    path given as a function of time: a sine (``reference="sine"``, ``1.5 sin(2 pi t / 10)``) or a
    double lane change (``reference="double_line"``: 0 m until 5 s, up to 3.5 m by 9 s, held until
    14 s, back to 0 m by 18 s). The vehicle's longitudinal position is the reference's,
    ``x = u t``. Dynamics, references, reward and constraint live in
    :mod:`smoothgym.dynamics.vehicle`, shared with :class:`VehicleTrackingVectorEnv` and
    differentiable (torch) model-based methods.

    ## Action Space
    ``Box(-0.4, 0.4, (1,), float32)``: the front-wheel steering angle (rad). Out-of-bound actions
    are clipped (the reward uses the clipped angle); NaN, infinite or wrongly shaped actions raise
    ``ValueError`` before the state changes.

    ## Observation Space
    ``Box(-inf, inf, (5 + preview,), float32)``:

    | index | observation |
    |---|---|
    | 0 | ``delta_rho = y - y_ref(t)``, lateral tracking error (m) |
    | 1 | ``delta_alpha = wrap(phi - phi_ref(t))``, heading error (rad) |
    | 2 | ``u``, longitudinal speed (m/s, constant 5) |
    | 3 | ``v``, lateral speed (m/s) |
    | 4 | ``omega``, yaw rate (rad/s) |
    | 4 + i | ``y - y_ref(t + i dt)``, offset from the reference ``i = 1..preview`` steps ahead |

    ## Rewards
    ``r = -0.01 (4 delta_rho^2 + 2 delta_alpha^2 + v^2 + omega^2 + delta^2)`` from the state
    before the step and the clipped steering; ``-100`` more on the step that terminates.
    The safety constraint ``|delta_rho| < 0.1`` m is reported, for the state after the step, as
    ``info["constraint"] = |delta_rho| - 0.1`` (feasible where ``<= 0``) and ``info["cost"]``
    (``1.0`` where ``constraint > 0``, else ``0.0``), as safe-RL libraries expect.

    ## Starting State
    Tracking errors ``[delta_rho, delta_alpha, v, omega] ~ U(-e, e)`` with
    ``e = init_errors = [1, pi/6, 0.1, 0.1]``, at reference time ``t0 ~ U(t0_range)``: ``(0, 20)``
    s for the sine (the reference code's); ``(0, 5)`` s for the double lane, so that the whole lane
    change (5 s to 18 s) happens inside the 20 s episode. ``reset(options={"t0": t, "state":
    [delta_rho, delta_alpha, v, omega]})`` sets either exactly.

    ## Episode End
    * Termination: ``|delta_rho| > 2`` m or ``|delta_alpha| > pi``.
    * Truncation: 200 steps (20 s), the registered ``max_episode_steps``.

    ## Info
    ``t`` (reference time of the returned state, s), ``ground_state`` (``[y, phi, v, omega]`` in
    the ground frame; ``x = u t``), ``y_ref``, ``constraint`` and ``cost``: enough to reconstruct
    everything.

    ## Arguments
    ```python
    gym.make("SmoothGym/VehicleSine-v0", preview=10, render_mode=None,
             init_errors=(1.0, pi / 6, 0.1, 0.1), t0_range=None)
    gym.make("SmoothGym/VehicleDoubleLine-v0", ...)   # reference="double_line"
    ```
    * ``reference``: ``"sine"`` or ``"double_line"`` (set by the registered id).
    * ``preview``: number of future reference offsets in the observation (default 10, the paper's
      prediction horizon; 0 allowed).
    * ``render_mode``: ``None`` or ``"rgb_array"`` (the car on its road with the reference ahead).
    * ``init_errors``: half-widths of the uniform start errors.
    * ``t0_range``: ``(low, high)`` of the uniform start time, ``None`` for the default above.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / veh.PARAMS.dt))}
    #: The paper's observation noise level for figures 6 and 7, U(-0.002, 0.002) per dimension.
    paper_obs_noise = 0.002
    #: The paper scored the fluctuation over every step of an episode.
    scoring_window: int | None = None
    dt = veh.PARAMS.dt

    def __init__(
        self,
        reference: str = "sine",
        preview: int = 10,
        render_mode: str | None = None,
        *,
        init_errors: Any = DEFAULT_INIT_ERRORS,
        t0_range: tuple[float, float] | None = None,
    ) -> None:
        self.preview = _check_config(reference, preview)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.reference = reference
        self.render_mode = render_mode
        self._half, self._t0_bounds = _start_sampler(reference, init_errors, t0_range)
        self.observation_space, self.action_space = _spaces(self.preview)
        self._window = ReferenceWindow(reference, self.preview, 1, self.dt)
        self._y = self._phi = self._v = self._w = self._t0 = 0.0
        self._k = 0
        self._drho = self._dalpha = 0.0
        self._last_action = 0.0
        self._has_state = False

    @property
    def t(self) -> float:
        """Reference time of the current state (s)."""
        return self._t0 + self._k * self.dt

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = _check_start_options(check_options(options, ("t0", "state")), None)
        errors, t0 = _start_from_uniform(
            self.np_random.random(N_START_DRAWS), self._half, self._t0_bounds
        )
        t0 = float(opts.get("t0", t0))
        errors = opts.get("state", errors)
        drho, dalpha, v, w = (float(e) for e in errors)
        self._t0, self._k = t0, 0
        self._y, self._phi = veh.ground_state(drho, dalpha, t0, self.reference)
        self._v, self._w = v, w
        self._window.fill(t0)
        self._last_action = 0.0
        self._has_state = True
        return self._observe(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._has_state:
            raise RuntimeError("call reset() before step()")
        delta = veh.clip_steer(scalar_action(action))
        reward = veh.reward(self._drho, self._dalpha, self._v, self._w, delta)
        self._y, self._phi, self._v, self._w = veh.step(self._y, self._phi, self._v, self._w, delta)
        self._k += 1
        self._window.advance(self._t0 + (self._k + self.preview) * self.dt)
        obs = self._observe()
        terminated = bool(veh.terminated(self._drho, self._dalpha))
        if terminated:
            reward -= veh.TERMINATION_PENALTY
        self._last_action = delta
        return obs, float(reward), terminated, False, self._info()

    def _observe(self) -> np.ndarray:
        self._drho, self._dalpha = veh.tracking_errors(
            self._y, self._phi, self.t, self.reference, float(self._window.current[0])
        )
        obs = np.empty(N_STATE_OBS + self.preview, dtype=np.float32)
        obs[:N_STATE_OBS] = (self._drho, self._dalpha, veh.PARAMS.u, self._v, self._w)
        obs[N_STATE_OBS:] = self._y - self._window.ahead[:, 0]
        return obs

    def dynamics_model(self) -> VehicleTrackingModel:
        """The differentiable (torch) model of this env (its reference and preview)."""
        return VehicleTrackingModel(self.reference, self.preview)

    def _info(self) -> dict[str, Any]:
        g = veh.constraint(self._drho)
        return {
            "t": self.t,
            "ground_state": np.array((self._y, self._phi, self._v, self._w)),
            "y_ref": self._y - self._drho,
            "constraint": g,
            "cost": 1.0 if g > 0.0 else 0.0,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from smoothgym.envs.rendering import render_vehicle

        return render_vehicle(
            self.t, self._y, self._phi, self.reference, self._last_action, self._drho,
            self.dt * np.arange(1, self.preview + 1),
        )


class VehicleTrackingVectorEnv(NativeVectorEnv):
    """``num_envs`` tracking vehicles stepped together on NumPy arrays.

    The same dynamics, reference, reward and constraint code as :class:`VehicleTrackingEnv`; env
    ``i`` of ``reset(seed=s)`` reproduces ``VehicleTrackingEnv`` seeded ``s + i``. Made by
    ``gym.make_vec("SmoothGym/VehicleSine-v0", num_envs=N,
    vectorization_mode="vector_entry_point")``.
    ``reset(options=...)`` takes ``t0`` as a float or ``(num_envs,)`` and ``state`` as ``(4,)`` or
    ``(num_envs, 4)``. ``info`` holds ``t``, ``ground_state`` ``(num_envs, 4)``, ``y_ref``,
    ``constraint`` and ``cost``, each with its ``_key`` mask.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    paper_obs_noise = VehicleTrackingEnv.paper_obs_noise
    scoring_window = VehicleTrackingEnv.scoring_window
    dt = veh.PARAMS.dt
    reset_option_keys = ("t0", "state")

    def __init__(
        self,
        num_envs: int = 1,
        reference: str = "sine",
        preview: int = 10,
        render_mode: str | None = None,
        *,
        max_episode_steps: int | None = 200,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        init_errors: Any = DEFAULT_INIT_ERRORS,
        t0_range: tuple[float, float] | None = None,
    ) -> None:
        preview = _check_config(reference, preview)
        obs_space, act_space = _spaces(preview)
        super().__init__(
            num_envs, obs_space, act_space, max_episode_steps, autoreset_mode, render_mode
        )
        self.reference = reference
        self.preview = preview
        self._half, self._t0_bounds = _start_sampler(reference, init_errors, t0_range)
        n = self.num_envs
        self._y, self._phi, self._v, self._w, self._t0 = (np.zeros(n) for _ in range(5))
        self._drho, self._dalpha = np.zeros(n), np.zeros(n)
        self._window = ReferenceWindow(reference, preview, n, self.dt)
        self._all = np.ones(n, dtype=np.bool_)

    @property
    def t(self) -> np.ndarray:
        """Reference time of each env's current state (s), shape ``(num_envs,)``."""
        return self._t0 + self._steps * self.dt

    def _reset_rows(self, rows: np.ndarray, options: dict[str, Any]) -> None:
        opts = _check_start_options(options, self.num_envs)
        errors, t0 = _start_from_uniform(
            self._uniform_draws(rows, N_START_DRAWS), self._half, self._t0_bounds
        )
        if "t0" in opts:
            t0 = np.broadcast_to(opts["t0"], (self.num_envs,))[rows]
        if "state" in opts:
            errors = np.broadcast_to(opts["state"], (self.num_envs, 4))[rows]
        self._t0[rows] = t0
        self._window.fill(t0, rows)
        self._y[rows], self._phi[rows] = veh.ground_state(
            errors[:, 0], errors[:, 1], t0, self.reference
        )
        self._v[rows], self._w[rows] = errors[:, 2], errors[:, 3]
        self._drho[rows], self._dalpha[rows] = veh.tracking_errors(
            self._y[rows], self._phi[rows], t0, self.reference, self._window.current[rows]
        )

    def _transition(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        delta = veh.clip_steer(actions[:, 0])
        reward = veh.reward(self._drho, self._dalpha, self._v, self._w, delta)
        self._y, self._phi, self._v, self._w = veh.step(self._y, self._phi, self._v, self._w, delta)
        k = self._steps + 1
        self._window.advance(self._t0 + (k + self.preview) * self.dt)
        self._drho, self._dalpha = veh.tracking_errors(
            self._y, self._phi, self._t0 + k * self.dt, self.reference, self._window.current
        )
        terminated = veh.terminated(self._drho, self._dalpha)
        reward -= veh.TERMINATION_PENALTY * terminated
        return reward, terminated

    def _observe(self) -> np.ndarray:
        # Assembled feature-major (contiguous rows), then one transposing float32 copy.
        rows = np.empty((N_STATE_OBS + self.preview, self.num_envs))
        rows[0], rows[1], rows[2], rows[3], rows[4] = (
            self._drho, self._dalpha, veh.PARAMS.u, self._v, self._w
        )
        np.subtract(self._y, self._window.ahead, out=rows[N_STATE_OBS:])
        return rows.T.astype(np.float32, order="C")

    def dynamics_model(self) -> VehicleTrackingModel:
        """The differentiable (torch) model of every sub-env (their reference and preview)."""
        return VehicleTrackingModel(self.reference, self.preview)

    def _info(self) -> dict[str, Any]:
        g = veh.constraint(self._drho)
        info = {
            "t": self.t,
            # (num_envs, 4), Fortran-ordered: stacking rows and transposing avoids a strided copy
            "ground_state": np.stack((self._y, self._phi, self._v, self._w)).T,
            "y_ref": self._y - self._drho,
            "constraint": g,
            "cost": (g > 0.0).astype(np.float64),
        }
        for key in list(info):
            info[f"_{key}"] = self._all
        return info
