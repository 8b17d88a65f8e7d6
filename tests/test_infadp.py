"""INFADP: losses against hand computations, gradients through the model, resume, bad input,
the learning-rate schedule."""

from __future__ import annotations

import io
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.model_based import EnvUnitLipsNet, original_init_

DI = "SmoothGym/DoubleIntegrator-v0"


def linear_tanh_actor(obs_dim: int, act_dim: int) -> nn.Module:
    """a = tanh(W o): small enough to differentiate by hand."""
    net = nn.Sequential(nn.Linear(obs_dim, act_dim, bias=False), nn.Tanh())
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[-0.3, -0.4]]))
    return net


def small_config(**kw: object) -> INFADPConfig:
    base = dict(buffer_size=500, learning_starts=16, batch_size=8, actor_lr=1e-3, k_lr=1e-3,
                critic_lr=1e-3, critic_hidden_sizes=(8, 8))
    base.update(kw)
    return INFADPConfig(**base)  # type: ignore[arg-type]


def mlp_numpy(net: nn.Sequential, x: np.ndarray) -> np.ndarray:
    """Forward pass of a Linear/ReLU value network in float64 numpy."""
    h = x
    for m in net:
        if isinstance(m, nn.Linear):
            h = h @ m.weight.detach().double().numpy().T + m.bias.detach().double().numpy()
        elif isinstance(m, nn.ReLU):
            h = np.maximum(h, 0.0)
    return h[:, 0]


def hand_targets(agent: INFADP, obs: np.ndarray, states: np.ndarray, n: int,
                 stored_first: bool) -> np.ndarray:
    """sum_k gamma^k r_k + gamma^n V'(x_n) for the double integrator, written out."""
    w = np.array([-0.3, -0.4])
    gamma = agent.config.gamma
    out = []
    for o, s in zip(obs, states, strict=True):
        x1, x2 = s
        ret = 0.0
        for k in range(n):
            seen = o if (k == 0 and stored_first) else np.array([x1, x2])
            a = 5.0 * math.tanh(float(w @ seen))  # normalised -> force units
            a = min(max(a, -5.0), 5.0)
            ret += gamma**k * -(2 * x1 * x1 + x2 * x2 + a * a)
            x1, x2 = x1 + 0.05 * x2 + 0.0025 * a, x2 + 0.05 * a
        v = mlp_numpy(agent.value_target, np.array([[x1, x2]]))[0]
        out.append(ret + gamma**n * v)
    return np.array(out)


@pytest.mark.parametrize("rollout_obs", ["stored", "clean"])
def test_losses_match_hand_computation(rollout_obs: str) -> None:
    agent = INFADP(make_env(DI), linear_tanh_actor,
                   config=small_config(prediction_steps=2, rollout_obs=rollout_obs), seed=3)
    states = np.array([[0.5, -0.2], [-0.8, 0.3], [0.1, 0.9]])
    obs = states + np.array([[0.05, -0.1], [0.02, 0.0], [-0.07, 0.04]])  # "noisy" observations
    obs_t = torch.tensor(obs, dtype=torch.float32)
    st_t = torch.tensor(states, dtype=torch.float32)
    target = hand_targets(agent, obs, states, 2, rollout_obs == "stored")
    v = mlp_numpy(agent.value, states)
    loss_v, got_target = agent.value_loss(obs_t, st_t)
    np.testing.assert_allclose(got_target.numpy(), target, rtol=1e-5, atol=1e-5)
    assert loss_v.item() == pytest.approx(np.mean((v - target) ** 2), rel=1e-5)
    assert not got_target.requires_grad
    loss_pi = agent.policy_loss(obs_t, st_t)
    assert loss_pi.item() == pytest.approx(-np.mean(target), rel=1e-5)


def test_stored_observation_reaches_the_first_step_only() -> None:
    agent = INFADP(make_env(DI), linear_tanh_actor, config=small_config(), seed=0)
    st = torch.tensor([[0.5, -0.2]])
    clean = agent.value_loss(st, st)[1]
    noisy = agent.value_loss(st + 0.3, st)[1]
    assert not torch.allclose(clean, noisy)  # the policy saw the stored observation
    agent_c = INFADP(make_env(DI), linear_tanh_actor,
                     config=small_config(rollout_obs="clean"), seed=0)
    agent_c.value_target.load_state_dict(agent.value_target.state_dict())
    assert torch.allclose(agent_c.value_loss(st + 0.3, st)[1], clean)


