"""Action-smoothness metrics: pure NumPy functions over one episode's action sequence.

Every function takes ``actions`` shaped

- ``(T,)``: one episode of a one-dimensional action,
- ``(T, action_dim)``: one episode,
- ``(B, T, action_dim)``: a batch of ``B`` episodes of equal length (the result has shape ``(B,)``),

and scores the time axis (the one of length ``T``). Differences are only ever taken inside the
given sequence, so pass one episode at a time (or a batch of equal-length episodes): never
concatenate episodes. ``window=N`` scores only the first ``N`` steps (the paper scored the first
500 of 1000 steps for cartpole and reacher); a shorter episode is scored whole.

Convention for short sequences: a metric that needs ``k`` consecutive actions and gets fewer
(an episode of one step for the first differences, of two steps for the second difference, a
constant sequence for the energy fraction) scores ``0.0``: there was no observable fluctuation.
It never returns NaN. An empty sequence (``T = 0``) is an error; an empty batch
(``B = 0``, shape ``(0, T, action_dim)``) gives empty results (shape ``(0,)``) from every function.

See ``docs/metrics.md`` for the formulas, the variants chosen and a worked example.

Examples:
    >>> from smoothgym import metrics
    >>> metrics.fluctuation_ratio([1.0, 0.5, 0.5, -1.0])  # (0.5 + 0 + 1.5) / 3
    0.6666666666666666
    >>> float(metrics.total_variation([[0.0, 0.0], [3.0, 4.0]]))  # |3| + |4|
    7.0
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import numpy.typing as npt

from smoothgym import validation

__all__ = [
    "discrete_fluctuation",
    "fluctuation_ratio",
    "high_frequency_energy",
    "ragged_scores",
    "second_difference",
    "smoothness_sm",
    "smoothness_scores",
    "total_variation",
]

ArrayLike = npt.ArrayLike
Score = Any  # a Python float for one episode, an ndarray of shape (B,) for a batch


def _as_actions(actions: ArrayLike, window: int | None, *, discrete: bool = False) -> np.ndarray:
    """Validate ``actions`` and return a float64 (or integer) array shaped (B, T, D)."""
    arr = np.asarray(actions)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise validation.ArgumentTypeError(
            f"actions must be a numeric array, got dtype {arr.dtype}"
        )
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"actions must be real, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[None, :, None]
    elif arr.ndim == 2:
        arr = arr[None]
    elif arr.ndim != 3:
        raise ValueError(
            "actions must have shape (T,), (T, action_dim) or (B, T, action_dim), "
            f"got ndim={arr.ndim} with shape {arr.shape}"
        )
    if arr.shape[1] == 0:
        raise ValueError("actions must contain at least one step (T >= 1), got T = 0")
    if arr.shape[2] == 0:
        raise ValueError("actions must have at least one action dimension, got action_dim = 0")
    window = validation.optional_positive_int(window, "window")
    if window is not None:
        arr = arr[:, :window]
    if not discrete:
        arr = arr.astype(np.float64, copy=False)
        if not np.isfinite(arr).all():
            raise ValueError("actions must be finite (found NaN or inf)")
    return arr


def _check_dt(dt: float) -> float:
    return validation.positive_real(dt, "dt", "seconds (the sampling period)")


def _out(values: np.ndarray, batched: bool) -> Score:
    return values if batched else float(values[0])


def _prepare(actions: ArrayLike, window: int | None) -> tuple[np.ndarray, bool]:
    """Validated float64 actions as a time-major (T, B, D) view, and whether input was batched."""
    return np.moveaxis(_as_actions(actions, window), 1, 0), np.ndim(actions) == 3


# ------------------------------------------------------------------ cores
# x is time-major (T, B, D), float32 or float64 (sums accumulate in float64). Episode j may
# occupy only rows offset[j] .. offset[j] + length[j] - 1 of a shared block (the vector wrapper
# scores episodes of different lengths in one call); with offset=None every episode is the
# whole block. Time-major is the layout of the wrappers' buffers: no copy, contiguous rows.

ALL_SCORES = ("fluctuation", "sm", "tv", "d2")


def _valid_rows(t: int, offset: np.ndarray, length: np.ndarray) -> np.ndarray:
    r = np.arange(t)[:, None]
    return (r >= offset) & (r < offset + length)


def _abs_sum(v: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Sum over time of |v| (T, B, D) -> (T, B) L1 norms summed -> (B,), in float64."""
    a = np.abs(v)
    a = a[..., 0] if a.shape[-1] == 1 else a.sum(axis=-1, dtype=np.float64)
    if valid is not None:
        a = np.where(valid, a, 0.0)
    return a.sum(axis=0, dtype=np.float64)


