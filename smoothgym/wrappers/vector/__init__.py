"""Vector versions of the SmoothGym wrappers (``gymnasium.vector.VectorEnv``).

Correct under ``AutoresetMode.NEXT_STEP`` (the reset step's action is never scored or counted)
and ``SAME_STEP``; each agrees episode by episode with its single-env counterpart.
"""

from smoothgym.wrappers.vector.action_bounds import ActionBounds
from smoothgym.wrappers.vector.action_filter import LowPassFilterAction
from smoothgym.wrappers.vector.action_fluctuation import RecordActionFluctuation
from smoothgym.wrappers.vector.action_jerk_penalty import ActionJerkPenalty
from smoothgym.wrappers.vector.action_penalty import ActionRatePenalty
from smoothgym.wrappers.vector.observation_noise import ObservationNoise

__all__ = [
    "ActionBounds",
    "ActionJerkPenalty",
    "ActionRatePenalty",
    "LowPassFilterAction",
    "ObservationNoise",
    "RecordActionFluctuation",
]
