"""One autograd node for a LipsNet training step: K(x), f(x), ||J_f(x)||_F and the output.

Autograd through the analytic Jacobian is exact, but it records some forty small nodes per call,
and at the paper's sizes (f [64, 64]) the per-node cost is a large share of a training step.
``mgn`` runs the same forward, the very same ``PLMLP`` code (``forward_with_factors`` and
``rows``), inside one ``torch.autograd.Function`` and writes the backward by hand
(``PLMLP.rows_backward``, ``PLMLP.f_backward`` and the K network's backward below): the matrix
products autograd would run, read backwards, without the graph around them. The tests pin its
gradients to autograd's (``fused_backward=False``) on many shapes and activations.

The node also adds the penalty gradient: ``coef * K`` joins the gradient of K inside the
backward, so the penalty reaches K's parameters once per backward pass whatever the call order
(the autograd path does the same with the tensor hook of ``lipsnet.penalty``).

Scope. ``supports`` (fixed when the net is built): f has at least one hidden layer, biases, and
ReLU / LeakyReLU / Hardtanh activations (not Identity; not PReLU, whose slope is a parameter).
``applies`` (per call): the Jacobian's rows are computed output-first without the Gram shortcut,
for a batch of more than one and more than one output (for one output or one sample the
autograd path's 2-D layouts are as fast). ``LipsNet`` also requires ``norm="fro"`` and an input
that does not require grad, and otherwise takes the autograd path. A K network with activations
other than Tanh / ReLU / LeakyReLU / Sigmoid / Softplus / Identity is differentiated by autograd
and only its output K(x) enters the node. The node is first-order only: a double backward
(``create_graph=True``) raises and names ``fused_backward=False``, which supports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .jacobian import PLMLP

__all__ = ["KPlan", "applies", "k_plan", "mgn", "supports"]

_aten = torch.ops.aten

# K(x): None (K given as a tensor), "scalar" (LipsNet-G: softplus of one parameter) or one
# (kind, argument) pair per Linear of the K network, the activation that follows it.
KPlan = None | str | tuple[tuple[str, float], ...]


def supports(plmlp: PLMLP | None) -> bool:
    """Whether the node can compute this f at all (see the module docstring)."""
    return (
        plmlp is not None
        and len(plmlp.acts) >= 1
        and all(lin.bias is not None for lin in plmlp.linears)
        and all(kind in ("relu", "leaky", "hardtanh") for kind, _ in plmlp.acts)
    )


def applies(plmlp: PLMLP, batch: int) -> bool:
    """Whether the node computes a batch of this size (for an f that ``supports`` accepts):
    more than one sample and one output, and J's rows computed output-first (out <= in) without
    the Gram shortcut (which pays for wide inputs, e.g. 376 against a hidden width of 64)."""
    if batch <= 1 or plmlp.dims[-1] <= 1:
        return False
    plan = plmlp.plan(batch)
    return plan.output_first and not plan.gram


def _k_kind(m: nn.Module) -> tuple[str, float] | None:
    t = type(m)
    if t is nn.Tanh:
        return ("tanh", 0.0)
    if t is nn.ReLU:
        return ("relu", 0.0)
    if t is nn.Sigmoid:
        return ("sigmoid", 0.0)
    if t is nn.Identity:
        return ("identity", 0.0)
    if t is nn.LeakyReLU:
        return ("leaky", float(m.negative_slope))
    if t is nn.Softplus and m.beta == 1 and m.threshold == 20:
        return ("softplus", 0.0)
    return None


def k_plan(k_net: nn.Sequential | None) -> KPlan:
    """The KPlan for a K network (Linear, act, ..., Linear, act), "scalar" for None (LipsNet-G);
    None when an activation is not one the node differentiates by hand."""
    if k_net is None:
        return "scalar"
    mods = list(k_net)
    kinds = []
    for i in range(0, len(mods), 2):
        lin = mods[i]
        kind = _k_kind(mods[i + 1]) if i + 1 < len(mods) else ("identity", 0.0)
        if not isinstance(lin, nn.Linear) or lin.bias is None or kind is None:
            return None
        kinds.append(kind)
    return tuple(kinds)


def _act(kind: str, arg: float, z: Tensor) -> tuple[Tensor, Tensor]:
    """(activation(z), what its backward needs)."""
    if kind == "tanh":
        h = torch.tanh(z)
        return h, h
    if kind == "relu":
        h = torch.relu(z)
        return h, h
    if kind == "sigmoid":
        h = torch.sigmoid(z)
        return h, h
    if kind == "leaky":
        return F.leaky_relu(z, arg), z
    if kind == "softplus":
        return F.softplus(z), z
    return z, z


def _act_backward(kind: str, arg: float, g: Tensor, saved: Tensor) -> Tensor:
    """The same backward formulas autograd uses, so the gradients match it exactly."""
    if kind == "tanh":
        return _aten.tanh_backward(g, saved)
    if kind == "relu":
        return _aten.threshold_backward(g, saved, 0)
    if kind == "sigmoid":
        return _aten.sigmoid_backward(g, saved)
    if kind == "leaky":
        return _aten.leaky_relu_backward(g, saved, arg, False)
    if kind == "softplus":
        return _aten.softplus_backward(g, saved, 1.0, 20.0)
    return g


class _MGN(torch.autograd.Function):
    """out = K * f(x) / (||J_f(x)||_F + eps) with gradients for K (or K's parameters) and f's."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, cfg: tuple[PLMLP, KPlan, float, float], x: Tensor, *params: Tensor
    ) -> Tensor:
        plmlp, kplan, eps, coef = cfg
        n_f = 2 * len(plmlp.linears)
        k = params[-1] if kplan is None else None
        k_saved: list[tuple[Tensor, Tensor]] = []
        if kplan == "scalar":
            k = F.softplus(params[n_f])
        elif kplan is not None:
            h = x
            for j, (kind, arg) in enumerate(kplan):  # type: ignore[union-attr]
                z = F.linear(h, params[n_f + 2 * j], params[n_f + 2 * j + 1])
                out, saved = _act(kind, arg, z)
                k_saved.append((h, saved))
                h = out
            k = h
        assert k is not None
        inputs: list[Tensor] = []
        y, factors = plmlp.forward_with_factors(x, inputs, params[:n_f])
        saved: list[Tensor] = []
        rows = plmlp.rows(factors, saved, params[0:n_f:2]).flatten(1)  # J_f(x), (B, out * in)
        n = torch.linalg.vector_norm(rows, dim=1, keepdim=True)
        inv = (n + eps).reciprocal_()  # (B, 1)
        r = k * inv
        ctx.plmlp, ctx.kplan, ctx.coef = plmlp, kplan, coef
        ctx.inter = (inputs, factors, saved, rows, n, y, inv, r, k, k_saved)
        if kplan == "scalar":
            ctx.save_for_backward(*params[0:n_f:2], params[n_f])
        else:  # the weights (biases are not needed)
            ctx.save_for_backward(*params[0::2])
        return y * r

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, ...]:
        if torch.is_grad_enabled():  # create_graph=True: this backward is not differentiable
            raise RuntimeError(
                "LipsNet's fused backward is not twice differentiable; build the network "
                "with fused_backward=False for double backward (create_graph=True)"
            )
        plmlp: PLMLP = ctx.plmlp
        kplan: KPlan = ctx.kplan
        saved = ctx.saved_tensors  # raises if a weight was modified in place since forward
        inputs, factors, saved_rows, rows, n, y, inv, r, k, k_saved = ctx.inter
        n_lin = len(plmlp.linears)
        ws = saved[:n_lin]
        gr = torch.linalg.vecdot(g, y).unsqueeze(1)  # d out / d r, (B, 1)
        gk = gr * inv
        if gk.shape != k.shape:  # LipsNet-G (or a fixed K): one K for the whole batch
            gk = gk.sum_to_size(k.shape)
        if ctx.coef:  # the penalty coef/2 * sum(K^2) = lambda * mean(K^2)
            gk = torch.add(gk, k, alpha=ctx.coef)
        gw: list[Tensor | None] = [None] * n_lin
        gb: list[Tensor | None] = [None] * n_lin
        # d out / d n = -K y / (n + eps)^2 and d n / d J = J / n (zero where J == 0).
        scale = (gr * r).mul_(inv).div_(n.clamp_min(1e-30)).neg_()
        g_rows = (rows * scale).view(rows.shape[0], plmlp.dims[-1], -1)  # (B, out, in)
        plmlp.rows_backward(factors, saved_rows, g_rows, ws, gw)
        plmlp.f_backward(inputs, factors, g * r, ws, gw, gb)
        grads: list[Tensor | None] = []
        for w_grad, b_grad in zip(gw, gb, strict=True):
            grads += [w_grad, b_grad]
        if kplan is None:
            return (None, None, *grads, gk)
        if kplan == "scalar":
            k_raw = saved[n_lin]
            grads.append(_aten.softplus_backward(gk, k_raw, 1.0, 20.0))
            return (None, None, *grads)
        k_ws = saved[n_lin:]
        k_grads: list[Tensor | None] = []
        gz = gk
        for j in range(len(kplan) - 1, -1, -1):  # type: ignore[arg-type]
            kind, arg = kplan[j]  # type: ignore[index]
            h_in, act_saved = k_saved[j]
            gz = _act_backward(kind, arg, gz, act_saved)
            k_grads = [torch.mm(gz.t(), h_in), gz.sum(0), *k_grads]
            if j > 0:
                gz = torch.mm(gz, k_ws[j])
        return (None, None, *grads, *k_grads)


def mgn(
    plmlp: PLMLP,
    x: Tensor,
    eps: float,
    coef: float = 0.0,
    *,
    k: Tensor | None = None,
    k_params: Sequence[Tensor] = (),
    kplan: KPlan = None,
) -> Tensor:
    """K f(x) / (||J_f(x)||_F + eps) for a (B, in) batch as one autograd node.

    K is either ``k`` (a tensor of shape (B, 1) or (1,), differentiated by whatever computed
    it; ``kplan`` None) or computed in the node from ``k_params`` by ``kplan``: "scalar" with
    ``k_params = [k_raw]`` (LipsNet-G, K = softplus(k_raw)), or the K network's (weight, bias)
    tensors with its activation kinds (LipsNet-L, see ``k_plan``). ``coef`` > 0 adds
    ``coef * K`` to K's gradient in the backward pass (the penalty lambda * mean(K^2) has
    coef = 2 lambda / numel(K)).
    """
    params = plmlp.params()
    if kplan is None:
        if k is None:
            raise ValueError("give k, or k_params with their kplan")
        return _MGN.apply((plmlp, None, eps, coef), x, *params, k)
    return _MGN.apply((plmlp, kplan, eps, coef), x, *params, *k_params)