def test_policy_gradient_matches_finite_differences() -> None:
    agent = INFADP(make_env(DI), linear_tanh_actor, config=small_config(prediction_steps=3),
                   seed=1)
    st = torch.tensor([[0.5, -0.2], [-0.8, 0.3]])
    agent.actor.double()
    agent.value_target.double()
    agent._mid, agent._half = agent._mid.double(), agent._half.double()
    loss = agent.policy_loss(st.double(), st.double())
    (grad,) = torch.autograd.grad(loss, [agent.actor[0].weight])
    w = agent.actor[0].weight
    num = torch.zeros_like(w)
    for j in range(2):
        with torch.no_grad():
            w[0, j] += 1e-6
            up = agent.policy_loss(st.double(), st.double())
            w[0, j] -= 2e-6
            down = agent.policy_loss(st.double(), st.double())
            w[0, j] += 1e-6
        num[0, j] = (up - down) / 2e-6
    torch.testing.assert_close(grad, num, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("actor", ["lipsnet-l", "lipsnet-g", "lipsnet-l-env", "lipsnet-g-env"])
def test_gradients_reach_f_and_k_through_the_model(actor: str) -> None:
    agent = INFADP(make_env(DI), actor, {"penalty": 0.0, "hidden_sizes": [8, 8]},
                   config=small_config(prediction_steps=3, rollout_obs="clean"), seed=0)
    st = torch.tensor([[0.5, -0.2], [-0.8, 0.3], [0.3, 0.4]])
    agent.actor.train()
    loss = agent.policy_loss(st, st)
    agent.actor_opt.zero_grad()
    loss.backward()
    groups = {g["name"]: g["params"] for g in agent.actor_opt.param_groups}
    for name in ("f", "k"):
        grads = [p.grad for p in groups[name]]
        assert all(g is not None for g in grads), name
        assert sum(float(g.abs().sum()) for g in grads) > 0, name


@pytest.mark.parametrize("actor", ["lipsnet-l", "lipsnet-l-env"])
def test_penalty_reaches_the_step_even_when_zeroed_after_forward(actor: str) -> None:
    """K's gradient = the loss's + lambda * d mean(K(o)^2), whatever the zero_grad order."""
    lam = 0.5
    grads = {}
    for penalty in (0.0, lam):
        agent = INFADP(make_env(DI), actor, {"penalty": penalty, "hidden_sizes": [8]},
                       config=small_config(), seed=0)
        st = torch.tensor([[0.5, -0.2], [-0.8, 0.3]])
        agent.actor.train()
        loss = agent.policy_loss(st, st)  # forward first ...
        agent.actor_opt.zero_grad()  # ... then zero_grad (erased the official module's)
        loss.backward()
        k_params = agent.actor_opt.param_groups[1]["params"]
        grads[penalty] = [p.grad.clone() for p in k_params]
    net = agent.actor.net if isinstance(agent.actor, EnvUnitLipsNet) else agent.actor
    pen = lam * net.lipschitz(st).square().mean()
    expected = torch.autograd.grad(pen, net.k_parameters())
    for g0, g1, e in zip(grads[0.0], grads[lam], expected, strict=True):
        torch.testing.assert_close(g1 - g0, e, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("actor", ["mlp", "lipsnet-l-env"])
def test_resume_equals_uninterrupted_run(actor: str) -> None:
    opts = {"hidden_sizes": [8, 8]}
    cfg = small_config(exploration_noise=0.3, prediction_steps=2)
    full = INFADP(make_env(DI, 0.1), actor, opts, cfg, seed=5).learn(96)
    half = INFADP(make_env(DI, 0.1), actor, opts, cfg, seed=5).learn(48)
    buf = io.BytesIO()
    torch.save(half.state_dict(), buf)
    buf.seek(0)
    resumed = INFADP(make_env(DI, 0.1), actor, opts, cfg, seed=5)
    resumed.load_state_dict(torch.load(buf, weights_only=False))
    resumed.learn(96)
    assert resumed.global_step == full.global_step == 96
    for a, b in zip(full.actor.state_dict().values(), resumed.actor.state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)
    for a, b in zip(full.value.parameters(), resumed.value.parameters(), strict=True):
        assert torch.equal(a, b)
    assert torch.equal(full.buffer.data, resumed.buffer.data)
    np.testing.assert_array_equal(full.obs, resumed.obs)


def test_buffer_holds_clean_states_beside_noisy_observations() -> None:
    agent = INFADP(make_env(DI, 0.2), "mlp", config=small_config(), seed=0)
    agent.collect(50)
    obs, state = agent.buffer.data[:50, :2], agent.buffer.data[:50, 2:]
    diff = (obs - state).abs()
    assert float(diff.max()) <= 0.2 + 1e-6 and float(diff.max()) > 0.01


def test_original_initialisation_and_softplus_k() -> None:
    torch.manual_seed(0)
    seq = nn.Sequential(nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 256), nn.Tanh())
    original_init_(seq)
    assert seq[0].weight.std().item() == pytest.approx(math.sqrt(2 / 256), rel=0.05)
    assert seq[2].weight.std().item() == pytest.approx(math.sqrt(2 / 512), rel=0.05)
    from agents.networks.actors import make_actor

    g = make_actor("lipsnet-g-env", 2, 1, {"k_init": 1.0, "k_init_softplus": True})
    k0 = g.lipschitz(torch.zeros(1, 2)).detach().item()
    assert k0 == pytest.approx(math.log1p(math.e), rel=1e-5)
    with pytest.raises(ValueError, match="init"):
        make_actor("lipsnet-l-env", 2, 1, {"init": "kaiming"})


def test_env_unit_actor_clips_in_env_units_and_saves_bounds() -> None:
    agent = INFADP(make_env(DI), "lipsnet-g-env", {"k_init": 50.0}, small_config(), seed=0)
    actor = agent.actor
    assert torch.equal(actor.action_high, torch.tensor([5.0]))
    x = torch.randn(256, 2) * 3
    a_env = actor.env_action(x)
    assert float(a_env.abs().max()) == pytest.approx(5.0)  # K = 50: saturates, clipped
    torch.testing.assert_close(actor(x), a_env / 5.0)
    rebuilt = type(actor)(actor.net, 1)
    rebuilt.load_state_dict(actor.state_dict())
    assert torch.equal(rebuilt.action_low, torch.tensor([-5.0]))


def test_unclipped_rollouts_pass_the_gradient_a_saturated_actor_loses() -> None:
    """With K = 50 the clipped actor sits at the bound: its policy loss passes no gradient to
    f. ``rollout_clip=False`` rolls the model on the raw output, whose reward and next state
    are the double integrator's formulas at that force, and f gets a gradient."""
    cfgs = {clip: small_config(rollout_clip=clip, rollout_obs="clean") for clip in (True, False)}
    agents = {clip: INFADP(make_env(DI), "lipsnet-g-env", {"k_init": 50.0, "penalty": 0.0},
                           cfgs[clip], seed=0) for clip in cfgs}
    x = torch.rand(512, 2) * 2 - 1  # the training square: no state leaves it in one step
    raw = agents[False].actor.env_action(x, clip=False).detach()[:, 0]
    st = x[raw.abs() > 5.0][:16]
    assert len(st) == 16  # saturated states
    grads = {}
    for clip, agent in agents.items():
        agent.actor_opt.zero_grad()
        agent.policy_loss(st, st).backward()
        f_params = next(g["params"] for g in agent.actor_opt.param_groups if g["name"] == "f")
        grads[clip] = sum(float(p.grad.abs().sum()) for p in f_params)
    assert grads[True] == 0.0 and grads[False] > 0.0
    a = agents[False].actor.env_action(st, clip=False).detach()[:, 0]
    ro = agents[False].rollout(st, st, 1)
    x1, x2, dt = st[:, 0], st[:, 1], 0.05  # dt of section 4.1
    torch.testing.assert_close(ro.returns, -(2 * x1**2 + x2**2 + a**2))
    torch.testing.assert_close(ro.final_state,
                               torch.stack((x1 + dt * x2 + dt**2 * a, x2 + dt * a), 1))
    # inside the bounds the two rollouts agree
    inner = x[raw.abs() < 4.0][:16]
    torch.testing.assert_close(agents[True].rollout(inner, inner, 1).returns,
                               agents[False].rollout(inner, inner, 1).returns)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("batch_size", 0, "batch_size"), ("gamma", 1.5, "gamma"), ("actor_lr", 0.0, "actor_lr"),
    ("rollout_obs", "noisy", "rollout_obs"), ("prediction_steps", 1.5, "prediction_steps"),
    ("learning_starts", 10**6, "learning_starts"), ("alternate_updates", 1, "alternate"),
    ("exploration_noise", -0.1, "exploration_noise"), ("rollout_clip", "no", "rollout_clip"),
])
def test_bad_config_values_raise(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        INFADPConfig(**{field: value})  # type: ignore[arg-type]


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="unknown INFADPConfig field"):
        INFADPConfig.from_dict({"batch": 3})
    with pytest.raises(TypeError, match="INFADPConfig"):
        from agents.algorithms.spil import SPILConfig

        INFADP(make_env(DI), config=SPILConfig())
    with pytest.raises(ValueError, match="no differentiable model"):
        INFADP(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="seed"):
        INFADP(make_env(DI), seed=-1)


