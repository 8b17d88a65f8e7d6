"""Observation normalisation as part of a policy: running statistics and the normalised actor.

PPO normalises its observations (CleanRL's ``NormalizeObservation`` + clip to [-10, 10]); the
statistics belong to the trained policy, so they live in a module beside the actor, travel in
``policy.pt`` and are part of the exported graph.

    >>> import torch
    >>> norm = ObservationNormalizer(2)
    >>> norm.update(torch.tensor([[1.0, 2.0], [3.0, 6.0]]))
    >>> [round(v, 3) for v in norm.mean.tolist()], [round(v, 3) for v in norm.var.tolist()]
    ([2.0, 4.0], [1.0, 4.001])

(the batch's own mean and variance up to the initial count of 1e-4, as in Gymnasium).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["NormalizedActor", "ObservationNormalizer"]


class ObservationNormalizer(nn.Module):
    """``clip((obs - mean) / sqrt(var + eps), -clip, clip)`` with running mean and variance.

    :meth:`update` merges a batch's mean and (population) variance into the running ones
    (Chan et al.'s parallel algorithm, as Gymnasium's ``RunningMeanStd``, which starts from
    ``count = 1e-4``: so does this one, so the first update gives the batch's own statistics up to
    1e-4). The statistics are buffers: ``state_dict`` carries them, autograd does not touch them.
    """

    def __init__(self, obs_dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = float(clip), float(eps)
        self.register_buffer("mean", torch.zeros(obs_dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(obs_dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @classmethod
    def from_state(cls, state: dict[str, torch.Tensor]) -> ObservationNormalizer:
        """The normaliser a :meth:`state_dict` describes (its size from the saved mean)."""
        norm = cls(int(state["mean"].shape[0]))
        norm.load_state_dict(state)
        return norm

    @torch.no_grad()
    def update(self, obs: torch.Tensor) -> None:
        """Merge the batch ``obs`` ``(B, obs_dim)`` into the running statistics."""
        x = obs.detach().to(torch.float64).reshape(-1, self.mean.shape[0])
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(dim=0), x.var(dim=0, unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        scale = (self.var + self.eps).rsqrt().to(obs.dtype)
        return ((obs - self.mean.to(obs.dtype)) * scale).clamp(-self.clip, self.clip)


class NormalizedActor(nn.Module):
    """``actor(normalizer(obs))``: the deterministic policy on raw observations.

    Lipschitz-style extras of the actor (``lipschitz``) are forwarded on normalised inputs.
    """

    def __init__(self, normalizer: ObservationNormalizer, actor: nn.Module) -> None:
        super().__init__()
        self.normalizer, self.actor = normalizer, actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.normalizer(obs))
