"""The activation registry and the argument checks: each entry and check against its definition."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch
from torch import nn

from lipsnet import validation as check
from lipsnet.activations import REGISTRY, lipschitz_of, piecewise_linear_kind, spec_of

INSTANCES = [
    nn.ReLU(), nn.LeakyReLU(0.2), nn.LeakyReLU(-1.5), nn.PReLU(3, init=0.3), nn.Hardtanh(-0.5, 0.7),
    nn.ReLU6(), nn.Identity(), nn.Tanh(), nn.Sigmoid(), nn.Softplus(), nn.Softplus(2.0, 1.0),
    nn.Softsign(), nn.ELU(1.7),
]


def probe() -> torch.Tensor:
    """Random points plus every kink used above (0, the Hardtanh bounds, 6) and Softplus's
    threshold region, in float64."""
    torch.manual_seed(0)
    kinks = torch.tensor([0.0, -0.5, 0.7, 6.0, -1.0, 1.0, 0.5, 10.0])
    return torch.cat([8 * torch.randn(40), kinks]).double().reshape(-1, 3)


@pytest.mark.parametrize("act", INSTANCES, ids=lambda m: repr(m))
def test_functional_form_equals_the_module(act: nn.Module) -> None:
    act = act.double()
    z = probe()
    assert torch.equal(spec_of(act).apply(act, z), act(z))


@pytest.mark.parametrize(
    "act", [m for m in INSTANCES if spec_of(m).piecewise_linear], ids=lambda m: repr(m)
)
def test_masks_equal_autograd_derivative_also_at_kinks(act: nn.Module) -> None:
    act = act.double()
    spec = spec_of(act)
    z = probe().requires_grad_(True)
    h, mask = spec.masked(act, z, True)
    torch.testing.assert_close(h, act(z), rtol=0.0, atol=0.0)
    (want,) = torch.autograd.grad(act(z).sum(), z)
    got = torch.ones_like(z) if mask is None else mask.expand_as(z)
    torch.testing.assert_close(got, want, rtol=0.0, atol=0.0)
    with torch.no_grad():  # the in-place variant gives the same numbers
        h2, mask2 = spec.masked(act, z.detach().clone(), False)
    torch.testing.assert_close(h2, h.detach(), rtol=0.0, atol=0.0)
    if mask is not None:
        torch.testing.assert_close(mask2, mask.detach(), rtol=0.0, atol=0.0)


@pytest.mark.parametrize("act", INSTANCES, ids=lambda m: repr(m))
def test_lipschitz_constant_bounds_the_slope(act: nn.Module) -> None:
    """|a'(z)| <= L on a fine grid, and L is attained (or approached) somewhere."""
    lip = lipschitz_of(act)
    if lip is None:  # PReLU: the slope is a parameter, no constant is claimed
        assert isinstance(act, nn.PReLU)
        return
    act = act.double()
    z = torch.linspace(-30, 30, 60003, dtype=torch.float64).reshape(-1, 3).requires_grad_(True)
    (slope,) = torch.autograd.grad(act(z).sum(), z)
    assert slope.abs().max() <= lip * (1 + 1e-12)
    assert slope.abs().max() >= 0.99 * lip


def test_kinds_and_exact_types() -> None:
    assert piecewise_linear_kind(nn.ReLU()) == "relu"
    assert piecewise_linear_kind(nn.ReLU6()) == "hardtanh"
    assert piecewise_linear_kind(nn.Tanh()) is None

    class MyReLU(nn.ReLU):  # overrides forward: must not be taken for ReLU
        def forward(self, x):
            return 2 * torch.relu(x)

    assert spec_of(MyReLU()) is None and lipschitz_of(MyReLU()) is None
    assert all(isinstance(t, type) and issubclass(t, nn.Module) for t in REGISTRY)


# ---------------------------------------------------------------------------- lipsnet.validation
@pytest.mark.parametrize("value", [1, 7, np.int64(3), np.uint8(2)])
def test_positive_int_accepts_integers(value) -> None:
    out = check.positive_int(value, "n")
    assert out == int(value) and type(out) is int


@pytest.mark.parametrize("value", [0, -1, True, 2.0, 2.5, "3", None, np.float64(3)])
def test_positive_int_rejects(value) -> None:
    with pytest.raises(ValueError, match="n must be a positive int"):
        check.positive_int(value, "n")


def test_non_negative_int() -> None:
    assert check.nonnegative_int(0, "steps") == 0
    with pytest.raises(ValueError, match="steps must be a non-negative int"):
        check.nonnegative_int(-1, "steps")


def test_sizes() -> None:
    assert check.sizes([64, np.int32(32)], "hidden") == (64, 32)
    assert check.sizes((), "hidden") == ()
    for bad in ("64", 64, None):
        with pytest.raises(TypeError, match="hidden must be a sequence of ints"):
            check.sizes(bad, "hidden")
    for bad in ((64, 0), (64, 2.5), (True,)):
        with pytest.raises(ValueError, match="hidden must contain positive ints"):
            check.sizes(bad, "hidden")


@pytest.mark.parametrize(
    ("fn", "ok", "bad_values", "what"),
    [
        (check.positive_real, [1e-300, 3, np.float32(2.0)], [0.0, -1.0, math.inf, math.nan],
         "a positive finite number"),
        (check.nonnegative_real, [0.0, 0, 5.5], [-1e-9, math.inf, math.nan],
         "a finite number >= 0"),
    ],
)
def test_real_checks(fn, ok, bad_values, what) -> None:
    for v in ok:
        out = fn(v, "x")
        assert type(out) is float and out == float(v)
    for v in bad_values:
        with pytest.raises(ValueError, match=f"x must be {what}"):
            fn(v, "x")
    for v in ("a", "0.5", None, True, [1.0], functools.partial(int)):
        with pytest.raises(TypeError, match=f"x must be {what}"):
            fn(v, "x")


def test_one_of() -> None:
    assert check.one_of("fro", "norm", ("fro", "spectral")) == "fro"
    with pytest.raises(ValueError, match="norm must be one of"):
        check.one_of("l1", "norm", ("fro", "spectral"))
