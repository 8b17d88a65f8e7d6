"""Unit tests of the TD3 pieces: target, critic, buffer, bootstrapping, updates, actors."""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from agents import TD3, ReplayBuffer, TD3Config, TwinCritic, make_actor, register_actor, td_target
from agents.algorithms.envs import make_env
from agents.networks.actors import actor_names, resolve_actor_options

SMALL = dict(random_steps=20, learning_starts=20, batch_size=8, train_freq=10,
             gradient_steps=10, buffer_size=500, critic_hidden_sizes=(8, 8))


class CountEnv(gym.Env):
    """obs = [t]; reward = t; terminates at step ``end`` (if given); actions in [-2, 2]^2."""

    def __init__(self, end: int | None = None) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = spaces.Box(-2.0, 2.0, (2,), np.float32)
        self.end = end
        self.t = 0
        self.actions: list[np.ndarray] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.actions.append(np.array(action))
        self.t += 1
        terminated = self.end is not None and self.t == self.end
        return np.array([self.t], np.float32), float(self.t), terminated, False, {}


# -- the TD target ----------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(r=st.floats(-100, 100), q=st.floats(-1e3, 1e3), gamma=st.floats(0, 1))
def test_td_target_bootstraps_unless_terminated(r: float, q: float, gamma: float) -> None:
    rewards, next_q = torch.tensor([[r], [r]]), torch.tensor([[q], [q]])
    y = td_target(rewards, torch.tensor([[0.0], [1.0]]), next_q, gamma)
    assert y[0, 0].item() == pytest.approx(r + gamma * q, rel=1e-5, abs=1e-3)  # truncated/alive
    assert y[1, 0].item() == pytest.approx(r, rel=1e-6, abs=1e-6)  # terminated: no bootstrap


def test_truncation_is_stored_as_not_terminal_and_termination_as_terminal() -> None:
    trunc = TD3(TimeLimit(CountEnv(), max_episode_steps=3), config=TD3Config(**SMALL))
    term = TD3(CountEnv(end=3), config=TD3Config(**SMALL))
    for agent in (trunc, term):
        finished = agent.collect(3)
        assert len(finished) == 1 and agent.ep_length == 0  # the episode ended and reset
    rows_tr, rows_te = trunc.buffer.data[:3], term.buffer.data[:3]
    o, a = 1, 2
    assert rows_tr[:, o + a + 1].tolist() == [0.0, 0.0, 0.0]  # truncated: bootstraps
    assert rows_te[:, o + a + 1].tolist() == [0.0, 0.0, 1.0]  # terminated: does not
    # next_obs of the last transition is the final observation, not the reset one
    assert rows_tr[2, -1].item() == 3.0 and rows_te[2, -1].item() == 3.0
    assert trunc.obs[0] == 0.0  # current obs is the reset one


def test_compute_target_matches_formula_without_target_noise() -> None:
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    agent = TD3(env, config=TD3Config(**{**SMALL, "target_noise": 0.0}), seed=3)
    g = torch.Generator().manual_seed(0)
    next_obs = torch.randn(6, 2, generator=g)
    rewards = torch.randn(6, 1, generator=g)
    terminated = torch.tensor([[0.0], [1.0], [0.0], [1.0], [0.0], [0.0]])
    y = agent.compute_target(rewards, terminated, next_obs)
    with torch.no_grad():
        a = agent.actor_target(next_obs)
        ws = [w for w in agent.critic_target.weights]
        bs = [b for b in agent.critic_target.biases]
        qs = []
        for i in range(2):  # each critic as a plain MLP, written out
            h = torch.cat([next_obs, a], 1)
            for j, (w, b) in enumerate(zip(ws, bs, strict=True)):
                h = h @ w[i] + b[i, 0]
                if j < len(ws) - 1:
                    h = torch.relu(h)
            qs.append(h)
        expected = rewards + 0.99 * (1 - terminated) * torch.minimum(qs[0], qs[1])
    torch.testing.assert_close(y, expected)


