"""What envs say about themselves: env_attr through wrappers, PaperSetup, the envs' models."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import smoothgym  # noqa: F401
from smoothgym.attributes import env_attr
from smoothgym.dynamics.models import DoubleIntegratorModel, VehicleTrackingModel, model_for_env
from smoothgym.envs.double_integrator import DoubleIntegratorEnv, DoubleIntegratorVectorEnv
from smoothgym.envs.vehicle_tracking import VehicleTrackingEnv, VehicleTrackingVectorEnv
from smoothgym.setups import PAPER_SETUPS, PaperSetup, scoring_window
from smoothgym.wrappers import ObservationNoise, RecordActionFluctuation
from smoothgym.wrappers import vector as V


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ------------------------------------------------------------------------------- env_attr
def test_env_attr_finds_the_outermost_layer_that_has_it():
    base = gym.make("Pendulum-v1")
    inner = PaperSetup(base, paper_obs_noise=0.1, scoring_window=7)
    outer = PaperSetup(ObservationNoise(inner, 0.0), paper_obs_noise=0.3)
    assert env_attr(inner, "paper_obs_noise") == 0.1
    assert env_attr(outer, "paper_obs_noise") == 0.3
    assert env_attr(outer, "scoring_window") is None  # the outer one says None: every step
    assert env_attr(ObservationNoise(inner, 0.0), "scoring_window") == 7
    assert env_attr(outer, "dt") == pytest.approx(0.05)  # Pendulum's, on the unwrapped env
    assert env_attr(base, "paper_obs_noise") is None
    assert env_attr(base, "paper_obs_noise", default="none") == "none"


def test_env_attr_of_vector_envs():
    native = V.RecordActionFluctuation(DoubleIntegratorVectorEnv(2))
    assert env_attr(native, "paper_obs_noise") == 0.2  # the native env's class attribute
    sync = gym.vector.SyncVectorEnv(
        [lambda: PaperSetup(gym.make("Pendulum-v1"), 0.5, scoring_window=3)] * 2
    )
    wrapped = V.RecordActionFluctuation(sync, window=None)
    assert env_attr(wrapped, "paper_obs_noise") == 0.5  # from the first sub-env's wrappers
    assert env_attr(wrapped, "scoring_window") == 3
    assert env_attr(wrapped, "no_such_attribute") is None


# ----------------------------------------------------------------------------- PaperSetup
def test_paper_setup_carries_the_papers_settings():
    env = PaperSetup(gym.make("Pendulum-v1"), paper_obs_noise=np.array([0.1, 0.1, 0.5]))
    assert env.paper_obs_noise == (0.1, 0.1, 0.5) and env.scoring_window is None
    np.testing.assert_array_equal(ObservationNoise(env, "paper").sigma, [0.1, 0.1, 0.5])
    assert RecordActionFluctuation(PaperSetup(gym.make("Pendulum-v1"), 0.0, 20)).window == 20
    again = gym.make(env.spec)  # re-creatable from its spec
    assert again.get_wrapper_attr("paper_obs_noise") == (0.1, 0.1, 0.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"paper_obs_noise": "paper"}, "paper_obs_noise must be the paper's level"),
        ({"paper_obs_noise": -1.0}, "paper_obs_noise must be >= 0"),
        ({"paper_obs_noise": [0.1, 0.1]}, "paper_obs_noise has 2 values .* 3 dimensions"),
        ({"paper_obs_noise": 0.1, "scoring_window": 0}, "scoring_window must be a positive"),
    ],
)
def test_paper_setup_checks_its_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PaperSetup(gym.make("Pendulum-v1"), **kwargs)


def test_paper_setup_passes_good_actions_on_unchanged():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-3, 3, (20, 1)).astype(np.float32)  # out of bounds: the env clips
    plain, setup = gym.make("Pendulum-v1"), PaperSetup(gym.make("Pendulum-v1"), 0.0)
    np.testing.assert_array_equal(plain.reset(seed=1)[0], setup.reset(seed=1)[0])
    for a in actions:
        np.testing.assert_array_equal(plain.step(a)[0], setup.step(a)[0])


def test_paper_setup_leaves_non_box_actions_to_the_env():
    env = PaperSetup(gym.make("CartPole-v1"), paper_obs_noise=0.0)
    env.reset(seed=0)
    assert env.step(1)[0].shape == (4,)


@pytest.mark.parametrize("env_id", sorted(PAPER_SETUPS))
def test_made_setups_carry_the_registered_window_and_set_nothing_on_the_library_env(env_id):
    if "Humanoid" in env_id:
        pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    else:
        pytest.importorskip("shimmy", reason="shimmy (smoothgym[dmc]) is not installed")
        pytest.importorskip("dm_control", reason="dm_control (smoothgym[dmc]) is not installed")
    env = gym.make(env_id)
    assert env_attr(env, "scoring_window") == scoring_window(env_id)
    assert RecordActionFluctuation(env).window == scoring_window(env_id)
    assert env_attr(env, "paper_obs_noise") is not None
    for name in ("paper_obs_noise", "scoring_window"):
        assert not hasattr(env.unwrapped, name), (env_id, name)


def test_smoothgym_envs_declare_their_window():
    for cls in (DoubleIntegratorEnv, DoubleIntegratorVectorEnv, VehicleTrackingEnv,
                VehicleTrackingVectorEnv):
        assert cls.scoring_window is None and cls.paper_obs_noise > 0


# ------------------------------------------------------------------------ the envs' models
def test_envs_name_their_model():
    assert repr(model_for_env(gym.make("SmoothGym/DoubleIntegrator-v0"))) == repr(
        DoubleIntegratorModel()
    )
    env = ObservationNoise(gym.make("SmoothGym/VehicleDoubleLine-v0", preview=3), "paper")
    model = model_for_env(env)
    assert isinstance(model, VehicleTrackingModel)
    assert (model.reference, model.preview, model.obs_dim) == ("double_line", 3, 8)
    vector = model_for_env(VehicleTrackingVectorEnv(2, reference="sine", preview=0))
    assert (vector.reference, vector.preview) == ("sine", 0)
    assert isinstance(model_for_env(DoubleIntegratorVectorEnv(2)), DoubleIntegratorModel)


def test_any_env_class_can_name_a_model():
    class WithModel(DoubleIntegratorEnv):
        def dynamics_model(self) -> DoubleIntegratorModel:
            return "my model"  # type: ignore[return-value]

    assert model_for_env(gym.wrappers.TimeLimit(WithModel(), 5)) == "my model"


def test_envs_without_a_model():
    with pytest.raises(ValueError, match="no differentiable model for PendulumEnv"):
        model_for_env(gym.make("Pendulum-v1"))


def test_mujoco_model_attribute_is_not_a_dynamics_model():
    """Gymnasium's MuJoCo envs have a ``model`` (the MjModel): not what model_for_env reads."""
    pytest.importorskip("mujoco", reason="mujoco (smoothgym[mujoco]) is not installed")
    with pytest.raises(ValueError, match="no differentiable model for HumanoidEnv"):
        model_for_env(gym.make("SmoothGym/Humanoid-v0"))
