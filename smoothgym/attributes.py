"""What an env says about itself, read through its wrappers and vector envs.

Three attributes describe an env to SmoothGym's wrappers:

- ``dt``: the control period in seconds (RecordActionFluctuation's ``"hf"`` score);
- ``paper_obs_noise``: the paper's observation-noise level, the sigma of U(-sigma, sigma), one
  number or one per observation dimension (``ObservationNoise(env, "paper")``);
- ``scoring_window``: the steps of each episode the paper scored for the fluctuation ratio, or
  None for every step (``RecordActionFluctuation(env)``, ``window="auto"``).

SmoothGym's env classes declare them as class attributes; the paper setups built on other
libraries' envs (DMControl through Shimmy, Gymnasium's Humanoid) carry the paper's two on a
:class:`smoothgym.setups.PaperSetup` wrapper, so nothing is set on those libraries' envs.
:func:`env_attr` finds either, the way Gymnasium's ``env.get_wrapper_attr`` does.

Examples:
    >>> import gymnasium as gym
    >>> import smoothgym
    >>> from smoothgym.attributes import env_attr
    >>> env = gym.make("SmoothGym/DoubleIntegrator-v0")
    >>> env_attr(env, "paper_obs_noise"), env_attr(env, "scoring_window")
    (0.2, None)
    >>> env_attr(gym.make("Pendulum-v1"), "paper_obs_noise") is None
    True
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["PAPER_OBS_NOISE", "SCORING_WINDOW", "env_attr"]

#: The attribute naming the paper's observation-noise level of an env.
PAPER_OBS_NOISE = "paper_obs_noise"
#: The attribute naming the steps per episode the paper scored (None: every step).
SCORING_WINDOW = "scoring_window"


def env_attr(env: Any, name: str, default: Any = None) -> Any:
    """The attribute ``name`` of the outermost layer of ``env`` that has it, else ``default``.

    The layers are ``env`` and the envs it wraps (``.env`` of Gymnasium's wrappers, single and
    vector) down to ``env.unwrapped``; for a vector env made of sub-envs (``SyncVectorEnv``,
    ``AsyncVectorEnv``) whose layers do not have it, the first sub-env's (Gymnasium's
    ``get_attr``, which looks through each sub-env's wrappers the same way).
    """
    layer = env
    while True:
        if hasattr(layer, name):
            return getattr(layer, name)
        inner = getattr(layer, "env", None)
        if not isinstance(layer, (gym.Wrapper, gym.vector.VectorWrapper)) or inner is None:
            break
        layer = inner
    if isinstance(layer, gym.vector.VectorEnv):
        try:
            values = layer.get_attr(name)
        except (AttributeError, NotImplementedError, TypeError):
            values = None
        if values:
            return values[0]
    return default
