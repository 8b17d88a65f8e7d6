"""Native vector envs: row by row equal to the single envs, under every autoreset mode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import smoothgym  # noqa: F401

IDS = ["SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0",
       "SmoothGym/VehicleDoubleLine-v0"]
N = 5


def make_vec(env_id: str, **kwargs):
    return gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)


def actions_for(env_id: str, steps: int, seed: int = 0) -> np.ndarray:
    """Random actions, a little beyond the bounds, so that episodes both terminate and truncate."""
    high = 5.0 if "Double" in env_id and "Vehicle" not in env_id else 0.4
    rng = np.random.default_rng(seed)
    scale = 60.0 if high == 5.0 else 1.2  # the double integrator needs a push to terminate
    return rng.uniform(-scale * high, scale * high, size=(steps, N, 1)).astype(np.float32)


@pytest.mark.parametrize("env_id", IDS)
def test_metadata_and_spaces(env_id: str) -> None:
    envs = make_vec(env_id)
    single = gym.make(env_id)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (N, *single.observation_space.shape)
    assert envs.unwrapped.max_episode_steps == 200
    assert envs.unwrapped.dt == single.unwrapped.dt


@pytest.mark.parametrize("env_id", IDS)
def test_next_step_rows_equal_single_envs(env_id: str) -> None:
    """Row i of the vector env seeded s is the single env seeded s + i, autoresets included."""
    envs = make_vec(env_id)
    singles = [gym.make(env_id) for _ in range(N)]
    obs, _ = envs.reset(seed=10)
    for i, env in enumerate(singles):
        np.testing.assert_allclose(obs[i], env.reset(seed=10 + i)[0], rtol=1e-6, atol=1e-6)
    needs_reset = [False] * N
    ends = 0
    for a in actions_for(env_id, 450):
        obs, rew, term, trunc, _ = envs.step(a)
        for i, env in enumerate(singles):
            if needs_reset[i]:  # NEXT_STEP: the action is ignored and the env is reset
                o, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, _ = env.step(a[i])
            np.testing.assert_allclose(obs[i], o, rtol=1e-6, atol=1e-6)
            assert rew[i] == pytest.approx(r, rel=1e-9, abs=1e-9)
            assert (term[i], trunc[i]) == (te, tr)
            needs_reset[i] = te or tr
            ends += te or tr
    assert ends >= N  # both kinds of episode end were crossed
    assert term.dtype == np.bool_ and rew.shape == (N,)


@pytest.mark.parametrize("env_id", IDS)
def test_same_step_final_obs_and_reset_obs(env_id: str) -> None:
    envs = make_vec(env_id, autoreset_mode="SameStep")
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    singles = [gym.make(env_id) for _ in range(N)]
    envs.reset(seed=3)
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    seen_final = 0
    for a in actions_for(env_id, 250, seed=1):
        obs, rew, term, trunc, info = envs.step(a)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(a[i])
            assert rew[i] == pytest.approx(r, rel=1e-9, abs=1e-9)
            assert (term[i], trunc[i]) == (te, tr)
            if te or tr:
                assert info["_final_obs"][i]
                np.testing.assert_allclose(info["final_obs"][i], o, rtol=1e-6, atol=1e-6)
                o = env.reset()[0]
                seen_final += 1
            np.testing.assert_allclose(obs[i], o, rtol=1e-6, atol=1e-6)
    assert seen_final >= N


def test_disabled_autoreset_requires_reset_mask() -> None:
    envs = make_vec(IDS[0], autoreset_mode=AutoresetMode.DISABLED)
    envs.reset(seed=0, options={"state": [19.99, 5.0]})
    _, _, term, _, _ = envs.step(np.zeros((N, 1), np.float32))
    assert term.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        envs.step(np.zeros((N, 1), np.float32))
    mask = np.array([True, False, True, False, True])
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": mask.astype(int)})
    obs, _ = envs.reset(options={"reset_mask": np.ones(N, bool), "state": [0.5, 0.0]})
    np.testing.assert_allclose(obs, np.tile([0.5, 0.0], (N, 1)))


def test_seed_list_and_reproducibility() -> None:
    envs = make_vec(IDS[1])
    a, _ = envs.reset(seed=[7, 8, 9, 10, 11])
    b, _ = envs.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    c, _ = envs.reset(seed=8)
    assert not np.array_equal(b, c)
    np.testing.assert_array_equal(b[1:], c[:-1])
    with pytest.raises(ValueError, match="list of 5 seeds"):
        envs.reset(seed=[1, 2])


@pytest.mark.parametrize("env_id", IDS)
def test_bad_batched_actions(env_id: str) -> None:
    envs = make_vec(env_id)
    obs0, _ = envs.reset(seed=0)
    for bad in (np.zeros((N,)), np.zeros((N + 1, 1)), np.full((N, 1), np.nan)):
        with pytest.raises(ValueError):
            envs.step(bad)
    obs1, *_ = envs.step(np.zeros((N, 1), np.float32))
    ref = make_vec(env_id)
    ref.reset(seed=0)
    np.testing.assert_array_equal(obs1, ref.step(np.zeros((N, 1), np.float32))[0])


def test_vehicle_reset_options_per_env_and_info() -> None:
    envs = make_vec(IDS[2])
    t0 = np.arange(N, dtype=float)
    state = np.zeros((N, 4))
    state[:, 0] = np.linspace(-0.5, 0.5, N)
    obs, info = envs.reset(options={"t0": t0, "state": state})
    np.testing.assert_allclose(info["t"], t0)
    np.testing.assert_allclose(obs[:, 0], state[:, 0], atol=1e-7)
    np.testing.assert_allclose(info["constraint"], np.abs(state[:, 0]) - 0.1)
    np.testing.assert_array_equal(info["cost"], (np.abs(state[:, 0]) > 0.1).astype(float))
    assert info["_cost"].all() and info["ground_state"].shape == (N, 4)
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        envs.reset(options={"state": np.zeros((N, 3))})


def test_constructor_errors() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(IDS[0], num_envs=0, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_vec(IDS[0], autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="render"):
        make_vec(IDS[1], render_mode="rgb_array")
    with pytest.raises(ValueError, match="preview"):
        make_vec(IDS[1], preview=-2)


def test_custom_episode_length() -> None:
    envs = gym.make_vec(IDS[0], num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=3)
    envs.reset(seed=0)
    truncs = [envs.step(np.zeros((2, 1), np.float32))[3].all() for _ in range(4)]
    assert truncs == [False, False, True, False]
