"""One autograd node for a LipsNet training step, in C++: K(x), f(x), ||J_f(x)||_F and the output.

Autograd through the analytic Jacobian (``lipsnet.jacobian``) is exact, but it records some
forty small nodes per training call, each costing a few microseconds of Python and engine
overhead; at the paper's sizes (f [64, 64]) that is most of a step. ``csrc/mgn.cpp`` writes the
same forward (the masks of ``PLMLP.forward_with_factors``, the folded output-first chain of
``PLMLP.rows``) and its backward out with ATen calls inside one C++ ``autograd::Function``,
about 1.5x faster per step at 24/6 than autograd (benchmarks/lipsnet_speed.py). The tests pin
its outputs and gradients to the autograd path (``fused_backward=False``).

The node also adds the penalty gradient: ``coef * K`` joins the gradient of K inside the
backward, so the penalty reaches K's parameters once per backward pass whatever the call order
(the autograd path does the same with the tensor hook of ``lipsnet.penalty``).

Building. The extension is compiled on first use with ``torch.utils.cpp_extension`` (a C++
compiler and ``ninja`` are needed: ``pip install ninja``, or the ``fast`` extra), which takes
about 30 s once and is cached (``TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``).
``lipsnet.fused.load()`` builds it ahead of time. If the build fails, or ``LIPSNET_CPP=0`` is set,
LipsNet warns once (not with ``LIPSNET_CPP=0``) and uses the autograd path: same results,
slower training.

Scope. ``supports`` (fixed when the net is built): f has at least one hidden layer, biases, and
ReLU / LeakyReLU / Hardtanh activations (not Identity; not PReLU, whose slope is a parameter).
``applies`` (per call): J's rows are computed output-first (out <= in) without the Gram
shortcut, which wide inputs such as 376/17 use (input-first and Gram plans run through autograd,
which is fast enough there). ``LipsNet`` also requires
``norm="fro"`` and an input that does not require grad. A K network with activations other than
Tanh / ReLU / LeakyReLU / Sigmoid / Softplus / Identity is differentiated by autograd and only
its output K(x) enters the node. The node is first-order: a double backward
(``create_graph=True``) raises and names ``fused_backward=False``, which supports it.
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from .jacobian import PLMLP

__all__ = [
    "FPlan",
    "KPlan",
    "applies",
    "available",
    "f_plan",
    "k_plan",
    "load",
    "mgn",
    "supports",
    "unavailable_reason",
]

_F_KINDS = {"relu": 0, "leaky": 1, "hardtanh": 2}
_K_KINDS = {"tanh": 0, "relu": 1, "sigmoid": 2, "leaky": 3, "softplus": 4, "identity": 5}
_K_GIVEN, _K_SCALAR, _K_NET = 0, 1, 2

# How the node computes K: None (K is given as a tensor), "scalar" (LipsNet-G: softplus of one
# parameter) or, for the K network, (kind codes, arguments), one of each per Linear.
KPlan = None | str | tuple[list[int], list[float]]
# f's activations for the node: (kind codes, two arguments per hidden layer).
FPlan = tuple[list[int], list[float]]


def supports(plmlp: PLMLP | None) -> bool:
    """Whether the node can compute this f at all (see the module docstring)."""
    return (
        plmlp is not None
        and len(plmlp.acts) >= 1
        and all(lin.bias is not None for lin in plmlp.linears)
        and all(kind in _F_KINDS for kind, _ in plmlp.acts)
    )


def applies(plmlp: PLMLP, batch: int) -> bool:
    """Whether the node computes a batch of this size (for an f that ``supports`` accepts):
    when J's rows are computed output-first (out <= in) without the Gram shortcut."""
    plan = plmlp.plan(batch)
    return plan.output_first and not plan.gram


def f_plan(plmlp: PLMLP) -> FPlan:
    """f's activation kinds and arguments (slope, or min and max) as the node takes them."""
    kinds: list[int] = []
    args: list[float] = []
    for kind, act in plmlp.acts:
        kinds.append(_F_KINDS[kind])
        if kind == "leaky":
            args += [float(act.negative_slope), 0.0]
        elif kind == "hardtanh":
            args += [float(act.min_val), float(act.max_val)]
        else:
            args += [0.0, 0.0]
    return kinds, args


def _k_kind(m: nn.Module) -> tuple[int, float] | None:
    t = type(m)
    if t is nn.Tanh:
        return (_K_KINDS["tanh"], 0.0)
    if t is nn.ReLU:
        return (_K_KINDS["relu"], 0.0)
    if t is nn.Sigmoid:
        return (_K_KINDS["sigmoid"], 0.0)
    if t is nn.Identity:
        return (_K_KINDS["identity"], 0.0)
    if t is nn.LeakyReLU:
        return (_K_KINDS["leaky"], float(m.negative_slope))
    if t is nn.Softplus and m.beta == 1 and m.threshold == 20:
        return (_K_KINDS["softplus"], 0.0)
    return None


