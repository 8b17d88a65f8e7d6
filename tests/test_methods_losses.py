"""Each method's loss term against a hand computation on a tiny batch (fixed tiny nets, the
numbers computed with NumPy from the papers' formulas), and their sums when combined."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from agents.methods import UpdateContext, make_method

W = np.array([[0.5, -1.0], [2.0, 0.25]])  # actor: a = W s + b (2 actions, 2 observations)
B = np.array([0.1, -0.3])
S = np.array([[1.0, 2.0], [-0.5, 0.0], [0.3, -0.7]])
S_NEXT = np.array([[1.2, 1.5], [-0.4, 0.2], [0.3, -0.6]])
S_PREV = np.array([[0.7, 2.4], [-0.5, 0.0], [0.1, -0.9]])  # row 1: an episode's first step
A_REPLAY = np.array([[0.2, -0.1], [0.0, 0.5], [-0.3, 0.3]])
C = np.array([[1.0, -2.0, 0.5, 1.5], [-0.5, 0.25, 2.0, -1.0]])  # twin critic: Q_k = C_k [s, a]


def actor_net() -> nn.Linear:
    net = nn.Linear(2, 2)
    with torch.no_grad():
        net.weight.copy_(torch.tensor(W))
        net.bias.copy_(torch.tensor(B))
    return net.double()


class TwinLinear(nn.Module):
    """Q_k(s, a) = C_k [s, a], returned as (2, B, 1) like the agent's twin critic."""

    def __init__(self) -> None:
        super().__init__()
        self.c = nn.Parameter(torch.tensor(C))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return torch.einsum("kd,bd->kb", self.c, torch.cat([obs, act], dim=1)).unsqueeze(-1)


def pi(s: np.ndarray) -> np.ndarray:
    return s @ W.T + B


def context(seed: int = 0, with_actions: bool = True) -> UpdateContext:
    actor = actor_net()
    t = lambda x: torch.tensor(x)  # noqa: E731
    batch = SimpleNamespace(obs=t(S), next_obs=t(S_NEXT), prev_obs=t(S_PREV), actions=t(A_REPLAY),
                            rewards=torch.zeros(3, 1), terminated=torch.zeros(3, 1))
    return UpdateContext(
        actor=actor, critic=TwinLinear().double(), batch=batch,
        actions=actor(batch.obs) if with_actions else None,
        generator=torch.Generator().manual_seed(seed),
    )


def draws(seed: int, kind: str, n: int) -> list[np.ndarray]:
    """The method's random inputs, drawn again from a generator with the same seed."""
    g = torch.Generator().manual_seed(seed)
    fn = torch.randn if kind == "normal" else torch.rand
    return [fn(S.shape, generator=g, dtype=torch.float64).numpy() for _ in range(n)]


# -- CAPS --------------------------------------------------------------------------------------


def test_caps_temporal_term_by_hand() -> None:
    ctx = context()
    loss = make_method("caps", {"lambda_t": 0.1, "lambda_s": 0.0}).actor_loss(ctx)
    expected = 0.1 * np.linalg.norm(pi(S) - pi(S_NEXT), axis=1).mean()
    assert loss.item() == pytest.approx(expected, rel=1e-12)
    loss.backward()
    # d/dW mean_b ||W (s - s') ||: mean_b (u_b (s - s')_b^T) with u the unit difference
    diff = pi(S) - pi(S_NEXT)
    unit = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    grad = 0.1 * np.einsum("bi,bj->ij", unit, S - S_NEXT) / 3
    np.testing.assert_allclose(ctx.actor.weight.grad.numpy(), grad, rtol=1e-10)
    np.testing.assert_allclose(ctx.actor.bias.grad.numpy(), 0.0, atol=1e-12)  # b cancels


def test_caps_spatial_term_by_hand() -> None:
    ctx = context(seed=3)
    loss = make_method("caps", {"lambda_t": 0.0, "lambda_s": 0.5, "sigma": 0.2}).actor_loss(ctx)
    (noise,) = draws(3, "normal", 1)
    expected = 0.5 * np.linalg.norm(pi(S) - pi(S + 0.2 * noise), axis=1).mean()
    assert loss.item() == pytest.approx(expected, rel=1e-12)


def test_caps_both_terms_and_zero_weights() -> None:
    ctx = context(seed=5)
    loss = make_method("caps").actor_loss(ctx)  # defaults 0.1, 0.5, 0.2
    (noise,) = draws(5, "normal", 1)
    expected = (0.1 * np.linalg.norm(pi(S) - pi(S_NEXT), axis=1).mean()
                + 0.5 * np.linalg.norm(pi(S) - pi(S + 0.2 * noise), axis=1).mean())
    assert loss.item() == pytest.approx(expected, rel=1e-12)
    assert make_method("caps", {"lambda_t": 0.0, "lambda_s": 0.0}).actor_loss(context()) is None


