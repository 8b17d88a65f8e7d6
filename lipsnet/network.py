"""LipsNet-G and LipsNet-L (Song et al., ICML 2023, section 3), built to be used like an MLP.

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

``forward`` has one training path (grad enabled: autograd through f(x), K(x) and the analytic
||J_f(x)||) and one inference path (no graph: the same arithmetic, the last steps in place).
Networks that opt in (``fused_backward=True`` or ``LIPSNET_CPP=1``) run training calls that it
applies to through the C++ node of ``lipsnet.cpp`` instead. Every call reads the current
submodules and parameters (nothing is cached on the module), so replaced layers, optimiser
steps and ``torch.nn.parallel.replicate`` behave as for any ``nn.Module``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import cpp
from . import validation as check
from .activations import REGISTRY, ActivationFactory, make_activation
from .jacobian import (
    MLPTensors,
    dims_of,
    forward_with_masks,
    func_jacobian,
    jacobian,
    jacobian_norm,
    matrix_norm,
    parameter,
    plan,
    read_mlp,
)
from .penalty import inject_penalty_grad, penalty_grad_term

__all__ = ["LipsNet", "build_mlp", "training_path"]

_NORMS = ("fro", "spectral")
_JACOBIAN_METHODS = ("auto", "analytic", "func")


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


def _inverse_softplus(y: float) -> float:
    """x with softplus(x) == y, stable for large y."""
    return y + math.log(-math.expm1(-y))


def check_input(x: Any, dtype: Any, *, training: bool, name: str = "x") -> Any:
    """``x`` itself if it is a tensor of ``dtype`` (the network's), with only finite entries
    when ``training``; TypeError / ValueError naming ``name`` otherwise.

    The input check of every lipsnet network, so that each refuses a NumPy array, an integer
    tensor or (in training) NaN and inf with the same message. The finiteness check is one
    reduction (NaN/inf make the sum non-finite; an overflowing sum is re-checked exactly) and
    is skipped inside ``torch.func`` transforms, where data-dependent checks cannot run.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype != dtype:
        raise TypeError(
            f"{name} has dtype {x.dtype} but the network's parameters are {dtype}; "
            "convert one of them (x.to(...) or net.to(...))"
        )
    if training:
        try:
            total = float(x.detach().sum())
        except RuntimeError:  # inside torch.func.vmap a data-dependent check cannot run
            total = 0.0
        if not math.isfinite(total) and not bool(torch.isfinite(x).all()):
            raise ValueError(f"{name} contains NaN or inf (checked in training mode)")
    return x


def representable_real(value: float, name: str, dtype: Any) -> float:
    """``value`` (already checked > 0) unless it rounds to 0 or loses precision in ``dtype``
    (below its smallest normal number): ValueError naming ``name``."""
    tiny = torch.finfo(dtype).tiny
    if value < tiny:
        raise ValueError(f"{name} must be at least {tiny:.3g} (the smallest normal {dtype}; "
                         f"smaller values round to 0 or lose precision), got {value!r}")
    return value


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
        fused_backward: opt in to the C++ training node (``lipsnet.cpp``: compiled on first
            use and cached, a faster training step, needs a C++ toolchain) for the training
            calls it applies to. None (default) reads ``LIPSNET_CPP`` when the network is
            built: on only for ``LIPSNET_CPP=1``. False always trains through autograd (what
            double backward needs). The two paths agree to rounding, not bit for bit.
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
        fused_backward: bool | None = None,
    ) -> None:
        super().__init__()
        self.in_features = check.positive_int(in_features, "in_features")
        self.out_features = check.positive_int(out_features, "out_features")
        hidden = check.sizes(hidden_sizes, "hidden_sizes")
        k_hidden = check.sizes(k_hidden_sizes, "k_hidden_sizes")
        self.k_init = check.positive_real(k_init, "k_init")
        self.eps = representable_real(check.positive_real(eps, "eps"), "eps",
                                      torch.get_default_dtype())
        self.penalty = check.nonnegative_real(penalty, "penalty")
        self.norm = check.one_of(norm, "norm", _NORMS)
        self.jacobian_method = check.one_of(jacobian, "jacobian", _JACOBIAN_METHODS)
        self.local = bool(local)
        self.auto_penalty = bool(auto_penalty)
        self.fused_backward = (
            cpp.env_setting() is True if fused_backward is None else bool(fused_backward)
        )

        self.f = build_mlp(in_features, out_features, hidden, activation, "activation")
        analytic = read_mlp(self.f).analytic
        if jacobian == "analytic" and not analytic:
            raise ValueError(
                "jacobian='analytic' needs piecewise-linear activations (ReLU, LeakyReLU, "
                f"PReLU, Hardtanh, Identity); got {type(self.f[1]).__name__}"
            )
        if jacobian == "func" and any(isinstance(m, nn.PReLU) for m in self.f):
            raise ValueError("jacobian='func' cannot be used with PReLU (vmap cannot batch it)")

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
        else:
            self.k_net = None
            self.k_raw = nn.Parameter(torch.tensor([_inverse_softplus(self.k_init)]))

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
    def _prepare(self, x: Tensor, f: MLPTensors) -> tuple[Tensor, bool]:
        """Validate x; return it as (B, in) and whether it was unbatched."""
        if not isinstance(x, Tensor):
            check_input(x, None, training=False)  # the shared message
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
        check_input(x, f.weights[0].dtype, training=self.training)
        return x, unbatched

    def _k(self, x: Tensor) -> Tensor:
        """K(x) for a (B, in) batch: shape (B, 1) for LipsNet-L, (1,) for LipsNet-G."""
        if not self.local:
            k_raw = self._parameters.get("k_raw")  # (a replica holds it as a plain attribute)
            return F.softplus(self.k_raw if k_raw is None else k_raw)
        mods = list(self._modules["k_net"]._modules.values())  # Linear, act, ..., Softplus
        h = x
        for i in range(0, len(mods), 2):
            lin, act = mods[i], mods[i + 1]
            p = lin._parameters  # the fast path of ``parameter``
            w, b = p.get("weight"), p.get("bias")
            z = F.linear(h, lin.weight if w is None else w, lin.bias if b is None else b)
            spec = REGISTRY.get(type(act))
            h = act(z) if spec is None else spec.apply(act, z)
        return h

    def lipschitz(self, x: Tensor) -> Tensor:
        """K(x): shape (B, 1) for a (B, in) input, (1,) for an (in,) input.

        This is the bound of the MGN part; with action bounds the output's bound is
        ``K(x) * net.output_gain``. Differentiable, without the penalty injection.
        """
        xb, unbatched = self._prepare(x, read_mlp(self.f))
        k = self._k(xb)
        if k.dim() == 1:
            k = k.expand(xb.shape[0], 1)
        return k.squeeze(0) if unbatched else k

    def penalty_loss(self, x: Tensor) -> Tensor:
        """penalty * mean(K(x)^2) as a tensor, for adding to a loss by hand (0 for an empty
        batch).

        Use it with ``auto_penalty=False``; with the automatic injection on, adding it again
        would count the penalty twice.
        """
        xb, _ = self._prepare(x, read_mlp(self.f))
        k2 = self._k(xb).square()
        if xb.shape[0] == 0:  # no sample, no penalty (a zero that keeps K in the graph)
            return self.penalty * k2.sum() * 0.0
        return self.penalty * k2.mean()

    # ------------------------------------------------------------------ Jacobian of f
    def _analytic(self, f: MLPTensors) -> bool:
        """Whether f's Jacobian is computed analytically in this call (else torch.func)."""
        if self.jacobian_method == "func":
            return False
        if not f.analytic and self.jacobian_method == "analytic":
            raise ValueError(
                "jacobian='analytic' needs piecewise-linear activations; f now holds "
                f"{[type(a).__name__ for a in f.acts]}"
            )
        return f.analytic

    def _f_and_norm(self, x: Tensor, f: MLPTensors) -> tuple[Tensor, Tensor]:
        """f(x) (B, out) and ||J_f(x)|| (B, 1), in one pass over f's layers when analytic."""
        if self._analytic(f):
            y, masks = forward_with_masks(x, f)
            return y, jacobian_norm(masks, f.weights, self.norm, x.shape[0])
        y, jac = func_jacobian(self.f, x)
        return y, matrix_norm(jac, self.norm).unsqueeze(-1)

    def jacobian(self, x: Tensor) -> Tensor:
        """J_f(x), the Jacobian of the f MLP: shape (B, out, in), or (out, in) unbatched."""
        f = read_mlp(self.f)
        xb, unbatched = self._prepare(x, f)
        if self._analytic(f):
            _, masks = forward_with_masks(xb, f)
            jac = jacobian(masks, f.weights, xb.shape[0])
        else:
            _, jac = func_jacobian(self.f, xb)
        return jac.squeeze(0) if unbatched else jac

    # ------------------------------------------------------------------ forward
    def _squash(self, out: Tensor) -> Tensor:
        if self.squash:
            out = torch.tanh(out)
            if self.action_scale is not None:
                out = torch.addcmul(self.action_bias, out, self.action_scale)
        return out

    def _inject(self, k_requires_grad: bool, batch: int) -> bool:
        """Whether this call adds the penalty gradient (train mode, grad on, K trainable, and
        at least one sample: the penalty of an empty batch is 0)."""
        return (
            self.auto_penalty
            and self.training
            and self.penalty > 0
            and batch > 0
            and k_requires_grad
            and torch.is_grad_enabled()
        )

    def forward(self, x: Tensor) -> Tensor:
        """The action f_MGN(x) (squashed/scaled if configured): (B, out), or (out,) unbatched.

        In train mode with grad enabled (and ``auto_penalty``), the backward pass of any loss
        using this output also adds grad of ``penalty * mean(K(x)^2)`` to K's parameters.
        """
        return self._forward(x, as_term=False)[0]

    def forward_and_penalty(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(forward(x), term)``: the same action, and instead of the injected penalty
        gradient a scalar term to add to the loss that gives the same gradient, bit for bit
        (:func:`~lipsnet.penalty.penalty_grad_term`; None where ``forward`` injects nothing).
        For code that cannot use gradient hooks, such as ``torch.func.vmap`` over stacked
        networks; the autograd path is always taken."""
        return self._forward(x, as_term=True)

    def _forward(self, x: Tensor, *, as_term: bool) -> tuple[Tensor, Tensor | None]:
        f = read_mlp(self._modules["f"])  # f's tensors and activations, read once per call
        xb, unbatched = self._prepare(x, f)
        term = None
        if torch.is_grad_enabled():
            out = self._node_forward(xb, f) if self.fused_backward and not as_term else None
            if out is None:  # the training path: autograd records every step
                k = self._k(xb)
                # (under torch.func transforms requires_grad is not visible: a term is asked
                # for, so it is given whenever training would inject one)
                if self._inject(k.requires_grad or as_term, xb.shape[0]):
                    if as_term:
                        term = penalty_grad_term(k, self.penalty)
                    else:
                        k = inject_penalty_grad(k, self.penalty)
                y, n = self._f_and_norm(xb, f)
                out = self._squash(y * (k / (n + self.eps)))
        else:  # the inference path: no graph, so the last steps run in place
            k = self._k(xb)
            y, n = self._f_and_norm(xb, f)
            out = y.mul_(k).div_(n.add_(self.eps))
            if self.squash:
                out = out.tanh_()
                if self.action_scale is not None:
                    out = out.mul_(self.action_scale).add_(self.action_bias)
        return (out.squeeze(0) if unbatched else out), term

    def forward_fixed_k(self, x: Tensor, k: Tensor | float) -> Tensor:
        """The network with K held at ``k`` (a float, or a tensor broadcastable to (B, 1)).

        For LipsNet-L, x -> forward_fixed_k(x, K(x0)) is the function whose gradient theorem
        3.1 bounds by K(x0) near x0; the full network's gradient also has a term
        f(x) / (||J_f|| + eps) * grad K(x). No penalty injection here.
        """
        f = read_mlp(self.f)
        xb, unbatched = self._prepare(x, f)
        kt = torch.as_tensor(k, dtype=xb.dtype, device=xb.device)
        y, n = self._f_and_norm(xb, f)
        out = self._squash(y * (kt / (n + self.eps)))
        return out.squeeze(0) if unbatched else out

    # ------------------------------------------------------------------ the opt-in C++ node
    def _read_k(self) -> list[tuple[Tensor, Tensor | None, nn.Module]] | None:
        """K's (weight, bias, activation) per Linear, None for LipsNet-G."""
        if self.k_net is None:
            return None
        mods = list(self.k_net)
        return [
            (parameter(mods[i], "weight"), parameter(mods[i], "bias"), mods[i + 1])  # type: ignore[misc]
            for i in range(0, len(mods), 2)
        ]

    def _node_args(self, f: MLPTensors, batch: int) -> tuple[Any, ...] | None:
        """The C++ node's arguments when it computes a training call of this batch size with
        the current layers (building the node on first use), else None."""
        if self.norm != "fro" or not f.analytic or self.jacobian_method == "func":
            return None
        p = plan(dims_of(f.weights), batch)
        if not p.output_first or p.gram:
            return None
        ext = cpp.load()
        if ext is None:
            return None
        k_layers = self._read_k()
        inputs = cpp.node_inputs(ext, f, k_layers)
        if inputs is None:
            return None
        k_params = (
            [self.k_raw] if k_layers is None else [t for w, b, _ in k_layers for t in (w, b)]
        )
        return (*inputs, k_params)

    def _node_forward(self, x: Tensor, f: MLPTensors) -> Tensor | None:
        """The training output through the C++ node, None where it does not apply."""
        if x.requires_grad or x.shape[0] == 0:
            return None
        args = self._node_args(f, x.shape[0])
        if args is None:
            return None
        f_params, f_kinds, f_args, k_kinds, k_args, k_params = args
        inject = self._inject(any(p.requires_grad for p in k_params), x.shape[0])
        numel_k = x.shape[0] if self.local else 1
        coef = 2.0 * self.penalty / numel_k if inject else 0.0
        try:
            out = cpp.mgn(
                x, f_params, f_kinds, f_args, k_params, k_kinds, k_args, self.local, self.eps,
                coef,
            )
        except RuntimeError as exc:  # a C++ autograd node refuses torch.func transforms
            if "functorch" not in str(exc):
                raise
            return None
        return self._squash(out)

    def _training_path(self) -> str:
        """"cpp" when some training calls (at least batch 1) run through the C++ node."""
        if not self.fused_backward:
            return "autograd"
        return "cpp" if self._node_args(read_mlp(self.f), 1) is not None else "autograd"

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
        lr_f = check.positive_real(lr_f, "lr_f")
        lr_k = check.positive_real(lr_k, "lr_k")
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
        if not self._analytic(read_mlp(self.f)):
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
        jac = "analytic" if self._analytic(read_mlp(self.f)) else "torch.func"
        return (
            f"LipsNet-{kind}, in={self.in_features}, out={self.out_features}, norm={self.norm}, "
            f"eps={self.eps}, penalty={self.penalty}, squash={self.squash}, jacobian={jac}"
        )


def training_path(module: nn.Module) -> str:
    """"cpp" or "autograd": the path that the LipsNet submodules of ``module`` train through.

    "cpp" when at least one of them opted in to the C++ node (``fused_backward=True`` or
    ``LIPSNET_CPP=1`` when it was built), the node is available (this builds it on first use)
    and it computes that network's training calls (at least those of batch 1; see
    ``lipsnet.cpp`` for the scope); "autograd" otherwise, and for a module without LipsNet.
    Results are bit-identical from run to run within one path (same seed, machine, torch build
    and thread count), not across the two paths: record this value with a run and compare it
    on resume.
    """
    if not isinstance(module, nn.Module):
        raise TypeError(f"module must be an nn.Module, got {type(module).__name__}")
    for m in module.modules():
        if isinstance(m, LipsNet) and m._training_path() == "cpp":
            return "cpp"
    return "autograd"
