"""A minimal array namespace so that one dynamics function serves floats, NumPy and torch.

The dynamics in :mod:`smoothgym.dynamics` are written with arithmetic, comparisons, ``abs``, ``%``
and eight functions (``sin``, ``cos``, ``sincos``, ``atan2``, ``clip``, ``floor``, ``interp`` and
``indicator``, a boolean as 0/1 in the dtype of a reference operand). :func:`namespace` picks
the implementation matching the input:

* Python floats -> :mod:`math` (the single environments step on floats: no array overhead),
* NumPy arrays -> NumPy (the native vector environments),
* torch tensors -> torch (differentiable, for model-based methods).

torch is never imported here: a tensor is recognised by its type's module name.
"""

from __future__ import annotations

import bisect
import math
from types import SimpleNamespace
from typing import Any

import numpy as np


def _clip_float(x: float, low: float, high: float) -> float:
    return min(max(x, low), high)


def _piecewise_linear(clip: Any) -> Any:
    """Piecewise-linear interpolation through ``(knots, values)``, constant outside, built from
    ``clip`` alone so that it exists (and is differentiable) for every backend."""

    def interp(x: Any, knots: tuple[float, ...], values: tuple[float, ...]) -> Any:
        out = values[0] + 0.0 * x
        for k in range(len(knots) - 1):
            width = knots[k + 1] - knots[k]
            out = out + (values[k + 1] - values[k]) / width * clip(x - knots[k], 0.0, width)
        return out

    return interp


def _interp_float(x: float, knots: tuple[float, ...], values: tuple[float, ...]) -> float:
    """Scalar piecewise-linear interpolation with :func:`numpy.interp`'s formula and clamping."""
    if x <= knots[0]:
        return values[0]
    if x >= knots[-1]:
        return values[-1]
    k = bisect.bisect_right(knots, x) - 1
    slope = (values[k + 1] - values[k]) / (knots[k + 1] - knots[k])
    return slope * (x - knots[k]) + values[k]


MATH = SimpleNamespace(
    sin=math.sin, cos=math.cos, sincos=lambda x: (math.sin(x), math.cos(x)),
    atan2=math.atan2, clip=_clip_float, floor=math.floor,
    indicator=lambda cond, like: float(cond),
    interp=_interp_float,
)
def _clip_numpy(x: np.ndarray, low: float, high: float) -> np.ndarray:
    # np.minimum/np.maximum: same result as np.clip, several times less overhead on small arrays
    return np.minimum(np.maximum(x, low), high)


def _sin_numpy(x: np.ndarray) -> np.ndarray:
    # Half-angle form, sin x = 2 tau / (1 + tau^2) with tau = tan(x / 2): NumPy's float64 tan is
    # vectorised (SIMD) where its sin and cos are not, which makes this 3-4x faster on large
    # batches; within 1 ulp of absolute error of np.sin (tests/test_dynamics.py checks it).
    tau = np.tan(0.5 * x)
    return (2.0 * tau) / (1.0 + tau * tau)


def _cos_numpy(x: np.ndarray) -> np.ndarray:
    # cos x = (1 - tau^2) / (1 + tau^2), tau = tan(x / 2): see _sin_numpy
    tau2 = np.tan(0.5 * x) ** 2
    return (1.0 - tau2) / (1.0 + tau2)


def _sincos_numpy(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # both from one tan: see _sin_numpy
    tau = np.tan(0.5 * x)
    tau2 = tau * tau
    inv = 1.0 / (1.0 + tau2)
    return (2.0 * tau) * inv, (1.0 - tau2) * inv


NUMPY = SimpleNamespace(
    sin=_sin_numpy, cos=_cos_numpy, sincos=_sincos_numpy, atan2=np.arctan2, clip=_clip_numpy,
    floor=np.floor,
    indicator=lambda cond, like: np.asarray(cond, dtype=np.result_type(like, np.float64)),
    interp=np.interp,  # the same values as _piecewise_linear, one call
)
_TORCH: SimpleNamespace | None = None


def _torch_namespace() -> SimpleNamespace:
    global _TORCH
    if _TORCH is None:
        import torch

        _TORCH = SimpleNamespace(
            sin=torch.sin, cos=torch.cos, sincos=lambda x: (torch.sin(x), torch.cos(x)),
            atan2=torch.atan2, clip=torch.clamp, floor=torch.floor,
            indicator=lambda cond, like: cond.to(like.dtype),
            interp=_piecewise_linear(torch.clamp),
        )
    return _TORCH


def namespace(*xs: Any) -> SimpleNamespace:
    """The array namespace for the operands: torch if any is a tensor, else NumPy if any is an
    array, else :mod:`math` (called on every dynamics call, so kept cheap)."""
    result = MATH
    for x in xs:
        kind = type(x)
        if kind is float or kind is int or kind is bool:
            continue
        if kind is np.ndarray or isinstance(x, np.generic):
            result = NUMPY
        elif kind.__module__.startswith("torch"):
            return _torch_namespace()
    return result


def wrap_to_pi(angle: Any) -> Any:
    """Wrap an angle to [-pi, pi) (floats, arrays and tensors; gradient 1 almost everywhere)."""
    turns = namespace(angle).floor((angle + math.pi) * (0.5 / math.pi))
    return angle - (2.0 * math.pi) * turns
