"""agents.analysis.stats against hand computations and properties (Agarwal et al. 2021 "
"definitions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.analysis import stats

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
samples = st.lists(finite, min_size=1, max_size=12)


def test_iqm_of_known_samples() -> None:
    # n = 8: cut 2 from each end, mean of the middle four 3, 4, 5, 6.
    assert stats.iqm([100, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # n = 5: floor(5 / 4) = 1 cut from each end: mean(2, 3, 4).
    assert stats.iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)
    # n = 3: nothing is cut (floor(3 / 4) = 0): the plain mean.
    assert stats.iqm([1, 2, 9]) == pytest.approx(4.0)


def test_mean_std_is_population_std() -> None:
    mean, std = stats.mean_std([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5
    assert std == pytest.approx(math.sqrt((1.5**2 + 0.5**2) * 2 / 4))


@pytest.mark.parametrize("value", [0.0, -3.25, 7.0])
def test_ci_of_a_constant_sample_is_a_point(value: float) -> None:
    point, low, high = stats.iqm_ci([value] * 5)
    assert point == low == high == value
    point, low, high = stats.iqm_ci([[value] * 3, [value] * 4])  # stratified
    assert point == low == high == value


def test_ci_needs_two_scores() -> None:
    point, low, high = stats.iqm_ci([2.0])
    assert point == 2.0 and math.isnan(low) and math.isnan(high)


def test_ci_is_seeded_and_brackets_the_iqm() -> None:
    x = np.random.default_rng(3).normal(size=10)
    a, b = stats.iqm_ci(x, seed=7), stats.iqm_ci(x, seed=7)
    assert a == b
    point, low, high = a
    assert x.min() <= low <= point <= high <= x.max()
    _, low2, high2 = stats.iqm_ci(x, seed=8)
    assert (low2, high2) != (low, high)  # the seed is the bootstrap's


def test_stratified_bootstrap_resamples_within_strata() -> None:
    # Two strata, each constant: every resample has the same union, so the CI is a point,
    # unlike the pooled bootstrap of the same 8 scores.
    strata = [[0.0] * 4, [10.0] * 4]
    point, low, high = stats.iqm_ci(strata)
    assert point == low == high == 5.0
    _, low_pooled, high_pooled = stats.iqm_ci(sum(strata, []))
    assert low_pooled < 5.0 < high_pooled


def test_probability_of_improvement_by_hand() -> None:
    # x = (2, 3), y = (1, 3): pairs (2>1) 1, (2<3) 0, (3>1) 1, (3=3) 1/2 -> 2.5 / 4.
    assert stats.probability_of_improvement([2, 3], [1, 3]) == pytest.approx(0.625)
    assert stats.probability_of_improvement([2, 3], [1, 3], higher_is_better=False) == \
        pytest.approx(0.375)
    assert stats.probability_of_improvement([5, 6], [1, 2]) == 1.0


@settings(max_examples=50, deadline=None)
@given(samples)
def test_a_method_identical_to_the_baseline_has_poi_one_half(x: list[float]) -> None:
    assert stats.probability_of_improvement(x, x) == 0.5
    assert stats.probability_of_improvement(x, x, higher_is_better=False) == 0.5
    point, low, high = stats.poi_ci([(x, x)])
    assert point == 0.5
    if len(x) >= 2 and len(set(x)) > 1:
        assert low <= 0.5 <= high


@settings(max_examples=50, deadline=None)
@given(samples, samples)
def test_poi_is_antisymmetric(x: list[float], y: list[float]) -> None:
    p, q = stats.probability_of_improvement(x, y), stats.probability_of_improvement(y, x)
    assert p + q == pytest.approx(1.0)
    assert stats.probability_of_improvement(x, y, higher_is_better=False) == pytest.approx(q)


def test_poi_over_tasks_is_the_mean_of_per_task_pois() -> None:
    pairs = [([2.0, 3.0], [1.0, 3.0]), ([0.0, 0.0], [1.0, 1.0])]
    point, low, high = stats.poi_ci(pairs, n_resamples=500)
    assert point == pytest.approx((0.625 + 0.0) / 2)
    assert 0.0 <= low <= point <= high <= 0.5


@settings(max_examples=30, deadline=None)
@given(st.lists(finite, min_size=2, max_size=10))
def test_summary_agrees_with_its_parts(x: list[float]) -> None:
    s = stats.summarize(x, n_resamples=200)
    assert s.n == len(x)
    assert s.iqm == pytest.approx(stats.iqm(x))
    assert (s.mean, s.std) == pytest.approx(stats.mean_std(x))
    assert min(x) - 1e-9 <= s.ci_low <= s.iqm + 1e-9 <= s.ci_high + 2e-9 <= max(x) + 3e-9


@pytest.mark.parametrize("bad", [[], [1.0, math.nan], [[1.0, 2.0]]])
def test_bad_scores_are_a_value_error(bad: list) -> None:
    with pytest.raises(ValueError, match="scores"):
        stats.iqm(bad)


def test_column_intervals_agree_with_one_column_at_a_time() -> None:
    a = np.random.default_rng(0).normal(size=(6, 4))
    a[:, 2] = 1.5  # a constant column
    point, low, high = stats.iqm_ci_columns(a, n_resamples=300)
    for j in range(4):
        assert point[j] == pytest.approx(stats.iqm(a[:, j]))
        assert low[j] <= point[j] <= high[j]
    assert low[2] == high[2] == 1.5
    single = stats.iqm_ci_columns(a[:1])
    assert np.array_equal(single[1], single[0])


def test_iqm_cuts_a_quarter_from_each_end() -> None:
    """Samples on which a trim fraction of 0.2 (one score from each end of 8) and 0.25 (two)
    differ, by hand, and a sort-and-cut reference on random samples of every size."""
    x = [0.0, 0.0, 0.0, 1.0, 10.0, 20.0, 30.0, 1000.0]
    assert stats.iqm(x) == pytest.approx((0 + 1 + 10 + 20) / 4)  # 0.2 would give 61 / 6
    rng = np.random.default_rng(0)
    differ = 0
    for n in range(1, 41):
        sample = rng.standard_exponential(n) ** 3  # skewed: the cut matters
        cut = n // 4
        reference = np.sort(sample)[cut:n - cut].mean()
        assert stats.iqm(sample) == pytest.approx(reference, rel=1e-12)
        other = int(n * 0.2)
        differ += other != cut and not np.isclose(np.sort(sample)[other:n - other].mean(),
                                                  reference)
    assert differ > 10  # the reference tells 0.25 from 0.2 on many sizes
