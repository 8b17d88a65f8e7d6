"""smoothgym.metrics against hand-computed values, independent formulas and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from smoothgym import metrics as M

CONTINUOUS = [M.fluctuation_ratio, M.total_variation, M.second_difference]


def sm(a, dt=0.05, window=None):
    return M.smoothness_sm(a, dt, window)


def hf(a, dt=0.1, cutoff=2.0, window=None):
    return M.high_frequency_energy(a, dt, cutoff, window)


ALL = [*CONTINUOUS, sm, hf, M.discrete_fluctuation]

episodes = hnp.arrays(
    np.float64,
    st.tuples(st.integers(1, 40), st.integers(1, 4)),
    elements=st.floats(-10, 10, allow_nan=False, width=64),
)


# ---------------------------------------------------------------- hand-computed values
def test_fluctuation_ratio_hand_values():
    # steps (3, 4) and (0, 0): norms 5 and 0
    assert M.fluctuation_ratio([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0]]) == pytest.approx(2.5)
    assert M.fluctuation_ratio([0.0, 1.0, 3.0]) == pytest.approx(1.5)  # 1-D: one action dim


def test_total_variation_and_second_difference_hand_values():
    assert M.total_variation([[0.0, 0.0], [1.0, -2.0], [0.0, 0.0]]) == pytest.approx(6.0)
    # squares: second differences 4 - 2 + 0 = 2 and 9 - 8 + 1 = 2
    assert M.second_difference([0.0, 1.0, 4.0, 9.0]) == pytest.approx(2.0)
    assert M.second_difference(np.arange(10.0)) == pytest.approx(0.0)  # a ramp has none


def test_sm_of_a_pure_tone():
    n, k, dt = 8, 2, 0.05
    fs = 1 / dt
    a = np.cos(2 * np.pi * k * np.arange(n) / n)
    # amplitude 1 at f = k fs / N, M = N // 2 bins: Sm = 2 / (M fs) * 1 * f
    expected = 2 / ((n // 2) * fs) * 1.0 * (k * fs / n)
    assert expected == pytest.approx(0.125)
    assert M.smoothness_sm(a, dt) == pytest.approx(expected)


def direct_sm(a: np.ndarray, dt: float) -> float:
    """Sm with an explicit DFT sum, per dimension, averaged (independent of numpy.fft)."""
    a = a.reshape(len(a), -1)
    n = len(a)
    m = n // 2
    fs = 1 / dt
    total = 0.0
    for d in range(a.shape[1]):
        s = 0.0
        for i in range(m):
            x = sum(
                a[t, d]
                * complex(math.cos(2 * math.pi * i * t / n), -math.sin(2 * math.pi * i * t / n))
                for t in range(n)
            )
            s += (2 / n) * abs(x) * (i * fs / n)
        total += 2 / (m * fs) * s if m else 0.0
    return total / a.shape[1]


@settings(max_examples=25, deadline=None)
@given(episodes)
def test_sm_matches_direct_dft(a):
    assert M.smoothness_sm(a, 0.02) == pytest.approx(direct_sm(a, 0.02), abs=1e-9)


def test_high_frequency_energy_hand_values():
    n, dt = 8, 0.1  # bins at 1.25 Hz steps, Nyquist 5 Hz
    t = np.arange(n)
    a = np.cos(2 * np.pi * 1 * t / n) + 2 * np.cos(2 * np.pi * 3 * t / n)
    # energies 1^2 (1.25 Hz) and 2^2 (3.75 Hz): 4 / 5 above 2 Hz
    assert M.high_frequency_energy(a, dt, 2.0) == pytest.approx(0.8)
    assert M.high_frequency_energy(a, dt, 4.0) == pytest.approx(0.0)
    alt = (-1.0) ** t  # all energy at Nyquist
    assert M.high_frequency_energy(alt, dt, 4.9) == pytest.approx(1.0)
    assert M.high_frequency_energy(alt + 3.0, dt, 0.0) == pytest.approx(1.0)  # DC left out


def test_discrete_fluctuation_hand_values():
    assert M.discrete_fluctuation([0, 0, 1, 1, 2]) == pytest.approx(0.5)
    assert M.discrete_fluctuation([[0, 1], [0, 1], [1, 1]]) == pytest.approx(0.5)
    assert M.discrete_fluctuation(np.array([3, 3, 3])) == 0.0


def test_window_scores_the_first_steps_only():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3))
    for f in ALL:
        assert f(a, window=20) == pytest.approx(f(a[:20]))
        assert f(a, window=500) == pytest.approx(f(a))  # a shorter episode is scored whole


def test_batched_equals_per_episode():
    rng = np.random.default_rng(1)
    batch = rng.normal(size=(4, 30, 2))
    for f in ALL:
        out = f(batch)
        assert isinstance(out, np.ndarray) and out.shape == (4,)
        np.testing.assert_allclose(out, [f(ep) for ep in batch])
    assert isinstance(M.fluctuation_ratio(batch[0]), float)


def test_smoothness_scores_dict():
    a = np.random.default_rng(2).normal(size=(30, 2))
    s = M.smoothness_scores(a, 0.05, hf_cutoff=3.0)
    assert s == pytest.approx(
        {
            "fluctuation": M.fluctuation_ratio(a),
            "sm": M.smoothness_sm(a, 0.05),
            "tv": M.total_variation(a),
            "d2": M.second_difference(a),
            "hf": M.high_frequency_energy(a, 0.05, 3.0),
        }
    )
    assert "hf" not in M.smoothness_scores(a, 0.05)


# ---------------------------------------------------------------- properties
@pytest.mark.parametrize("f", ALL)
@pytest.mark.parametrize("length", [1, 2, 3, 17])
def test_constant_actions_score_zero(f, length):
    value = f(np.full((length, 3), 0.7))
    assert value == 0.0 or value == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("f", ALL)
def test_single_step_episode_is_zero_not_nan(f):
    for a in ([1.5], [[1.0, -2.0]], np.ones((3, 1, 2))):
        v = np.asarray(f(a))
        assert not np.isnan(v).any()
        assert (v == 0.0).all()


@settings(max_examples=40, deadline=None)
@given(episodes, st.floats(-5, 5, allow_nan=False))
def test_shift_invariance(a, c):
    for f in [*CONTINUOUS, sm]:
        assert f(a + c) == pytest.approx(f(a), rel=1e-6, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(episodes, st.floats(-5, 5, allow_nan=False))
def test_scaling_by_c_scales_by_abs_c(a, c):
    for f in [*CONTINUOUS, sm]:
        assert f(c * a) == pytest.approx(abs(c) * f(a), rel=1e-6, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(episodes)
def test_energy_fraction_in_unit_interval_and_scale_free(a):
    v = hf(a)
    assert 0.0 <= v <= 1.0 + 1e-12
    if M.fluctuation_ratio(a) > 1e-3:
        assert hf(3.0 * a - 1.0) == pytest.approx(v, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(episodes)
def test_fluctuation_bounded_by_tv(a):
    # ||d||_2 <= ||d||_1, so (T-1) * xi <= TV
    t = len(a)
    assert (t - 1) * M.fluctuation_ratio(a) <= M.total_variation(a) + 1e-9


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("f", ALL)
def test_rejects_bad_shapes(f):
    with pytest.raises(ValueError, match="ndim"):
        f(np.float64(1.0))
    with pytest.raises(ValueError, match="ndim"):
        f(np.zeros((2, 2, 2, 2)))
    with pytest.raises(ValueError, match="T = 0"):
        f(np.zeros((0, 2)))


@pytest.mark.parametrize("f", [*CONTINUOUS, sm, hf])
def test_rejects_nan_and_inf(f):
    with pytest.raises(ValueError, match="finite"):
        f([0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="finite"):
        f([0.0, np.inf, 1.0])


@pytest.mark.parametrize("f", ALL)
def test_rejects_bad_window(f):
    for w in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="window"):
            f(np.zeros((5, 1)), window=w)


def test_rejects_bad_dt_and_cutoff():
    for dt in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt"):
            M.smoothness_sm(np.zeros(5), dt)
        with pytest.raises(ValueError, match="dt"):
            M.high_frequency_energy(np.zeros(5), dt, 1.0)
    with pytest.raises(TypeError, match="dt"):
        M.smoothness_sm(np.zeros(5), "0.1")
    for cutoff in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="cutoff"):
            M.high_frequency_energy(np.zeros(5), 0.1, cutoff)


def test_rejects_non_numeric():
    with pytest.raises(TypeError, match="numeric"):
        M.fluctuation_ratio(np.array(["a", "b"]))


def test_ragged_scores_equal_per_episode_scores():
    # episodes of different lengths at different offsets of one time-major block
    rng = np.random.default_rng(3)
    block = rng.normal(size=(30, 5, 2))
    offset = np.array([0, 3, 10, 0, 29])
    length = np.array([30, 20, 7, 2, 1])
    got = M.ragged_scores(block, 0.05, offset, length, hf_cutoff=4.0)
    for j in range(5):
        ep = block[offset[j] : offset[j] + length[j], j]
        want = M.smoothness_scores(ep, 0.05, hf_cutoff=4.0)
        for key, value in want.items():
            assert got[key][j] == pytest.approx(value, abs=1e-12), (key, j)
    codes = rng.integers(0, 3, size=(30, 5, 1))
    onehot = np.eye(3)[codes[..., 0]]
    got = M.ragged_scores(onehot, 0.05, offset, length, codes=codes, which=("fluctuation",))
    for j in range(5):
        ep = codes[offset[j] : offset[j] + length[j], j, 0]
        assert got["fluctuation"][j] == pytest.approx(M.discrete_fluctuation(ep))


def test_float32_input_sums_in_float64():
    a = np.random.default_rng(4).normal(size=(200, 1)).astype(np.float32)
    x = a[:, None, :]  # (T, 1, 1) time-major, float32
    got = M.ragged_scores(x, 0.05, which=("fluctuation", "tv"))
    assert got["fluctuation"][0] == pytest.approx(M.fluctuation_ratio(a), rel=1e-6)
    assert got["tv"][0] == pytest.approx(M.total_variation(a), rel=1e-6)
