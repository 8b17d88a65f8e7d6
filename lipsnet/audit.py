"""Empirical Lipschitz audit of a network: local gradient norms and pairwise ratios.

What MGN guarantees, and what this measures (see docs/lipsnet.md):

* local: with piecewise-linear f, ||J_f|| is constant on each linear region, so inside a region
  ||J_{f_MGN}(x)||_2 <= K (theorem 3.1's actual content). ``grad_*`` fields measure this with
  torch.func at the given points (the spectral norm of the full network's Jacobian);
* global: ||J_f|| jumps between regions, so f_MGN is discontinuous on region boundaries and the
  ratio ||net(x1) - net(x2)|| / ||x1 - x2|| can exceed K for far pairs and blow up for near
  pairs that straddle a boundary. ``far``, ``near`` and ``bisected`` measure this.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from . import validation as check

__all__ = ["AuditReport", "PairStats", "audit", "bisect_max_ratio", "pair_ratios"]


@dataclass(frozen=True)
class PairStats:
    """Summary of difference quotients ||net(x1) - net(x2)|| / ||x1 - x2|| over pairs."""

    n_pairs: int
    median: float
    max: float
    frac_exceed: float  # fraction of pairs whose ratio exceeds the pair's bound (nan: no bound)
    max_over_bound: float  # max of ratio / bound (nan: no bound)

    def line(self, name: str) -> str:
        return (
            f"{name:<10} {self.n_pairs:>6d} pairs  median {self.median:10.4g}  max "
            f"{self.max:10.4g}  max/bound {self.max_over_bound:10.4g}  "
            f"exceed {100 * self.frac_exceed:6.2f}%"
        )


@dataclass(frozen=True)
class AuditReport:
    """Result of :func:`audit`. All norms are Euclidean / spectral (the Lipschitz norm)."""

    n_points: int
    bound_min: float  # smallest per-point bound (K(x) * output_gain for LipsNet); nan if none
    bound_max: float
    grad_norm_median: float  # ||J_net(x)||_2 over the points
    grad_norm_max: float
    grad_frac_exceed: float  # fraction of points with ||J_net(x)||_2 > bound(x)
    grad_k_frozen_max_over_bound: float  # LipsNet-L: max ||J|| / K(x) with K held fixed; else nan
    near_radius: float
    near: PairStats
    far: PairStats
    bisected: PairStats  # worst far pairs, bisected towards the largest difference quotient
    bisected_gap: float  # largest segment length left after the bisection

    def __str__(self) -> str:
        lines = [
            f"Lipschitz audit over {self.n_points} points",
            f"  bound(x)    min {self.bound_min:.4g}  max {self.bound_max:.4g}",
            f"  ||J_net||_2 median {self.grad_norm_median:.4g}  max {self.grad_norm_max:.4g}  "
            f"exceed bound at {100 * self.grad_frac_exceed:.2f}% of points",
        ]
        if not math.isnan(self.grad_k_frozen_max_over_bound):
            lines.append(
                "  K frozen    max ||J||/K(x) "
                f"{self.grad_k_frozen_max_over_bound:.6g} (theorem 3.1: <= 1 a.e.)"
            )
        lines += [
            "  " + self.near.line(f"near r={self.near_radius:.0e}"),
            "  " + self.far.line("far"),
            "  " + self.bisected.line(f"bisected gap={self.bisected_gap:.0e}"),
        ]
        return "\n".join(lines)


def _bounds(module: nn.Module, x: Tensor, bound: float | None) -> Tensor | None:
    """Per-point bound (B,): explicit float, LipsNet K(x)*gain, MLP-SN product, or None."""
    if bound is not None:
        return torch.full((x.shape[0],), float(bound), dtype=x.dtype)
    lip = getattr(module, "lipschitz", None)
    if callable(lip):
        return lip(x).reshape(-1) * float(getattr(module, "output_gain", 1.0))
    lb = getattr(module, "lipschitz_bound", None)
    if isinstance(lb, (int, float)):
        return torch.full((x.shape[0],), float(lb), dtype=x.dtype)
    return None


def pair_ratios(module: nn.Module, x1: Tensor, x2: Tensor) -> Tensor:
    """||module(x1) - module(x2)|| / ||x1 - x2|| row by row, for (B, in) batches."""
    with torch.no_grad():
        num = torch.linalg.vector_norm(module(x1) - module(x2), dim=-1)
        return num / torch.linalg.vector_norm(x1 - x2, dim=-1)


def bisect_max_ratio(
    module: nn.Module, x1: Tensor, x2: Tensor, steps: int = 40
) -> tuple[Tensor, Tensor, Tensor]:
    """Shrink each segment [x1, x2] (rows) by halving, keeping the half with the larger ratio.

    If net jumps by a fixed amount somewhere on the segment, the half that contains the jump has
    the larger difference quotient, which doubles with every step: the result exposes the
    discontinuity. A row stops shrinking once its gap is near rounding level (1e3 machine eps).
    Returns (ratio (B,), a (B, in), b (B, in)) with ||a - b|| >= ||x1 - x2|| / 2^steps.
    """
    a, b = x1.clone(), x2.clone()
    # Stop shrinking a row once its gap nears rounding level (else a == b and 0/0).
    scale = torch.maximum(a.abs().amax(-1), b.abs().amax(-1)).clamp_min(1.0)
    min_gap = 1e3 * torch.finfo(a.dtype).eps * scale
    with torch.no_grad():
        for _ in range(steps):
            active = (torch.linalg.vector_norm(a - b, dim=-1) / 2 > min_gap).unsqueeze(-1)
            if not bool(active.any()):
                break
            m = (a + b) / 2
            left = pair_ratios(module, a, m)
            right = pair_ratios(module, m, b)
            keep_left = (left >= right).unsqueeze(-1)
            new_a = torch.where(keep_left, a, m)
            new_b = torch.where(keep_left, m, b)
            a, b = torch.where(active, new_a, a), torch.where(active, new_b, b)
    return pair_ratios(module, a, b), a, b


def _stats(ratios: Tensor, bounds: Tensor | None, rtol: float) -> PairStats:
    if bounds is None:
        frac, over = float("nan"), float("nan")
    else:
        frac = float((ratios > bounds * (1 + rtol)).double().mean())
        over = float((ratios / bounds).max())
    return PairStats(
        n_pairs=int(ratios.numel()),
        median=float(ratios.median()),
        max=float(ratios.max()),
        frac_exceed=frac,
        max_over_bound=over,
    )


def _jacobians(fn: Callable[..., Tensor], *args: Tensor) -> Tensor:
    """Per-row Jacobians of fn with respect to its first argument (vmap, else a loop).

    vmap cannot batch some backward formulas (PReLU's, in current torch): fall back to one
    jacrev per row, feeding each row as a batch of one.
    """
    try:
        return torch.func.vmap(torch.func.jacrev(fn))(*args).detach()
    except RuntimeError:
        rows = []
        for row in zip(*args, strict=True):
            jac = torch.func.jacrev(lambda v, *rest: fn(v[None], *(r[None] for r in rest))[0])
            rows.append(jac(*row))
        return torch.stack(rows).detach()


def _spectral(jac: Tensor) -> Tensor:
    if min(jac.shape[-2:]) == 1:
        return torch.linalg.vector_norm(jac, dim=(-2, -1))
    return torch.linalg.matrix_norm(jac, ord=2)


def audit(
    module: nn.Module,
    x: Tensor,
    *,
    bound: float | None = None,
    n_pairs: int = 2000,
    near_radius: float = 1e-3,
    n_bisect: int = 16,
    bisect_steps: int = 30,
    rtol: float = 1e-4,
    seed: int = 0,
) -> AuditReport:
    """Audit ``module`` (eval mode, restored afterwards) at the points ``x`` of shape (B, in).

    Args:
        bound: Lipschitz bound to compare against. Default: ``K(x) * output_gain`` for a LipsNet
            (per point; a pair is compared with the larger of its two bounds), the
            ``lipschitz_bound`` attribute for an MLPSN, else no comparison (nan fields).
        n_pairs: number of far pairs (random pairs of rows of x) and of near pairs (a row and a
            point at distance ``near_radius`` in a random direction).
        n_bisect, bisect_steps: the ``n_bisect`` far pairs with the largest ratio are bisected
            ``bisect_steps`` times (see :func:`bisect_max_ratio`).
        rtol: relative slack before a ratio or gradient norm counts as exceeding its bound.
        seed: seeds the pair sampling (a local generator; global RNG untouched).
    """
    if not isinstance(x, Tensor) or x.dim() != 2 or x.shape[0] < 2:
        raise ValueError("x must be a tensor of shape (batch >= 2, in_features)")
    if not bool(torch.isfinite(x).all()):
        raise ValueError("x contains NaN or inf")
    n_pairs = check.positive_int(n_pairs, "n_pairs")
    n_bisect = check.positive_int(n_bisect, "n_bisect")
    bisect_steps = check.nonnegative_int(bisect_steps, "bisect_steps")
    near_radius = check.positive_real(near_radius, "near_radius")
    rtol = check.nonnegative_real(rtol, "rtol")
    if bound is not None:
        bound = check.positive_real(bound, "bound")
    gen = torch.Generator().manual_seed(seed)
    was_training = module.training
    module.eval()
    try:
        x = x.detach()
        n = x.shape[0]
        with torch.no_grad():
            probe = module(x[:2])
        if not isinstance(probe, Tensor) or probe.dim() != 2:
            raise ValueError("module must map (batch, in) to (batch, out) tensors")
        with torch.no_grad():
            bounds = _bounds(module, x, bound)
        jac = _jacobians(module, x)
        gnorm = _spectral(jac)
        frozen = float("nan")
        if getattr(module, "local", False) and hasattr(module, "forward_fixed_k"):
            with torch.no_grad():
                k = module.lipschitz(x)  # (B, 1)

            def fixed(xi: Tensor, ki: Tensor) -> Tensor:
                return module.forward_fixed_k(xi, ki)

            jf = _jacobians(fixed, x, k)
            gain = float(getattr(module, "output_gain", 1.0))
            frozen = float((_spectral(jf) / (k.reshape(-1) * gain)).max())

        i = torch.randint(0, n, (n_pairs,), generator=gen)
        j = (i + torch.randint(1, n, (n_pairs,), generator=gen)) % n  # j != i
        far = pair_ratios(module, x[i], x[j])
        u = torch.randn(n_pairs, x.shape[1], generator=gen, dtype=x.dtype)
        u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True)
        x_near = x[i] + near_radius * u
        near = pair_ratios(module, x[i], x_near)
        with torch.no_grad():
            b_near = b_far = None
            if bounds is not None:
                b_far = torch.maximum(bounds[i], bounds[j])
                bn = _bounds(module, x_near, bound)
                assert bn is not None
                b_near = torch.maximum(bounds[i], bn)
        top = torch.argsort(far, descending=True)[:n_bisect]
        bis, a, b = bisect_max_ratio(module, x[i[top]], x[j[top]], steps=bisect_steps)
        gap = float(torch.linalg.vector_norm(a - b, dim=-1).max())
        b_bis = b_far[top] if b_far is not None else None
        return AuditReport(
            n_points=n,
            bound_min=float(bounds.min()) if bounds is not None else float("nan"),
            bound_max=float(bounds.max()) if bounds is not None else float("nan"),
            grad_norm_median=float(gnorm.median()),
            grad_norm_max=float(gnorm.max()),
            grad_frac_exceed=(
                float((gnorm > bounds * (1 + rtol)).double().mean())
                if bounds is not None
                else float("nan")
            ),
            grad_k_frozen_max_over_bound=frozen,
            near_radius=float(near_radius),
            near=_stats(near, b_near, rtol),
            far=_stats(far, b_far, rtol),
            bisected=_stats(bis, b_bis, rtol),
            bisected_gap=gap,
        )
    finally:
        module.train(was_training)
