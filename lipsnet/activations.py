"""Activation handling shared by LipsNet and MLP-SN.

An activation argument is a zero-argument factory (usually the class itself, e.g. ``nn.ReLU``,
or ``functools.partial(nn.LeakyReLU, 0.1)``) so that every layer gets its own instance (PReLU
has parameters). This module checks such factories and classifies the instances:

* piecewise linear (ReLU, LeakyReLU, PReLU, Hardtanh and its subclass ReLU6, Identity): the
  Jacobian of an MLP built from them is a product of weights and diagonal 0/slope masks, which
  LipsNet computes analytically (and theorem 3.1 applies);
* anything else that is deterministic and shape-preserving (Tanh, ELU, SiLU, ...): allowed, but
  LipsNet falls back to ``torch.func`` for the Jacobian and theorem 3.1 no longer applies;
* random or shape-changing modules (Dropout, RReLU, Flatten, ...): rejected.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

__all__ = ["ActivationFactory", "make_activation", "piecewise_linear_kind", "lipschitz_of"]

ActivationFactory = Callable[[], nn.Module]

# Modules whose output is random in training mode: their "Jacobian" is not a function of x.
_RANDOM = (nn.modules.dropout._DropoutNd, nn.RReLU, nn.AlphaDropout, nn.FeatureAlphaDropout)


def make_activation(factory: ActivationFactory, name: str = "activation") -> nn.Module:
    """Build one activation instance from ``factory`` and check it is usable.

    Raises TypeError when ``factory`` is an instance rather than a factory, or does not build an
    ``nn.Module``; ValueError when the module is random or changes the shape of its input.
    """
    if isinstance(factory, nn.Module):
        raise TypeError(
            f"{name} must be a module class or zero-argument factory (e.g. nn.ReLU), "
            f"got the instance {factory!r}; pass type(...) or a functools.partial instead"
        )
    if not callable(factory):
        raise TypeError(f"{name} must be a module class or factory, got {factory!r}")
    module = factory()
    if not isinstance(module, nn.Module):
        raise TypeError(f"{name}() must return an nn.Module, got {type(module).__name__}")
    if isinstance(module, _RANDOM):
        raise ValueError(
            f"{name} {type(module).__name__} is random in training mode; a Lipschitz network "
            "needs a deterministic activation (ReLU, LeakyReLU, PReLU, Hardtanh, Tanh, ...)"
        )
    probe = torch.linspace(-2.0, 2.0, 8).reshape(2, 4)
    try:
        with torch.no_grad():
            out = module(probe)
    except Exception as exc:  # noqa: BLE001 - report any failure as unsupported
        raise ValueError(
            f"{name} {type(module).__name__} cannot be applied elementwise to a (batch, width) "
            f"tensor: {exc}"
        ) from exc
    if not isinstance(out, torch.Tensor) or out.shape != probe.shape:
        raise ValueError(
            f"{name} {type(module).__name__} must preserve the shape of its input "
            f"(got {getattr(out, 'shape', type(out).__name__)} for input {tuple(probe.shape)})"
        )
    return module


def piecewise_linear_kind(module: nn.Module) -> str | None:
    """Return "relu", "leaky", "prelu", "hardtanh" or "identity", or None if not piecewise linear.

    Exact type checks (plus Hardtanh subclasses such as ReLU6, which only fix the bounds):
    a user subclass of ReLU that overrides forward must not be treated as ReLU.
    """
    t = type(module)
    if t is nn.ReLU:
        return "relu"
    if t is nn.LeakyReLU:
        return "leaky"
    if t is nn.PReLU:
        return "prelu"
    if t in (nn.Hardtanh, nn.ReLU6):
        return "hardtanh"
    if t is nn.Identity:
        return "identity"
    return None


def lipschitz_of(module: nn.Module) -> float | None:
    """Global Lipschitz constant of a known elementwise activation, None when unknown."""
    t = type(module)
    if t in (nn.ReLU, nn.Hardtanh, nn.ReLU6, nn.Identity, nn.Tanh, nn.Softsign, nn.Softplus):
        return 1.0
    if t is nn.LeakyReLU:
        return max(1.0, abs(float(module.negative_slope)))
    if t is nn.ELU:
        return max(1.0, float(module.alpha))
    if t is nn.Sigmoid:
        return 0.25
    return None
