"""Statistics for comparing RL methods over a few seeds (Agarwal et al. 2021, "Deep RL at the edge
of the statistical precipice").

- :func:`iqm`: the interquartile mean, the mean of the middle 50 % of the scores
  (``scipy.stats.trim_mean(x, 0.25)``: ``floor(n / 4)`` scores cut from each end, as rliable
  does). Robust to one outlying seed, less noisy than the median.
- :func:`iqm_ci`: a percentile bootstrap confidence interval of the IQM
  (``scipy.stats.bootstrap``, seeded). Given several strata (e.g. one array of seeds per task),
  each stratum is resampled separately: the *stratified* bootstrap.
- :func:`probability_of_improvement`: ``P(X > Y)`` for a run ``X`` of one method and ``Y`` of
  another (the Mann-Whitney U statistic over ``n * m``; ties count 1/2), and
  :func:`poi_ci`, its average over tasks with a stratified-bootstrap interval.
- :func:`permutation_p_value`: the one-sided permutation test of "X is better than Y" on the
  difference of means (``scipy.stats.permutation_test``, exact over every split for small
  samples: with 3 runs against 3 the smallest p-value there is is 1/20 = 0.05).
- :func:`mean_std`: the mean and the population standard deviation (``ddof=0``), the
  ``mean ± std`` most papers (and the LipsNet paper's tables) print.

With fewer than :data:`MIN_CI_N` (5) scores the percentile bootstrap interval of the IQM is the
range of the scores (a resample made of the smallest score alone, or with it three times in
four, is more likely than 2.5 %), so :func:`summarize` gives the range ``[min, max]`` and says so
(``Summary.interval == "range"``): it is not a 95 % confidence interval.

    >>> iqm([1, 2, 3, 4, 5, 6, 7, 100])
    4.5
    >>> probability_of_improvement([2.0, 3.0], [1.0, 3.0])
    0.625
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: Bootstrap resamples; 2000 is the usual minimum for a 95 % percentile interval.
N_RESAMPLES = 2000
CONFIDENCE = 0.95
#: Fewer scores than this: the bootstrap interval of the IQM is their range (module doc).
MIN_CI_N = 5


def _array(x: Any, name: str = "scores") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def iqm(scores: Sequence[float]) -> float:
    """Interquartile mean: the mean after cutting ``floor(n / 4)`` scores from each end."""
    return float(_iqm(_array(scores)))


def mean_std(scores: Sequence[float]) -> tuple[float, float]:
    """Mean and population standard deviation (``ddof=0``)."""
    a = _array(scores)
    return float(a.mean()), float(a.std())


def _bootstrap(samples: Sequence[np.ndarray], statistic: Any, *, confidence: float,
               n_resamples: int, seed: int) -> tuple[float, float]:
    """Percentile interval of ``statistic(*samples)``, each sample resampled separately."""
    from scipy.stats import bootstrap

    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if any(len(s) < 2 for s in samples):  # no spread to resample
        return math.nan, math.nan
    if all(np.all(s == s[0]) for s in samples):  # a constant sample: the interval is a point
        value = float(statistic(*[s[None, :] for s in samples], axis=-1)[0])
        return value, value
    res = bootstrap(tuple(samples), statistic, n_resamples=n_resamples, vectorized=True,
                    confidence_level=confidence, method="percentile",
                    rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm_ci(strata: Sequence[float] | Sequence[Sequence[float]], *,
           confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
           seed: int = 0) -> tuple[float, float, float]:
    """IQM of all scores and its stratified-bootstrap confidence interval ``(iqm, low, high)``.

    ``strata`` is one sequence of scores, or several (one per task: each resampled with
    replacement within itself, then the IQM of their union is taken). A stratum with fewer
    than two scores has no bootstrap interval: ``low`` and ``high`` are NaN.
    """
    groups = _strata(strata)
    point = float(_iqm(np.concatenate(groups)))

    def stat(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        return _iqm(np.concatenate(xs, axis=-1), axis=-1)

    low, high = _bootstrap(groups, stat, confidence=confidence, n_resamples=n_resamples,
                           seed=seed)
    return point, low, high


def iqm_ci_columns(scores: Any, *, confidence: float = CONFIDENCE, n_resamples: int = 500,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`iqm_ci` of every column of a (runs, points) array at once (e.g. a learning curve).

    Returns three arrays of length ``points``; with fewer than two runs the bounds are the IQM.
    """
    from scipy.stats import bootstrap

    a = np.asarray(scores, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0 or not np.all(np.isfinite(a)):
        raise ValueError(f"scores must be a finite (runs, points) array, got shape {a.shape}")
    point = _iqm(a, axis=0)
    if a.shape[0] < 2:
        return point, point.copy(), point.copy()
    low, high = point.copy(), point.copy()
    spread = ~np.all(a == a[0], axis=0)  # constant columns: the interval is a point
    if spread.any():
        res = bootstrap((a[:, spread],), lambda x, axis: _iqm(x, axis=axis), axis=0,
                        n_resamples=n_resamples, vectorized=True, confidence_level=confidence,
                        method="percentile", rng=np.random.default_rng(seed))
        low[spread], high[spread] = res.confidence_interval.low, res.confidence_interval.high
    return point, low, high


def _strata(strata: Any) -> list[np.ndarray]:
    if len(strata) and np.ndim(strata[0]) == 0:
        return [_array(strata)]
    if not len(strata):
        raise ValueError("scores must not be empty")
    return [_array(s, f"stratum {i}") for i, s in enumerate(strata)]


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Vectorised P(X > Y) + P(X == Y) / 2 over the last axis of ``x`` and ``y``."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def probability_of_improvement(x: Sequence[float], y: Sequence[float], *,
                               higher_is_better: bool = True) -> float:
    """``P(X > Y)``: the chance that a random run of ``x`` beats a random run of ``y``.

    Ties count one half, so identical samples give exactly 0.5. With
    ``higher_is_better=False`` (e.g. action fluctuation) "beats" means "is lower".
    """
    a, b = _array(x, "x"), _array(y, "y")
    if not higher_is_better:
        a, b = -a, -b
    return float(_poi(a, b))


