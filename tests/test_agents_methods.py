"""TD3's side of the smoothing-method extension point: every hook at its fixed point.

The methods here are small test methods with known loss terms, so that each hook's effect can
be checked against a hand-built autograd loss.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch import nn

from agents import TD3, TD3Config
from agents.algorithms.envs import make_env
from agents.evaluate import main as evaluate_main
from agents.methods import SmoothingMethod, UpdateContext, make_methods, register_method
from agents.runs.checkpoint import CHECKPOINT_FORMAT, load_file
from agents.runs.evaluate import load_policy
from agents.train import main as train_main

SMALL = dict(random_steps=20, learning_starts=20, batch_size=8, train_freq=10,
             gradient_steps=10, buffer_size=500, critic_hidden_sizes=(8, 8))


@dataclass
class ActionSquare(SmoothingMethod):
    """Actor term ``coef * mean(a^2)``."""

    name: ClassVar[str] = "test-action-square"
    paper: ClassVar[str] = "a test method"
    coef: float = 0.5

    def validate(self) -> None:
        if self.coef < 0:
            raise ValueError(f"coef must be >= 0, got {self.coef}")

    def actor_loss(self, ctx: UpdateContext) -> torch.Tensor:
        assert ctx.actions is not None and ctx.actions.requires_grad
        return self.coef * ctx.actions.square().mean()


@dataclass
class ActionSquareB(ActionSquare):
    name: ClassVar[str] = "test-action-square-b"


@dataclass
class CriticSquare(SmoothingMethod):
    """Critic term ``coef * mean(Q(s, a)^2)`` over both heads."""

    name: ClassVar[str] = "test-critic-square"
    paper: ClassVar[str] = "a test method"
    coef: float = 0.25

    def critic_loss(self, ctx: UpdateContext) -> torch.Tensor:
        assert ctx.actions is None
        return self.coef * ctx.critic(ctx.batch.obs, ctx.batch.actions).square().mean()


@dataclass
class PrevObsProbe(SmoothingMethod):
    """Asks for prev_obs and records every batch its actor hook sees."""

    name: ClassVar[str] = "test-prev-obs"
    paper: ClassVar[str] = "a test method"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.seen: list[tuple[torch.Tensor, torch.Tensor]] = []

    def buffer_fields(self) -> frozenset[str]:
        return frozenset({"prev_obs"})

    def actor_loss(self, ctx: UpdateContext) -> None:
        self.seen.append((ctx.batch.obs.clone(), ctx.batch.prev_obs.clone()))
        return None


class FlagWrapper(gym.Wrapper):
    def __init__(self, env: gym.Env, training: bool) -> None:
        super().__init__(env)
        self.training = training


@dataclass
class WrapAndWiden(SmoothingMethod):
    """wrap_env marks the env; make_actor replaces the actor by a wider MLP."""

    name: ClassVar[str] = "test-wrap-widen"
    paper: ClassVar[str] = "a test method"
    width: int = 24

    def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
        return FlagWrapper(env, training)

    def make_actor(self, obs_dim: int, act_dim: int, actor: nn.Module) -> nn.Module:
        return nn.Sequential(nn.Linear(obs_dim, self.width), nn.ReLU(),
                             nn.Linear(self.width, act_dim), nn.Tanh())


for _cls in (ActionSquare, ActionSquareB, CriticSquare, PrevObsProbe, WrapAndWiden):
    register_method(_cls, overwrite=True)


class CountEnv(gym.Env):
    """obs = [t, episode]; terminates after ``end`` steps; actions in [-1, 1]."""

    def __init__(self, end: int = 3) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.end, self.t, self.episode = end, 0, -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.episode = 0, self.episode + 1
        return np.array([0.0, self.episode], np.float32), {}

    def step(self, action):
        self.t += 1
        return (np.array([self.t, self.episode], np.float32), 0.0, self.t == self.end, False,
                {})


def _agent(methods=(), actor="mlp", **cfg) -> TD3:
    env = make_env("SmoothGym/DoubleIntegrator-v0", record_fluctuation=False)
    config = TD3Config(**{**SMALL, "policy_delay": 1, "target_noise": 0.0, **cfg})
    return TD3(env, actor, {"hidden_sizes": (8, 8)}, config, seed=3, methods=list(methods))


def _grads_of_one_update(agent: TD3) -> tuple[list[torch.Tensor], list[torch.Tensor], object]:
    """Critic and actor gradients of one update (optimizer steps disabled) and its batch."""
    agent.collect(30)
    state = agent.gen.get_state()
    batch = agent.buffer.split(agent.buffer.sample_rows(1, agent.config.batch_size,
                                                        agent.gen)[0])
    agent.gen.set_state(state)  # update() draws the same batch
    agent.critic_opt.step = lambda *a, **k: None
    agent.actor_opt.step = lambda *a, **k: None
    agent.update(1)
    return ([p.grad.clone() for p in agent.critic.parameters()],
            [p.grad.clone() for p in agent.actor.parameters()], batch)


def test_actor_term_is_added_to_the_actor_loss() -> None:
    plain = _agent()
    actor0, critic0 = copy.deepcopy(plain.actor).train(), copy.deepcopy(plain.critic)
    _, actor_grads, batch = _grads_of_one_update(_agent(make_methods(
        ["test-action-square:coef=0.7"])))
    a = actor0(batch.obs)
    loss = -critic0.q1(batch.obs, a).mean() + 0.7 * a.square().mean()
    expected = torch.autograd.grad(loss, list(actor0.parameters()))
    for got, want in zip(actor_grads, expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)
    _, plain_grads, _ = _grads_of_one_update(plain)
    assert not all(torch.allclose(g, p) for g, p in zip(actor_grads, plain_grads, strict=True))


def test_critic_term_is_added_to_the_td_loss() -> None:
    agent = _agent(make_methods(["test-critic-square"]))
    critic0 = copy.deepcopy(agent.critic)
    agent.collect(30)
    state = agent.gen.get_state()
    batch = agent.buffer.split(agent.buffer.sample_rows(1, 8, agent.gen)[0])
    agent.gen.set_state(state)
    target = agent.compute_target(batch.rewards, batch.terminated, batch.next_obs)
    agent.critic_opt.step = lambda *a, **k: None
    agent.actor_opt.step = lambda *a, **k: None
    agent.update(1)
    q = critic0(batch.obs, batch.actions)
    loss = ((q[0] - target) ** 2).mean() + ((q[1] - target) ** 2).mean() + \
        0.25 * q.square().mean()
    expected = torch.autograd.grad(loss, list(critic0.parameters()))
    for p, want in zip(agent.critic.parameters(), expected, strict=True):
        torch.testing.assert_close(p.grad, want, rtol=1e-5, atol=1e-7)


def test_two_methods_sum_their_terms() -> None:
    _, both, _ = _grads_of_one_update(_agent(make_methods(
        ["test-action-square:coef=0.3", "test-action-square-b:coef=0.4"])))
    _, one, _ = _grads_of_one_update(_agent(make_methods(["test-action-square:coef=0.7"])))
    for a, b in zip(both, one, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_prev_obs_is_the_previous_observation_and_restarts_with_each_episode() -> None:
    probe = PrevObsProbe()
    cfg = TD3Config(**{**SMALL, "random_steps": 5, "learning_starts": 5, "train_freq": 7,
                       "gradient_steps": 7, "batch_size": 16})
    agent = TD3(CountEnv(end=3), "mlp", {"hidden_sizes": (4,)}, cfg, methods=[probe])
    agent.learn(40)
    buf = agent.buffer
    rows = buf.split(buf.data[: len(buf)])
    obs, prev, nxt = rows.obs.numpy(), rows.prev_obs.numpy(), rows.next_obs.numpy()
    for o, p, n in zip(obs, prev, nxt, strict=True):
        assert o[1] == p[1] == n[1]  # never across episodes
        assert p[0] == max(o[0] - 1, 0)  # s_{t-1}, and s_t itself at the first step
        assert n[0] == o[0] + 1
    assert len(buf) == 40 and (obs[:, 0] == 0).sum() >= 13  # many episode starts were stored
    assert probe.seen, "the actor hook ran"
    for o, p in probe.seen:  # the sampled batches carry the same relation
        assert torch.equal(p[:, 0], (o[:, 0] - 1).clamp(min=0)) and torch.equal(p[:, 1], o[:, 1])
    no_field = TD3(CountEnv(), "mlp", {"hidden_sizes": (4,)}, cfg)
    assert no_field.buffer.split(no_field.buffer.data[:1]).prev_obs is None


def test_make_actor_and_wrap_env_hooks() -> None:
    method = WrapAndWiden(width=24)
    agent = _agent([method])
    assert isinstance(agent.actor[0], nn.Linear) and agent.actor[0].out_features == 24
    opt_params = {id(p) for g in agent.actor_opt.param_groups for p in g["params"]}
    assert opt_params == {id(p) for p in agent.actor.parameters()}
    env, seen = agent.env, []
    while hasattr(env, "env"):
        if isinstance(env, FlagWrapper):
            seen.append(env.training)
        env = env.env
    assert seen == [True]


def test_bad_methods_fail_clearly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        make_methods(["nope"])
    with pytest.raises(ValueError, match="no option"):
        make_methods(["test-action-square:gain=1"])
    with pytest.raises(ValueError, match="coef"):
        make_methods(["test-action-square:coef=-1"])
    with pytest.raises(TypeError, match="SmoothingMethod"):
        _agent(["test-action-square"])
    base = ["--env", "SmoothGym/DoubleIntegrator-v0", "--total-steps", "10", "--no-progress",
            "--out", str(tmp_path / "run")]
    for spec, needle in (("nope", "unknown method"), ("test-action-square:gain=1", "gain")):
        with pytest.raises(SystemExit) as info:
            train_main([*base, "--method", spec])
        assert info.value.code == 2 and needle in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_list_methods(capsys: pytest.CaptureFixture[str]) -> None:
    assert train_main(["--list-methods"]) == 0
    out = capsys.readouterr().out
    assert "test-action-square" in out and "coef=0.5" in out and "a test method" in out


def test_methods_are_recorded_and_rebuilt_for_evaluation(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["--env", "SmoothGym/DoubleIntegrator-v0", "--total-steps", "200", "--out",
            str(out), "--random-steps", "100", "--learning-starts", "100", "--buffer-size",
            "1000", "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress",
            "--no-tensorboard", "--eval-episodes", "1",
            "--method", "test-wrap-widen:width=12", "test-action-square:coef=0.2"]
    assert train_main(args) == 0
    records = [{"name": "test-wrap-widen", "options": {"width": 12}},
               {"name": "test-action-square", "options": {"coef": 0.2}}]
    assert json.loads((out / "config.json").read_text())["methods"] == records
    assert json.loads((out / "evaluation.json").read_text())["methods"] == records
    policy, run = load_policy(out)
    assert policy.actor[0].out_features == 12  # make_actor rebuilt the saved network
    assert [m.name for m in policy.methods] == ["test-wrap-widen", "test-action-square"]
    assert evaluate_main([str(out), "--episodes", "1", "--json", str(tmp_path / "e.json")]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["methods"] == records
    ckpt = load_file(out / "checkpoint.pt", CHECKPOINT_FORMAT)
    assert ckpt["agent"]["methods"] == records


def test_evaluation_envs_get_wrap_env_training_false(tmp_path: Path) -> None:
    from agents.runs.evaluate import evaluate_policy

    seen: list[bool] = []

    @dataclass
    class Spy(SmoothingMethod):
        name: ClassVar[str] = "test-spy"

        def wrap_env(self, env: gym.Env, *, training: bool) -> gym.Env:
            seen.append(training)
            return env

    evaluate_policy(lambda obs: np.zeros(1), "SmoothGym/DoubleIntegrator-v0", episodes=1,
                    methods=[Spy()])
    assert seen == [False]


def test_resume_with_a_prev_obs_method_continues_exactly(tmp_path: Path) -> None:
    common = ["--env", "SmoothGym/DoubleIntegrator-v0", "--random-steps", "100",
              "--learning-starts", "100", "--buffer-size", "1000", "--actor-hidden", "8",
              "--critic-hidden", "8", "--no-progress", "--no-tensorboard",
              "--eval-episodes", "0", "--method", "test-prev-obs", "test-action-square"]
    full, half = tmp_path / "full", tmp_path / "half"
    assert train_main([*common, "--total-steps", "400", "--out", str(full)]) == 0
    assert train_main([*common, "--total-steps", "200", "--out", str(half)]) == 0
    assert train_main(["--resume", str(half), "--total-steps", "400", "--no-progress",
                       "--no-tensorboard"]) == 0
    a = load_file(full / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    b = load_file(half / "checkpoint.pt", CHECKPOINT_FORMAT)["agent"]
    assert torch.equal(a["buffer"]["data"], b["buffer"]["data"])
    for name in a["actor"]:
        assert torch.equal(a["actor"][name], b["actor"][name])
    assert a["prev_obs"] == b["prev_obs"]
