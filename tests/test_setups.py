"""The paper's DMControl (Shimmy) and Humanoid (MuJoCo) setups, and their lazy imports."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import smoothgym  # noqa: F401
from smoothgym import metrics
from smoothgym.setups import DMC_SETUPS, PAPER_SETUPS, scoring_window
from smoothgym.wrappers import ObservationNoise, RecordActionFluctuation
from smoothgym.wrappers import vector as V

DMC_IDS = {
    "SmoothGym/CartpoleSwingup-v0": ("cartpole-swingup", 5, 1, 0.01),
    "SmoothGym/ReacherEasy-v0": ("reacher-easy", 6, 2, 0.02),
    "SmoothGym/CheetahRun-v0": ("cheetah-run", 17, 6, 0.01),
    "SmoothGym/WalkerWalk-v0": ("walker-walk", 24, 6, 0.025),
}


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def test_paper_noise_table_with_dimension_fixes():
    # paper table 15, fixed to the suite's observation sizes: reacher has 6 dimensions (the
    # table lists 7), cheetah 17 (the table lists 18 values)
    assert DMC_SETUPS["cartpole-swingup"].paper_obs_noise == (0.1, 0.1, 0.1, 0.2, 0.2)
    assert DMC_SETUPS["reacher-easy"].paper_obs_noise == (0.001,) * 6
    cheetah = [0.01, 0.01, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.5, 0.05, 0.1]
    assert list(DMC_SETUPS["cheetah-run"].paper_obs_noise) == cheetah + [0.5] * 6
    assert DMC_SETUPS["walker-walk"].paper_obs_noise == (0.25,) * 24
    for setup in DMC_SETUPS.values():
        assert len(setup.paper_obs_noise) == setup.obs_size
    assert DMC_SETUPS["cartpole-swingup"].fluctuation_window == 500
    assert DMC_SETUPS["reacher-easy"].fluctuation_window == 500
    assert set(PAPER_SETUPS) == {*DMC_IDS, "SmoothGym/Humanoid-v0"}
    assert all(i in gym.registry for i in PAPER_SETUPS)


def test_import_smoothgym_imports_nothing_heavy():
    code = (
        "import sys, smoothgym, smoothgym.wrappers, smoothgym.setups, smoothgym.metrics;"
        "print(sorted(m for m in ('shimmy', 'dm_control', 'mujoco', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("env_id", list(DMC_IDS))
def test_dmc_setup(env_id):
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    name, obs_dim, act_dim, dt = DMC_IDS[env_id]
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 1000
    assert env.observation_space.shape == (obs_dim,) and env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Box(-1, 1, (act_dim,), env.action_space.dtype)
    assert env.unwrapped.dt == pytest.approx(dt)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (obs_dim,)
    # the flat observation is the dm_control dict in the documented key order
    raw = gym.make(env_id).unwrapped
    raw_obs, _ = raw.reset(seed=0)
    keys = [k for k, _ in DMC_SETUPS[name].obs_keys]
    assert sorted(raw_obs) == keys  # alphabetical, whatever order dm_control uses
    np.testing.assert_allclose(obs, np.concatenate([np.ravel(raw_obs[k]) for k in keys]), rtol=1e-6)
    obs, reward, term, trunc, _ = env.step(np.zeros(act_dim))
    assert env.observation_space.contains(obs) and np.isfinite(reward)


@pytest.mark.parametrize("env_id", list(DMC_IDS))
def test_dmc_paper_noise(env_id):
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    name = DMC_IDS[env_id][0]
    env = gym.make(env_id, obs_noise="paper")
    sigma = np.array(DMC_SETUPS[name].paper_obs_noise)
    np.testing.assert_array_equal(env.get_wrapper_attr("sigma"), sigma)
    obs, info = env.reset(seed=3)
    assert (np.abs(obs - info["clean_obs"]) <= sigma * (1 + 1e-5) + 1e-7).all()
    wrapped = ObservationNoise(gym.make(env_id), "paper")  # what agents do with a made env
    np.testing.assert_array_equal(wrapped.sigma, sigma)
    again = gym.make(env_id, obs_noise="paper")
    np.testing.assert_array_equal(again.reset(seed=3)[0], obs)  # same seed, same noise and state
    assert not np.array_equal(again.reset(seed=4)[0], obs)


def test_dmc_episode_is_1000_steps_and_scored():
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    env = RecordActionFluctuation(gym.make("SmoothGym/CartpoleSwingup-v0"), window=500)
    assert env.dt == pytest.approx(0.01)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(1, 1001):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 1))
        assert not term
        assert trunc == (t == 1000)
    assert info["smoothness"]["l"] == 1000


def test_missing_shimmy_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "shimmy", None)
    with pytest.raises(ImportError, match=r'pip install "smoothgym\[dmc\]"'):
        gym.make("SmoothGym/WalkerWalk-v0")


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r'pip install "smoothgym\[mujoco\]"'):
        gym.make("SmoothGym/Humanoid-v0")


def test_dmc_bad_setup():
    with pytest.raises(ValueError, match="setup must be one of"):
        gym.make("SmoothGym/CheetahRun-v0", setup="cheetah-walk")


def test_scoring_window_is_the_papers():
    # section 4.3 / appendix G: the first 500 of 1000 steps for cartpole and reacher only
    assert scoring_window("SmoothGym/CartpoleSwingup-v0") == 500
    assert scoring_window("SmoothGym/ReacherEasy-v0") == 500
    assert scoring_window("smoothgym:SmoothGym/ReacherEasy-v0") == 500
    for env_id in ("SmoothGym/CheetahRun-v0", "SmoothGym/WalkerWalk-v0", "SmoothGym/Humanoid-v0",
                   "SmoothGym/DoubleIntegrator-v0", "Pendulum-v1", "Not/Registered-v0"):
        assert scoring_window(env_id) is None, env_id
    with pytest.raises(ValueError, match="env_id"):
        scoring_window(None)
    # the wrappers' default ("auto") applies it; other envs score every step
    assert RecordActionFluctuation(gym.make("SmoothGym/DoubleIntegrator-v0")).window is None
    assert RecordActionFluctuation(gym.make("Pendulum-v1")).window is None


def _cartpole_scores(window, seed=0):
    """Scores of one 1000-step cartpole episode under uniform random actions, and the actions."""
    env = RecordActionFluctuation(gym.make("SmoothGym/CartpoleSwingup-v0"), window=window)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (1000, 1))
    for a in actions:
        *_, info = env.step(a)
    return env, info["smoothness"], actions


def test_paper_window_is_the_default_scoring_on_purpose():
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    env, auto, actions = _cartpole_scores("auto")
    assert env.window == 500 and auto["l"] == 1000
    assert auto["fluctuation"] == pytest.approx(metrics.fluctuation_ratio(actions[:500]))
    assert auto["sm"] == pytest.approx(metrics.smoothness_sm(actions[:500], 0.01))
    # window=None scores every step: a different number, on purpose
    _, every, _ = _cartpole_scores(None)
    assert every["fluctuation"] == pytest.approx(metrics.fluctuation_ratio(actions))
    assert every["fluctuation"] != pytest.approx(auto["fluctuation"], rel=1e-9)
    # the vector wrapper applies the same default to vector envs of the setup
    venv = V.RecordActionFluctuation(
        gym.make_vec("SmoothGym/CartpoleSwingup-v0", 2, vectorization_mode="sync")
    )
    assert venv.window == 500


def test_dmc_render_fps_is_the_control_rate():
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    for env_id, (*_, dt) in DMC_IDS.items():
        env = gym.make(env_id)
        assert env.metadata["render_fps"] == round(1 / dt), env_id  # Shimmy says 10
        assert env.unwrapped.metadata["render_fps"] == round(1 / env.unwrapped.dt)


def test_dmc_fluctuation_of_the_actions_the_env_received():
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    env = RecordActionFluctuation(gym.make("SmoothGym/ReacherEasy-v0"))
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.5, 1.5, (1000, 2))  # beyond [-1, 1]: clipped by ActionBounds
    for a in actions:
        *_, info = env.step(a)
    clipped = np.clip(actions, -1, 1)[:500]  # what the env received, in the paper's window
    assert info["smoothness"]["fluctuation"] == pytest.approx(metrics.fluctuation_ratio(clipped))


@pytest.mark.parametrize(("version", "obs_dim"), [("v5", 348), ("v4", 376)])
def test_humanoid(version, obs_dim):
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    env = gym.make("SmoothGym/Humanoid-v0", version=version)
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space == gym.spaces.Box(-1, 1, (17,), np.float32)
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.dt == pytest.approx(0.015)
    env.reset(seed=0)
    u = np.linspace(-1, 1, 17, dtype=np.float32)
    u[0] = 3.0  # clipped to 1
    _, _, _, _, info = env.step(u)
    expected = 0.4 * np.clip(u, -1, 1)  # Humanoid's actuators are bounded to [-0.4, 0.4]
    np.testing.assert_allclose(env.unwrapped.data.ctrl, expected, rtol=1e-6)
    assert info["action_saturated"] is True


def test_humanoid_noise_options():
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    paper = gym.make("SmoothGym/Humanoid-v0", obs_noise="paper")  # the paper used none
    assert "clean_obs" not in paper.reset(seed=0)[1]
    assert (ObservationNoise(gym.make("SmoothGym/Humanoid-v0"), "paper").sigma == 0).all()
    noisy = gym.make("SmoothGym/Humanoid-v0", obs_noise=0.01, action_mode="tanh")
    obs, info = noisy.reset(seed=0)
    assert 0 < np.abs(obs - info["clean_obs"]).max() <= 0.01 + 1e-7
    assert isinstance(noisy.env.env.env, ObservationNoise)
    with pytest.raises(ValueError, match="version"):
        gym.make("SmoothGym/Humanoid-v0", version="v3")


def test_humanoid_defaults_to_the_papers_376_observations():
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    assert gym.make("SmoothGym/Humanoid-v0").observation_space.shape == (376,)


def test_humanoid_fluctuation_in_env_units():
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, (20, 17)).astype(np.float32)
    scores = {}
    for units in ("env", "agent"):
        env = RecordActionFluctuation(
            gym.make("SmoothGym/Humanoid-v0", max_episode_steps=len(actions)), units=units
        )
        env.reset(seed=0)
        for a in actions:
            *_, term, trunc, info = env.step(a)
            if term:  # the humanoid fell: score the steps it took
                break
        steps = info["smoothness"]["l"]
        scores[units] = info["smoothness"]["fluctuation"]
    # the actuator commands, in [-0.4, 0.4]: the agent's clipped actions times 0.4
    env_units = 0.4 * np.clip(actions[:steps].astype(np.float64), -1, 1)
    assert scores["env"] == pytest.approx(metrics.fluctuation_ratio(env_units), rel=1e-5)
    assert scores["agent"] == pytest.approx(metrics.fluctuation_ratio(actions[:steps]), rel=1e-5)


# ------------------------------------------------------- bad actions never reach the physics
def _bad_actions(shape):
    """NaN, inf, None and a wrong shape, each with the error SmoothGym's own envs raise."""
    from smoothgym import validation

    nan = np.zeros(shape)
    nan[0] = np.nan
    inf = np.zeros(shape, np.float32)
    inf[-1] = -np.inf
    wrong = np.zeros((shape[0] + 1,))
    out = []
    for bad in (nan, inf, None, wrong, "0"):
        with pytest.raises(ValueError) as expected:
            validation.check_action(bad, shape)
        out.append((bad, str(expected.value)))
    return out


