"""LipsNet-G and LipsNet-L (Song et al., ICML 2023), built to be used like an MLP.

    f_MGN(x) = K(x) * f(x) / (||J_f(x)|| + eps)

* ``local=False`` (LipsNet-G): K is one learnable scalar, K = softplus(k_raw) > 0, initialised
  to exactly ``k_init``.
* ``local=True`` (LipsNet-L): K(x) = Softplus(MLP_K(x)), ``k_init`` added to the bias of the
  last Linear of MLP_K (paper, appendices E and G), so K(x) ~ softplus(k_init) at start.
* ``squash=True``: a = tanh(f_MGN(x)), and with ``action_low``/``action_high`` the result is
  mapped affinely onto the bounds (theorem 3.2: the Lipschitz bound is multiplied by the largest
  half-range, ``output_gain``).

The penalty lambda * mean(K(x)^2) enters through the backward pass of whatever loss uses the
output (see ``lipsnet.penalty``), so no call order of zero_grad / forward / backward loses it.

Training calls (grad enabled) run as one C++ autograd node where that applies (``lipsnet.fused``),
and through autograd otherwise; inference under ``no_grad`` records nothing and runs the last
steps in place.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import fused
from .activations import ActivationFactory, make_activation, piecewise_linear_kind
from .jacobian import PLMLP, func_jacobian, matrix_norm
from .penalty import inject_penalty_grad

__all__ = ["LipsNet", "build_mlp"]

_NORMS = ("fro", "spectral")
_JACOBIAN_METHODS = ("auto", "analytic", "func")


def _check_sizes(name: str, sizes: Sequence[int]) -> tuple[int, ...]:
    try:
        out = tuple(sizes)
    except TypeError as exc:
        raise TypeError(f"{name} must be a sequence of ints, got {sizes!r}") from exc
    for s in out:
        if isinstance(s, bool) or not isinstance(s, int) or s <= 0:
            raise ValueError(f"{name} must contain positive ints, got {sizes!r}")
    return out


def _check_positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


def _check_positive_float(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a real number, got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def build_mlp(
    in_features: int,
    out_features: int,
    hidden_sizes: Sequence[int],
    activation: ActivationFactory,
    name: str = "activation",
) -> nn.Sequential:
    """Linear, act, Linear, act, ..., Linear (no activation after the last layer)."""
    dims = [in_features, *hidden_sizes, out_features]
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2:
            layers.append(make_activation(activation, name))
    return nn.Sequential(*layers)


_FUNCTORCH_PROBE = getattr(torch._C, "_are_functorch_transforms_active", None)


def _functorch_active() -> bool:
    """True inside torch.func transforms (vmap, jacrev, ...)."""
    return bool(_FUNCTORCH_PROBE()) if _FUNCTORCH_PROBE is not None else False


def _fast_act(m: nn.Module) -> Any:
    """The plain torch function for common stateless activations, else the module itself."""
    t = type(m)
    if t is nn.Tanh:
        return torch.tanh
    if t is nn.ReLU:
        return torch.relu
    if t is nn.Softplus and m.beta == 1 and m.threshold == 20:
        return F.softplus
    return m


def _inverse_softplus(y: float) -> float:
    """x with softplus(x) == y, stable for large y."""
    return y + math.log(-math.expm1(-y))


class LipsNet(nn.Module):
    """LipsNet-L (``local=True``) or LipsNet-G (``local=False``) actor network.

    Args:
        in_features, out_features: input and output widths.
        local: K(x) from an MLP (LipsNet-L) or one learnable scalar (LipsNet-G).
        hidden_sizes, activation: the f MLP. Piecewise-linear activations (ReLU, LeakyReLU,
            PReLU, Hardtanh, Identity) get the exact analytic Jacobian and theorem 3.1's bound;
            others (Tanh, ...) use torch.func and carry no theorem.
        k_hidden_sizes, k_activation: the K MLP (LipsNet-L only), followed by Softplus.
        k_init: initial Lipschitz constant (> 0); added to the last K bias for LipsNet-L.
        penalty: lambda in lambda * mean(K(x)^2) (>= 0).
        eps: epsilon in the MGN denominator (> 0).
        norm: "fro" (official) or "spectral" (exact 2-norm of J_f; tighter, a little slower).
        squash, action_low, action_high: tanh after MGN, then an affine map onto the bounds.
        auto_penalty: inject the penalty gradient automatically during backward (default). When
            False, add ``net.penalty_loss(x)`` to your loss yourself.
        jacobian: "auto" (analytic when possible), "analytic" (error if impossible) or "func"
            (always torch.func, the official approach; mainly for testing and comparison).
        fused_backward: with grad enabled, compute the output and its backward as one C++
            autograd node (``lipsnet.fused``, compiled on first use and cached; the same
            numbers, a faster training step) wherever it applies: analytic Jacobian,
            ``norm="fro"``, ReLU / LeakyReLU / Hardtanh activations, the output-first plan, an
            input that does not require grad, and a C++ toolchain. False always
            differentiates the analytic forward with autograd (needed for double backward).
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        local: bool = True,
        hidden_sizes: Sequence[int] = (64, 64),
        activation: ActivationFactory = nn.ReLU,
        k_hidden_sizes: Sequence[int] = (32,),
        k_activation: ActivationFactory = nn.Tanh,
        k_init: float = 1.0,
        penalty: float = 1e-3,
        eps: float = 1e-4,
        norm: str = "fro",
        squash: bool = False,
        action_low: float | Sequence[float] | Tensor | None = None,
        action_high: float | Sequence[float] | Tensor | None = None,
        auto_penalty: bool = True,
        jacobian: str = "auto",
        fused_backward: bool = True,
    ) -> None:
        super().__init__()
        self.in_features = _check_positive_int("in_features", in_features)
        self.out_features = _check_positive_int("out_features", out_features)
        hidden = _check_sizes("hidden_sizes", hidden_sizes)
        k_hidden = _check_sizes("k_hidden_sizes", k_hidden_sizes)
        self.k_init = _check_positive_float("k_init", k_init)
        self.eps = _check_positive_float("eps", eps)
        try:
            pen = float(penalty)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"penalty must be a real number, got {penalty!r}") from exc
        if not (math.isfinite(pen) and pen >= 0):
            raise ValueError(f"penalty must be finite and >= 0, got {penalty!r}")
        self.penalty = pen
        if norm not in _NORMS:
            raise ValueError(f"norm must be one of {_NORMS}, got {norm!r}")
        self.norm = norm
        if jacobian not in _JACOBIAN_METHODS:
            raise ValueError(f"jacobian must be one of {_JACOBIAN_METHODS}, got {jacobian!r}")
        self.local = bool(local)
        self.auto_penalty = bool(auto_penalty)

        self.f = build_mlp(in_features, out_features, hidden, activation, "activation")
        # A tuple, so the first Linear is not registered a second time as a submodule.
        self._f0: tuple[nn.Linear] = (self.f[0],)  # type: ignore[assignment]
        pl = all(piecewise_linear_kind(m) is not None for m in list(self.f)[1::2])
        if jacobian == "analytic" and not pl:
            raise ValueError(
                "jacobian='analytic' needs piecewise-linear activations (ReLU, LeakyReLU, "
                f"PReLU, Hardtanh, Identity); got {type(self.f[1]).__name__}"
            )
        if jacobian == "func" and any(isinstance(m, nn.PReLU) for m in self.f):
            raise ValueError("jacobian='func' cannot be used with PReLU (vmap cannot batch it)")
        self._analytic: PLMLP | None = PLMLP(self.f) if pl and jacobian != "func" else None

        if self.local:
            self.k_net: nn.Sequential | None = build_mlp(
                in_features, 1, k_hidden, k_activation, "k_activation"
            )
            self.k_net.append(nn.Softplus())
            last = self.k_net[-2]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.bias.add_(self.k_init)
            self.k_raw: nn.Parameter | None = None
            # (Linear, activation) pairs called functionally: no per-module call overhead.
            mods = list(self.k_net)
            self._k_layers: tuple[tuple[nn.Linear, Any], ...] | None = tuple(
                (mods[i], _fast_act(mods[i + 1])) for i in range(0, len(mods), 2)
            )
        else:
            self.k_net = None
            self._k_layers = None
            self.k_raw = nn.Parameter(torch.tensor([_inverse_softplus(self.k_init)]))

        self.fused_backward = bool(fused_backward)
        self._fusable = fused.supports(self._analytic)
        self._fplan: fused.FPlan | None = (
            fused.f_plan(self._analytic) if self._fusable else None  # type: ignore[arg-type]
        )
        # How the fused node computes K (None: K's activations are differentiated by autograd).
        self._kplan: fused.KPlan = fused.k_plan(self.k_net)

        self.squash = bool(squash)
        if (action_low is None) != (action_high is None):
            raise ValueError("give both action_low and action_high, or neither")
        if action_low is not None and not self.squash:
            raise ValueError("action_low/action_high need squash=True (tanh, then scaling)")
        if action_low is not None:
            low = self._bound("action_low", action_low)
            high = self._bound("action_high", action_high)
            if not bool((high > low).all()):
                raise ValueError("action_high must be > action_low in every dimension")
            self.register_buffer("action_scale", (high - low) / 2)
            self.register_buffer("action_bias", (high + low) / 2)
            self.output_gain = float(((high - low) / 2).max())
        else:
            self.register_buffer("action_scale", None)
            self.register_buffer("action_bias", None)
            self.output_gain = 1.0

    def _bound(self, name: str, value: Any) -> Tensor:
        t = torch.as_tensor(value, dtype=torch.get_default_dtype()).detach().clone()
        if t.dim() == 0:
            t = t.expand(self.out_features).clone()
        if t.shape != (self.out_features,):
            raise ValueError(
                f"{name} must be a scalar or have shape ({self.out_features},), "
                f"got {tuple(t.shape)}"
            )
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} must be finite, got {t.tolist()}")
        return t

    # ------------------------------------------------------------------ inputs and K
    def _prepare(self, x: Tensor) -> tuple[Tensor, bool]:
        """Validate x; return it as (B, in) and whether it was unbatched."""
        if not isinstance(x, Tensor):
            raise TypeError(f"x must be a torch.Tensor, got {type(x).__name__}")
        unbatched = x.dim() == 1
        if unbatched:
            x = x.unsqueeze(0)
        elif x.dim() != 2:
            raise ValueError(
                f"x must have shape ({self.in_features},) or (batch, {self.in_features}), "
                f"got {tuple(x.shape)}"
            )
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"x must have {self.in_features} features in its last dim, got {tuple(x.shape)}"
            )
        dtype = self._f0[0].weight.dtype
        if x.dtype != dtype:
            raise TypeError(
                f"x has dtype {x.dtype} but the network's parameters are {dtype}; "
                "convert one of them (x.to(...) or net.to(...))"
            )
        # One reduction instead of isfinite().all(): NaN/inf anywhere make the sum non-finite
        # (an overflowing sum of huge finite values is then re-checked exactly).
        # (Skipped inside torch.func transforms, where a data-dependent check cannot run.)
        if (
            self.training
            and not _functorch_active()
            and not math.isfinite(float(x.detach().sum()))
            and not bool(torch.isfinite(x).all())
        ):
            raise ValueError("x contains NaN or inf (checked in training mode)")
        return x, unbatched

    def _k_tensors(self) -> list[Tensor]:
        """K's parameters as the fused node takes them: (weight, bias) per Linear, or [k_raw]."""
        if self._k_layers is None:
            return [self._parameters["k_raw"]]  # type: ignore[list-item]
        out: list[Tensor] = []
        for lin, _ in self._k_layers:
            p = lin._parameters
            out += [p["weight"], p["bias"]]  # type: ignore[list-item]
        return out

    def _k(self, x: Tensor) -> Tensor:
        """K(x) for a (B, in) batch: shape (B, 1) for LipsNet-L, (1,) for LipsNet-G."""
        if self._k_layers is None:
            return F.softplus(self.k_raw)
        h = x
        for lin, act in self._k_layers:
            h = act(F.linear(h, lin.weight, lin.bias))
        return h

    def lipschitz(self, x: Tensor) -> Tensor:
        """K(x): shape (B, 1) for a (B, in) input, (1,) for an (in,) input.

        This is the bound of the MGN part; with action bounds the output's bound is
        ``K(x) * net.output_gain``. Differentiable, without the penalty injection.
        """
        xb, unbatched = self._prepare(x)
        k = self._k(xb)
        if k.dim() == 1:
            k = k.expand(xb.shape[0], 1)
        return k.squeeze(0) if unbatched else k

    def penalty_loss(self, x: Tensor) -> Tensor:
        """penalty * mean(K(x)^2) as a tensor, for adding to a loss by hand.

        Use it with ``auto_penalty=False``; with the automatic injection on, adding it again
        would count the penalty twice.
        """
        xb, _ = self._prepare(x)
        return self.penalty * self._k(xb).square().mean()

    # ------------------------------------------------------------------ Jacobian of f
    def _f_and_norm(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """f(x) (B, out) and ||J_f(x)|| (B, 1) in one pass over f's layers."""
        if self._analytic is not None:
            params = self._analytic.params()  # looked up once for f and its Jacobian
            y, factors = self._analytic.forward_with_factors(x, params)
            return y, self._analytic.jacobian_norm(factors, self.norm, x.shape[0], params[0::2])
        y, jac = func_jacobian(self.f, x)
        return y, matrix_norm(jac, self.norm).unsqueeze(-1)

    def jacobian(self, x: Tensor) -> Tensor:
        """J_f(x), the Jacobian of the f MLP: shape (B, out, in), or (out, in) unbatched."""
        xb, unbatched = self._prepare(x)
        if self._analytic is not None:
            _, factors = self._analytic.forward_with_factors(xb)
            jac = self._analytic.jacobian(factors, xb.shape[0])
        else:
            _, jac = func_jacobian(self.f, xb)
        return jac.squeeze(0) if unbatched else jac

    # ------------------------------------------------------------------ forward
    def _fused_ok(self, x: Tensor) -> bool:
        """Whether the C++ training node (``lipsnet.fused``) computes this call."""
        return (
            self.fused_backward
            and self._fusable
            and self.norm == "fro"
            and not x.requires_grad
            and not _functorch_active()
            and fused.applies(self._analytic, x.shape[0])  # type: ignore[arg-type]
            and fused.available()  # builds the C++ node on first use (cached)
        )

    def _squash(self, out: Tensor) -> Tensor:
        if self.squash:
            out = torch.tanh(out)
            if self.action_scale is not None:
                out = torch.addcmul(self.action_bias, out, self.action_scale)
        return out

    def _head(
        self, x: Tensor, k: Tensor, inject: bool = False, fused_ok: bool | None = None
    ) -> Tensor:
        """K f(x) / (||J_f(x)|| + eps), then tanh / scaling; ``inject`` adds the penalty grad.

        ``fused_ok``: ``_fused_ok(x)`` when the caller has already evaluated it.
        """
        if torch.is_grad_enabled():
            if self._fused_ok(x) if fused_ok is None else fused_ok:
                assert self._analytic is not None
                coef = 2.0 * self.penalty / k.numel() if inject else 0.0
                return self._squash(
                    fused.mgn(self._analytic, self._fplan, x, self.eps, coef, k=k)  # type: ignore[arg-type]
                )
            if inject:
                k = inject_penalty_grad(k, self.penalty)
            y, n = self._f_and_norm(x)
            return self._squash(y * (k / (n + self.eps)))
        # No graph: the same arithmetic in place, on tensors created in this call only.
        y, n = self._f_and_norm(x)
        out = y.mul_(k).div_(n.add_(self.eps))
        if self.squash:
            out = out.tanh_()
            if self.action_scale is not None:
                out = out.mul_(self.action_scale).add_(self.action_bias)
        return out

    def _inject(self, k_requires_grad: bool) -> bool:
        """Whether this call adds the penalty gradient (train mode, grad on, K trainable)."""
        return (
            self.auto_penalty
            and self.training
            and self.penalty > 0
            and k_requires_grad
            and torch.is_grad_enabled()
        )

    def forward(self, x: Tensor) -> Tensor:
        """The action f_MGN(x) (squashed/scaled if configured): (B, out), or (out,) unbatched.

        In train mode with grad enabled (and ``auto_penalty``), the backward pass of any loss
        using this output also adds grad of ``penalty * mean(K(x)^2)`` to K's parameters.
        """
        xb, unbatched = self._prepare(x)
        fused_ok = torch.is_grad_enabled() and self._fused_ok(xb)
        if fused_ok and self._kplan is not None:
            # K(x), f(x), ||J_f(x)|| and the output in one autograd node.
            assert self._analytic is not None
            k_params = self._k_tensors()
            inject = self._inject(any(p.requires_grad for p in k_params))
            numel_k = xb.shape[0] if self._k_layers is not None else 1
            coef = 2.0 * self.penalty / numel_k if inject else 0.0
            out = fused.mgn(
                self._analytic,
                self._fplan,  # type: ignore[arg-type]
                xb,
                self.eps,
                coef,
                k_params=k_params,
                kplan=self._kplan,
            )
            out = self._squash(out)
        else:
            k = self._k(xb)
            out = self._head(xb, k, self._inject(k.requires_grad), fused_ok)
        return out.squeeze(0) if unbatched else out

    def forward_fixed_k(self, x: Tensor, k: Tensor | float) -> Tensor:
        """The network with K held at ``k`` (a float, or a tensor broadcastable to (B, 1)).

        For LipsNet-L, x -> forward_fixed_k(x, K(x0)) is the function whose gradient theorem
        3.1 bounds by K(x0) near x0; the full network's gradient also has a term
        f(x) / (||J_f|| + eps) * grad K(x). No penalty injection here.
        """
        xb, unbatched = self._prepare(x)
        kt = torch.as_tensor(k, dtype=xb.dtype, device=xb.device)
        out = self._head(xb, kt)
        return out.squeeze(0) if unbatched else out

    # ------------------------------------------------------------------ training helpers
    def k_parameters(self) -> list[nn.Parameter]:
        """Parameters of K (the K MLP, or the scalar k_raw)."""
        if self.k_net is not None:
            return list(self.k_net.parameters())
        assert self.k_raw is not None
        return [self.k_raw]

    def param_groups(self, lr_f: float, lr_k: float) -> list[dict[str, Any]]:
        """Optimizer parameter groups: f's parameters at ``lr_f``, K's at ``lr_k``.

        The paper trains K slower than f (e.g. 1e-3 vs 1e-5 for TD3 on DMControl):
        ``torch.optim.Adam(net.param_groups(1e-3, 1e-5))``.
        """
        lr_f = _check_positive_float("lr_f", lr_f)
        lr_k = _check_positive_float("lr_k", lr_k)
        return [
            {"params": list(self.f.parameters()), "lr": lr_f, "name": "f"},
            {"params": self.k_parameters(), "lr": lr_k, "name": "k"},
        ]

    # ------------------------------------------------------------------ export
    def export_inference(
        self, example_input: Tensor | None = None, *, dynamic_batch: bool = True
    ) -> torch.export.ExportedProgram:
        """``torch.export`` the eval-mode forward (actions only, no autograd machinery).

        ``example_input`` defaults to zeros of shape (2, in); with ``dynamic_batch`` the
        program accepts any batch size (>= 1). Run it with ``program.module()(obs)``. The
        module's train/eval mode is restored afterwards.
        """
        if self._analytic is None:
            raise ValueError(
                "export_inference needs the analytic Jacobian (piecewise-linear activations); "
                "the torch.func fallback used for other activations does not export"
            )
        if example_input is None:
            p = self.f[0].weight
            example_input = torch.zeros(2, self.in_features, dtype=p.dtype, device=p.device)
        if example_input.dim() != 2:
            raise ValueError("example_input must have shape (batch, in_features)")
        if dynamic_batch and example_input.shape[0] < 2:
            example_input = example_input.expand(2, -1).clone()  # avoid 0/1 specialisation
        dynamic_shapes = {"x": {0: torch.export.Dim("batch")}} if dynamic_batch else None
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                return torch.export.export(self, (example_input,), dynamic_shapes=dynamic_shapes)
        finally:
            self.train(was_training)

    def extra_repr(self) -> str:
        kind = "L" if self.local else "G"
        jac = "analytic" if self._analytic is not None else "torch.func"
        return (
            f"LipsNet-{kind}, in={self.in_features}, out={self.out_features}, norm={self.norm}, "
            f"eps={self.eps}, penalty={self.penalty}, squash={self.squash}, jacobian={jac}"
        )
