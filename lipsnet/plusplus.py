"""LipsNet++: a learnable Fourier filter over an observation history, then an MLP controller.

Song et al., "LipsNet++: Unifying Filter and Controller into a Policy Network", ICML 2025
(public code: xjsong99/LipsNet_v2, Apache-2.0). The policy sees the last ``H`` observations
``X`` (an ``(H, D)`` window, oldest first, as Gymnasium's ``FrameStackObservation`` stacks
them) and computes

    X_f = IFFT( W * FFT(X) )          # the Fourier filter layer, W complex and learnable
    a   = tanh(mlp(X_f[newest]))      # the controller on the filtered newest observation

with the FFT over both axes of the window (``fft="2d"``, the authors' default) or over time
only (``fft="1d"``). Training adds two penalties to the loss:

    lambda_t * sum |W|^2                          # the filter: keeps only what the task needs
    lambda_k * mean_x ||J_mlp(X_f[newest])||_F    # the controller's Jacobian (Frobenius) norm

The Jacobian is taken at the detached filter output, so the Jacobian penalty trains the
controller only, as in the authors' code. Defaults are the authors' code's: kernel initialised
to 1 (real part) and N(0, 0.02^2) (imaginary part), lambda_t = 0.1; their constructor's
lambda_k default is 0 (the term off), which ``jacobian_penalty`` overrides when given.

Order-proof penalties: the authors' module accumulated the penalty and called ``backward()``
on it from a module backward hook. Here, in train mode with grad enabled, the penalty is
joined to the output through a zero-valued branch whose gradient hook sends exactly 1 to the
penalty: the backward pass of any loss that uses the output adds the penalty's gradient, as if
the penalty had been added to that loss, whatever the order of ``zero_grad``, forward and
backward (the pattern of :mod:`lipsnet.penalty`). Each forward pass in train mode carries its
own penalty: a loss that uses two forward passes counts it twice, as adding it per pass would.

One difference from the authors' code: they read the filtered window's *first* row; with
Gymnasium's oldest-first stacking that is the oldest observation, so here the *newest* row is
read (with the initial all-pass kernel the policy then starts from the current observation).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from . import validation as check
from .network import check_input

__all__ = ["LipsNetPlusPlus"]

_ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "tanh": nn.Tanh, "elu": nn.ELU}


class LipsNetPlusPlus(nn.Module):
    """The LipsNet++ policy network (see the module docstring for the formulas).

    Args:
        obs_dim: ``D``, the size of one observation.
        act_dim: the action size.
        history: ``H``, the number of stacked observations (20 in the paper).
        hidden_sizes: the controller MLP's hidden layers.
        activation: the controller's hidden activation: "relu", "gelu", "tanh" or "elu".
        filter_penalty: ``lambda_t`` (>= 0).
        jacobian_penalty: ``lambda_k`` (>= 0).
        kernel_scale: standard deviation of the kernel's initial imaginary part.
        fft: ``"2d"`` (over time and observation dimensions) or ``"1d"`` (over time).
        squash: end with tanh (actions in [-1, 1]); the Jacobian includes it.
        auto_penalty: add the penalties' gradient automatically in train mode; when False add
            :meth:`penalty_loss` to your loss yourself.

    Input: ``(B, H * D)`` (a flattened window, oldest first) or ``(B, H, D)``; output
    ``(B, act_dim)``.

    Examples:
        >>> import torch
        >>> from lipsnet import LipsNetPlusPlus
        >>> net = LipsNetPlusPlus(obs_dim=2, act_dim=1, history=4)
        >>> net(torch.zeros(5, 8)).shape
        torch.Size([5, 1])
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        history: int = 20,
        hidden_sizes: Sequence[int] = (64, 64),
        activation: str = "relu",
        filter_penalty: float = 0.1,
        jacobian_penalty: float = 0.0,
        kernel_scale: float = 0.02,
        fft: str = "2d",
        squash: bool = True,
        auto_penalty: bool = True,
    ) -> None:
        super().__init__()
        self.obs_dim = check.positive_int(obs_dim, "obs_dim")
        self.act_dim = check.positive_int(act_dim, "act_dim")
        self.history = check.positive_int(history, "history")
        hidden = check.sizes(hidden_sizes, "hidden_sizes")
        check.one_of(activation, "activation", tuple(_ACTIVATIONS))
        check.one_of(fft, "fft", ("1d", "2d"))
        self.filter_penalty = check.nonnegative_real(filter_penalty, "filter_penalty")
        self.jacobian_penalty = check.nonnegative_real(jacobian_penalty, "jacobian_penalty")
        kernel_scale = check.nonnegative_real(kernel_scale, "kernel_scale")
        self.fft = fft
        self.squash = bool(squash)
        self.auto_penalty = bool(auto_penalty)
        # Kernel in real/imaginary pairs: the rfft2 half-spectrum over the observation axis
        # (2d) or the rfft half-spectrum over time (1d); 1 + small imaginary noise ~ all-pass.
        shape = (
            (self.history, self.obs_dim // 2 + 1)
            if fft == "2d"
            else (self.history // 2 + 1, self.obs_dim)
        )
        self.filter_kernel = nn.Parameter(
            torch.stack([torch.ones(shape), torch.randn(shape) * kernel_scale], dim=-1)
        )
        dims = [self.obs_dim, *hidden, self.act_dim]
        layers: list[nn.Module] = []
        for i in range(len(dims) - 1):
            linear = nn.Linear(dims[i], dims[i + 1])
            last = i == len(dims) - 2
            if not last and activation == "relu":
                nn.init.kaiming_normal_(linear.weight, nonlinearity="relu")
            else:
                nn.init.xavier_normal_(linear.weight)
            layers.append(linear)
            if not last:
                layers.append(_ACTIVATIONS[activation]())
        if self.squash:
            layers.append(nn.Tanh())
        self.mlp = nn.Sequential(*layers)

    def _window(self, x: Tensor) -> Tensor:
        """``x`` as ``(B, history, obs_dim)``, checked as LipsNet checks its input (a float
        tensor of the network's dtype, finite in training)."""
        check_input(x, self.filter_kernel.dtype, training=self.training)
        if x.dim() == 2 and x.shape[1] == self.history * self.obs_dim:
            return x.reshape(x.shape[0], self.history, self.obs_dim)
        if x.dim() == 3 and tuple(x.shape[1:]) == (self.history, self.obs_dim):
            return x
        raise ValueError(
            f"LipsNetPlusPlus expects (B, {self.history * self.obs_dim}) or "
            f"(B, {self.history}, {self.obs_dim}) observations, got {tuple(x.shape)}"
        )

    def filtered(self, x: Tensor) -> Tensor:
        """The Fourier filter layer's output for the newest observation, ``(B, D)``."""
        window = self._window(x)
        kernel = torch.view_as_complex(self.filter_kernel)
        if self.fft == "2d":
            size = (self.history, self.obs_dim)
            spectrum = torch.fft.rfft2(window, s=size, dim=(1, 2), norm="ortho")
            out = torch.fft.irfft2(spectrum * kernel, s=size, dim=(1, 2), norm="ortho")
        else:
            spectrum = torch.fft.rfft(window, n=self.history, dim=1, norm="ortho")
            out = torch.fft.irfft(spectrum * kernel, n=self.history, dim=1, norm="ortho")
        return out[:, -1, :]

    def jacobian(self, z: Tensor) -> Tensor:
        """``J_mlp(z)``, ``(B, act_dim, D)``, differentiable with respect to the MLP's weights."""
        return torch.func.vmap(torch.func.jacrev(self.mlp))(z)

    def _penalty(self, z: Tensor) -> Tensor:
        total = self.filter_penalty * self.filter_kernel.square().sum()
        if self.jacobian_penalty > 0:
            norms = torch.linalg.matrix_norm(self.jacobian(z.detach()), ord="fro")
            total = total + self.jacobian_penalty * norms.mean()
        return total

    def penalty_loss(self, x: Tensor) -> Tensor:
        """``lambda_t sum |W|^2 + lambda_k mean ||J||_F`` at ``x``, to add by hand (with
        ``auto_penalty=False``; with it on, adding this would count the penalty twice); 0 for
        an empty batch, as LipsNet's (a zero that keeps the kernel in the graph)."""
        window = self._window(x)
        if window.shape[0] == 0:
            return self.filter_kernel.sum() * 0.0
        return self._penalty(self.filtered(window))

    def forward(self, x: Tensor) -> Tensor:
        """The action; in train mode with grad on, backward also adds the penalties' gradient.

        An empty batch ``(0, ...)`` gives an empty ``(0, act_dim)`` action (the FFT is not
        run on it) and no penalty, as LipsNet.
        """
        return self._forward(x, as_term=False)[0]

    def forward_and_penalty(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(forward(x), term)``: the action without the hooked penalty branch, and a scalar
        whose gradient is exactly the one that branch's hook gives (None when ``forward``
        adds nothing); for code that cannot use gradient hooks (``torch.func.vmap``)."""
        return self._forward(x, as_term=True)

    def _forward(self, x: Tensor, *, as_term: bool) -> tuple[Tensor, Tensor | None]:
        window = self._window(x)
        if window.shape[0] == 0:  # torch's FFT fails on empty batches (MKL)
            return self.mlp(window[:, -1, :]), None  # (0, obs_dim), still in the graph
        z = self.filtered(window)
        out = self.mlp(z)
        inject = (
            self.auto_penalty
            and self.training
            and torch.is_grad_enabled()
            and (out.requires_grad or as_term)  # (not visible under torch.func transforms)
            and (self.filter_penalty > 0 or self.jacobian_penalty > 0)
        )
        term = None
        if inject:
            penalty = self._penalty(z)
            # A zero-valued branch: its hook turns whatever gradient reaches the output into a
            # gradient of exactly 1 on the penalty (sum of numel entries of 1/numel).
            bridge = (penalty - penalty.detach()).expand_as(out)
            if as_term:  # the hook's gradient, 1/numel on each entry, as a loss term
                term = (bridge * (1.0 / bridge.numel())).sum()
            elif bridge.requires_grad:  # False inside torch.func.jacrev of this network
                bridge.register_hook(lambda g: torch.full_like(g, 1.0 / g.numel()))
                out = out + bridge
        return out, term

    def extra_repr(self) -> str:
        return (
            f"obs_dim={self.obs_dim}, history={self.history}, fft={self.fft!r}, "
            f"filter_penalty={self.filter_penalty}, jacobian_penalty={self.jacobian_penalty}"
        )
