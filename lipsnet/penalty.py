"""Order-proof injection of the Lipschitz penalty gradient.

The paper trains with loss' = loss + lambda * mean(K(x)^2) (section 3). The official module
added that term's gradient by calling backward() inside forward(), which the common
``out = actor(x); opt.zero_grad(); loss.backward(); opt.step()`` (CleanRL, SB3) erases.

Here a gradient hook on the freshly computed K(x) adds d(lambda * mean(K^2))/dK =
2 lambda K / numel(K) to the gradient arriving at K (the optional C++ node of ``lipsnet.cpp``
does the same inside its own backward). The extra gradient therefore flows into K's parameters
during the backward pass of whatever loss uses the output, exactly as if the penalty had been
added to that loss, whatever the order of zero_grad, forward and backward. Autograd sums all
uses of the output before it reaches K, so within one backward pass the hook fires once; every
separate backward pass through the same graph (retain_graph=True, or two losses built on one
output) fires it again, just as adding the term to each of those losses would.

(A tensor hook costs less than a custom autograd.Function here: a functorch-compatible Function
adds ~0.1 ms of dispatch per training step at batch 100, measured with
benchmarks/lipsnet_speed.py.)
"""

from __future__ import annotations

from torch import Tensor

__all__ = ["inject_penalty_grad", "penalty_grad_term"]


def inject_penalty_grad(k: Tensor, penalty: float) -> Tensor:
    """Wire K (a non-leaf tensor that requires grad) so that backward adds grad of
    ``penalty * mean(K^2)``; returns K itself. An empty K (no sample) gets nothing: its
    penalty is 0.
    """
    if k.grad_fn is None:
        raise ValueError("inject_penalty_grad needs a non-leaf K computed from parameters")
    if k.numel() == 0:
        return k
    coef = 2.0 * penalty / k.numel()
    k_value = k.detach()
    k.register_hook(lambda grad: grad + coef * k_value)
    return k


def penalty_grad_term(k: Tensor, penalty: float) -> Tensor:
    """A scalar whose gradient with respect to K is exactly what :func:`inject_penalty_grad`
    adds, ``2 penalty K / numel(K)`` (its value, ``2 penalty mean(K^2)``, is not the penalty's).

    For code that cannot register gradient hooks (``torch.func.vmap`` over stacked networks:
    a population of agents trained together): add it to the loss instead of injecting, and the
    gradients are those of :func:`inject_penalty_grad`, bit for bit. 0 for an empty K.
    """
    if k.numel() == 0:
        return k.sum() * 0.0
    coef = 2.0 * penalty / k.numel()
    return (k * (coef * k.detach())).sum()
