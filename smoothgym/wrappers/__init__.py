"""Smoothness wrappers for any Gymnasium environment.

- :class:`RecordActionFluctuation`: per-episode action-smoothness scores in ``info["smoothness"]``
- :class:`ObservationNoise`: reproducible U(-sigma, sigma) / N(0, sigma^2) observation noise
- :class:`ActionBounds`: the agent acts in [-1, 1]^n, the env receives its own bounds
- :class:`ActionRatePenalty`: reward minus alpha * ||a_t - a_{t-1}|| (a smoothing baseline)
- :class:`ActionJerkPenalty`: reward minus alpha * ||a_t - 2 a_{t-1} + a_{t-2}|| (second order)
- :class:`LowPassFilterAction`: executes a first-order low-pass filter of the actions

Vector versions (NEXT_STEP and SAME_STEP autoreset) are in :mod:`smoothgym.wrappers.vector`.
"""

from smoothgym.wrappers.action_bounds import ActionBounds
from smoothgym.wrappers.action_filter import LowPassFilterAction
from smoothgym.wrappers.action_fluctuation import RecordActionFluctuation
from smoothgym.wrappers.action_jerk_penalty import ActionJerkPenalty
from smoothgym.wrappers.action_penalty import ActionRatePenalty
from smoothgym.wrappers.observation_noise import ObservationNoise

__all__ = [
    "ActionBounds",
    "ActionJerkPenalty",
    "ActionRatePenalty",
    "LowPassFilterAction",
    "ObservationNoise",
    "RecordActionFluctuation",
]