def k_plan(k_net: nn.Sequential | None) -> KPlan:
    """The KPlan for a K network (Linear, act, ..., Linear, act), "scalar" for None (LipsNet-G);
    None when an activation is not one the node differentiates itself."""
    if k_net is None:
        return "scalar"
    mods = list(k_net)
    kinds: list[int] = []
    args: list[float] = []
    for i in range(0, len(mods), 2):
        lin = mods[i]
        kind = _k_kind(mods[i + 1]) if i + 1 < len(mods) else (_K_KINDS["identity"], 0.0)
        if not isinstance(lin, nn.Linear) or lin.bias is None or kind is None:
            return None
        kinds.append(kind[0])
        args.append(kind[1])
    return kinds, args


# ---------------------------------------------------------------------- the extension
_SOURCE = Path(__file__).with_name("csrc") / "mgn.cpp"
_state: dict[str, Any] = {"tried": False, "module": None, "reason": None}


def load(verbose: bool = False) -> Any:
    """The compiled extension, building it on the first call (about 30 s, then cached).

    Returns None, and records the reason, when ``LIPSNET_CPP=0`` is set or the build fails;
    the first failure also warns once. Later calls return the cached result.
    """
    if _state["tried"]:
        return _state["module"]
    _state["tried"] = True
    if os.environ.get("LIPSNET_CPP", "1").strip().lower() in ("0", "false", "no", "off"):
        _state["reason"] = "disabled by LIPSNET_CPP=0"
        return None
    try:
        from torch.utils import cpp_extension

        _ninja_on_path()
        tag = torch.__version__.replace(".", "_").replace("+", "_")
        _state["module"] = cpp_extension.load(
            name=f"lipsnet_mgn_{tag}",
            sources=[str(_SOURCE)],
            extra_cflags=["-O2"],
            verbose=verbose,
        )
    except Exception as exc:  # noqa: BLE001 - any build problem means: use autograd
        _state["reason"] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1][:300]}"
        warnings.warn(
            "lipsnet: the C++ training kernel could not be built "
            f"({_state['reason']}); training runs through autograd (same results, slower). "
            "It needs a C++ compiler and ninja (pip install ninja); set LIPSNET_CPP=0 to skip "
            "it without this warning.",
            RuntimeWarning,
            stacklevel=3,
        )
    return _state["module"]


def _ninja_on_path() -> None:
    """Put the ``ninja`` PyPI package's binary on PATH if no ninja is found there (a venv used
    without activation: ``.venv/bin/python ...``), since the build runs ``ninja`` by name."""
    if shutil.which("ninja") is not None:
        return
    try:
        import ninja  # type: ignore[import-not-found]
    except ImportError:
        return
    os.environ["PATH"] = ninja.BIN_DIR + os.pathsep + os.environ.get("PATH", "")


def available() -> bool:
    """Whether the C++ node can be used (builds it on the first call)."""
    return load() is not None


def unavailable_reason() -> str | None:
    """Why the C++ node is not used (None when it is, or has not been tried yet)."""
    return _state["reason"]


def mgn(
    plmlp: PLMLP,
    fplan: FPlan,
    x: Tensor,
    eps: float,
    coef: float = 0.0,
    *,
    k: Tensor | None = None,
    k_params: Sequence[Tensor] = (),
    kplan: KPlan = None,
) -> Tensor:
    """K f(x) / (||J_f(x)||_F + eps) for a (B, in) batch as one autograd node (``available()``
    must be True).

    K is either ``k`` (a tensor of shape (B, 1) or (1,), differentiated by whatever computed it;
    ``kplan`` None) or computed in the node from ``k_params`` by ``kplan``: "scalar" with
    ``k_params = [k_raw]`` (LipsNet-G, K = softplus(k_raw)), or the K network's (weight, bias)
    tensors (LipsNet-L, see ``k_plan``). ``coef`` > 0 adds ``coef * K`` to K's gradient in the
    backward pass (the penalty lambda * mean(K^2) has coef = 2 lambda / numel(K)).
    """
    ext = _state["module"]
    f_kinds, f_args = fplan
    params = plmlp.params()
    if kplan is None:
        if k is None:
            raise ValueError("give k, or k_params with their kplan")
        return ext.mgn(x, params, f_kinds, f_args, k, [], [], [], _K_GIVEN, eps, coef)
    if kplan == "scalar":
        return ext.mgn(x, params, f_kinds, f_args, None, list(k_params), [], [], _K_SCALAR, eps,
                       coef)
    kinds, args = kplan  # type: ignore[misc]
    return ext.mgn(x, params, f_kinds, f_args, None, list(k_params), kinds, args, _K_NET, eps,
                   coef)
