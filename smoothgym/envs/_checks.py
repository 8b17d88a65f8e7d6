"""Input validation shared by the SmoothGym environments: clear, early errors."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``action`` as a float64 array of ``shape``, or raise ``ValueError``.

    Rejects wrong shapes and NaN or infinite entries before anything touches the state;
    out-of-bound values are left to the environment, which clips them.
    """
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

    The common case (a float array of shape ``(1,)`` holding a finite number) takes a fast path;
    anything else goes through :func:`check_action` for its checks and error messages.
    """
    if type(action) is np.ndarray and action.shape == (1,):
        value = float(action[0])
        if math.isfinite(value):
            return value
    return float(check_action(action, (1,))[0])


def check_options(options: Mapping[str, Any] | None, allowed: Iterable[str]) -> dict[str, Any]:
    """Return ``options`` as a dict, raising ``ValueError`` for unknown keys."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    allowed = tuple(allowed)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; expected a subset of {list(allowed)}")
    return dict(options)


def finite_array(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite float64 array (of ``shape`` if given), or ``ValueError``."""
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
