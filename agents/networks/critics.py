"""The critic network of TD3: the twin Q functions as one batched, differentiable module.

The actors live in :mod:`agents.networks.actors` (selectable by name); the critic is always the
same
ReLU MLP on ``cat(obs, action)``, so it is a fixed class here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class TwinCritic(nn.Module):
    """Q1 and Q2 as one batched network: layer weights are ``(2, in, out)``, one bmm per layer.

    The same function and initialisation as two ``nn.Linear`` ReLU MLPs on
    ``cat(obs, action)``, at half the kernel launches. An ordinary differentiable module:
    TD3 trains it with autograd (``loss.backward()``, ``optimizer.step()``).

    Args:
        obs_dim: observation size.
        act_dim: action size.
        hidden_sizes: widths of the ReLU hidden layers (the paper's table 13: 64, 64).
        n: number of Q heads (2 for TD3's clipped double Q).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], n: int = 2):
        super().__init__()
        sizes = (obs_dim + act_dim, *hidden_sizes, 1)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init
            self.weights.append(
                nn.Parameter(torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, fan_out).uniform_(-bound, bound)))
        # The same Parameter objects as plain (weight, bias) pairs: iterating a ParameterList
        # costs a module attribute lookup per item. deepcopy's memo, ``.to()`` and
        # ``load_state_dict`` all keep these the module's own parameters.
        self._layers = list(zip(self.weights, self.biases, strict=True))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Both Q values, shape ``(2, B, 1)``."""
        h = torch.cat([obs, action], dim=-1).expand(self._layers[0][0].shape[0], -1, -1)
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.relu(h)
        return h

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q1 only, shape ``(B, 1)`` (the actor's objective)."""
        h = torch.cat([obs, action], dim=-1)
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            h = torch.addmm(b[0], h, w[0])
            if i < last:
                h = torch.relu(h)
        return h


def stacked_twin_q(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], obs: torch.Tensor,
                   action: torch.Tensor) -> torch.Tensor:
    """N twin critics at once: :meth:`TwinCritic.forward` of each member, ``(N, 2, B, 1)``.

    ``layers`` are the members' stacked ``(weight, bias)``, ``(N, 2, in, out)`` and
    ``(N, 2, 1, out)``; ``obs`` / ``action`` are ``(N, B, ...)``. The 2N heads are one batched
    matrix product per layer, as the two heads of one critic are.
    """
    n, heads = layers[0][0].shape[:2]
    h = torch.cat([obs, action], dim=-1)
    h = h.unsqueeze(1).expand(n, heads, *h.shape[1:]).reshape(n * heads, *h.shape[1:])
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b.reshape(n * heads, *b.shape[2:]), h,
                          w.reshape(n * heads, *w.shape[2:]))
        if i < last:
            h = torch.relu(h)
    return h.view(n, heads, *h.shape[1:])


def stacked_q1(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], obs: torch.Tensor,
               action: torch.Tensor) -> torch.Tensor:
    """Q1 of N stacked twin critics (:meth:`TwinCritic.q1` of each member), ``(N, B, 1)``."""
    h = torch.cat([obs, action], dim=-1)
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b[:, 0], h, w[:, 0])
        if i < last:
            h = torch.relu(h)
    return h