def test_alternate_updates_do_value_then_policy() -> None:
    agent = INFADP(make_env(DI), "mlp", config=small_config(alternate_updates=True), seed=0)
    agent.collect(32)
    agent.update(1)
    assert set(agent.last_losses) == {"critic"}
    agent.update(1)
    assert set(agent.last_losses) == {"critic", "actor"}


class QuadraticValue(nn.Module):
    """V(x) = -x^T P x."""

    def __init__(self, p: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("p", torch.tensor(p, dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return -((x @ self.p) * x).sum(-1, keepdim=True)


def test_the_lqr_solution_is_the_fixed_point_of_both_losses() -> None:
    """With V' = the LQR value -x'Px and pi = the LQR gain, the value target is V'(x) itself
    (Bellman's equation) and the policy gradient vanishes (the greedy action is -Kx)."""
    from scipy.linalg import solve_discrete_are

    gamma, dt = 0.99, 0.05
    a_mat, b_mat = np.array([[1.0, dt], [0.0, 1.0]]), np.array([[dt * dt], [dt]])
    q, r = np.diag([2.0, 1.0]), np.eye(1)
    a_s, b_s = a_mat * np.sqrt(gamma), b_mat * np.sqrt(gamma)
    p = solve_discrete_are(a_s, b_s, q, r)
    k = np.linalg.solve(r + b_s.T @ p @ b_s, b_s.T @ p @ a_s)

    def lqr_actor(obs_dim: int, act_dim: int) -> nn.Module:
        lin = nn.Linear(obs_dim, act_dim, bias=False)
        with torch.no_grad():
            lin.weight.copy_(torch.tensor(-k / 5.0))  # normalised units: force / 5
        return lin

    for n in (1, 3):
        agent = INFADP(make_env(DI), lqr_actor, config=small_config(prediction_steps=n), seed=0)
        agent.actor.double()
        agent.value_target = QuadraticValue(p)
        agent._mid, agent._half = agent._mid.double(), agent._half.double()
        x = torch.tensor([[0.5, -0.2], [-0.3, 0.4], [0.1, 0.1]], dtype=torch.float64)
        with torch.no_grad():
            ro = agent.rollout(x, x, n)
            target = ro.returns + agent.bootstrap(ro, n)
        torch.testing.assert_close(target, agent.value_target(x).squeeze(-1), rtol=1e-9,
                                   atol=1e-10)
        (grad,) = torch.autograd.grad(agent.policy_loss(x, x), [agent.actor.weight])
        assert float(grad.abs().max()) < 1e-6  # the gain was copied through float32
        # and a perturbed gain is worse
        with torch.no_grad():
            agent.actor.weight.mul_(1.1)
        assert agent.policy_loss(x, x).item() > float(-agent.value_target(x).mean())


# -- learning-rate schedule -----------------------------------------------------------------


def rates(agent: INFADP) -> list[float]:
    """Every param-group rate of the actor optimizer (f, then K), then the value optimizer."""
    return [g["lr"] for opt in (agent.actor_opt, agent.critic_opt) for g in opt.param_groups]


def test_linear_schedule_rates_match_the_formula() -> None:
    """lr(s) = lr0 * (1 - (1 - f) * s / total) at each iteration's updates; f * lr0 at the
    end; rates untouched before learning starts and under the constant schedule."""
    cfg = small_config(actor_lr=2e-3, k_lr=5e-4, critic_lr=1e-3, lr_schedule="linear",
                       lr_final_fraction=0.1, learning_starts=24)
    agent = INFADP(make_env(DI), "lipsnet-l", {"hidden_sizes": [8]}, cfg, seed=1)
    initial = [2e-3, 5e-4, 1e-3]
    assert rates(agent) == initial  # f and K groups, then V
    seen: dict[int, list[float]] = {}
    agent.learn(96, lambda a, _: seen.update({a.global_step: rates(a)}))
    assert sorted(seen) == list(range(8, 97, 8))
    for step, got in seen.items():
        if step < 24:  # the buffer holds < learning_starts entries: no update, no change
            assert got == initial
        else:
            expected = [lr * (1 - 0.9 * step / 96) for lr in initial]
            assert got == pytest.approx(expected, rel=1e-12)
    assert seen[96] == pytest.approx([0.1 * lr for lr in initial], rel=1e-12)
    assert seen[48] == pytest.approx([0.55 * lr for lr in initial], rel=1e-12)

    const = INFADP(make_env(DI), "lipsnet-l", {"hidden_sizes": [8]},
                   small_config(actor_lr=2e-3, k_lr=5e-4, critic_lr=1e-3), seed=1).learn(96)
    assert rates(const) == initial


def test_linear_schedule_resume_equals_uninterrupted_run() -> None:
    cfg = small_config(lr_schedule="linear", lr_final_fraction=0.05, exploration_noise=0.3)
    opts = {"hidden_sizes": [8]}
    full = INFADP(make_env(DI, 0.1), "lipsnet-l", opts, cfg, seed=4)
    full_rates: dict[int, list[float]] = {}
    full.learn(96, lambda a, _: full_rates.update({a.global_step: rates(a)}))
    half = INFADP(make_env(DI, 0.1), "lipsnet-l", opts, cfg, seed=4)
    half.learn(96, lambda a, _: a.global_step < 40)  # stopped early, as a signal would
    assert half.global_step == 40
    buf = io.BytesIO()
    torch.save(half.state_dict(), buf)
    buf.seek(0)
    resumed = INFADP(make_env(DI, 0.1), "lipsnet-l", opts, cfg, seed=4)
    resumed.load_state_dict(torch.load(buf, weights_only=False))
    assert rates(resumed) == full_rates[40]
    resumed_rates: dict[int, list[float]] = {}
    resumed.learn(96, lambda a, _: resumed_rates.update({a.global_step: rates(a)}))
    assert resumed_rates == {s: r for s, r in full_rates.items() if s > 40}
    for a, b in zip(full.actor.state_dict().values(), resumed.actor.state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)
    for a, b in zip(full.value.parameters(), resumed.value.parameters(), strict=True):
        assert torch.equal(a, b)


def test_schedule_flags_and_checkpoints_without_them(tmp_path: Path) -> None:
    from agents.runs.checkpoint import load_checkpoint
    from agents.train import main as train_main

    out = tmp_path / "run"
    common = ["--env", DI, "--actor-hidden", "8", "--critic-hidden", "8", "--total-steps",
              "64", "--learning-starts", "16", "--eval-episodes", "0", "--no-progress",
              "--no-tensorboard"]
    assert train_main([*common, "--algo", "infadp", "--lr-schedule", "linear",
                       "--lr-final-fraction", "0.05", "--out", str(out)]) == 0
    ckpt, _ = load_checkpoint(out)
    assert ckpt["run"]["infadp"]["lr_schedule"] == "linear"
    assert ckpt["run"]["infadp"]["lr_final_fraction"] == 0.05
    cfg = INFADPConfig()
    got = [g["lr"] for g in ckpt["agent"]["actor_opt"]["param_groups"]] + \
        [g["lr"] for g in ckpt["agent"]["critic_opt"]["param_groups"]]
    assert got == pytest.approx([0.05 * cfg.actor_lr, 0.05 * cfg.critic_lr], rel=1e-12)
    with pytest.raises(SystemExit):  # a model-based flag: td3 keeps its constant rates
        train_main([*common, "--lr-schedule", "linear", "--out", str(tmp_path / "td3")])

    # A checkpoint written before the schedule fields existed loads (they take defaults).
    agent = INFADP(make_env(DI), "mlp", config=small_config(), seed=0).learn(16)
    state = agent.state_dict()
    state["config"] = {k: v for k, v in state["config"].items() if not k.startswith("lr_")}
    INFADP(make_env(DI), "mlp", config=small_config(), seed=0).load_state_dict(state)
    state["config"]["batch_size"] = 9
    with pytest.raises(ValueError, match="checkpoint mismatch in config"):
        INFADP(make_env(DI), "mlp", config=small_config(), seed=0).load_state_dict(state)


@pytest.mark.parametrize(("field", "value"), [
    ("lr_schedule", "cosine"), ("lr_final_fraction", 1.5), ("lr_final_fraction", -0.1),
    ("lr_final_fraction", float("nan")),
])
def test_bad_schedule_values_raise(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        INFADPConfig(**{field: value})  # type: ignore[arg-type]
