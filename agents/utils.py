"""Helpers every part of :mod:`agents` shares (generic; nothing here knows about runs)."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """Tuples -> lists and NumPy scalars -> Python numbers, recursively, so options compare
    equal after a JSON round trip.

        >>> jsonable({"sizes": (64, 64), "k": np.float32(0.5)})
        {'sizes': [64, 64], 'k': 0.5}
    """
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["jsonable", "tomllib"]
