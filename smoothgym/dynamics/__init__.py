"""The paper's dynamics, rewards, constraints and references, written once.

Each function works on Python floats, NumPy arrays of any batch shape and torch tensors, and
returns the same kind: the single environments, their native vector twins and differentiable
model-based methods (the paper's INFADP and SPIL) use the same code. With torch tensors the
functions are differentiable with respect to states and actions::

    import torch
    from smoothgym.dynamics import vehicle
    y, phi, v, w = (torch.zeros(8, requires_grad=True) for _ in range(4))
    delta = torch.full((8,), 0.1, requires_grad=True)
    y1, phi1, v1, w1 = vehicle.step(y, phi, v, w, delta)
    (y1.sum() + w1.sum()).backward()   # gradients reach the state and the steering

See ``docs/dynamics.md``.
"""

from smoothgym.dynamics import double_integrator, vehicle
from smoothgym.dynamics._backend import wrap_to_pi

__all__ = ["double_integrator", "vehicle", "wrap_to_pi"]