def _assert_bad_actions_rejected(env_id, **kwargs):
    """Each bad action raises check_action's ValueError, and the episode goes on as if it had
    not been sent: the same observations as an env that was only sent the good actions."""
    env, clean = gym.make(env_id, **kwargs), gym.make(env_id, **kwargs)
    shape = env.action_space.shape
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, clean.reset(seed=0)[0])
    good = np.linspace(-0.5, 0.5, int(np.prod(shape)), dtype=np.float32).reshape(shape)
    for bad, message in _bad_actions(shape):
        with pytest.raises(ValueError) as got:
            env.step(bad)
        assert str(got.value) == message, (env_id, bad)
        obs = env.step(good)[0]
        np.testing.assert_array_equal(obs, clean.step(good)[0])
        assert np.isfinite(obs).all()


@pytest.mark.parametrize("env_id", list(DMC_IDS))
def test_dmc_rejects_bad_actions_before_the_physics(env_id):
    pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
    pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    _assert_bad_actions_rejected(env_id)
    _assert_bad_actions_rejected(env_id, obs_noise="paper")


def test_humanoid_rejects_bad_actions_before_the_physics():
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    _assert_bad_actions_rejected("SmoothGym/Humanoid-v0")
    _assert_bad_actions_rejected("SmoothGym/Humanoid-v0", version="v5", action_mode="tanh")


def test_smoothgym_envs_raise_the_same_errors():
    """The reference the setups follow: SmoothGym's own envs and check_action agree."""
    env = gym.make("SmoothGym/DoubleIntegrator-v0")
    env.reset(seed=0)
    for bad, message in _bad_actions((1,)):
        with pytest.raises(ValueError) as got:
            env.step(bad)
        assert str(got.value) == message
