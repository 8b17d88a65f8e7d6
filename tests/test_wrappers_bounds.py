"""ActionBounds: [-1, 1] -> env bounds, clip vs tanh, saturation counts, errors, check_env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from smoothgym.envs.double_integrator import DoubleIntegratorEnv
from smoothgym.wrappers import ActionBounds


class Recorder(gym.Wrapper):
    """Stores the action the env receives."""

    def step(self, action):
        self.received = np.array(action, copy=True)
        return self.env.step(action)


class AsymmetricEnv(gym.Env):
    """A 2-D action in [0, 2] x [-1, 3]; the observation is the last action."""

    action_space = spaces.Box(np.array([0.0, -1.0], np.float32), np.array([2.0, 3.0], np.float32))
    observation_space = spaces.Box(-10, 10, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.asarray(action, np.float32), 0.0, False, False, {}


def affine(u, low, high):
    return low + (u + 1.0) * (high - low) / 2.0


def test_clip_mode_maps_and_clips():
    rec = Recorder(AsymmetricEnv())
    env = ActionBounds(rec, mode="clip")
    assert env.action_space == spaces.Box(-1, 1, (2,), np.float32)
    env.reset(seed=0)
    low, high = AsymmetricEnv.action_space.low, AsymmetricEnv.action_space.high
    for u in ([-1.0, 1.0], [0.0, 0.0], [0.5, -0.25]):
        *_, info = env.step(np.array(u, np.float32))
        np.testing.assert_allclose(rec.received, affine(np.array(u), low, high), rtol=1e-6)
        assert info["action_saturated"] is False
    *_, info = env.step(np.array([3.0, -0.5], np.float32))
    np.testing.assert_allclose(rec.received, affine(np.array([1.0, -0.5]), low, high), rtol=1e-6)
    assert info["action_saturated"] is True and info["saturated_steps"] == 1
    *_, info = env.step(np.array([-7.0, 9.0], np.float32))
    np.testing.assert_allclose(rec.received, low * [1, 0] + high * [0, 1])
    assert info["saturated_steps"] == 2
    env.reset()
    *_, info = env.step(np.zeros(2, np.float32))
    assert info["saturated_steps"] == 0  # counted per episode


def test_tanh_mode_squashes():
    rec = Recorder(AsymmetricEnv())
    env = ActionBounds(rec, mode="tanh", tanh_saturation=0.95)
    env.reset(seed=0)
    low, high = AsymmetricEnv.action_space.low, AsymmetricEnv.action_space.high
    u = np.array([0.3, -1.5], np.float32)
    *_, info = env.step(u)
    np.testing.assert_allclose(rec.received, affine(np.tanh(u), low, high), rtol=1e-6)
    assert info["action_saturated"] is False  # |tanh(-1.5)| = 0.905 < 0.95
    *_, info = env.step(np.array([0.0, 2.0], np.float32))  # tanh(2) = 0.964 > 0.95
    assert info["action_saturated"] is True and info["saturated_steps"] == 1
    *_, info = env.step(np.array([40.0, -40.0], np.float32))
    assert np.all((rec.received >= low) & (rec.received <= high))


def test_double_integrator_bounds():
    rec = Recorder(DoubleIntegratorEnv())
    env = ActionBounds(rec)
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    np.testing.assert_allclose(rec.received, [2.5])


def test_errors():
    with pytest.raises(TypeError, match="Box"):
        ActionBounds(gym.make("CartPole-v1"))
    inf_env = AsymmetricEnv()
    inf_env.action_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    with pytest.raises(ValueError, match="finite"):
        ActionBounds(inf_env)
    with pytest.raises(ValueError, match="mode"):
        ActionBounds(AsymmetricEnv(), mode="sigmoid")
    with pytest.raises(ValueError, match="tanh_saturation"):
        ActionBounds(AsymmetricEnv(), mode="tanh", tanh_saturation=1.0)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_check_env_and_spec():
    check_env(ActionBounds(DoubleIntegratorEnv()), skip_render_check=True)
    check_env(ActionBounds(DoubleIntegratorEnv(), mode="tanh"), skip_render_check=True)
    wrapped = ActionBounds(gym.make("Pendulum-v1"), mode="tanh")
    again = gym.make(wrapped.spec)
    assert isinstance(again, ActionBounds) and again.mode == "tanh"
    assert again.action_space == wrapped.action_space