def test_target_noise_is_clipped() -> None:
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    agent = TD3(env, config=TD3Config(**{**SMALL, "target_noise": 100.0,
                                         "target_noise_clip": 0.25}), seed=0)
    captured: list[torch.Tensor] = []
    orig = agent.critic_target.forward
    agent.critic_target.forward = lambda o, a, params=None: (captured.append(a), orig(o, a))[1]
    next_obs = torch.zeros(500, 2)
    agent.compute_target(torch.zeros(500, 1), torch.zeros(500, 1), next_obs)
    with torch.no_grad():
        base = agent.actor_target(next_obs)
    delta = captured[0] - base
    assert delta.abs().max().item() <= 0.25 + 1e-6
    assert delta.abs().max().item() > 0.24  # the noise (std 100) saturates the clip


# -- critic -----------------------------------------------------------------------------------


def test_twin_critic_is_two_independent_mlps() -> None:
    torch.manual_seed(0)
    critic = TwinCritic(3, 2, (5, 4))
    obs, act = torch.randn(7, 3), torch.randn(7, 2)
    q = critic(obs, act)
    assert q.shape == (2, 7, 1)
    for i in range(2):
        h = torch.cat([obs, act], 1)
        for j, (w, b) in enumerate(zip(critic.weights, critic.biases, strict=True)):
            h = h @ w[i] + b[i, 0]
            if j < 2:
                h = torch.relu(h)
        torch.testing.assert_close(q[i], h)
    torch.testing.assert_close(critic.q1(obs, act), q[0])
    # nn.Linear's default init bound 1/sqrt(fan_in)
    assert critic.weights[0].abs().max() <= 1 / math.sqrt(5)
    assert not torch.equal(q[0], q[1])


# -- buffer -----------------------------------------------------------------------------------


def test_buffer_ring_and_round_trip() -> None:
    buf = ReplayBuffer(4, 2, 1)
    for t in range(6):
        buf.add(np.array([t, t], np.float32), np.array([t / 10]), float(t), t == 5,
                np.array([t + 1, t + 1], np.float32))
    assert len(buf) == 4 and buf.pos == 2
    assert sorted(buf.data[:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0]  # oldest two overwritten
    batch = buf.sample(64, torch.Generator().manual_seed(0))
    torch.testing.assert_close(batch.next_obs, batch.obs + 1)
    torch.testing.assert_close(batch.rewards[:, 0], batch.obs[:, 0])
    torch.testing.assert_close(batch.terminated[:, 0], (batch.obs[:, 0] == 5).float())
    other = ReplayBuffer(4, 2, 1)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.data, buf.data) and (other.pos, other.size) == (2, 4)
    with pytest.raises(ValueError, match="mismatch"):
        ReplayBuffer(5, 2, 1).load_state_dict(buf.state_dict())
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 1, 1).sample(2, torch.Generator())


def test_buffer_samples_only_filled_rows() -> None:
    buf = ReplayBuffer(100, 1, 1)
    for t in range(3):
        buf.add(np.array([t + 1.0]), np.array([0.0]), 0.0, False, np.array([0.0]))
    batch = buf.sample(200, torch.Generator().manual_seed(1))
    assert set(batch.obs[:, 0].tolist()) == {1.0, 2.0, 3.0}


# -- acting and updating ----------------------------------------------------------------------