# -- L2C2 --------------------------------------------------------------------------------------


def l2c2_weight(u: np.ndarray, lo: float = 1e-5, hi: float = 1e-3) -> np.ndarray:
    e = lo / (hi - lo)
    p = u.shape[1] * (1 - hi * e / math.sqrt(lo * hi))
    return hi * e / (np.abs(u).max(axis=1) ** p + e)


def test_l2c2_weight_endpoints_and_monotone() -> None:
    method = make_method("l2c2", {"lambda_min": 1e-4, "lambda_max": 1e-2})
    u = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.2, 0.0], [0.5, 0.5, 0.1], [0.25, 0.0, 0.0]])
    w = method.weight(u).numpy()
    assert w[0] == pytest.approx(1e-2) and w[1] == pytest.approx(1e-4)
    np.testing.assert_allclose(w, l2c2_weight(u.numpy(), 1e-4, 1e-2), rtol=1e-6)
    assert w[3] > w[2] > w[1]  # nearer points weigh more


@settings(max_examples=25, deadline=None)
@given(lo=st.floats(1e-6, 1e-2), ratio=st.floats(2.7, 1e3))
def test_l2c2_weight_stays_between_its_bounds(lo: float, ratio: float) -> None:
    hi = lo * ratio
    method = make_method("l2c2", {"lambda_min": lo, "lambda_max": hi})
    w = method.weight(torch.rand(64, 4, generator=torch.Generator().manual_seed(0),
                                 dtype=torch.float64)).numpy()
    assert np.all(w <= hi * (1 + 1e-9)) and np.all(w >= lo * (1 - 1e-9))


def test_l2c2_actor_term_by_hand() -> None:
    ctx = context(seed=7)
    loss = make_method("l2c2").actor_loss(ctx)
    (u,) = draws(7, "uniform", 1)
    s_bar = S + (S_NEXT - S) * u
    expected = np.mean(l2c2_weight(u) * ((pi(S) - pi(s_bar)) ** 2).sum(axis=1))
    assert loss.item() == pytest.approx(expected, rel=1e-10)


def test_l2c2_critic_term_by_hand() -> None:
    ctx = context(seed=11, with_actions=False)
    loss = make_method("l2c2", {"critic_gain": 2.0, "scale": 0.5}).critic_loss(ctx)
    (u,) = draws(11, "uniform", 1)
    s_bar = S + 0.5 * (S_NEXT - S) * u
    q = np.concatenate([S, A_REPLAY], 1) @ C.T  # (B, 2)
    q_bar = np.concatenate([s_bar, A_REPLAY], 1) @ C.T
    expected = 2.0 * np.mean(l2c2_weight(u) * ((q - q_bar) ** 2).mean(axis=1))
    assert loss.item() == pytest.approx(expected, rel=1e-10)
    loss.backward()
    assert ctx.critic.c.grad is not None and float(ctx.critic.c.grad.abs().sum()) > 0
    assert make_method("l2c2", {"critic_gain": 0.0}).critic_loss(ctx) is None


# -- Grad-CAPS ---------------------------------------------------------------------------------


def grad_caps_by_hand(prev: np.ndarray, lam: float = 1.0, eps: float = 1e-4) -> float:
    a, a_next, a_prev = pi(S), pi(S_NEXT), pi(prev)
    weight = np.tanh(1.0 / (np.abs(a_next - a_prev) + eps) ** 2)
    return lam * np.mean(0.5 * (2 * a - a_next - a_prev) ** 2 * weight)


def test_grad_caps_by_hand() -> None:
    method = make_method("grad-caps", {"lambda_t": 0.7})
    assert method.buffer_fields() == frozenset({"prev_obs"})
    loss = method.actor_loss(context())
    assert loss.item() == pytest.approx(grad_caps_by_hand(S_PREV, lam=0.7), rel=1e-10)


def test_grad_caps_episode_start_is_the_first_difference() -> None:
    """At an episode's first step prev_obs is s_t: the term is 0.5 (a_t - a_{t+1})^2 h."""
    ctx = context()
    ctx.batch.prev_obs = ctx.batch.obs.clone()  # every row a first step
    loss = make_method("grad-caps").actor_loss(ctx)
    a, a_next = pi(S), pi(S_NEXT)
    first = np.mean(0.5 * (a - a_next) ** 2 * np.tanh(1 / (np.abs(a_next - a) + 1e-4) ** 2))
    assert loss.item() == pytest.approx(first, rel=1e-10)
    # and the mixed batch (row 1 a first step) uses s_{t-1} where it exists
    assert grad_caps_by_hand(S_PREV) != pytest.approx(first)
    assert make_method("grad-caps").actor_loss(context()).item() == pytest.approx(
        grad_caps_by_hand(S_PREV), rel=1e-10)


