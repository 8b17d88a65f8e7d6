"""Argument checks shared by SmoothGym's environments, wrappers, setups and metrics.

Each check has one behaviour wherever it is used: it returns the value in a canonical form
(a Python ``int`` or ``float``, a float64 array) or raises an error that names the argument,
before any state is touched. A value of the wrong *type* raises :class:`ArgumentTypeError`,
which is both a ``TypeError`` and a ``ValueError``: ``except ValueError`` catches every bad
argument, and code that expects Python's ``TypeError`` for a wrong type still gets one.

Examples:
    >>> from smoothgym import validation
    >>> validation.positive_int(3, "num_envs")
    3
    >>> validation.positive_int(0, "window")
    Traceback (most recent call last):
    ...
    ValueError: window must be a positive integer, got 0
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "ArgumentTypeError",
    "boolean",
    "check_action",
    "check_bounds",
    "check_options",
    "finite_array",
    "finite_real",
    "nonnegative_int",
    "nonnegative_real",
    "one_of",
    "optional_positive_int",
    "positive_int",
    "positive_real",
    "real_array",
    "real_in_closed_interval",
    "real_in_half_open_interval",
    "real_in_open_interval",
    "scalar_action",
    "seed",
    "sizes",
    "vector_seed",
]


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type (a TypeError, and a ValueError like every bad argument)."""


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def positive_int(value: Any, name: str) -> int:
    """``value`` as an ``int >= 1`` (bools and floats are rejected), else ValueError."""
    if not _is_int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def nonnegative_int(value: Any, name: str) -> int:
    """``value`` as an ``int >= 0`` (bools and floats are rejected), else ValueError."""
    if not _is_int(value) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def optional_positive_int(value: Any, name: str) -> int | None:
    """None, or ``value`` as an ``int >= 1`` (see :func:`positive_int`)."""
    if value is None:
        return None
    if not _is_int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer or None, got {value!r}")
    return int(value)


def positive_real(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite ``float > 0`` (e.g. a sampling period ``dt`` in seconds)."""
    what = f"a positive finite number{' of ' + unit if unit else ''}"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def nonnegative_real(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite ``float >= 0`` (e.g. a cut-off frequency in Hz)."""
    what = f"a finite number >= 0{' in ' + unit if unit else ''}"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def finite_real(value: Any, name: str) -> float:
    """``value`` as a finite ``float`` of any sign."""
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be a finite number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def real_in_closed_interval(value: Any, name: str, low: float, high: float) -> float:
    """``value`` as a float with ``low <= value <= high`` (e.g. a discount or a probability
    in [0, 1])."""
    what = f"a number in [{low:g}, {high:g}]"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not (low <= value <= high):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def real_in_open_interval(value: Any, name: str, low: float, high: float) -> float:
    """``value`` as a float with ``low < value < high``."""
    what = f"a number in ({low:g}, {high:g})"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not (low < value < high):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def real_in_half_open_interval(value: Any, name: str, low: float, high: float) -> float:
    """``value`` as a float with ``low < value <= high`` (e.g. a filter weight in (0, 1])."""
    what = f"a number in ({low:g}, {high:g}]"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not (low < value <= high):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def boolean(value: Any, name: str) -> bool:
    """``value`` as a ``bool``: True or False (NumPy's too), not 0, 1 or a string."""
    if not isinstance(value, (bool, np.bool_)):
        raise ArgumentTypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def one_of(value: Any, name: str, choices: Iterable[Any]) -> Any:
    """``value`` itself if it is one of ``choices``, else ValueError listing them."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def sizes(value: Any, name: str) -> tuple[int, ...]:
    """``value`` as a tuple of positive ints (layer widths; may be empty): ArgumentTypeError
    unless an iterable other than a string, ValueError unless every entry is an ``int >= 1``."""
    if isinstance(value, (str, bytes)):
        raise ArgumentTypeError(f"{name} must be a sequence of ints, got {value!r}")
    try:
        entries = tuple(value)
    except TypeError as exc:
        raise ArgumentTypeError(f"{name} must be a sequence of ints, got {value!r}") from exc
    if not all(_is_int(s) and s >= 1 for s in entries):
        raise ValueError(f"{name} must contain positive ints, got {value!r}")
    return tuple(int(s) for s in entries)


def seed(value: Any, name: str = "seed") -> int | None:
    """None or a non-negative ``int`` (what ``numpy.random.SeedSequence`` accepts)."""
    if value is None:
        return None
    if not _is_int(value):
        raise ArgumentTypeError(f"{name} must be a non-negative int or None, got {value!r}")
    if value < 0:
        raise ValueError(f"{name} must be a non-negative int or None, got {value!r}")
    return int(value)


def vector_seed(value: Any, num_envs: int, name: str = "seed") -> int | list[int | None] | None:
    """A vector env's seed: None, a non-negative int, or a list of ``num_envs`` of those."""
    if value is None or _is_int(value):
        return seed(value, name)
    if not isinstance(value, (list, tuple)):
        raise ArgumentTypeError(
            f"{name} must be a non-negative int, None or a list of {num_envs} of those, "
            f"got {value!r}"
        )
    if len(value) != num_envs:
        raise ValueError(
            f"{name} must be an int, None or a list of {num_envs} seeds, got a list of {len(value)}"
        )
    return [seed(s, f"{name}[{i}]") for i, s in enumerate(value)]


def real_array(value: Any, name: str, dtype: Any) -> np.ndarray:
    """``value`` as an array of ``dtype``, or ValueError (complex or non-numeric input).

    No shape or finiteness check: the cheap check of a wrapper's per-step action.
    """
    if getattr(value, "dtype", None) is not None and value.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got a complex value {value!r}")
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real array, got {value!r}") from exc


def finite_array(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite real float64 array (of ``shape`` if given), or ValueError."""
    if np.iscomplexobj(value):
        raise ValueError(f"{name} must be real, got a complex value {value!r}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def check_bounds(low: Any, high: Any, size: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast a ``(low, high)`` pair to ``(size,)`` arrays with ``low <= high``."""
    lo = np.broadcast_to(finite_array(low, f"{name} low"), (size,)).copy()
    hi = np.broadcast_to(finite_array(high, f"{name} high"), (size,)).copy()
    if (lo > hi).any():
        raise ValueError(f"{name}: low must be <= high, got low={lo.tolist()}, high={hi.tolist()}")
    return lo, hi


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a float64 array of ``shape``, or ValueError (wrong shape, complex, NaN, inf).

    Out-of-bound values are left to the environment, which clips them.
    """
    if np.iscomplexobj(action):
        raise ValueError(f"action must be real, got a complex action {action!r}")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be numeric with shape {shape}, got {action!r}") from exc
    if a.shape != shape:
        raise ValueError(
            f"action must have shape {shape} (the action space's), got shape {a.shape}"
        )
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite, got {a.tolist()}")
    return a


def scalar_action(action: Any) -> float:
    """The single value of a one-dimensional action, validated as :func:`check_action` does.

    The common case (a real float array of shape ``(1,)`` holding a finite number) takes a fast
    path; anything else goes through :func:`check_action` for its checks and error messages.
    """
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        value = float(action[0])
        if math.isfinite(value):
            return value
    return float(check_action(action, (1,))[0])


def check_options(options: Mapping[str, Any] | None, allowed: Iterable[str]) -> dict[str, Any]:
    """``options`` as a dict, raising ValueError for unknown keys."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    allowed = tuple(allowed)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; expected a subset of {list(allowed)}")
    return dict(options)