def poi_ci(pairs: Sequence[tuple[Sequence[float], Sequence[float]]], *,
           higher_is_better: bool = True, confidence: float = CONFIDENCE,
           n_resamples: int = N_RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """Average over tasks of ``P(X_t > Y_t)``, with a stratified-bootstrap interval.

    ``pairs`` holds one ``(x, y)`` per task; every ``x`` and every ``y`` is resampled within
    itself (Agarwal et al. 2021, section 4.3). Returns ``(poi, low, high)``.
    """
    if not pairs:
        raise ValueError("pairs must hold at least one (x, y) task")
    sign = 1.0 if higher_is_better else -1.0
    samples: list[np.ndarray] = []
    for i, (x, y) in enumerate(pairs):
        samples += [sign * _array(x, f"x of task {i}"), sign * _array(y, f"y of task {i}")]
    point = float(np.mean([_poi(samples[2 * i], samples[2 * i + 1])
                           for i in range(len(pairs))]))

    def stat(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean([_poi(xs[2 * i], xs[2 * i + 1]) for i in range(len(xs) // 2)], axis=0)

    low, high = _bootstrap(samples, stat, confidence=confidence, n_resamples=n_resamples,
                           seed=seed)
    return point, low, high


def permutation_p_value(x: Sequence[float], y: Sequence[float], *,
                        higher_is_better: bool = True, n_resamples: int = 10_000,
                        seed: int = 0) -> float:
    """One-sided permutation p-value of "runs of ``x`` are better than runs of ``y``".

    The statistic is ``mean(x) - mean(y)`` (``-`` that with ``higher_is_better=False``); the
    p-value is the share of the splits of the pooled scores into groups of their sizes whose
    statistic is at least the observed one (``scipy.stats.permutation_test``, independent
    samples; exact when there are at most ``n_resamples`` splits, e.g. 20 for 3 against 3).
    NaN when either sample has a single score (no test).
    """
    from scipy.stats import permutation_test

    a, b = _array(x, "x"), _array(y, "y")
    if min(a.size, b.size) < 2:
        return math.nan
    sign = 1.0 if higher_is_better else -1.0

    def stat(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return sign * (np.mean(u, axis=axis) - np.mean(v, axis=axis))

    res = permutation_test((a, b), stat, permutation_type="independent", vectorized=True,
                           alternative="greater", n_resamples=n_resamples,
                           rng=np.random.default_rng(seed))
    return float(res.pvalue)


@dataclass(frozen=True)
class Summary:
    """Every number the report shows for one cell: n, IQM and its interval, mean and std.

    ``interval`` says what ``[ci_low, ci_high]`` is: ``"95 % CI"`` (the percentile bootstrap
    interval of the IQM) from :data:`MIN_CI_N` scores on, ``"range"`` (``[min, max]``) below.
    """

    n: int
    iqm: float
    ci_low: float
    ci_high: float
    mean: float
    std: float
    interval: str = "95 % CI"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def interval_name(n: int, confidence: float = CONFIDENCE) -> str:
    """What :func:`summarize` gives as the interval of ``n`` scores: a CI, their range, or
    none (one score)."""
    return "none" if n < 2 else "range" if n < MIN_CI_N else f"{confidence * 100:g} % CI"


def summarize(scores: Sequence[float], *, confidence: float = CONFIDENCE,
              n_resamples: int = N_RESAMPLES, seed: int = 0) -> Summary:
    """IQM with its interval and mean ± std of one sample (e.g. one score per seed): the
    bootstrap CI from :data:`MIN_CI_N` scores on, the range ``[min, max]`` below (what the
    bootstrap gives there, labelled as what it is)."""
    a = _array(scores)
    mean, std = mean_std(a)
    if 2 <= a.size < MIN_CI_N:  # one score: no interval (NaN, from iqm_ci)
        return Summary(int(a.size), iqm(a), float(a.min()), float(a.max()), mean, std,
                       interval_name(int(a.size), confidence))
    point, low, high = iqm_ci(a, confidence=confidence, n_resamples=n_resamples, seed=seed)
    return Summary(int(a.size), point, low, high, mean, std, interval_name(a.size, confidence))
