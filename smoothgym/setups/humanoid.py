"""The paper's Humanoid setup (section 4.4): Gymnasium's MuJoCo Humanoid behind ActionBounds.

``gym.make("SmoothGym/Humanoid-v0")`` is Gymnasium's ``Humanoid-v4``, the paper's
376-dimensional observation (17 actions bounded to [-0.4, 0.4]), with the agent acting in
[-1, 1]^17; ``version="v5"`` selects ``Humanoid-v5`` (348 observations: v5 drops 28
always-zero entries, restores the contact cost and changes the healthy reward, so its returns
differ from the paper's), for comparisons with newer work. RecordActionFluctuation scores the
actions in the env's units ([-0.4, 0.4], what the actuators receive: it maps them through
ActionBounds). The paper added no observation noise here, so ``obs_noise="paper"`` adds none
(the :class:`~smoothgym.setups.PaperSetup` wrapper says ``paper_obs_noise = 0.0``); a number
or per-dimension sigma adds ObservationNoise. NaN, infinite, None or wrongly shaped actions are
rejected with a ValueError before MuJoCo sees them. ``env.unwrapped.dt`` is MuJoCo's 0.015 s
(frame skip 5). MuJoCo is imported only when the env is made.
"""

from __future__ import annotations

from typing import Any

__all__ = ["HUMANOID_VERSIONS", "make_humanoid"]

_MUJOCO_EXTRA = 'pip install "smoothgym[mujoco]"'

#: version -> flat observation size with the default arguments.
HUMANOID_VERSIONS: dict[str, int] = {"v4": 376, "v5": 348}


def _require_mujoco() -> None:
    try:
        import mujoco  # noqa: F401
    except ImportError as e:
        raise ImportError(
            f"the Humanoid setup needs MuJoCo ({e}); install it with {_MUJOCO_EXTRA}"
        ) from e


def make_humanoid(
    version: str = "v4",
    action_mode: str = "clip",
    obs_noise: Any = None,
    noise_distribution: str = "uniform",
    **kwargs: Any,
) -> Any:
    """Build ``Humanoid-<version>`` (extra ``kwargs`` go to its constructor) behind ActionBounds.

    Args:
        version: ``"v4"`` (default, the paper's 376 observations) or ``"v5"`` (348).
        action_mode: ActionBounds's ``mode``, ``"clip"`` or ``"tanh"``.
        obs_noise: None or ``"paper"`` (no noise, as in the paper), or a sigma.
        noise_distribution: ``"uniform"`` or ``"gaussian"``.
    """
    if version not in HUMANOID_VERSIONS:
        raise ValueError(f"version must be one of {sorted(HUMANOID_VERSIONS)}, got {version!r}")
    _require_mujoco()
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    from smoothgym.setups.control import with_obs_noise
    from smoothgym.setups.paper import PaperSetup
    from smoothgym.wrappers import ActionBounds

    spec = gym.spec(f"Humanoid-{version}")
    env = load_env_creator(spec.entry_point)(**{**spec.kwargs, **kwargs})
    env = ActionBounds(env, mode=action_mode)
    # The paper's noise level here is none (so obs_noise="paper" adds no wrapper); every step
    # is scored; actions are checked before MuJoCo sees them.
    env = PaperSetup(env, paper_obs_noise=0.0, scoring_window=None)
    return with_obs_noise(env, obs_noise, noise_distribution)
