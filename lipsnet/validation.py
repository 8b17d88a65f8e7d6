"""Argument checks shared by every lipsnet class: one behaviour per check.

The checks lipsnet needs, with the signatures (``check(value, name, ...)``) and messages of
SmoothGym's ``smoothgym.validation`` (lipsnet needs only torch, so it has its own copy). Each
check names the argument, returns the value converted to its canonical Python type and raises
before any work is done. A value of the wrong *type* raises :class:`ArgumentTypeError`, both a
``TypeError`` and a ``ValueError``:

* ``positive_int`` / ``nonnegative_int``: ValueError unless an integer >= 1 (>= 0) (``bool``
  is not an integer here; numpy integers and anything with ``__index__`` are accepted);
* ``positive_real`` / ``nonnegative_real``: ArgumentTypeError unless a real number (``bool``
  and strings excluded), ValueError unless finite and > 0 (>= 0);
* ``sizes``: ArgumentTypeError unless an iterable (not a string), ValueError unless every
  entry is a positive int (empty is allowed: no hidden layer); returns a tuple;
* ``one_of``: ValueError unless the value is one of the allowed choices.

Examples:
    >>> from lipsnet import validation
    >>> validation.positive_int(3, "in_features"), validation.sizes([64, 64], "hidden_sizes")
    (3, (64, 64))
    >>> validation.positive_real(0.0, "k_init")
    Traceback (most recent call last):
    ...
    ValueError: k_init must be a positive finite number, got 0.0
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = [
    "ArgumentTypeError",
    "nonnegative_int",
    "nonnegative_real",
    "one_of",
    "positive_int",
    "positive_real",
    "sizes",
]


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type (a TypeError, and a ValueError like every bad argument)."""


def _int(value: Any) -> int | None:
    """``value`` as an int if it is an integer (not a bool), else None."""
    if isinstance(value, bool):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def positive_int(value: Any, name: str) -> int:
    """``value`` as an ``int >= 1`` (bools and floats are rejected), else ValueError."""
    v = _int(value)
    if v is None or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return v


def nonnegative_int(value: Any, name: str) -> int:
    """``value`` as an ``int >= 0`` (bools and floats are rejected), else ValueError."""
    v = _int(value)
    if v is None or v < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return v


def positive_real(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite ``float > 0`` (e.g. a learning rate)."""
    what = f"a positive finite number{' of ' + unit if unit else ''}"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def nonnegative_real(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite ``float >= 0`` (e.g. a penalty weight)."""
    what = f"a finite number >= 0{' in ' + unit if unit else ''}"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} must be {what}, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def sizes(value: Iterable[int], name: str) -> tuple[int, ...]:
    """``value`` as a tuple of positive ints (layer widths; may be empty)."""
    if isinstance(value, (str, bytes)):
        raise ArgumentTypeError(f"{name} must be a sequence of ints, got {value!r}")
    try:
        out = tuple(value)
    except TypeError as exc:
        raise ArgumentTypeError(f"{name} must be a sequence of ints, got {value!r}") from exc
    ints = [_int(s) for s in out]
    if any(s is None or s < 1 for s in ints):
        raise ValueError(f"{name} must contain positive ints, got {value!r}")
    return tuple(ints)  # type: ignore[arg-type]


def one_of(value: Any, name: str, choices: Sequence[Any]) -> Any:
    """``value`` itself, ValueError unless it is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value

