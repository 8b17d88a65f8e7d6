"""SmoothGym: environments, wrappers and metrics for smooth control with reinforcement learning.

``import smoothgym`` registers every environment with Gymnasium::

    >>> import gymnasium as gym
    >>> import smoothgym
    >>> env = gym.make("SmoothGym/DoubleIntegrator-v0")
    >>> env.observation_space.shape
    (2,)
"""

from smoothgym.registration import register_envs, registered_ids

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "register_envs", "registered_ids"]
