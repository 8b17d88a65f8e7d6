"""MLP-SN: the paper's spectral-normalisation baseline (appendix J).

Every Linear weight is parametrised as c_i * W_i / sigma(W_i): torch's spectral-norm
parametrisation (power iteration, updated in train mode) followed by a fixed scale c_i. With
activations of Lipschitz constant L_act, the network is Lipschitz with constant at most
prod_i c_i * L_act^(n_layers - 1) (``lipschitz_bound``), up to the power iteration's accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn.utils import parametrize
from torch.nn.utils.parametrizations import spectral_norm

from . import validation as check
from .activations import ActivationFactory, lipschitz_of
from .network import build_mlp, check_input

__all__ = ["MLPSN"]


class _Scale(nn.Module):
    """Parametrisation W -> c * W (c fixed, stored as a buffer so it follows .to())."""

    def __init__(self, c: float) -> None:
        super().__init__()
        self.register_buffer("c", torch.tensor(float(c)))

    def forward(self, w: Tensor) -> Tensor:
        return w * self.c


class MLPSN(nn.Module):
    """MLP whose layer i has spectral norm ``layer_norms[i]``.

    Args:
        in_features, out_features, hidden_sizes: the MLP's widths.
        layer_norms: one positive spectral norm per Linear layer (len(hidden_sizes) + 1), or
            one float for all layers.
        activation: factory of a 1-Lipschitz-known activation (ReLU default); its Lipschitz
            constant enters ``lipschitz_bound``.
        n_power_iterations: power-iteration steps per training forward pass.

    Saving: through ``state_dict()`` (weights, scales and the power iteration's vectors),
    loaded into an MLPSN built with the same arguments; that round trip is exact. The module
    itself cannot be pickled or saved whole (``torch.save(net)``, ``pickle.dumps(net)``):
    torch refuses to serialise parametrised modules ("only supported through state_dict()").
    ``copy.deepcopy`` works (TD3's target actor).
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        hidden_sizes: Sequence[int],
        layer_norms: Sequence[float] | float,
        *,
        activation: ActivationFactory = nn.ReLU,
        n_power_iterations: int = 1,
    ) -> None:
        super().__init__()
        self.in_features = check.positive_int(in_features, "in_features")
        self.out_features = check.positive_int(out_features, "out_features")
        hidden = check.sizes(hidden_sizes, "hidden_sizes")
        n_layers = len(hidden) + 1
        if isinstance(layer_norms, (int, float)):
            norms = [check.positive_real(layer_norms, "layer_norms")] * n_layers
        else:
            norms = [check.positive_real(c, "layer_norms") for c in layer_norms]
        if len(norms) != n_layers:
            raise ValueError(
                f"layer_norms must have {n_layers} entries (one per Linear), got {len(norms)}"
            )
        check.positive_int(n_power_iterations, "n_power_iterations")
        self.layer_norms = tuple(norms)
        self.net = build_mlp(in_features, out_features, hidden, activation)
        act_lip = 1.0
        for act in list(self.net)[1::2]:
            lip = lipschitz_of(act)
            if lip is None:
                raise ValueError(
                    f"activation {type(act).__name__} has no known Lipschitz constant; use ReLU, "
                    "LeakyReLU, Tanh, Hardtanh, ELU, Sigmoid, Softplus or Identity"
                )
            act_lip *= lip
        for lin, c in zip(self.linears(), norms, strict=True):
            spectral_norm(lin, n_power_iterations=n_power_iterations)
            parametrize.register_parametrization(lin, "weight", _Scale(c))
        self.lipschitz_bound = math.prod(norms) * act_lip

    def linears(self) -> list[nn.Linear]:
        return [m for m in self.net if isinstance(m, nn.Linear)]

    def layer_spectral_norms(self) -> list[float]:
        """Exact 2-norms (largest singular values) of the effective weights, via SVD."""
        with torch.no_grad():
            return [float(torch.linalg.matrix_norm(lin.weight, ord=2)) for lin in self.linears()]

    def forward(self, x: Tensor) -> Tensor:
        check_input(x, next(self.parameters()).dtype, training=self.training)
        if x.dim() not in (1, 2) or x.shape[-1] != self.in_features:
            raise ValueError(
                f"x must have shape ({self.in_features},) or (batch, {self.in_features}), "
                f"got {tuple(x.shape)}"
            )
        return self.net(x)

    def extra_repr(self) -> str:
        return f"layer_norms={self.layer_norms}, lipschitz_bound={self.lipschitz_bound:.4g}"