def test_grad_caps_without_prev_obs_is_a_clear_error() -> None:
    ctx = context()
    del ctx.batch.prev_obs
    with pytest.raises(ValueError, match="prev_obs"):
        make_method("grad-caps").actor_loss(ctx)


def test_grad_caps_weight_is_detached() -> None:
    ctx = context()
    make_method("grad-caps").actor_loss(ctx).backward()
    a, a_next, a_prev = pi(S), pi(S_NEXT), pi(S_PREV)
    h = np.tanh(1.0 / (np.abs(a_next - a_prev) + 1e-4) ** 2)
    r = (2 * a - a_next - a_prev) * h / a.size  # d/d(second difference) of mean 0.5 r^2 h
    grad_w = np.einsum("bi,bj->ij", r, 2 * S - S_NEXT - S_PREV)
    np.testing.assert_allclose(ctx.actor.weight.grad.numpy(), grad_w, rtol=1e-10)


# -- combining ---------------------------------------------------------------------------------


def test_combined_methods_sum_their_terms() -> None:
    methods = [make_method("caps", {"lambda_s": 0.0}), make_method("grad-caps"),
               make_method("l2c2", {"critic_gain": 0.0})]
    ctx = context(seed=2)
    terms = [m.actor_loss(ctx) for m in methods]
    total = sum(t for t in terms if t is not None)
    (u,) = draws(2, "uniform", 1)  # only l2c2 draws
    s_bar = S + (S_NEXT - S) * u
    expected = (0.1 * np.linalg.norm(pi(S) - pi(S_NEXT), axis=1).mean()
                + grad_caps_by_hand(S_PREV)
                + np.mean(l2c2_weight(u) * ((pi(S) - pi(s_bar)) ** 2).sum(axis=1)))
    assert total.item() == pytest.approx(expected, rel=1e-10)
    # and the gradients add up as well: one backward of the sum = the sum of separate ones
    total.backward()
    summed = ctx.actor.weight.grad.clone()
    separate = torch.zeros_like(summed)
    for m in methods:
        c = context(seed=2)
        m.actor_loss(c).backward()
        separate += c.actor.weight.grad
    torch.testing.assert_close(summed, separate)


def test_l2c2_interpolates_on_the_side_of_s_toward_s_next() -> None:
    """With a nonlinear actor and critic the two sides of s give different losses (a linear
    pair cannot tell them apart): only s + scale (s' - s) u matches the method."""
    actor = nn.Sequential(actor_net(), nn.Tanh())

    class TanhTwin(TwinLinear):
        def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
            return torch.tanh(super().forward(obs, act))

    t = lambda x: torch.tensor(x)  # noqa: E731
    batch = SimpleNamespace(obs=t(S), next_obs=t(S_NEXT), prev_obs=t(S_PREV),
                            actions=t(A_REPLAY), rewards=torch.zeros(3, 1),
                            terminated=torch.zeros(3, 1))
    ctx = UpdateContext(actor=actor, critic=TanhTwin().double(), batch=batch,
                        actions=actor(batch.obs), generator=torch.Generator().manual_seed(13))
    method = make_method("l2c2", {"scale": 2.0, "critic_gain": 1.0})
    actor_loss, critic_loss = method.actor_loss(ctx).item(), method.critic_loss(ctx).item()
    u_actor, u_critic = draws(13, "uniform", 2)

    def pi_tanh(s: np.ndarray) -> np.ndarray:
        return np.tanh(pi(s))

    def q_tanh(s: np.ndarray) -> np.ndarray:
        return np.tanh(np.concatenate([s, A_REPLAY], 1) @ C.T)

    def by_hand(sign: float) -> tuple[float, float]:
        s_a = S + sign * 2.0 * (S_NEXT - S) * u_actor
        s_c = S + sign * 2.0 * (S_NEXT - S) * u_critic
        a = np.mean(l2c2_weight(u_actor) * ((pi_tanh(S) - pi_tanh(s_a)) ** 2).sum(axis=1))
        c = np.mean(l2c2_weight(u_critic) * ((q_tanh(S) - q_tanh(s_c)) ** 2).mean(axis=1))
        return a, c

    (right_a, right_c), (wrong_a, wrong_c) = by_hand(1.0), by_hand(-1.0)
    assert actor_loss == pytest.approx(right_a, rel=1e-10)
    assert critic_loss == pytest.approx(right_c, rel=1e-10)
    assert abs(wrong_a - right_a) > 0.05 * right_a and abs(wrong_c - right_c) > 0.05 * right_c
