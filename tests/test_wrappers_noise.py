"""ObservationNoise: distribution, reproducibility, spaces, errors, check_env, specs, obs_noise=."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import smoothgym  # noqa: F401  (registers the envs)
from smoothgym.envs.double_integrator import DoubleIntegratorEnv
from smoothgym.envs.vehicle_tracking import VehicleTrackingEnv
from smoothgym.wrappers import ObservationNoise


def noise_samples(env: gym.Env, steps: int, seed: int = 0) -> np.ndarray:
    """(steps + 1, obs_dim) of noisy - clean, under a zero policy (the noise ignores the state)."""
    out = []
    obs, info = env.reset(seed=seed)
    out.append(obs.astype(np.float64) - info["clean_obs"])
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        out.append(obs.astype(np.float64) - info["clean_obs"])
        if term or trunc:
            obs, info = env.reset()
    return np.array(out)


def test_uniform_noise_bounds_mean_and_spread():
    sigma = np.array([0.2, 0.05])
    env = ObservationNoise(DoubleIntegratorEnv(), sigma)
    d = noise_samples(env, 3000)
    n = len(d)
    assert (np.abs(d) <= sigma * (1 + 1e-5) + 1e-6).all()
    assert (np.abs(d).max(axis=0) > 0.95 * sigma).all()  # the whole interval is used
    # U(-s, s): mean 0, std s / sqrt(3); 5-sigma tolerance on the sample mean
    std = sigma / np.sqrt(3)
    assert (np.abs(d.mean(axis=0)) < 5 * std / np.sqrt(n)).all()
    np.testing.assert_allclose(d.std(axis=0), std, rtol=0.05)


def test_gaussian_noise_mean_and_spread():
    sigma = 0.1
    env = ObservationNoise(DoubleIntegratorEnv(), sigma, distribution="gaussian")
    d = noise_samples(env, 3000)
    assert (np.abs(d.mean(axis=0)) < 5 * sigma / np.sqrt(len(d))).all()
    np.testing.assert_allclose(d.std(axis=0), sigma, rtol=0.05)
    assert np.abs(d).max() > sigma  # not bounded by sigma, unlike the uniform


def test_dimensions_and_steps_are_independent():
    env = ObservationNoise(DoubleIntegratorEnv(), 1.0)
    d = noise_samples(env, 3000)
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 0.1
    assert abs(np.corrcoef(d[1:, 0], d[:-1, 0])[0, 1]) < 0.1


def test_same_seed_same_noise_and_stream_continues():
    a = noise_samples(ObservationNoise(DoubleIntegratorEnv(), 0.2), 50, seed=3)
    b = noise_samples(ObservationNoise(DoubleIntegratorEnv(), 0.2), 50, seed=3)
    c = noise_samples(ObservationNoise(DoubleIntegratorEnv(), 0.2), 50, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    env = ObservationNoise(DoubleIntegratorEnv(), 0.2)
    first = env.reset(seed=3)
    second = env.reset()  # no seed: the noise stream goes on
    assert not np.allclose(first[0] - first[1]["clean_obs"], second[0] - second[1]["clean_obs"])


def test_noise_does_not_touch_the_env_rng_and_is_not_its_stream():
    seed = 11
    clean_env = DoubleIntegratorEnv()
    expected, _ = clean_env.reset(seed=seed)
    env = ObservationNoise(DoubleIntegratorEnv(), 0.2)
    obs, info = env.reset(seed=seed)
    np.testing.assert_array_equal(info["clean_obs"], expected)  # same start state
    # the noise is not the env's own stream (seeded with the same integer) in disguise
    gen = np.random.default_rng(seed)
    same_stream = (2 * gen.random(2, dtype=np.float32) - 1) * np.float32(0.2)
    assert not np.allclose(obs - info["clean_obs"], same_stream, atol=1e-6)


def test_space_and_dtype_preserved_and_clean_obs():
    env = ObservationNoise(VehicleTrackingEnv(), 0.002)
    assert env.observation_space == env.env.observation_space
    obs, info = env.reset(seed=0)
    assert obs.dtype == env.observation_space.dtype == np.float32
    assert obs.shape == info["clean_obs"].shape
    assert not np.array_equal(obs, info["clean_obs"])
    obs, *_, info = env.step(np.zeros(1, np.float32))
    assert obs.dtype == np.float32 and "clean_obs" in info


def test_clean_obs_of_nested_noise_is_the_noiseless_one():
    env = ObservationNoise(ObservationNoise(DoubleIntegratorEnv(), 0.1), 0.1)
    clean_env = DoubleIntegratorEnv()
    _, info = env.reset(seed=5)
    np.testing.assert_array_equal(info["clean_obs"], clean_env.reset(seed=5)[0])


def test_clip_keeps_observations_in_a_bounded_space():
    env = ObservationNoise(gym.make("Pendulum-v1"), 0.5)
    low, high = env.observation_space.low, env.observation_space.high
    obs, _ = env.reset(seed=0)
    hits = 0
    for _ in range(200):
        obs, *_ = env.step(np.zeros(1, np.float32))
        assert env.observation_space.contains(obs)
        hits += int(np.any((obs == low) | (obs == high)))
    assert hits > 0  # clipping actually happened (cos and sin live in [-1, 1])
    unclipped = ObservationNoise(gym.make("Pendulum-v1"), 0.5, clip=False)
    unclipped.reset(seed=0)
    outside = [
        not unclipped.observation_space.contains(unclipped.step(np.zeros(1, np.float32))[0])
        for _ in range(200)
    ]
    assert any(outside)


def test_paper_sigma_from_the_env_class():
    assert ObservationNoise(DoubleIntegratorEnv(), "paper").sigma.tolist() == [0.2, 0.2]
    env = ObservationNoise(VehicleTrackingEnv(), "paper")
    np.testing.assert_array_equal(env.sigma, np.full(env.observation_space.shape, 0.002))


# ---------------------------------------------------------------- errors at construction
class DictObsEnv(gym.Env):
    observation_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Box(-1, 1, (1,))})
    action_space = spaces.Discrete(2)


def test_bad_sigma_errors():
    env = DoubleIntegratorEnv()
    with pytest.raises(ValueError, match=r"3 values .* observation has 2 dimensions"):
        ObservationNoise(env, [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match=">= 0"):
        ObservationNoise(env, -0.1)
    with pytest.raises(ValueError, match=">= 0"):
        ObservationNoise(env, [0.1, -0.1])
    for bad in (float("nan"), float("inf"), [0.1, float("nan")]):
        with pytest.raises(ValueError, match="finite"):
            ObservationNoise(env, bad)
    with pytest.raises(ValueError, match="'paper'"):
        ObservationNoise(env, "papers")
    with pytest.raises(TypeError, match="sigma"):
        ObservationNoise(env, {"x": 1})
    with pytest.raises(ValueError, match="paper_obs_noise"):
        ObservationNoise(gym.make("Pendulum-v1"), "paper")
    with pytest.raises(ValueError, match="distribution"):
        ObservationNoise(env, 0.1, distribution="laplace")


def test_unsupported_observation_spaces():
    with pytest.raises(TypeError, match="FlattenObservation"):
        ObservationNoise(DictObsEnv(), 0.1)
    with pytest.raises(TypeError, match="Box"):
        ObservationNoise(gym.make("FrozenLake-v1"), 0.1)
    flat = gym.wrappers.FlattenObservation(DictObsEnv())
    assert ObservationNoise(flat, [0.1, 0.2, 0.3]).sigma.shape == (3,)


# ---------------------------------------------------------------- Gymnasium integration
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_check_env_on_wrapped_smoothgym_envs():
    for cls in (DoubleIntegratorEnv, VehicleTrackingEnv):
        check_env(ObservationNoise(cls(), "paper"), skip_render_check=True)
    env = gym.make("SmoothGym/VehicleDoubleLine-v0", obs_noise="paper")
    assert type(env.unwrapped) is VehicleTrackingEnv
    check_env(env.unwrapped, skip_render_check=True)


def test_recreate_from_spec():
    wrapped = ObservationNoise(gym.make("Pendulum-v1"), [0.1, 0.2, 0.3], distribution="gaussian")
    again = gym.make(wrapped.spec)
    assert isinstance(again, ObservationNoise)
    np.testing.assert_array_equal(again.sigma, wrapped.sigma)
    np.testing.assert_array_equal(again.reset(seed=2)[0], wrapped.reset(seed=2)[0])


@pytest.mark.parametrize(
    ("env_id", "paper"),
    [
        ("SmoothGym/DoubleIntegrator-v0", 0.2),
        ("SmoothGym/VehicleSine-v0", 0.002),
        ("SmoothGym/VehicleDoubleLine-v0", 0.002),
    ],
)
def test_obs_noise_kwarg_of_registered_envs(env_id, paper):
    plain = gym.make(env_id)
    assert "clean_obs" not in plain.reset(seed=0)[1]
    env = gym.make(env_id, obs_noise="paper")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["clean_obs"], plain.reset(seed=0)[0])
    assert np.abs(obs - info["clean_obs"]).max() <= paper * (1 + 1e-5)
    dim = plain.observation_space.shape[0]
    per_dim = gym.make(env_id, obs_noise=[0.0] * (dim - 1) + [0.5])
    obs, info = per_dim.reset(seed=0)
    np.testing.assert_array_equal(obs[:-1], info["clean_obs"][:-1])
    assert obs[-1] != info["clean_obs"][-1]
    # the spec records obs_noise, so the env is re-creatable
    again = gym.make(env.spec)
    np.testing.assert_array_equal(again.reset(seed=1)[0], env.reset(seed=1)[0])
    with pytest.raises(ValueError, match=f"observation has {dim} dimensions"):
        gym.make(env_id, obs_noise=[0.1] * (dim + 1))
