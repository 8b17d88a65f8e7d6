"""The paper's experimental setups, one ``gym.make`` away (registered by ``import smoothgym``).

- ``SmoothGym/CartpoleSwingup-v0``: dm_control cartpole-swingup through Shimmy, 5 observations
- ``SmoothGym/ReacherEasy-v0``: dm_control reacher-easy, 6 observations
- ``SmoothGym/CheetahRun-v0``: dm_control cheetah-run, 17 observations
- ``SmoothGym/WalkerWalk-v0``: dm_control walker-walk, 24 observations
- ``SmoothGym/Humanoid-v0``: Gymnasium Humanoid-v4 (376 observations, the paper's;
  ``version="v5"``: 348) behind ActionBounds

All have 1000-step episodes. Each takes ``obs_noise=`` (None, ``"paper"`` or a sigma). The
paper's noise level and scoring window of these envs of other libraries are carried by a
:class:`PaperSetup` wrapper (SmoothGym's own envs declare them as class attributes), where
``ObservationNoise(env, "paper")`` and RecordActionFluctuation's default window find them;
:func:`scoring_window` gives the window of an id before any env is made. The modules import only
NumPy and Gymnasium; Shimmy, dm_control and MuJoCo are imported when an env is made. See
``docs/setups.md``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from smoothgym.registration import register_envs
from smoothgym.setups.dmc import DMC_SETUPS, DmcSetup
from smoothgym.setups.humanoid import HUMANOID_VERSIONS
from smoothgym.setups.paper import PaperSetup

__all__ = [
    "DMC_SETUPS",
    "HUMANOID_VERSIONS",
    "PAPER_SETUPS",
    "DmcSetup",
    "PaperSetup",
    "scoring_window",
]

register_envs()

_PAPER_ENTRY_POINTS = ("smoothgym.setups.dmc:make_dmc", "smoothgym.setups.humanoid:make_humanoid")

#: id -> (entry point, max_episode_steps, kwargs) of every paper setup (read from the registry).
PAPER_SETUPS: dict[str, tuple[str, int, dict[str, Any]]] = {
    spec.id: (str(spec.entry_point), int(spec.max_episode_steps or 0), dict(spec.kwargs))
    for spec in gym.registry.values()
    if spec.entry_point in _PAPER_ENTRY_POINTS
}


def scoring_window(env_id: str) -> int | None:
    """The steps of each episode the paper scored for the fluctuation ratio on ``env_id``.

    500 (of 1000) for ``SmoothGym/CartpoleSwingup-v0`` and ``SmoothGym/ReacherEasy-v0`` (paper
    section 4.3, appendix G); None (every step) for every other id, registered or not.
    ``"smoothgym:SmoothGym/..."`` ids work too. Read from the registered kwargs, without making
    the env; a made env carries the same number as its ``scoring_window`` (on its
    :class:`PaperSetup` wrapper), which RecordActionFluctuation's ``window="auto"`` applies.

    Examples:
        >>> from smoothgym.setups import scoring_window
        >>> scoring_window("SmoothGym/CartpoleSwingup-v0"), scoring_window("Pendulum-v1")
        (500, None)
    """
    if not isinstance(env_id, str):
        raise ValueError(f"env_id must be a string, got {env_id!r}")
    spec = gym.registry.get(env_id.rsplit(":", 1)[-1])
    if spec is None or spec.entry_point != "smoothgym.setups.dmc:make_dmc":
        return None
    return DMC_SETUPS[spec.kwargs["setup"]].fluctuation_window
