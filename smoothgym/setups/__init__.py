"""The paper's experimental setups, one ``gym.make`` away (registered by ``import smoothgym``).

- ``SmoothGym/CartpoleSwingup-v0``: dm_control cartpole-swingup through Shimmy, 5 observations
- ``SmoothGym/ReacherEasy-v0``: dm_control reacher-easy, 6 observations
- ``SmoothGym/CheetahRun-v0``: dm_control cheetah-run, 17 observations
- ``SmoothGym/WalkerWalk-v0``: dm_control walker-walk, 24 observations
- ``SmoothGym/Humanoid-v0``: Gymnasium Humanoid-v5 (348; ``version="v4"``: 376) behind
  ActionBounds

All have 1000-step episodes. Each takes ``obs_noise=`` (None, ``"paper"`` or a sigma). The
modules import only NumPy; Shimmy, dm_control and MuJoCo are imported when an env is made.
See ``docs/setups.md``.
"""

from __future__ import annotations

from typing import Any

from smoothgym.setups.dmc import DMC_SETUPS, DmcSetup
from smoothgym.setups.humanoid import HUMANOID_VERSIONS

__all__ = ["DMC_SETUPS", "HUMANOID_VERSIONS", "PAPER_SETUPS", "DmcSetup"]

#: id -> (entry point, max_episode_steps, kwargs) of every paper setup.
PAPER_SETUPS: dict[str, tuple[str, int, dict[str, Any]]] = {
    "SmoothGym/CartpoleSwingup-v0": (
        "smoothgym.setups.dmc:make_dmc",
        1000,
        {"setup": "cartpole-swingup"},
    ),
    "SmoothGym/ReacherEasy-v0": ("smoothgym.setups.dmc:make_dmc", 1000, {"setup": "reacher-easy"}),
    "SmoothGym/CheetahRun-v0": ("smoothgym.setups.dmc:make_dmc", 1000, {"setup": "cheetah-run"}),
    "SmoothGym/WalkerWalk-v0": ("smoothgym.setups.dmc:make_dmc", 1000, {"setup": "walker-walk"}),
    "SmoothGym/Humanoid-v0": ("smoothgym.setups.humanoid:make_humanoid", 1000, {}),
}
