"""What MGN does and does not guarantee, demonstrated on seeded nets (docs/lipsnet.md)."""

from __future__ import annotations

import math

import pytest
import torch

from lipsnet import MLPSN, AuditReport, LipsNet, audit, bisect_max_ratio, pair_ratios


def paper_net(seed: int = 0) -> LipsNet:
    """A random 2-64-64-1 ReLU LipsNet-G with K = 1 (float64 for clean bisection)."""
    torch.manual_seed(seed)
    return LipsNet(2, 1, local=False, k_init=1.0).double().eval()


def points(n: int, seed: int = 1, half_width: float = 10.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 2, generator=g, dtype=torch.float64) * 2 - 1) * half_width


def grad_norms(net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    jac = torch.func.vmap(torch.func.jacrev(net))(x)
    return torch.linalg.vector_norm(jac, dim=(-2, -1))  # one output: spectral == Euclidean


def test_local_bound_holds_almost_everywhere() -> None:
    """Theorem 3.1's actual content: inside a linear region ||grad f_MGN|| <= K."""
    net = paper_net()
    g = grad_norms(net, points(2000))
    assert (g <= 1.0 + 1e-12).all()
    assert g.median() > 0.99  # ||J|| / (||J|| + eps), eps = 1e-4: the bound is nearly tight


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_far_pairs_exceed_k(seed: int) -> None:
    """Globally the bound fails: a clearly non-zero fraction of random far pairs exceed K."""
    net = paper_net(seed)
    x = points(4000, seed=10 + seed)
    r = pair_ratios(net, x[:2000], x[2000:])
    frac = (r > 1.0).double().mean().item()
    assert frac > 0.05, frac
    assert r.max() > 2.0


def test_near_pair_across_a_region_boundary_blows_up() -> None:
    """Bisecting a violating far pair exposes a jump: ratio >> K over a tiny gap."""
    net = paper_net()
    x = points(4000)
    a, b = x[:2000], x[2000:]
    r = pair_ratios(net, a, b)
    i = int(torch.argmax((r > 1.0).int()))  # first far pair that violates the bound
    assert r[i] > 1.0
    ratio, lo, hi = bisect_max_ratio(net, a[i : i + 1], b[i : i + 1], steps=40)
    gap = torch.linalg.vector_norm(lo - hi).item()
    assert gap < 1e-9
    assert ratio.item() > 1e4  # orders of magnitude above K = 1
    # ... because the two ends lie in linear regions with different ||J_f||: a discontinuity.
    n_lo = torch.linalg.matrix_norm(net.jacobian(lo)).item()
    n_hi = torch.linalg.matrix_norm(net.jacobian(hi)).item()
    assert not math.isclose(n_lo, n_hi, rel_tol=1e-6)
    jump = (net(lo) - net(hi)).abs().item()
    assert jump > 1e-6  # a finite jump over a vanishing gap


def test_audit_report_for_lipsnet_g() -> None:
    net = paper_net()
    rep = audit(net, points(300), n_pairs=1500, n_bisect=4, bisect_steps=35)
    assert isinstance(rep, AuditReport)
    assert rep.bound_min == pytest.approx(1.0) and rep.bound_max == pytest.approx(1.0)
    assert rep.grad_frac_exceed == 0.0 and rep.grad_norm_max <= 1.0 + 1e-9
    assert rep.far.frac_exceed > 0.05 and rep.far.max > 2.0
    assert rep.bisected.max > 1e3
    assert math.isnan(rep.grad_k_frozen_max_over_bound)  # only for LipsNet-L
    text = str(rep)
    assert "far" in text and "near" in text and "bisected" in text and "300 points" in text


def test_audit_report_for_lipsnet_l() -> None:
    torch.manual_seed(3)
    net = LipsNet(3, 2, local=True, k_init=2.0, squash=True, action_low=-2.0, action_high=2.0)
    rep = audit(net.double(), torch.randn(200, 3, dtype=torch.float64), n_pairs=300)
    assert rep.bound_min > 0 and rep.bound_max >= rep.bound_min
    assert rep.grad_k_frozen_max_over_bound <= 1.0 + 1e-9  # K frozen: theorem 3.1 locally
    assert "K frozen" in str(rep)
    assert net.training  # audit restores the mode


def test_audit_mlpsn_bound_holds_globally() -> None:
    """Contrast: MLP-SN's product bound is a true global Lipschitz bound."""
    torch.manual_seed(4)
    net = MLPSN(2, 1, (64, 64), (1.0, 1.5, 0.8), n_power_iterations=50).double()
    net(torch.randn(4, 2, dtype=torch.float64))  # converge the power iterations
    rep = audit(net, points(300), n_pairs=1500, n_bisect=4)
    assert rep.bound_max == pytest.approx(1.2)
    assert rep.far.frac_exceed == 0.0 and rep.near.frac_exceed == 0.0
    assert rep.grad_frac_exceed == 0.0


def test_audit_explicit_bound_and_plain_module() -> None:
    torch.manual_seed(5)
    plain = torch.nn.Sequential(torch.nn.Linear(2, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
    x = torch.randn(50, 2)
    rep = audit(plain, x, n_pairs=100)
    assert math.isnan(rep.far.frac_exceed) and math.isnan(rep.bound_min)
    rep = audit(plain, x, bound=1e-6, n_pairs=100)
    assert rep.far.frac_exceed > 0.5


def test_audit_bad_input() -> None:
    net = paper_net()
    with pytest.raises(ValueError, match="shape"):
        audit(net, torch.zeros(2, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN"):
        audit(net, torch.tensor([[0.0, math.nan], [1.0, 1.0]], dtype=torch.float64))
    with pytest.raises(ValueError, match="near_radius"):
        audit(net, points(5), near_radius=0.0)
    with pytest.raises(ValueError, match="n_bisect"):
        audit(net, points(5), n_bisect=0)
    with pytest.raises(ValueError, match=r"\(batch, out\)"):
        audit(lambda_module(), points(5))


def lambda_module() -> torch.nn.Module:
    class Flat(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x.sum(-1)

    return Flat()
