"""smoothgym.noise.NoiseSpec: parsing, checks, labels, zero-ness, "paper" and round trips."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import smoothgym  # noqa: F401
from smoothgym.envs.double_integrator import DoubleIntegratorEnv, DoubleIntegratorVectorEnv
from smoothgym.noise import NoiseSpec
from smoothgym.setups import PaperSetup
from smoothgym.wrappers import ObservationNoise, RecordActionFluctuation
from smoothgym.wrappers import vector as V

SETTINGS = settings(max_examples=60, deadline=None)
SIGMAS = st.floats(0, 1e6, allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize(
    ("value", "label"),
    [
        (None, "0"),
        (0, "0"),
        (0.0, "0"),
        (-0.0, "0"),
        (0.1, "0.1"),
        (np.float32(0.1), "0.1"),
        (2, "2"),
        (1e-5, "1e-05"),
        (0.123456789, "0.123457"),  # %g: six significant digits
        ("paper", "paper"),
        ([0.1, 0.2], "[0.1, 0.2]"),
        ((0.0, 2), "[0, 2]"),
        (np.array([0.01, 0.5]), "[0.01, 0.5]"),
        ([0.1], "[0.1]"),  # one value per dimension, not a number
    ],
)
def test_label_is_the_table_and_json_key(value, label):
    assert NoiseSpec(value).label == label


def test_labels_are_those_of_the_agents_tables():
    from agents.runs.evaluate import noise_label

    for value in (None, 0.0, 0.01, 0.002, 1e-5, 0.123456789, "paper", [0.1, 0.2], (0.0, 2)):
        assert NoiseSpec(value).label == noise_label(value), value


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0.1", NoiseSpec(0.1)),
        (" 0 ", NoiseSpec(None)),
        ("1e-3", NoiseSpec(0.001)),
        ("paper", NoiseSpec("paper")),
        ("[0.1, 0.2]", NoiseSpec([0.1, 0.2])),
        ("[0.5]", NoiseSpec([0.5])),
    ],
)
def test_parse_reads_a_command_line_word(text, expected):
    assert NoiseSpec.parse(text) == expected


@pytest.mark.parametrize("text", ["", "papers", "-0.1", "nan", "inf", "[0.1, x]", "[]", "0,1"])
def test_parse_rejects_other_words_naming_the_argument(text):
    with pytest.raises(ValueError, match="--obs-noise must be"):
        NoiseSpec.parse(text, "--obs-noise")


def test_parse_takes_only_strings():
    with pytest.raises(TypeError, match="obs_noise must be a string"):
        NoiseSpec.parse(0.1)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("bad", "error", "match"),
    [
        (-0.1, ValueError, r"noise must be >= 0, got -0.1"),
        ([0.1, -1e-9], ValueError, "noise must be >= 0"),
        (float("nan"), ValueError, "noise must be finite"),
        ([0.1, float("inf")], ValueError, "noise must be finite"),
        ("papers", ValueError, "noise must be a number, a sequence or 'paper'"),
        ("0.1", ValueError, "noise must be a number, a sequence or 'paper'"),
        (True, TypeError, "noise must be a number"),
        ({"x": 1}, TypeError, "noise must be a number"),
        (["0.1"], TypeError, "noise must be a number"),
        ([[0.1], [0.1, 0.2]], TypeError, "noise must be a number"),
        (0.1j, ValueError, "noise must be real"),
        ([], ValueError, "noise must have one value per observation dimension"),
    ],
)
def test_bad_values_raise_a_value_error_naming_the_argument(bad, error, match):
    with pytest.raises(error, match=match) as info:
        NoiseSpec(bad, "noise")
    assert isinstance(info.value, ValueError)  # a wrong type is a ValueError too


def test_is_zero_and_is_paper():
    for zero in (None, 0, 0.0, [0.0, 0.0], np.zeros((2, 3))):
        assert NoiseSpec(zero).is_zero and not NoiseSpec(zero).is_paper
    for nonzero in (1e-300, [0.0, 0.1]):
        assert not NoiseSpec(nonzero).is_zero
    paper = NoiseSpec("paper")
    assert paper.is_paper and not paper.is_zero  # not known before it is resolved


def test_resolve_reads_the_paper_level_through_wrappers_and_vector_envs():
    env = RecordActionFluctuation(ObservationNoise(gym.make("SmoothGym/VehicleSine-v0"), 0.1))
    assert NoiseSpec("paper").resolve(env) == NoiseSpec(0.002)
    sync = gym.make_vec("SmoothGym/DoubleIntegrator-v0", 2, vectorization_mode="sync")
    assert NoiseSpec("paper").resolve(sync) == NoiseSpec(0.2)
    assert NoiseSpec("paper").resolve(DoubleIntegratorVectorEnv(3)) == NoiseSpec(0.2)
    setup = PaperSetup(gym.make("Pendulum-v1"), paper_obs_noise=[0.0, 0.0, 0.1])
    assert NoiseSpec("paper").resolve(setup).value == [0.0, 0.0, 0.1]
    assert NoiseSpec("paper").resolve(PaperSetup(gym.make("Pendulum-v1"), 0.0)).is_zero
    assert NoiseSpec(0.3).resolve(setup) == NoiseSpec(0.3)  # only "paper" is resolved
    with pytest.raises(ValueError, match="obs_noise='paper' needs .* PendulumEnv does not"):
        NoiseSpec("paper").resolve(gym.make("Pendulum-v1"))


def test_per_dimension():
    np.testing.assert_array_equal(NoiseSpec(0.2).per_dimension((2,)), [0.2, 0.2])
    np.testing.assert_array_equal(NoiseSpec([0.1, 0.3]).per_dimension((2,)), [0.1, 0.3])
    flat = NoiseSpec([1, 2, 3, 4, 5, 6]).per_dimension((2, 3))
    np.testing.assert_array_equal(flat, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(NoiseSpec(flat).per_dimension((2, 3)), flat)
    assert flat.dtype == np.float64 and not flat.flags.writeable
    with pytest.raises(ValueError, match=r"sigma has 3 values \(shape \(3,\)\) but the observ"):
        NoiseSpec([0.1] * 3).per_dimension((2,), "sigma")
    with pytest.raises(ValueError, match=r"has 6 values \(shape \(3, 2\)\)"):
        NoiseSpec(np.ones((3, 2))).per_dimension((2, 3))
    with pytest.raises(ValueError, match="resolve it against the env first"):
        NoiseSpec("paper").per_dimension((2,))


def test_immutable_and_independent_of_its_input():
    values = np.array([0.1, 0.2])
    spec = NoiseSpec(values)
    values[0] = 5.0
    assert spec.value == [0.1, 0.2]
    with pytest.raises(AttributeError, match="immutable"):
        spec._sigma = None  # type: ignore[misc]
    assert copy.deepcopy(spec) == spec and pickle.loads(pickle.dumps(spec)) == spec


def test_equality_and_hash():
    assert NoiseSpec(0.1) == NoiseSpec(np.float64(0.1)) == NoiseSpec(NoiseSpec(0.1))
    assert NoiseSpec(None) == NoiseSpec(0) == NoiseSpec(-0.0)
    assert NoiseSpec(0.1) != NoiseSpec([0.1])  # a number and one value per dimension differ
    assert NoiseSpec("paper") != NoiseSpec(0.0) and NoiseSpec(0.1) != 0.1
    assert len({NoiseSpec(0.1), NoiseSpec(0.1), NoiseSpec("paper"), NoiseSpec([0.1])}) == 3


@SETTINGS
@given(value=st.one_of(SIGMAS, st.lists(SIGMAS, min_size=1, max_size=5), st.just("paper")))
def test_value_and_repr_round_trip(value):
    spec = NoiseSpec(value)
    assert NoiseSpec(spec.value) == spec
    assert eval(repr(spec), {"NoiseSpec": NoiseSpec}) == spec  # noqa: S307


@SETTINGS
@given(
    value=st.one_of(
        st.integers(0, 10**6).map(lambda k: k / 1000),
        st.lists(st.integers(0, 9999).map(lambda k: k / 100), min_size=1, max_size=5),
        st.just("paper"),
    )
)
def test_parse_of_the_label_gives_the_spec_back(value):
    # at most six significant digits: what %g writes without rounding
    spec = NoiseSpec(value)
    assert NoiseSpec.parse(spec.label) == spec


@SETTINGS
@given(sigma=st.one_of(SIGMAS, st.lists(SIGMAS, min_size=2, max_size=2)))
def test_observation_noise_takes_a_spec_as_it_takes_its_value(sigma):
    single = ObservationNoise(DoubleIntegratorEnv(), NoiseSpec(sigma))
    plain = ObservationNoise(DoubleIntegratorEnv(), sigma)
    np.testing.assert_array_equal(single.sigma, plain.sigma)
    assert single.noise_spec == NoiseSpec(sigma)
    vector = V.ObservationNoise(DoubleIntegratorVectorEnv(2), NoiseSpec(sigma))
    np.testing.assert_array_equal(vector.sigma, single.sigma)


def test_observation_noise_keeps_the_spec_as_given_and_is_re_creatable():
    env = ObservationNoise(gym.make("SmoothGym/DoubleIntegrator-v0"), NoiseSpec("paper"))
    assert env.noise_spec == NoiseSpec("paper")
    np.testing.assert_array_equal(env.sigma, [0.2, 0.2])
    again = gym.make(env.spec)  # the spec records "paper", not the NoiseSpec object
    assert env.spec.additional_wrappers[-1].kwargs["sigma"] == "paper"
    np.testing.assert_array_equal(again.reset(seed=4)[0], env.reset(seed=4)[0])
