"""Adam with torch's fused CPU kernel and the per-step Python bookkeeping cached.

``torch.optim.Adam(fused=True).step`` regroups parameters, grads and state into lists on every
call; for the small networks of TD3 that bookkeeping costs as much as the update itself. This
subclass builds those lists once (after the first step created the state) and then calls the
same kernel (``torch._fused_adam_``) with the same arguments, so the arithmetic is Adam's
exactly and ``state_dict`` / ``load_state_dict`` keep torch's format. Anything the fast path does
not cover (a closure, a parameter without a gradient, amsgrad, ...) goes to ``Adam.step``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


class FusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(..., fused=True)`` with a cached fast path for ``step()``."""

    def __init__(self, params: Iterable[Any], lr: float = 1e-3, **kwargs: Any) -> None:
        super().__init__(params, lr=lr, fused=True, **kwargs)
        self._cache: list[tuple[dict[str, Any], list[torch.Tensor], list[torch.Tensor],
                                list[torch.Tensor], list[torch.Tensor]]] | None = None

    def add_param_group(self, param_group: dict[str, Any]) -> None:
        super().add_param_group(param_group)
        self._cache = None

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self._cache = None

    def _build_cache(self) -> bool:
        cache = []
        for group in self.param_groups:
            if group["amsgrad"] or group["maximize"] or group["decoupled_weight_decay"] or \
                    group["capturable"] or group["differentiable"]:
                return False
            params = list(group["params"])
            states = [self.state.get(p) for p in params]
            if any(not s for s in states):
                return False
            cache.append((group, params, [s["exp_avg"] for s in states],
                          [s["exp_avg_sq"] for s in states], [s["step"] for s in states]))
        self._cache = cache
        return True

    @torch.no_grad()
    def step(self, closure: Any = None) -> Any:  # type: ignore[override]
        if closure is not None or (self._cache is None and not self._build_cache()):
            out = super().step(closure)
            self._cache = None
            return out
        assert self._cache is not None
        for group, params, exp_avgs, exp_avg_sqs, steps in self._cache:
            grads = [p.grad for p in params]
            if any(g is None for g in grads):
                self._cache = None
                return super().step()
            beta1, beta2 = group["betas"]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(
                params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)
        return None