def test_actions_are_scaled_to_env_bounds_and_random_phase_is_uniform() -> None:
    base = CountEnv()
    agent = TD3(TimeLimit(base, 1000), config=TD3Config(**{**SMALL, "random_steps": 400}))
    agent.collect(400)
    acts = np.array(base.actions)
    assert acts.min() >= -2.0 and acts.max() <= 2.0
    assert acts.min() < -1.9 and acts.max() > 1.9  # uniform over the env's [-2, 2]
    stored = agent.buffer.data[:400, 1:3].numpy()  # the agent's [-1, 1] units
    np.testing.assert_allclose(acts, 2.0 * stored, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(agent.predict(np.zeros(1, np.float32)),
                               2.0 * agent.policy(np.zeros(1, np.float32)), rtol=1e-6)


def test_delayed_actor_and_soft_target_updates() -> None:
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    cfg = TD3Config(**{**SMALL, "tau": 0.1})
    agent = TD3(env, config=cfg, seed=1)
    agent.collect(30)
    actor0 = [p.detach().clone() for p in agent.actor.parameters()]
    target0 = [p.detach().clone() for p in agent.actor_target.parameters()]
    agent.update(1)
    assert all(torch.equal(a, p) for a, p in zip(actor0, agent.actor.parameters(), strict=True))
    assert all(torch.equal(a, p) for a, p in
               zip(target0, agent.actor_target.parameters(), strict=True))
    agent.update(1)  # second critic update: actor and targets move
    for t0, online, target in zip(target0, agent.actor.parameters(),
                                  agent.actor_target.parameters(), strict=True):
        torch.testing.assert_close(target, 0.9 * t0 + 0.1 * online.detach())
    assert not all(torch.equal(a, p) for a, p in
                   zip(actor0, agent.actor.parameters(), strict=True))
    assert agent.n_updates == 2


@pytest.mark.parametrize("actor", ["mlp", "lipsnet-l"])
def test_update_gives_autograd_gradients_to_actor_and_critic(actor: str) -> None:
    """One delayed update step equals the textbook autograd losses' gradients."""
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    cfg = TD3Config(**{**SMALL, "policy_delay": 1, "target_noise": 0.0})
    opts = {"hidden_sizes": (8, 8)}
    if actor == "lipsnet-l":
        opts["k_hidden_sizes"] = (4,)
    agent = TD3(env, actor, opts, cfg, seed=2)
    agent.collect(30)
    gen_state = agent.gen.get_state()
    rows = agent.buffer.sample_rows(1, cfg.batch_size, agent.gen)[0]
    agent.gen.set_state(gen_state)  # update() draws the same batch
    batch = agent.buffer.split(rows)
    target = agent.compute_target(batch.rewards, batch.terminated, batch.next_obs)
    critic = copy.deepcopy(agent.critic)
    q = critic(batch.obs, batch.actions)
    (((q[0] - target) ** 2).mean() + ((q[1] - target) ** 2).mean()).backward()
    actor_ref = copy.deepcopy(agent.actor).train()
    agent.critic_opt.step = lambda *a, **k: None  # freeze to compare the gradients only
    agent.actor_opt.step = lambda *a, **k: None
    agent.update(1)
    for p, ref in zip(agent.critic.parameters(), critic.parameters(), strict=True):
        torch.testing.assert_close(p.grad, ref.grad, rtol=1e-5, atol=1e-6)
    loss = -agent.critic.q1(batch.obs, actor_ref(batch.obs)).mean()
    loss.backward()  # includes LipsNet's injected penalty gradient on K
    for p, ref in zip(agent.actor.parameters(), actor_ref.parameters(), strict=True):
        torch.testing.assert_close(p.grad, ref.grad, rtol=1e-4, atol=1e-6)


def test_lipsnet_penalty_moves_k_down() -> None:
    """Same seed and data: a large lambda lowers K(x) relative to lambda = 0."""
    ks = {}
    for penalty in (0.0, 10.0):
        env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
        cfg = TD3Config(**{**SMALL, "k_lr": 1e-2, "random_steps": 40, "learning_starts": 40})
        agent = TD3(env, "lipsnet-l", {"hidden_sizes": (8, 8), "k_hidden_sizes": (4,),
                                       "k_init": 3.0, "penalty": penalty}, cfg, seed=0)
        probe = torch.randn(64, 2, generator=torch.Generator().manual_seed(0))
        with torch.no_grad():
            k0 = agent.actor.lipschitz(probe).mean().item()
        agent.learn(200)
        with torch.no_grad():
            ks[penalty] = agent.actor.lipschitz(probe).mean().item() - k0
        assert agent.lipschitz_stats()["k_mean"] > 0
    assert ks[10.0] < ks[0.0] - 0.05
    assert ks[10.0] < -0.1  # K actually decreased under the penalty


def test_k_learning_rate_goes_to_k_parameters() -> None:
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    agent = TD3(env, "lipsnet-g", {"hidden_sizes": (8,)}, TD3Config(**SMALL))
    lrs = sorted(g["lr"] for g in agent.actor_opt.param_groups)
    assert lrs == [1e-5, 1e-3]


def test_seeded_runs_are_identical_and_seeds_differ() -> None:
    def run(seed: int) -> list[torch.Tensor]:
        env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
        agent = TD3(env, config=TD3Config(**SMALL), seed=seed)
        agent.learn(60)
        return [p.detach().clone() for p in agent.actor.parameters()]

    a, b, c = run(0), run(0), run(1)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))


