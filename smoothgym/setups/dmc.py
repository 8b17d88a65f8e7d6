"""The paper's DeepMind Control Suite setups (section 4.3, appendix H) through Shimmy.

``gym.make("SmoothGym/CheetahRun-v0", obs_noise="paper")`` gives dm_control's cheetah-run with

- observations flattened to float32 in the documented key order (alphabetical, as
  ``FlattenObservation`` concatenates a Dict; checked when the env is made),
- actions in [-1, 1] (dm_control's own bounds; out-of-range actions clipped by ActionBounds),
- 1000-step episodes (dm_control's limit; also the registered ``max_episode_steps``),
- ``obs_noise="paper"``: table 15's U(-sigma, sigma), fixed to the suite's flat observation
  sizes (table 15 lists 7 values for reacher's 6 dimensions and 18 for cheetah's 17),
- ``env.unwrapped.dt``: the dm_control control timestep (for RecordActionFluctuation's "hf"),
  and ``metadata["render_fps"]`` its rate ``1 / dt``, so recorded videos play at real speed
  (Shimmy reports 10 frames per second whatever the task's rate),
- ``RecordActionFluctuation(env)`` scores the paper's window by default (the first 500 steps
  for cartpole and reacher, section 4.3 and appendix G; :func:`smoothgym.setups.scoring_window`),
- NaN, infinite, None or wrongly shaped actions rejected with a ValueError before dm_control's
  physics sees them (as SmoothGym's own envs reject them).

The paper's noise table and window are carried by a :class:`~smoothgym.setups.PaperSetup`
wrapper (above ActionBounds, below ObservationNoise), not set on Shimmy's env.

Shimmy and dm_control are imported only when such an env is made.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["DMC_SETUPS", "DmcSetup", "make_dmc"]

_DMC_EXTRA = 'pip install "smoothgym[dmc]"'


@dataclass(frozen=True)
class DmcSetup:
    """One of the paper's DMControl tasks.

    Attributes:
        domain, task: the dm_control suite names.
        obs_keys: (key, flat size) in the flattened observation's order.
        paper_obs_noise: table 15's per-dimension sigma of U(-sigma, sigma), fixed to the flat size.
        fluctuation_window: steps the paper scored for the fluctuation ratio (None: all 1000;
            the first 500 for cartpole and reacher, section 4.3 and appendix G).
        lipsnet_lambda: table 14's lambda of LipsNet-L's K(x)^2 penalty.
    """

    domain: str
    task: str
    obs_keys: tuple[tuple[str, int], ...]
    paper_obs_noise: tuple[float, ...]
    fluctuation_window: int | None
    lipsnet_lambda: float

    @property
    def obs_size(self) -> int:
        return sum(size for _, size in self.obs_keys)


DMC_SETUPS: dict[str, DmcSetup] = {
    "cartpole-swingup": DmcSetup(
        "cartpole",
        "swingup",
        (("position", 3), ("velocity", 2)),
        (0.1, 0.1, 0.1, 0.2, 0.2),
        500,
        1e-3,
    ),
    "reacher-easy": DmcSetup(
        "reacher",
        "easy",
        (("position", 2), ("to_target", 2), ("velocity", 2)),
        # The paper says 7 dimensions; the suite's flat observation has 6.
        (0.001,) * 6,
        500,
        1e-5,
    ),
    "cheetah-run": DmcSetup(
        "cheetah",
        "run",
        (("position", 8), ("velocity", 9)),
        # The paper lists 18 values (one 0.5 too many) for the 17 dimensions.
        (0.01, 0.01) + (0.05,) * 6 + (0.5, 0.05, 0.1) + (0.5,) * 6,
        None,
        1e-7,
    ),
    "walker-walk": DmcSetup(
        "walker",
        "walk",
        (("height", 1), ("orientations", 14), ("velocity", 9)),
        (0.25,) * 24,
        None,
        1e-5,
    ),
}


def _require_dmc() -> None:
    try:
        import dm_control  # noqa: F401
        import shimmy  # noqa: F401
    except ImportError as e:
        raise ImportError(
            f"the DMControl setups need Shimmy and dm_control ({e}); install them with {_DMC_EXTRA}"
        ) from e


def make_dmc(
    setup: str,
    obs_noise: Any = None,
    noise_distribution: str = "uniform",
    render_mode: str | None = None,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
) -> Any:
    """Build one of :data:`DMC_SETUPS` (the entry point of ``SmoothGym/<Domain><Task>-v0``).

    Args:
        setup: a key of :data:`DMC_SETUPS`, e.g. ``"cheetah-run"``.
        obs_noise: None, ``"paper"`` (table 15) or a sigma (scalar or one per flat dimension).
        noise_distribution: ``"uniform"`` or ``"gaussian"`` (see ObservationNoise).
        render_mode: passed to Shimmy (``"rgb_array"`` needs a working MuJoCo GL backend).
        task_kwargs, environment_kwargs: passed to ``dm_control.suite.load``.
    """
    if setup not in DMC_SETUPS:
        raise ValueError(f"setup must be one of {sorted(DMC_SETUPS)}, got {setup!r}")
    spec = DMC_SETUPS[setup]
    _require_dmc()
    from dm_control import suite
    from gymnasium.wrappers import DtypeObservation, FlattenObservation
    from shimmy.dm_control_compatibility import DmControlCompatibilityV0

    from smoothgym.setups.control import with_obs_noise
    from smoothgym.setups.paper import PaperSetup
    from smoothgym.wrappers import ActionBounds

    dm_env = suite.load(
        spec.domain, spec.task, task_kwargs=task_kwargs, environment_kwargs=environment_kwargs
    )
    env: Any = DmControlCompatibilityV0(dm_env, render_mode=render_mode)
    # Shimmy's metadata says 10 fps; a frame is rendered per control step of dt seconds.
    env.metadata = {**env.metadata, "render_fps": round(1.0 / dm_env.control_timestep())}
    keys = [(k, int(np.prod(s.shape))) for k, s in env.observation_space.spaces.items()]
    if tuple(keys) != spec.obs_keys:
        raise RuntimeError(
            f"dm_control's {setup} observation changed: expected {spec.obs_keys}, got {keys}"
        )
    env = FlattenObservation(env)
    with warnings.catch_warnings():  # the float64 -> float32 cast of the infinite bounds
        warnings.filterwarnings("ignore", message=".*precision lowered by casting to float32")
        env = DtypeObservation(env, np.float32)
    env = ActionBounds(env, mode="clip")
    # The paper's noise and window, as SmoothGym's env classes declare them; checked actions.
    env = PaperSetup(env, spec.paper_obs_noise, spec.fluctuation_window)
    return with_obs_noise(env, obs_noise, noise_distribution)
