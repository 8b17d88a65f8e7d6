"""The built-in methods: registered by name, clear errors for unknown or ill-configured ones,
their env wrapping (training vs evaluation, single vs vector) and their actors."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import FlattenObservation, FrameStackObservation

import smoothgym  # noqa: F401
from agents.methods import UpdateContext, make_method, make_methods, method_class, method_names
from lipsnet import LipsNet, LipsNetPlusPlus
from smoothgym.wrappers import ActionRatePenalty, LowPassFilterAction
from smoothgym.wrappers import vector as V

BUILT_IN = ["action-filter", "action-penalty", "caps", "grad-caps", "l2c2", "lipsnet++",
            "lipsnet-g", "lipsnet-l", "mlp-sn"]


def test_all_registered_with_paper_and_docstring() -> None:
    assert set(BUILT_IN) <= set(method_names())
    for name in BUILT_IN:
        cls = method_class(name)
        assert cls.name == name and cls.paper and cls.__doc__
        method = make_method(name)
        assert set(method.options()) == set(cls.option_names())


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nope", "unknown method 'nope'; known methods: action-filter"),
        ("caps:sigma=-0.1", "method 'caps': sigma must be a finite number >= 0"),
        ("caps:lambda_t='x'", "lambda_t must be a finite number >= 0, got 'x'"),
        ("caps:lambda_x=1", "has no option"),
        ("l2c2:lambda_min=1e-3,lambda_max=1e-4", "lambda_max"),
        ("l2c2:lambda_min=1e-3,lambda_max=2e-3", "2.618"),
        ("grad-caps:eps=0", "eps must be a positive finite number"),
        ("action-filter:beta=1.5", r"beta must be a number in \(0, 1\]"),
        ("action-filter:beta=0", r"beta must be a number in \(0, 1\]"),
        ("action-penalty:alpha=-1", "alpha"),
        ("lipsnet++:fft='3d'", "fft"),
        ("lipsnet++:history=0", "history must be a positive integer"),
        ("lipsnet++:hidden_sizes=(8, 2.5)", "hidden_sizes must contain positive ints"),
        ("lipsnet++:kernel_scale='0.1'", "kernel_scale must be a finite number >= 0"),
        ("action-penalty:alpha=True", "alpha must be a finite number >= 0"),
        ("lipsnet-l:k_init=-1.0", "method 'lipsnet-l'"),
        ("mlp-sn:hidden_sizes=(0,)", "method 'mlp-sn'"),
    ],
)
def test_clear_errors(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_methods([spec])


def test_action_penalty_wraps_training_only() -> None:
    method = make_method("action-penalty", {"alpha": 0.01})
    env = gym.make("SmoothGym/DoubleIntegrator-v0")
    wrapped = method.wrap_env(env, training=True)
    assert isinstance(wrapped, ActionRatePenalty) and wrapped.alpha == 0.01
    assert method.wrap_env(env, training=False) is env
    venv = gym.make_vec("Pendulum-v1", num_envs=2)
    assert isinstance(method.wrap_env(venv, training=True), V.ActionRatePenalty)


def test_action_filter_wraps_training_and_evaluation() -> None:
    method = make_method("action-filter", {"beta": 0.2})
    for training in (True, False):
        env = method.wrap_env(gym.make("SmoothGym/DoubleIntegrator-v0"), training=training)
        assert isinstance(env, LowPassFilterAction) and env.beta == 0.2
        assert env.observation_space.shape == (3,)
    venv = method.wrap_env(gym.make_vec("Pendulum-v1", num_envs=2), training=False)
    assert isinstance(venv, V.LowPassFilterAction)


def test_lipsnet_pp_history_wrappers_and_actor() -> None:
    method = make_method("lipsnet++", {"history": 4, "hidden_sizes": (8,)})
    env = method.wrap_env(gym.make("SmoothGym/DoubleIntegrator-v0"), training=False)
    assert isinstance(env, FlattenObservation) and isinstance(env.env, FrameStackObservation)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8,) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs.reshape(4, 2), np.tile(obs[-2:], (4, 1)))  # reset padding
    obs2, *_ = env.step(np.array([1.0], np.float32))
    np.testing.assert_array_equal(obs2[:6], obs[2:])  # oldest first, shifted by one
    actor = method.make_actor(8, 1, torch.nn.Identity())
    assert isinstance(actor, LipsNetPlusPlus) and actor.history == 4 and actor.obs_dim == 2
    assert actor.jacobian_penalty == 1e-3 and actor.filter_penalty == 0.1
    assert actor(torch.tensor(obs)[None]).shape == (1, 1)
    with pytest.raises(ValueError, match="not a window of 4"):
        method.make_actor(7, 1, torch.nn.Identity())
    with pytest.raises(TypeError, match="FrameStackObservation"):
        method.wrap_env(gym.make_vec("Pendulum-v1", num_envs=2), training=True)


def test_actor_methods_build_the_registered_actors() -> None:
    from agents.networks.actors import actor_spec

    torch.manual_seed(0)
    actor = make_method("lipsnet-l", {"k_init": 5.0}).make_actor(3, 2, torch.nn.Identity())
    lipsnet = actor if isinstance(actor, LipsNet) else actor[0]
    assert isinstance(lipsnet, LipsNet)
    assert actor(torch.zeros(4, 3)).shape == (4, 2)
    for name in ("mlp-sn", "lipsnet-g", "lipsnet-l"):
        assert make_method(name).options() == {
            k: tuple(v) if isinstance(v, list) else v for k, v in actor_spec(name).defaults.items()
        }
        assert make_method(name).make_actor(3, 2, torch.nn.Identity())(torch.zeros(1, 3)).shape \
            == (1, 2)


def test_loss_free_methods_add_nothing() -> None:
    for name in ("action-filter", "action-penalty", "lipsnet++", "lipsnet-l"):
        method = make_method(name)
        assert method.actor_loss(None) is None and method.critic_loss(None) is None  # type: ignore[arg-type]
        assert method.buffer_fields() == frozenset()


def test_methods_pickle_and_copy() -> None:
    import copy
    import pickle

    for name in BUILT_IN:
        method = make_method(name)
        assert pickle.loads(pickle.dumps(method)) == method
        assert copy.deepcopy(method) == method


@pytest.mark.parametrize("name", BUILT_IN)
def test_each_method_runs_in_a_minimal_td3_loop(name: str) -> None:
    """wrap_env -> make_actor on the wrapped observation -> hooks in critic and actor steps:
    the sizes fit, the terms are finite scalars, and the losses' gradients reach the actor."""
    method = make_method(name, {"history": 3} if name == "lipsnet++" else None)
    env = method.wrap_env(gym.make("SmoothGym/DoubleIntegrator-v0"), training=True)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    torch.manual_seed(0)
    default = torch.nn.Sequential(torch.nn.Linear(obs_dim, 8), torch.nn.ReLU(),
                                  torch.nn.Linear(8, act_dim), torch.nn.Tanh())
    actor = method.make_actor(obs_dim, act_dim, default) or default

    class Twin(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.q = torch.nn.Linear(obs_dim + act_dim, 2)

        def forward(self, o: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
            return self.q(torch.cat([o, a], 1)).T.unsqueeze(-1)

    critic = Twin()
    rows: dict[str, list] = {k: [] for k in ("obs", "prev_obs", "actions", "rewards", "next_obs")}
    obs, _ = env.reset(seed=0)
    prev = obs
    for t in range(60):
        a = np.random.default_rng(t).uniform(-5, 5, act_dim).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(rows, (obs, prev, a / 5, [r], nxt), strict=True):
            rows[k].append(np.asarray(v, np.float32))
        prev, obs = obs, nxt
        if term or trunc or t % 25 == 24:  # short episodes: prev_obs = obs at each start
            obs, _ = env.reset()
            prev = obs
    batch = SimpleNamespace(**{k: torch.tensor(np.stack(v)) for k, v in rows.items()},
                            terminated=torch.zeros(60, 1))
    gen = torch.Generator().manual_seed(0)
    critic_term = method.critic_loss(UpdateContext(actor, critic, batch, None, gen))
    actions = actor(batch.obs)
    actor_loss = -critic(batch.obs, actions)[0].mean()
    term = method.actor_loss(UpdateContext(actor, critic, batch, actions, gen))
    for extra in (critic_term, term):
        assert extra is None or (extra.dim() == 0 and torch.isfinite(extra))
    total = actor_loss + (term if term is not None else 0.0)
    total.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in actor.parameters()
               if p.requires_grad)


def test_hyperparameters_canonicalised_by_smoothgym_validation() -> None:
    """NumPy scalars are numbers (as Python floats / ints afterwards); bools are not."""
    caps = make_method("caps", {"sigma": np.float32(0.5), "lambda_t": np.int64(2)})
    assert (caps.sigma, caps.lambda_t) == (0.5, 2.0)
    assert type(caps.sigma) is float and type(caps.lambda_t) is float
    pp = make_method("lipsnet++", {"history": np.int64(4), "hidden_sizes": [np.int32(8)]})
    assert pp.history == 4 and type(pp.history) is int and pp.hidden_sizes == (8,)
    assert make_method("action-filter", {"beta": 1}).beta == 1.0  # (0, 1] includes 1
    with pytest.raises(ValueError, match="method 'grad-caps': eps"):
        make_method("grad-caps", {"eps": True})