# -- actors and bad input ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mlp", "mlp-sn", "lipsnet-g", "lipsnet-l"])
def test_builtin_actors_output_in_unit_box(name: str) -> None:
    torch.manual_seed(0)
    actor = make_actor(name, 3, 2, {"hidden_sizes": (8, 8)})
    out = actor(100 * torch.randn(50, 3))
    assert out.shape == (50, 2) and out.abs().max() <= 1.0


def test_unknown_actor_lists_valid_names() -> None:
    with pytest.raises(ValueError) as info:
        make_actor("transformer", 2, 1)
    for name in ("mlp", "mlp-sn", "lipsnet-g", "lipsnet-l"):
        assert name in str(info.value)
    with pytest.raises(ValueError, match="k_init"):
        resolve_actor_options("mlp", {"k_init": 2.0})


def test_custom_actor_factory_and_registration() -> None:
    def tiny(obs_dim: int, act_dim: int, *, width: int = 4) -> nn.Module:
        return nn.Sequential(nn.Linear(obs_dim, width), nn.ReLU(), nn.Linear(width, act_dim),
                             nn.Tanh())

    register_actor("tiny-test", tiny, overwrite=True)
    assert "tiny-test" in actor_names()
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    agent = TD3(env, "tiny-test", {"width": 3}, TD3Config(**SMALL))
    assert agent.actor[0].out_features == 3
    agent.learn(30)
    direct = TD3(make_env("SmoothGym/DoubleIntegrator-v0"), tiny, config=TD3Config(**SMALL))
    assert direct.actor[0].out_features == 4
    with pytest.raises(ValueError, match="expected"):
        make_actor(lambda o, a: nn.Linear(o, a + 1), 2, 1)
    with pytest.raises(TypeError, match="nn.Module"):
        make_actor(lambda o, a: "not a module", 2, 1)


def test_discrete_env_is_rejected() -> None:
    with pytest.raises(ValueError, match="Box"):
        TD3(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="Box"):
        make_env("CartPole-v1")


def test_unknown_env_id_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown env id"):
        make_env("SmoothGym/NoSuchEnv-v0")


@pytest.mark.parametrize("bad", [{"batch_size": 0}, {"gamma": 1.5}, {"tau": -0.1},
                                 {"actor_lr": float("nan")}, {"target_noise": -1.0},
                                 {"random_steps": 1.5}, {"critic_hidden_sizes": (0,)}])
def test_config_validation(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad)).split("_")[0]):
        TD3Config(**bad)


def test_config_defaults_are_table_13() -> None:
    c = TD3Config()
    assert (c.buffer_size, c.learning_starts, c.batch_size, c.gamma, c.tau) == (
        1_000_000, 1000, 100, 0.99, 0.005)
    assert (c.target_noise, c.target_noise_clip, c.exploration_noise, c.policy_delay) == (
        0.2, 0.5, 0.1, 2)
    assert (c.random_steps, c.train_freq, c.gradient_steps) == (25_000, 50, 50)
    assert (c.actor_lr, c.k_lr, c.critic_lr, c.critic_hidden_sizes) == (1e-3, 1e-5, 1e-3,
                                                                         (64, 64))
    assert TD3Config.from_dict(c.to_dict()) == c


