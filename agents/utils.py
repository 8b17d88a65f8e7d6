"""Helpers every part of :mod:`agents` shares (generic; nothing here knows about runs)."""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch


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


def polyak_update(targets: Sequence[torch.Tensor], sources: Sequence[torch.Tensor],
                  tau: float, buffers: tuple[Sequence[torch.Tensor],
                                             Sequence[torch.Tensor]] = ((), ())) -> None:
    """Soft target update ``target <- (1 - tau) target + tau source``, in place, without
    gradient (TD3's and DDPG's target networks); ``buffers``, a pair (target buffers, source
    buffers) such as spectral norm's power-iteration vectors, are copied as they are.

        >>> t, s = [torch.zeros(2)], [torch.ones(2)]
        >>> polyak_update(t, s, 0.25, buffers=([torch.zeros(1)], [torch.ones(1)])); t[0]
        tensor([0.2500, 0.2500])
    """
    with torch.no_grad():
        for target, source in zip(targets, sources, strict=True):
            target.lerp_(source, tau)
        for target, source in zip(*buffers, strict=True):
            target.copy_(source)


if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["jsonable", "polyak_update", "tomllib"]
