"""Registration of every SmoothGym environment with Gymnasium.

Importing :mod:`smoothgym` runs :func:`register_envs`, after which
``gymnasium.make("SmoothGym/VehicleSine-v0")`` works; ``gymnasium.make("smoothgym:SmoothGym/...")``
imports the package for you. Entry points are strings, so nothing heavy (Shimmy, dm_control,
MuJoCo) is imported until an environment that needs it is made.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from smoothgym.setups import PAPER_SETUPS

NAMESPACE = "SmoothGym"

#: The paper's control environments: id -> (entry point, vector entry point, steps, kwargs).
#: The entry points are factories (smoothgym.setups.control) that build the env class and add
#: ``obs_noise=`` (None, "paper" or a sigma) through ObservationNoise; ``env.unwrapped`` is the
#: env class.
CONTROL_ENVS: dict[str, tuple[str, str, int, dict[str, Any]]] = {
    f"{NAMESPACE}/DoubleIntegrator-v0": (
        "smoothgym.setups.control:make_double_integrator",
        "smoothgym.setups.control:make_double_integrator_vector",
        200,
        {},
    ),
    f"{NAMESPACE}/VehicleSine-v0": (
        "smoothgym.setups.control:make_vehicle_tracking",
        "smoothgym.setups.control:make_vehicle_tracking_vector",
        200,
        {"reference": "sine"},
    ),
    f"{NAMESPACE}/VehicleDoubleLine-v0": (
        "smoothgym.setups.control:make_vehicle_tracking",
        "smoothgym.setups.control:make_vehicle_tracking_vector",
        200,
        {"reference": "double_line"},
    ),
}


def register_envs() -> None:
    """Register all SmoothGym environments (idempotent)."""
    for env_id, (entry, vector_entry, steps, kwargs) in CONTROL_ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry,
            vector_entry_point=vector_entry,
            max_episode_steps=steps,
            kwargs=dict(kwargs),
        )
    # The paper's DMControl and Humanoid setups (smoothgym.setups; heavy imports on make only).
    for env_id, (entry, steps, kwargs) in PAPER_SETUPS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry, max_episode_steps=steps, kwargs=dict(kwargs))


def registered_ids() -> list[str]:
    """All registered SmoothGym ids, sorted."""
    return sorted(i for i in gym.registry if i.startswith(f"{NAMESPACE}/"))