# -- state round trips ------------------------------------------------------------------------


class EzCountEnv(CountEnv, gym.utils.EzPickle):
    """CountEnv that (like MuJoCo envs) unpickles by re-running its constructor."""

    def __init__(self) -> None:
        CountEnv.__init__(self)
        gym.utils.EzPickle.__init__(self)


def test_env_state_is_pickled_unless_ezpickle() -> None:
    from agents.algorithms.td3 import pickle_env

    agent = TD3(TimeLimit(CountEnv(), 50), config=TD3Config(**SMALL))
    agent.collect(7)
    state = agent.state_dict()
    assert state["env"] is not None
    other = TD3(TimeLimit(CountEnv(), 50), config=TD3Config(**SMALL))
    other.load_state_dict(state)
    assert other.env.unwrapped.t == 7 and other.obs[0] == 7.0  # the episode continues
    assert pickle_env(TimeLimit(EzCountEnv(), 50)) is None
    ez = TD3(TimeLimit(EzCountEnv(), 50), config=TD3Config(**SMALL), seed=4)
    ez.collect(7)
    state = ez.state_dict()
    assert state["env"] is None
    fresh = TD3(TimeLimit(EzCountEnv(), 50), config=TD3Config(**SMALL), seed=4)
    fresh.load_state_dict(state)
    # documented policy: the partial episode is dropped, a new one starts; counters are kept
    assert fresh.global_step == 7 and fresh.ep_length == 0 and fresh.obs[0] == 0.0
    assert torch.equal(fresh.buffer.data, ez.buffer.data)


def test_load_state_dict_rejects_a_different_setup() -> None:
    agent = TD3(TimeLimit(CountEnv(), 50), config=TD3Config(**SMALL))
    state = agent.state_dict()
    other = TD3(TimeLimit(CountEnv(), 50), config=TD3Config(**{**SMALL, "batch_size": 9}))
    with pytest.raises(ValueError, match="config"):
        other.load_state_dict(state)
    wider = TD3(TimeLimit(CountEnv(), 50), "mlp", {"hidden_sizes": (3,)}, TD3Config(**SMALL))
    with pytest.raises(ValueError, match="actor_options"):
        wider.load_state_dict(state)


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path) -> None:
    from agents.runs.checkpoint import atomic_write

    target = tmp_path / "file.bin"
    atomic_write(target, lambda f: f.write(b"old"))

    def broken(f) -> None:
        f.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.bin"]  # no temp file left
    atomic_write(target, lambda f: f.write(b"new"))
    assert target.read_bytes() == b"new"


def test_the_target_action_is_clamped_after_the_noise() -> None:
    """A saturated target actor (outputs exactly +1 and -1): noise pushes its actions past
    the bounds, and the critic must see them clamped back to [-1, 1]."""
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    agent = TD3(env, config=TD3Config(**SMALL), seed=0)
    last = [m for m in agent.actor_target.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(50.0)  # tanh(50) == 1.0 in float32: saturated
    next_obs = torch.randn(6, 2)
    noise = torch.tensor([[0.25], [-0.25], [0.1], [-0.1], [0.0], [0.2]])
    captured: list[torch.Tensor] = []
    orig = agent.critic_target.forward
    agent.critic_target.forward = lambda o, a, params=None: (captured.append(a), orig(o, a))[1]
    y = agent.compute_target(torch.zeros(6, 1), torch.zeros(6, 1), next_obs, noise)
    with torch.no_grad():
        assert torch.equal(agent.actor_target(next_obs), torch.ones(6, 1))
        expected_a = torch.tensor([[1.0], [0.75], [1.0], [0.9], [1.0], [1.0]])
        assert torch.equal(captured[0], expected_a)
        expected_y = agent.config.gamma * orig(next_obs, expected_a).amin(dim=0)
    torch.testing.assert_close(y, expected_y)  # rewards 0, not terminated: gamma min Q