def _l2_sum(v: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Sum over time of the Euclidean norms of (T, B, D) -> (B,), in float64."""
    if v.shape[-1] == 1:
        return _abs_sum(v, valid)
    n = np.sqrt(np.einsum("tbd,tbd->tb", v, v, dtype=np.float64))
    if valid is not None:
        n = np.where(valid, n, 0.0)
    return n.sum(axis=0)


def _per_step(total: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``total / count``, 0 where there is nothing to count."""
    return np.where(count > 0, total / np.maximum(count, 1), 0.0)


def _diff_scores(
    x: np.ndarray,
    offset: np.ndarray | None = None,
    length: np.ndarray | None = None,
    which: tuple[str, ...] = ALL_SCORES,
) -> dict[str, np.ndarray]:
    """Fluctuation ratio, total variation and mean second-difference norm (those in ``which``)."""
    t, b = x.shape[:2]
    if t < 2:
        return {k: np.zeros(b) for k in ("fluctuation", "tv", "d2") if k in which}
    d = np.subtract(x[1:], x[:-1])
    out: dict[str, np.ndarray] = {}
    if offset is None or length is None:  # whole columns: scalar counts, no masks
        if "fluctuation" in which:
            out["fluctuation"] = _l2_sum(d, None) / (t - 1)
        if "tv" in which:
            out["tv"] = _abs_sum(d, None)
        if "d2" in which:
            out["d2"] = (
                _l2_sum(np.subtract(d[1:], d[:-1]), None) / (t - 2) if t > 2 else np.zeros(b)
            )
        return out
    valid = _valid_rows(t, offset, length)
    vd = valid[1:] & valid[:-1]
    if "fluctuation" in which:
        out["fluctuation"] = _per_step(_l2_sum(d, vd), length - 1)
    if "tv" in which:
        out["tv"] = _abs_sum(d, vd)
    if "d2" in which:
        if t < 3:
            out["d2"] = np.zeros(b)
        else:
            vdd = vd[1:] & vd[:-1]
            out["d2"] = _per_step(_l2_sum(np.subtract(d[1:], d[:-1]), vdd), length - 2)
    return out


def _change_fraction(
    codes: np.ndarray, offset: np.ndarray | None = None, length: np.ndarray | None = None
) -> np.ndarray:
    """Fraction of steps whose (any component of the) action changed, (B,)."""
    t, b = codes.shape[:2]
    if length is None:
        length = np.full(b, t)
    if t < 2:
        return np.zeros(b)
    changed = (codes[1:] != codes[:-1]).any(axis=-1)
    if offset is not None:
        valid = _valid_rows(t, offset, length)
        changed &= valid[1:] & valid[:-1]
    return _per_step(changed.sum(axis=0, dtype=np.float64), length - 1)


def _spectrum(x: np.ndarray) -> np.ndarray:
    """rfft over time of (T, B, D) -> (B, D, K), computed on contiguous float64 rows."""
    t, b, d = x.shape
    # A 2-D transposing cast (B*D, T) is several times cheaper than the 3-D transpose(1, 2, 0).
    rows = np.ascontiguousarray(x.reshape(t, b * d).T, dtype=np.float64)
    return np.fft.rfft(rows, axis=-1).reshape(b, d, t // 2 + 1)


def _sm_core(x: np.ndarray) -> np.ndarray:
    """CAPS Sm of equal-length episodes (T, B, D) -> (B,)."""
    n = x.shape[0]
    m = n // 2
    if m < 1:
        return np.zeros(x.shape[1])
    amp = np.abs(_spectrum(x)[..., :m])  # (B, D, M); A_i = (2/N) |X_i|
    per_dim = amp @ _sm_weights(n)  # (B, D)
    return per_dim[:, 0] if per_dim.shape[1] == 1 else per_dim.mean(axis=1)


@functools.lru_cache(maxsize=64)
def _sm_weights(n: int) -> np.ndarray:
    """``(2/N) * (f_i / (f_s/2)) / M = (2/N) (2i/N) / M`` for ``i < M = N // 2`` (read-only)."""
    m = n // 2
    w = np.arange(m, dtype=np.float64) * (4.0 / (n * n * m))
    w.setflags(write=False)
    return w


def _hf_core(x: np.ndarray, dt: float, cutoff: float) -> np.ndarray:
    """High-frequency energy fraction of equal-length episodes (T, B, D) -> (B,)."""
    n = x.shape[0]
    power = np.abs(_spectrum(x)) ** 2  # (B, D, K), K = n // 2 + 1
    kk = power.shape[-1]
    w = np.full(kk, 2.0)
    w[0] = 0.0  # the mean is not a fluctuation
    if n % 2 == 0:
        w[-1] = 1.0  # the Nyquist bin has no mirror image
    per_bin = (power * w).sum(axis=1)  # (B, K)
    total = per_bin.sum(axis=1)
    high = per_bin[:, np.arange(kk) / (n * dt) > cutoff].sum(axis=1)
    # Relative tolerance: a constant sequence leaves only round-off energy.
    scale = np.einsum("tbd,tbd->b", x, x, dtype=np.float64) * n
    safe = total > 1e-24 * np.maximum(scale, 1e-300)
    return np.where(safe, high / np.where(safe, total, 1.0), 0.0)


def _spectral(
    core: Any, x: np.ndarray, offset: np.ndarray | None, length: np.ndarray | None
) -> np.ndarray:
    """Apply an equal-length spectral core to ragged episodes, one call per distinct length."""
    if offset is None or length is None:
        return core(x)
    out = np.zeros(x.shape[1])
    for w in np.unique(length):
        group = np.flatnonzero(length == w)
        rows = offset[group][None, :] + np.arange(w)[:, None]  # (w, g)
        out[group] = core(x[rows, group[None, :]])
    return out


def ragged_scores(
    x: np.ndarray,
    dt: float,
    offset: np.ndarray | None = None,
    length: np.ndarray | None = None,
    *,
    codes: np.ndarray | None = None,
    hf_cutoff: float | None = None,
    which: tuple[str, ...] = ALL_SCORES,
) -> dict[str, np.ndarray]:
    """The scores of :func:`smoothness_scores` for many episodes stored in one block, unchecked.

    ``x`` is time-major ``(T, B, D)`` (float32 or float64; sums accumulate in float64); episode
    ``j`` is rows ``offset[j] .. offset[j] + length[j] - 1`` of column ``j`` (the whole column
    when ``offset`` is None). ``codes`` (same layout) are raw discrete actions: then
    "fluctuation" is their change fraction and ``x`` is their one-hot encoding. ``which``
    selects among "fluctuation", "sm", "tv", "d2" ("hf" is added when ``hf_cutoff`` is given).
    Arguments are trusted (no validation): this is the fast path the wrappers use; call the
    public functions for checked input.
    """
    diff_which = which if codes is None else tuple(k for k in which if k != "fluctuation")
    diff = _diff_scores(x, offset, length, diff_which) if diff_which else {}
    scores: dict[str, np.ndarray] = {}
    for key in ALL_SCORES:  # canonical order
        if key not in which:
            continue
        if key == "sm":
            scores[key] = _spectral(_sm_core, x, offset, length)
        elif key == "fluctuation" and codes is not None:
            scores[key] = _change_fraction(codes, offset, length)
        else:
            scores[key] = diff[key]
    if hf_cutoff is not None:
        scores["hf"] = _spectral(lambda y: _hf_core(y, dt, hf_cutoff), x, offset, length)
    return scores


def fluctuation_ratio(actions: ArrayLike, window: int | None = None) -> Score:
    """Action fluctuation ratio of the LipsNet paper (eq. 3).

    ``xi = 1/(T-1) * sum_{t=1}^{T-1} ||a_t - a_{t-1}||_2`` for actions ``a_0 .. a_{T-1}``: the
    mean Euclidean norm of consecutive action differences (the paper's ``1/T sum_{t=1}^{T}``
    over an episode indexed ``a_0 .. a_T``). Units: those of the action. ``T = 1`` gives 0.
    """
    x, batched = _prepare(actions, window)
    return _out(_diff_scores(x, which=("fluctuation",))["fluctuation"], batched)


def total_variation(actions: ArrayLike, window: int | None = None) -> Score:
    """Total variation ``sum_{t=1}^{T-1} sum_d |a_{t,d} - a_{t-1,d}|``.

    Variant: an L1 sum over both time and action dimensions, not normalised by the length (so it
    grows with the episode; divide by ``T - 1`` for a per-step rate). ``T = 1`` gives 0.
    """
    x, batched = _prepare(actions, window)
    return _out(_diff_scores(x, which=("tv",))["tv"], batched)


def second_difference(actions: ArrayLike, window: int | None = None) -> Score:
    """Mean second-difference norm ``1/(T-2) sum_{t=2}^{T-1} ||a_t - 2 a_{t-1} + a_{t-2}||_2``.

    A discrete "acceleration" of the actions: zero for any linear ramp, so it separates jitter
    from steady change. ``T <= 2`` gives 0.
    """
    x, batched = _prepare(actions, window)
    return _out(_diff_scores(x, which=("d2",))["d2"], batched)


def smoothness_sm(actions: ArrayLike, dt: float, window: int | None = None) -> Score:
    """CAPS frequency-weighted smoothness ``Sm`` (Mysore et al., 2021).

    For each action dimension with samples ``a_0 .. a_{N-1}`` taken every ``dt`` seconds
    (``f_s = 1/dt``): amplitudes ``A_i = (2/N) |FFT(a)_i|`` at the exact FFT bin frequencies
    ``f_i = i f_s / N`` for the ``M = N // 2`` lowest bins ``i = 0 .. M-1`` (the Nyquist bin of an
    even ``N`` is not included), and

        ``Sm = 2 / (M f_s) * sum_i A_i f_i  =  mean_i A_i * f_i / (f_s / 2)``,

    then averaged over action dimensions. The DC bin has ``f_0 = 0``, so a constant offset adds
    nothing. ``Sm`` has the units of the action; ``dt`` only matters through ``f_i / f_s = i/N``,
    so Sm does not actually depend on ``dt`` (it is kept so the call states the sampling period and
    to validate it). Variant note: some implementations space the frequencies as
    ``linspace(0, f_s/2, N//2)`` instead of the FFT bins, which scales Sm by about
    ``N/(N-2)``. ``N < 2`` gives 0.
    """
    _check_dt(dt)
    x, batched = _prepare(actions, window)
    return _out(_sm_core(x), batched)


def high_frequency_energy(
    actions: ArrayLike, dt: float, cutoff: float, window: int | None = None
) -> Score:
    """Fraction of the actions' spectral energy above ``cutoff`` Hz.

    With the one-sided spectrum ``X_k = rfft(a)_k`` at ``f_k = k / (N dt)`` and one-sided weights
    ``w_k = 2`` (``w_{N/2} = 1`` for even N) so that the energies add up as in Parseval,

        ``E_hf = sum_{d} sum_{k >= 1, f_k > cutoff} w_k |X_{k,d}|^2 /
                 sum_{d} sum_{k >= 1} w_k |X_{k,d}|^2``.

    Variant: the DC bin is left out (the mean is removed), so a constant offset changes nothing;
    energies are pooled over action dimensions before dividing. A constant sequence (no
    fluctuation energy) or ``N = 1`` gives 0. The result is in [0, 1].
    """
    dt = _check_dt(dt)
    cutoff = validation.nonnegative_real(cutoff, "cutoff", "Hz")
    x, batched = _prepare(actions, window)
    return _out(_hf_core(x, dt, cutoff), batched)


def discrete_fluctuation(actions: ArrayLike, window: int | None = None) -> Score:
    """Fraction of steps whose action differs from the previous one (Chen et al., 2021).

    ``1/(T-1) * sum_{t=1}^{T-1} [a_t != a_{t-1}]`` for discrete actions (integers of any dtype);
    for vector-valued actions (shape ``(T, D)``) a step counts as changed if any component
    changed. ``T = 1`` gives 0.
    """
    a = _as_actions(actions, window, discrete=True)
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise ValueError("actions must be finite (found NaN or inf)")
    return _out(_change_fraction(np.moveaxis(a, 1, 0)), np.ndim(actions) == 3)


def smoothness_scores(
    actions: ArrayLike,
    dt: float,
    window: int | None = None,
    *,
    discrete: bool = False,
    hf_cutoff: float | None = None,
) -> dict[str, Score]:
    """All scores of one episode (or a batch of equal-length episodes) as a dict.

    Keys: ``"fluctuation"`` (:func:`fluctuation_ratio`, or :func:`discrete_fluctuation` when
    ``discrete``), ``"sm"`` (:func:`smoothness_sm`), ``"tv"`` (:func:`total_variation`),
    ``"d2"`` (:func:`second_difference`) and, when ``hf_cutoff`` is given, ``"hf"``
    (:func:`high_frequency_energy`). For discrete actions pass the one-hot encoding with
    ``discrete=True``: the change fraction is computed on it, the other scores treat it as a
    vector-valued action (a change between two actions is a step of length sqrt(2)).
    This is what :class:`smoothgym.wrappers.RecordActionFluctuation` reports.
    """
    dt = _check_dt(dt)
    if hf_cutoff is not None:
        hf_cutoff = validation.nonnegative_real(hf_cutoff, "hf_cutoff", "Hz")
    x, batched = _prepare(actions, window)
    scores = ragged_scores(x, dt, codes=x if discrete else None, hf_cutoff=hf_cutoff)
    return {key: _out(value, batched) for key, value in scores.items()}
