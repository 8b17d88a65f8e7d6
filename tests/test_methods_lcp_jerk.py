"""LCP, the jerk loss and the jerk reward penalty against hand computations: the penalties on
tiny fixed networks computed with NumPy from their formulas, and the wrappers' rewards step by
step, single and vector (NEXT_STEP, SAME_STEP, DISABLED)."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from agents.methods import UpdateContext, make_method
from smoothgym.wrappers import ActionJerkPenalty
from smoothgym.wrappers import vector as V

W = np.array([[0.5, -1.0, 0.2], [2.0, 0.25, -0.4]])  # a = W s + b: 2 actions, 3 observations
B = np.array([0.1, -0.3])
S = np.array([[1.0, 2.0, 0.0], [-0.5, 0.0, 1.0], [0.3, -0.7, 0.2]])
S_NEXT = S + np.array([[0.2, -0.5, 0.1], [0.1, 0.2, 0.0], [0.0, 0.1, -0.3]])
S_PREV = np.array([[0.7, 2.4, -0.2], [-0.5, 0.0, 1.0], [0.1, -0.9, 0.5]])  # row 1: a first step


def context(actor: nn.Module) -> UpdateContext:
    t = lambda x: torch.tensor(x)  # noqa: E731
    batch = SimpleNamespace(obs=t(S), next_obs=t(S_NEXT), prev_obs=t(S_PREV),
                            actions=torch.zeros(3, 2, dtype=torch.float64))
    return UpdateContext(actor=actor, critic=None, batch=batch, actions=actor(batch.obs),
                         generator=torch.Generator().manual_seed(0))


def linear(squash: bool = False) -> nn.Module:
    net = nn.Linear(3, 2).double()
    with torch.no_grad():
        net.weight.copy_(torch.tensor(W))
        net.bias.copy_(torch.tensor(B))
    return nn.Sequential(net, nn.Tanh()) if squash else net


def test_lcp_of_a_linear_policy_is_its_weights_frobenius_norm() -> None:
    actor = linear()
    loss = make_method("lcp", {"lambda_gp": 0.5}).actor_loss(context(actor))
    assert loss.item() == pytest.approx(0.5 * (W ** 2).sum(), rel=1e-12)
    loss.backward()  # d/dW lambda ||W||_F^2 = 2 lambda W: the double backward is autograd's
    np.testing.assert_allclose(actor.weight.grad.numpy(), 2 * 0.5 * W, rtol=1e-12)


def test_lcp_of_a_tanh_policy_by_hand() -> None:
    """J_b = diag(1 - tanh(z_b)^2) W, so ||J_b||_F^2 = sum_i (1 - t_bi^2)^2 sum_j W_ij^2."""
    loss = make_method("lcp", {"lambda_gp": 0.002}).actor_loss(context(linear(squash=True)))
    t = np.tanh(S @ W.T + B)
    expected = 0.002 * (((1 - t ** 2) ** 2) @ (W ** 2).sum(axis=1)).mean()
    assert loss.item() == pytest.approx(expected, rel=1e-10)


def test_jerk_loss_by_hand() -> None:
    """lambda mean ||W (s' - 2 s + s_prev)||^2 (the bias cancels); row 1 is an episode's first
    step (s_prev = s): the first difference."""
    actor = linear()
    loss = make_method("jerk", {"lambda_j": 0.3}).actor_loss(context(actor))
    second = (S_NEXT - 2 * S + S_PREV) @ W.T
    assert loss.item() == pytest.approx(0.3 * (second ** 2).sum(axis=1).mean(), rel=1e-12)
    np.testing.assert_allclose(second[1], (S_NEXT[1] - S[1]) @ W.T)


def test_zero_weights_add_no_term() -> None:
    ctx = context(linear())
    assert make_method("lcp", {"lambda_gp": 0.0}).actor_loss(ctx) is None
    assert make_method("jerk", {"lambda_j": 0.0}).actor_loss(ctx) is None


class Countdown(gym.Env):
    """Reward 1 + 0.5 * step index; terminates after ``length`` steps; 2-D Box actions."""

    def __init__(self, length: int = 3) -> None:
        self.length = length
        self.observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        reward = 1.0 + 0.5 * self.t
        self.t += 1
        return np.full(1, self.t, np.float32), reward, self.t >= self.length, False, {}


def test_single_rewards_step_by_step_and_across_reset() -> None:
    env = ActionJerkPenalty(Countdown(4), alpha=0.5)
    env.reset(seed=0)
    a = [np.array(x) for x in ([0.0, 0.0], [0.3, -0.4], [0.6, -0.8], [0.0, 1.0])]
    rewards = [env.step(x)[1] for x in a]
    # steps 1, 2 free; then 0.5 * ||(0.6, -0.8) - 2 (0.3, -0.4) + 0|| = 0 (a ramp) and
    # 0.5 * ||(0, 1) - 2 (0.6, -0.8) + (0.3, -0.4)|| = 0.5 * ||(-0.9, 2.2)||
    np.testing.assert_allclose(
        rewards, [1.0, 1.5, 2.0, 2.5 - 0.5 * np.hypot(0.9, 2.2)], atol=1e-7)
    env.reset()
    for x in ([1.0, 1.0], [0.0, 0.0]):  # nothing from the last episode
        _, r, *_, info = env.step(np.array(x))
        assert info["action_jerk_penalty"] == 0.0


@settings(max_examples=30, deadline=None)
@given(alpha=st.floats(0.0, 10.0),
       actions=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=1, max_size=9))
def test_single_true_reward_is_recoverable(alpha: float, actions: list) -> None:
    env, ref = ActionJerkPenalty(Countdown(4), alpha=alpha), Countdown(4)
    env.reset()
    ref.reset()
    hist: list[np.ndarray] = []
    for a in map(np.array, actions):
        _, r, term, _, info = env.step(a)
        _, r_true, *_ = ref.step(a)
        want = alpha * np.linalg.norm(a - 2 * hist[-1] + hist[-2]) if len(hist) >= 2 else 0.0
        assert info["action_jerk_penalty"] == pytest.approx(want)
        assert r + info["action_jerk_penalty"] == pytest.approx(r_true)
        hist.append(a)
        if term:
            env.reset()
            ref.reset()
            hist = []


def _single_rewards(lengths, actions, mode):
    """Each sub-env stepped as a single ActionJerkPenalty env, with the vector env's resets."""
    n = len(lengths)
    envs = [ActionJerkPenalty(Countdown(k), alpha=0.2) for k in lengths]
    for e in envs:
        e.reset()
    skip = np.zeros(n, bool)
    out = []
    for a in actions:
        r = np.zeros(n)
        for i, e in enumerate(envs):
            if skip[i]:  # NEXT_STEP: the reset step, reward 0
                e.reset()
                skip[i] = False
                continue
            _, r[i], term, _, _ = e.step(a[i])
            if term:
                if mode == AutoresetMode.NEXT_STEP:
                    skip[i] = True
                else:
                    e.reset()
        out.append(r)
    return np.array(out)


@pytest.mark.parametrize("lengths", [[2, 3, 5], [1, 4, 6]])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_rewards_equal_the_single_wrappers(mode: AutoresetMode, lengths) -> None:
    venv = SyncVectorEnv([lambda n=n: Countdown(n) for n in lengths], autoreset_mode=mode)
    env = V.ActionJerkPenalty(venv, alpha=0.2)
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 3, 2)).astype(np.float32)
    env.reset(seed=0)
    got = np.array([env.step(a)[1] for a in actions])
    np.testing.assert_allclose(got, _single_rewards(lengths, actions.astype(np.float64), mode),
                               atol=1e-6)


def test_vector_disabled_mode_reset_mask() -> None:
    venv = SyncVectorEnv([lambda: Countdown(10)] * 2, autoreset_mode=AutoresetMode.DISABLED)
    env = V.ActionJerkPenalty(venv, alpha=1.0)
    env.reset(seed=0)
    for a in (0.0, 1.0):
        env.step(np.full((2, 2), a, np.float32))
    env.reset(options={"reset_mask": np.array([True, False])})
    *_, info = env.step(np.full((2, 2), 3.0 / 4, np.float32))  # in the Box, any value works
    # sub-env 0 restarted (nothing to difference); sub-env 1: ||0.75 - 2 + 0|| * sqrt(2)
    np.testing.assert_allclose(info["action_jerk_penalty"], [0.0, 1.25 * np.sqrt(2)])


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="alpha"):
        ActionJerkPenalty(Countdown(), alpha=-0.1)
    with pytest.raises(TypeError, match="Box action space"):
        ActionJerkPenalty(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="lambda_gp"):
        make_method("lcp", {"lambda_gp": -1.0})
