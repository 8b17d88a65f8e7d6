"""Without the C++ training node (no compiler, a failed build, LIPSNET_CPP=0) LipsNet trains
through autograd with the same results, and says so once."""

from __future__ import annotations

import copy
import warnings

import pytest
import torch

from lipsnet import LipsNet, fused


@pytest.fixture
def fresh_state(monkeypatch: pytest.MonkeyPatch):
    """A loader that has not tried yet (restored afterwards)."""
    monkeypatch.setattr(fused, "_state", {"tried": False, "module": None, "reason": None})
    return fused._state


def test_failed_build_warns_once_and_falls_back(fresh_state, monkeypatch) -> None:
    from torch.utils import cpp_extension

    def broken(**kwargs):
        raise RuntimeError("Ninja is required to load C++ extensions")

    monkeypatch.setattr(cpp_extension, "load", broken)
    with pytest.warns(RuntimeWarning, match="could not be built.*Ninja is required"):
        assert fused.load() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second call must not warn again
        assert not fused.available()
    assert "Ninja is required" in fused.unavailable_reason()

    torch.manual_seed(0)
    net = LipsNet(24, 6).double()
    x = torch.randn(8, 24, dtype=torch.float64)
    out = net(x)
    assert "LipsNetMGN" not in out.grad_fn.name()  # the autograd path ran
    out.sum().backward()
    assert all(p.grad is not None for p in net.parameters())


def test_disabled_by_environment_without_warning(fresh_state, monkeypatch) -> None:
    monkeypatch.setenv("LIPSNET_CPP", "0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fused.load() is None
    assert fused.unavailable_reason() == "disabled by LIPSNET_CPP=0"


def test_fallback_gives_the_same_gradients_as_the_node(monkeypatch) -> None:
    """Whatever path runs, the numbers are the same (the node, when built, is pinned to
    autograd in test_lipsnet_fused.py; here the fallback is compared with the default)."""
    torch.manual_seed(0)
    net = LipsNet(24, 6, penalty=0.1).double()
    twin = copy.deepcopy(net)
    x = torch.randn(16, 24, dtype=torch.float64)
    net(x).square().mean().backward()
    monkeypatch.setattr(fused, "_state", {"tried": True, "module": None, "reason": "test"})
    out = twin(x)
    assert "LipsNetMGN" not in out.grad_fn.name()
    out.square().mean().backward()
    for (name, p), q in zip(net.named_parameters(), twin.parameters(), strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-10, atol=1e-12, msg=name)
