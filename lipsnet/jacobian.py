"""Exact Jacobians of MLPs: analytic for piecewise-linear activations, torch.func otherwise.

For f(x) = W_n a(W_{n-1} ... a(W_1 x + b_1) ...) + b_n with a piecewise-linear activation a,

    J_f(x) = W_n D_{n-1}(x) W_{n-1} ... D_1(x) W_1,      D_i(x) = diag(a'(z_i(x))),

where z_i is the pre-activation of layer i and a' is 0/1 (ReLU, Hardtanh), 1/slope (LeakyReLU,
PReLU) or 1 (Identity). ``PLMLP.forward_with_factors`` runs f once and collects the D_i on the
way (one pass over the layers), and ``PLMLP.jacobian_norm`` multiplies the chain from the
cheaper end: output-first (rows of J, cost ~ out) when out < in, input-first otherwise. The
product is built from the weights with ordinary differentiable ops, so in training the gradient
of ||J_f|| reaches the weights (and PReLU slopes) exactly as through jacrev, while the masks are
constant (their derivative is zero almost everywhere).

First step: S D_{n-1} W_{n-1} with S = W_n is computed as reshape(d_{n-1} @ T), where the
batch-free T[j] = W_n[:, j] (x) W_{n-1}[j, :]: the same multiply-adds without the broadcast
product, and a backward of one matmul (the mask is constant) instead of two.

Gram shortcut: the norm does not need the last factor explicitly. With S the partial product and
M the far-end weight (W_1 output-first), ||S M||_F^2 = <S G, S> and ||S M||_2^2 = lambda_max(S G
S^T) with G = M M^T computed once per call (batch-free). When M is wide (e.g. in = 376 against a
hidden width of 64) this is several times fewer flops than forming J.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .activations import piecewise_linear_kind

__all__ = ["PLMLP", "func_jacobian", "matrix_norm"]

_TINY = 1e-30  # floor under a squared norm before sqrt: keeps d sqrt finite when J == 0


def matrix_norm(jac: Tensor, norm: str) -> Tensor:
    """||J|| over the last two dims, keepdim=False: "fro" or "spectral" (exact 2-norm)."""
    if norm == "fro" or min(jac.shape[-2], jac.shape[-1]) == 1:
        # For a row or column vector the spectral norm is the Euclidean norm.
        return torch.linalg.vector_norm(jac, dim=(-2, -1))
    if norm == "spectral":
        return torch.linalg.matrix_norm(jac, ord=2)
    raise ValueError(f"norm must be 'fro' or 'spectral', got {norm!r}")


def func_jacobian(f: nn.Module, x: Tensor) -> tuple[Tensor, Tensor]:
    """(f(x), J_f(x)) for a batch x of shape (B, in) with torch.func (jacrev inside vmap).

    Works for any deterministic f; differentiable with respect to f's parameters (torch.func
    composes with ordinary autograd), which is the official LipsNet approach and our fallback.
    """

    def single(xi: Tensor) -> tuple[Tensor, Tensor]:
        y = f(xi)
        return y, y

    jac, y = torch.func.vmap(torch.func.jacrev(single, has_aux=True))(x)
    return y, jac


@dataclass(frozen=True)
class _Plan:
    """Static choice of multiplication order, made once from the layer widths."""

    output_first: bool
    gram: bool  # replace the last factor by its Gram matrix when computing the norm only


class PLMLP:
    """Analytic Jacobian machinery for an ``nn.Sequential`` of Linear / piecewise-linear layers.

    Holds references to the modules (not copies of the weights), so optimiser steps, ``.to()``
    and ``load_state_dict`` are seen on the next call. The layer structure itself is fixed when
    this object is built.
    """

    def __init__(self, seq: nn.Sequential) -> None:
        mods = list(seq)
        linears: list[nn.Linear] = []
        acts: list[tuple[str, nn.Module]] = []
        for i, m in enumerate(mods):
            if i % 2 == 0:
                if not isinstance(m, nn.Linear):
                    raise TypeError(f"layer {i} must be nn.Linear, got {type(m).__name__}")
                linears.append(m)
            else:
                kind = piecewise_linear_kind(m)
                if kind is None:
                    raise ValueError(
                        f"activation {type(m).__name__} is not piecewise linear; "
                        "use the torch.func Jacobian instead"
                    )
                acts.append((kind, m))
        if len(linears) != len(acts) + 1:
            raise ValueError("an MLP must end with a Linear layer")
        self.linears = linears
        self.acts = acts
        dims = [linears[0].in_features] + [lin.out_features for lin in linears]
        self.dims = dims
        n = len(linears)
        self._idx_out = list(range(n - 2, -1, -1))
        self._idx_in = list(range(n - 1))
        self.plan_full = self.plan(1, gram_allowed=False)  # batch does not change this one
        self._norm_plans: dict[int, _Plan] = {}

    def params(self) -> list[Tensor]:
        """The current (weight, bias) tensors of every Linear, in order (bias may be None).

        Read from each module's parameter dict: a plain lookup, about ten times cheaper than
        attribute access through ``nn.Module.__getattr__``, and never stale.
        """
        out: list[Tensor] = []
        for lin in self.linears:
            p = lin._parameters
            w, b = p.get("weight"), p.get("bias")
            # (A parametrised weight, e.g. spectral norm, lives elsewhere: ask the module.)
            out += [lin.weight if w is None else w, lin.bias if b is None else b]
        return out

    def plan(self, batch: int, gram_allowed: bool = True) -> _Plan:
        """The multiplication order with the fewest multiply-adds for this batch size.

        Output-first the partial product has k = out rows and costs out * d_i * d_{i-1} per
        sample for every weight but W_n; input-first k = in. The far-end factor costs
        k * d * far per sample explicitly, or d * d * far once (its Gram matrix, batch-free)
        plus k * d * d per sample: worth it for wide inputs and large enough batches.
        """
        if not isinstance(batch, int):  # symbolic (torch.export dynamic batch): plan for 1
            batch = 1
        if gram_allowed and batch in self._norm_plans:
            return self._norm_plans[batch]
        dims = self.dims
        pairs = [dims[i] * dims[i + 1] for i in range(len(dims) - 1)]
        best: tuple[int, _Plan] | None = None
        for output_first in (True, False):
            k = dims[-1] if output_first else dims[0]
            if len(pairs) == 1:  # a single Linear: J = W, nothing to multiply
                options = [(0, _Plan(output_first, False))]
            else:
                middle = pairs[1:-1]
                far = dims[0] if output_first else dims[-1]
                near = dims[1] if output_first else dims[-2]
                chain = batch * k * sum(middle)
                options = [(chain + batch * k * near * far, _Plan(output_first, False))]
                if gram_allowed:
                    gram_cost = near * near * far + batch * k * near * near
                    options.append((chain + gram_cost, _Plan(output_first, True)))
            for cost, plan in options:
                if best is None or cost < best[0]:
                    best = (cost, plan)
        assert best is not None
        if gram_allowed:
            if len(self._norm_plans) > 256:  # many distinct batch sizes: keep the cache small
                self._norm_plans.clear()
            self._norm_plans[batch] = best[1]
        return best[1]

    def forward_with_factors(
        self, x: Tensor, params: Sequence[Tensor] | None = None
    ) -> tuple[Tensor, list[Tensor | None]]:
        """f(x) for x of shape (B, in), and the activation derivatives a'(z_i), shape (B, d_i).

        ``None`` stands for an Identity layer (factor 1). The derivatives follow PyTorch's own
        backward conventions at the kinks (ReLU: 1 iff z > 0; LeakyReLU/PReLU: 1 iff z > 0,
        else the slope; Hardtanh: 1 iff min < z < max), so they agree with autograd exactly.
        ``params`` are the (weight, bias) tensors to use (default: ``self.params()``). The
        C++ training node (``csrc/mgn.cpp``) computes the same masks.
        """
        ps = self.params() if params is None else params
        factors: list[Tensor | None] = []
        grad = torch.is_grad_enabled()
        h = x
        for i, (kind, act) in enumerate(self.acts):
            z = F.linear(h, ps[2 * i], ps[2 * i + 1])
            if kind == "relu":
                h = torch.relu(z) if grad else z.relu_()
                # h >= 0, so sign(h) = 1 iff z > 0, else 0; detached: the mask is constant a.e.
                factors.append(torch.sign(h.detach() if grad else h))
            elif kind == "leaky":
                slope = act.negative_slope
                h = F.leaky_relu(z, slope)
                factors.append(torch.ones_like(z).masked_fill_(z <= 0, slope))
            elif kind == "prelu":
                a = act.weight
                h = F.prelu(z, a)
                factors.append(torch.where(z > 0, torch.ones_like(a), a))
            elif kind == "hardtanh":
                lo, hi = act.min_val, act.max_val
                h = F.hardtanh(z, lo, hi)
                factors.append(((z > lo) & (z < hi)).to(z.dtype))
            else:  # identity
                h = z
                factors.append(None)
        return F.linear(h, ps[-2], ps[-1]), factors

    def _chain(
        self,
        factors: list[Tensor | None],
        plan: _Plan,
        batch: int,
        weights: Sequence[Tensor] | None = None,
    ) -> tuple[Tensor, str]:
        """Partial product S: everything but the far-end weight when ``plan.gram``.

        Output-first S = W_n D_{n-1} ... (rows, k = out); input-first S = W_1^T D_1 ... (k = in),
        i.e. the transposed chain, so every step is a right-multiplication S @ M. Returns S and
        its layout, chosen to keep the tensors as small and 2-D as possible:

        * "row": (B, d) when k == 1 (a row vector propagated through the masks, e.g. one
          action: plain 2-D matmuls, the cheapest case);
        * "single": (k, d) for a batch of one (the (1, d) masks broadcast over the rows);
        * "batched": (B, k, d) otherwise.

        ``weights`` are the weight tensors to use (default: from ``self.params()``).
        """
        ws = self.params()[0::2] if weights is None else weights
        n = len(ws)
        if plan.output_first:
            s: Tensor = ws[-1]
            idx = self._idx_out  # factor i sits between W_{i+1} and W_i (0-based)
            mats = [ws[i] for i in idx]
        else:
            s = ws[0].t()
            idx = self._idx_in
            mats = [ws[i + 1].t() for i in idx]
        facs = [factors[i] for i in idx]
        if s.shape[0] == 1:
            layout = "row"
            s = s.squeeze(0)
        elif isinstance(batch, int) and batch == 1:
            layout = "single"
        else:
            layout = "batched"
        unsq = layout == "batched"
        stop = n - 2 if plan.gram else n - 1
        start = 0
        if (
            n >= 2
            and layout == "batched"
            and plan.output_first
            and not plan.gram
            and all(d is not None for d in facs)
        ):
            return self.rows(factors, weights=ws), layout  # (B, out, in)
        if stop >= 1 and facs[0] is not None and layout != "single":
            # First step folded into one matmul (``_fold``). (Not for a batch of one, where
            # building the batch-free T would cost more than it saves.)
            d, m = facs[0], mats[0]
            s = d @ (s.unsqueeze(-1) * m) if layout == "row" else self._fold(s, d, m)
            start = 1
        for j in range(start, stop):
            d = facs[j]
            if d is not None:
                s = s * (d.unsqueeze(-2) if unsq else d)  # (.., d) * (B, [1,] d)
            if s.dim() == 3:  # explicit 2-D mm: cheaper in autograd than a folded 3-D matmul
                b_, k_, d_ = s.shape
                s = (s.reshape(b_ * k_, d_) @ mats[j]).view(b_, k_, -1)
            else:
                s = s @ mats[j]
        if plan.gram and facs[-1] is not None:
            d = facs[-1]
            s = s * (d.unsqueeze(-2) if unsq else d)
        if layout == "row" and s.dim() == 1:  # only Identity activations: J is constant
            s = s.expand(batch, s.shape[0])
        elif layout == "batched" and s.dim() == 2:
            s = s.expand(batch, *s.shape)
        return s, layout

    def rows(
        self, factors: list[Tensor | None], weights: Sequence[Tensor] | None = None
    ) -> Tensor:
        """J_f(x) output-first for a batch, shape (B, out, in): W_n D_{n-1} W_{n-1} ... D_1 W_1.

        The first step is ``_fold``; every later step is one masked product and one 2-D
        matmul. Needs at least one hidden layer and a factor for every activation. ``weights``
        are the weight tensors to use (default: from ``self.params()``). The C++ training node
        (``csrc/mgn.cpp``) computes the same product and writes its backward out.
        """
        ws = self.params()[0::2] if weights is None else weights
        k_ = ws[-1].shape[0]
        d_last = factors[-1]
        assert d_last is not None
        s = self._fold(ws[-1], d_last, ws[-2])
        for i in range(len(ws) - 3, -1, -1):
            d = factors[i]
            assert d is not None
            du = d.unsqueeze(1)
            s2 = (s * du).view(-1, d.shape[1])  # (B * k, d_i)
            s = torch.mm(s2, ws[i]).view(-1, k_, ws[i].shape[1])
        return s

    @staticmethod
    def _fold(s: Tensor, d: Tensor, m: Tensor) -> Tensor:
        """S D M for a batch of masks d (B, d_) as reshape(d @ T), shape (B, k, c).

        T[j] = S[:, j] (x) M[j, :] is batch-free (d_, k * c): the same multiply-adds as
        (S * d) @ M without the (B, k, d_) broadcast product, and a backward of one matmul
        (d is constant) instead of two.
        """
        k_, d_ = s.shape
        c = m.shape[1]
        # S^T made contiguous first (k * d_ values): the broadcast product is then laid out
        # contiguously and the reshape is a view, not a copy.
        st = s.t().contiguous().unsqueeze(-1)  # (d_, k, 1)
        m3 = m.unsqueeze(1)  # (d_, 1, c)
        return torch.mm(d, (st * m3).reshape(d_, k_ * c)).view(-1, k_, c)

    def jacobian_norm(
        self,
        factors: list[Tensor | None],
        norm: str,
        batch: int,
        weights: Sequence[Tensor] | None = None,
    ) -> Tensor:
        """||J_f(x)|| of shape (B, 1) from the collected factors, differentiable in the weights.

        ``weights``: the weight tensors (default: from ``self.params()``), e.g. the ones the
        forward pass used, so they are looked up once per call.
        """
        ws = self.params()[0::2] if weights is None else weights
        plan = self.plan(batch)
        s, layout = self._chain(factors, plan, batch, ws)
        if not plan.gram:
            if layout == "row":  # a row (or column) vector: every norm is the Euclidean one
                return torch.linalg.vector_norm(s, dim=-1, keepdim=True)
            if layout == "single":
                return matrix_norm(s, norm).reshape(1, 1)
            if norm == "fro":  # one 2-D reduction straight to (B, 1)
                return torch.linalg.vector_norm(s.flatten(1), dim=1, keepdim=True)
            return matrix_norm(s, norm).unsqueeze(-1)
        m = ws[0] if plan.output_first else ws[-1].t()  # the far-end weight
        gram = m @ m.t()  # (d, d), batch-free
        sg = s @ gram
        if layout == "row":
            sq = (sg * s).sum(dim=-1)
        elif norm == "fro":
            sq = (sg * s).sum(dim=(-2, -1))
        else:
            sq = torch.linalg.eigvalsh(sg @ s.transpose(-2, -1))[..., -1]
        return sq.clamp_min(_TINY).sqrt().reshape(-1, 1)

    def jacobian(self, factors: list[Tensor | None], batch: int) -> Tensor:
        """The full J_f(x), shape (B, out, in)."""
        plan = self.plan_full
        s, layout = self._chain(factors, plan, batch)
        if layout != "batched":
            s = s.unsqueeze(-2) if layout == "row" else s.unsqueeze(0)
        return s if plan.output_first else s.transpose(-2, -1)
