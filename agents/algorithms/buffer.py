"""A pre-allocated replay buffer: numpy writes while acting, one torch gather per sampled batch.

All fields of a transition live side by side in one float32 tensor row::

    [obs (obs_dim) | action (act_dim) | reward (1) | terminated (1) | next_obs (obs_dim)
     | prev_obs (obs_dim, only when asked for)]

so a batch is a single ``index_select`` followed by free column views. The same memory is
exposed as a numpy array, which makes the per-step write in the acting loop a plain numpy row
assignment (no tensor allocation). Sampling indices come from a caller-owned
``torch.Generator`` so that the whole training run is reproducible and checkpointable.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A sampled minibatch; every field is a (B, ...) float32 tensor."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # (B, 1)
    terminated: torch.Tensor  # (B, 1), 1.0 where the episode really ended (not truncation)
    next_obs: torch.Tensor
    prev_obs: torch.Tensor | None = None  # s_{t-1} (= s_t at an episode's first step)


#: Optional fields a buffer can store on request (``ReplayBuffer(..., fields=...)``).
OPTIONAL_FIELDS = frozenset({"prev_obs"})


class ReplayBuffer:
    """Fixed-capacity ring buffer of transitions (FIFO once full).

    Only ``terminated`` is stored, never ``truncated``: a time-limit truncation is not a terminal
    state, so its transition must still bootstrap from ``next_obs`` (Pardo et al. 2018).

    ``fields`` names optional extra fields (:data:`OPTIONAL_FIELDS`): ``"prev_obs"`` stores the
    observation before ``obs`` (pass it to :meth:`add`), which smoothing methods such as a
    second-difference penalty need.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int,
                 fields: frozenset[str] | set[str] | tuple[str, ...] = ()) -> None:
        if int(capacity) <= 0:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        if int(obs_dim) <= 0 or int(act_dim) <= 0:
            raise ValueError(f"obs_dim and act_dim must be positive, got {obs_dim}, {act_dim}")
        unknown = sorted(set(fields) - OPTIONAL_FIELDS)
        if unknown:
            raise ValueError(f"unknown replay buffer field(s) {unknown}; known: "
                             f"{sorted(OPTIONAL_FIELDS)}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.fields = frozenset(fields)
        self.has_prev_obs = "prev_obs" in self.fields
        self.width = (3 if self.has_prev_obs else 2) * self.obs_dim + self.act_dim + 2
        self.data = torch.zeros((self.capacity, self.width), dtype=torch.float32)
        self._np = self.data.numpy()  # shares memory with ``data``
        o, a = self.obs_dim, self.act_dim
        self._a0, self._r, self._d, self._n0 = o, o + a, o + a + 1, o + a + 2
        self._p0 = self._n0 + o  # prev_obs columns (when stored)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self, obs: np.ndarray, action: np.ndarray, reward: float, terminated: bool,
        next_obs: np.ndarray, prev_obs: np.ndarray | None = None,
    ) -> None:
        """Store one transition (numpy inputs; copied into the pre-allocated row).

        ``prev_obs`` is required when the buffer stores it, ignored otherwise.
        """
        row = self._np[self.pos]
        row[: self._a0] = obs
        row[self._a0 : self._r] = action
        row[self._r] = reward
        row[self._d] = 1.0 if terminated else 0.0
        row[self._n0 : self._p0] = next_obs
        if self.has_prev_obs:
            if prev_obs is None:
                raise ValueError("this replay buffer stores prev_obs: pass it to add()")
            row[self._p0 :] = prev_obs
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> Batch:
        """Uniformly sample ``batch_size`` transitions with replacement."""
        return self.split(self.sample_rows(1, batch_size, generator)[0])

    def sample_rows(self, n: int, batch_size: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` independent uniform batches at once, as raw rows (n, batch_size, width).

        One ``randint`` and one gather for a whole iteration of updates (the buffer does not
        change while they run); :meth:`split` turns one batch of rows into a :class:`Batch`.
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.randint(self.size, (n * batch_size,), generator=generator)
        return self.data.index_select(0, idx).view(n, batch_size, self.width)

    def split(self, rows: torch.Tensor) -> Batch:
        """Column views of a (..., B, width) block of rows (leading dims: a population's)."""
        return Batch(
            rows[..., : self._a0],
            rows[..., self._a0 : self._r],
            rows[..., self._r : self._d],
            rows[..., self._d : self._n0],
            rows[..., self._n0 : self._p0],
            rows[..., self._p0 :] if self.has_prev_obs else None,
        )

    # -- checkpointing -------------------------------------------------------------------------

    def state_dict(self) -> dict[str, object]:
        """The filled rows only (a copy, so ``torch.save`` does not write the whole capacity)."""
        return {
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "fields": sorted(self.fields),
            "pos": self.pos,
            "size": self.size,
            "data": self.data[: self.size].clone(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore rows and pointers; the shapes must match this buffer's."""
        shape = (state.get("capacity"), state.get("obs_dim"), state.get("act_dim"),
                 sorted(state.get("fields", ())))  # type: ignore[call-overload]
        mine = (self.capacity, self.obs_dim, self.act_dim, sorted(self.fields))
        if shape != mine:
            raise ValueError(
                f"replay buffer mismatch: checkpoint has (capacity, obs_dim, act_dim, fields)="
                f"{shape}, expected {mine}"
            )
        data = state["data"]
        size = int(state["size"])  # type: ignore[arg-type]
        if not isinstance(data, torch.Tensor) or tuple(data.shape) != (size, self.width):
            raise ValueError("replay buffer mismatch: stored rows have the wrong shape")
        self.data[:size].copy_(data)
        self.size = size
        self.pos = int(state["pos"])  # type: ignore[arg-type]
