"""SPIL: indicator, multiplier and losses against hand computations; resume; bad input;
the training scalars in progress.csv and TensorBoard."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from agents.algorithms.envs import make_env
from agents.algorithms.spil import SPIL, SeparatedPIMultiplier, SPILConfig, smooth_indicator
from agents.runs.config import RunConfig
from agents.runs.lifecycle import make_agent
from agents.train import main as train_main
from smoothgym.dynamics import vehicle as veh

SINE = "SmoothGym/VehicleSine-v0"


def small_config(**kw: object) -> SPILConfig:
    base = dict(buffer_size=500, learning_starts=16, batch_size=8, prediction_steps=3,
                critic_hidden_sizes=(8, 8))
    base.update(kw)
    return SPILConfig(**base)  # type: ignore[arg-type]


def test_smooth_indicator_formula() -> None:
    g = torch.tensor([-1.0, 0.0, 0.035, 1.0])
    m1, m2, tau = 1.0, 0.9 * 1.0 / 2.0, 0.07
    expected = [(1 + tau * m1) / (1 + m2 * tau * math.exp(min(max(v / tau, -10), 5)))
                for v in g.tolist()]
    torch.testing.assert_close(smooth_indicator(g), torch.tensor(expected))
    assert float(smooth_indicator(torch.tensor(0.0))) == pytest.approx(1.07 / 1.0315)


def test_multiplier_sequence_by_hand() -> None:
    pi = SeparatedPIMultiplier(SPILConfig())
    # delta_p = 0.47 > 0.2: nothing integrated; lambda = 60 * 0.47
    w_r, w_c = pi.update(0.5)
    assert pi.value == pytest.approx(28.2) and pi.integral == 0.0
    assert (w_r, w_c) == pytest.approx((1 / 29.2, 28.2 / 29.2))
    # delta_p = 0.15 in (0.1, 0.2]: integrate 0.7 * 0.15
    pi.update(0.82)
    assert pi.integral == pytest.approx(0.105)
    assert pi.value == pytest.approx(0.02 * 0.105 + 60 * 0.15)
    # delta_p = -0.02: integral 0.085, lambda = 0.0017 - 1.2 clipped to 0
    w_r, w_c = pi.update(0.99)
    assert pi.integral == pytest.approx(0.085) and pi.value == 0.0 and (w_r, w_c) == (1.0, 0.0)
    # the integral never goes below 0
    for _ in range(10):
        pi.update(1.0)
    assert pi.integral == 0.0


def tiny_actor(obs_dim: int, act_dim: int) -> nn.Module:
    net = nn.Sequential(nn.Linear(obs_dim, act_dim), nn.Tanh())
    with torch.no_grad():
        net[0].weight.copy_(torch.linspace(-0.5, 0.3, obs_dim).reshape(1, -1))
        net[0].bias.fill_(0.05)
    return net


def hand_rollout(agent: SPIL, state: np.ndarray, n: int) -> tuple[float, list[float], float]:
    """(sum gamma^k r_k, [g(x_k)], V'(o(x_n))) for one vehicle state, in float64 by hand."""
    w = agent.actor[0].weight.detach().double().numpy()[0]
    b = float(agent.actor[0].bias.detach())
    gamma, p = agent.config.gamma, veh.PARAMS
    y, phi, v, om, t = (float(s) for s in state)
    ret, gs = 0.0, []
    for k in range(n):
        y_ref = 1.5 * math.sin(2 * math.pi * t / 10)
        dy = 1.5 * (2 * math.pi / 10) * math.cos(2 * math.pi * t / 10)
        drho = y - y_ref
        dalpha = (phi - math.atan2(dy, p.u) + math.pi) % (2 * math.pi) - math.pi
        preview = [y - 1.5 * math.sin(2 * math.pi * (t + i * p.dt) / 10) for i in range(1, 11)]
        obs = np.array([drho, dalpha, p.u, v, om, *preview])
        delta = 0.4 * math.tanh(float(w @ obs) + b)
        ret += gamma**k * -0.01 * (4 * drho**2 + 2 * dalpha**2 + v**2 + om**2 + delta**2)
        gs.append(abs(drho) - 0.1)
        a_vv, a_vw, b_v, a_wv, a_ww, b_w = p.lateral_map
        y, phi, v, om = (y + p.dt * (p.u * math.sin(phi) + v * math.cos(phi)), phi + p.dt * om,
                         a_vv * v + a_vw * om + b_v * delta, a_wv * v + a_ww * om + b_w * delta)
        t += p.dt
    final = torch.tensor([[y, phi, v, om, t]], dtype=torch.float32)
    v_next = float(agent.value_target(agent.model.observe(final)))
    return ret, gs, v_next


def test_losses_and_safe_probability_match_hand_computation() -> None:
    agent = SPIL(make_env(SINE), tiny_actor, config=small_config(rollout_obs="clean"), seed=0)
    on_ref = veh.ground_state(0.0, 0.0, 1.0, "sine")  # (y, phi) on the reference at t = 1
    states = np.array([[*on_ref, 0.0, 0.0, 1.0], [0.6, -0.1, 0.0, 0.05, 4.0],
                       [-0.3, 0.3, 0.02, -0.02, 7.5]])
    st = torch.tensor(states, dtype=torch.float32)
    obs = agent.model.observe(st)
    n, gamma = 3, agent.config.gamma
    rolls = [hand_rollout(agent, s, n) for s in states]
    targets = np.array([r + gamma**n * v for r, _, v in rolls])
    safe = np.array([all(g <= 0 for g in gs) for _, gs, _ in rolls])
    loss_v, target, p_hat = agent.value_loss_and_safety(obs, st)
    np.testing.assert_allclose(target.numpy(), targets, rtol=1e-4, atol=1e-6)
    v = agent.value(obs).detach().squeeze(-1).double().numpy()
    assert loss_v.item() == pytest.approx(np.mean((v - targets) ** 2), rel=1e-4)
    assert p_hat == pytest.approx(safe.mean())
    assert 0.0 < p_hat < 1.0  # the batch has safe and unsafe rollouts
    w_r, w_c = 0.25, 0.75
    phi = [np.prod([float(smooth_indicator(torch.tensor(g, dtype=torch.float64)))
                    for g in gs]) for _, gs, _ in rolls]
    expected = -np.mean([w_r * r + w_c * f for (r, _, _), f in zip(rolls, phi, strict=True)])
    assert agent.policy_loss(obs, st, w_r, w_c).item() == pytest.approx(expected, rel=1e-4)
    boot = SPIL(make_env(SINE), tiny_actor,
                config=small_config(rollout_obs="clean", policy_bootstrap=True), seed=0)
    boot.value_target.load_state_dict(agent.value_target.state_dict())
    with_v = -np.mean([w_r * (r + gamma**n * v) + w_c * f
                       for (r, _, v), f in zip(rolls, phi, strict=True)])
    assert boot.policy_loss(obs, st, w_r, w_c).item() == pytest.approx(with_v, rel=1e-4)


def test_constraint_term_pushes_the_policy_and_reaches_lipsnet_k() -> None:
    # K small enough that the clipped output is not saturated (saturation: zero gradient)
    agent = SPIL(make_env(SINE), "lipsnet-l-env", {"hidden_sizes": [8], "k_init": 0.05,
                                                   "penalty": 0.0}, small_config(), seed=0)
    # near the constraint boundary, where the indicator is not flat (|g| < 0.35)
    rows = [[*veh.ground_state(d, 0.0, t, "sine"), 0.0, 0.0, t] for d, t in ((0.15, 2.0),
                                                                             (-0.05, 6.0))]
    st = torch.tensor(rows, dtype=torch.float32)
    obs = agent.model.observe(st)
    agent.actor.train()
    loss = agent.policy_loss(obs, st, 0.0, 1.0)  # constraint term only
    agent.actor_opt.zero_grad()
    loss.backward()
    for group in agent.actor_opt.param_groups:
        assert sum(float(p.grad.abs().sum()) for p in group["params"]) > 0, group["name"]


def test_resume_equals_uninterrupted_run() -> None:
    cfg = small_config()
    opts = {"hidden_sizes": [8], "k_init": 5.0, "penalty": 1e-3}
    full = SPIL(make_env(SINE, 0.002), "lipsnet-l-env", opts, cfg, seed=2).learn(64)
    half = SPIL(make_env(SINE, 0.002), "lipsnet-l-env", opts, cfg, seed=2).learn(32)
    buf = io.BytesIO()
    torch.save(half.state_dict(), buf)
    buf.seek(0)
    resumed = SPIL(make_env(SINE, 0.002), "lipsnet-l-env", opts, cfg, seed=2)
    resumed.load_state_dict(torch.load(buf, weights_only=False))
    resumed.learn(64)
    for a, b in zip(full.actor.state_dict().values(), resumed.actor.state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)
    assert full.multiplier.state_dict() == resumed.multiplier.state_dict()
    assert full.multiplier.value > 0 or full.multiplier.integral >= 0
    assert torch.equal(full.buffer.data, resumed.buffer.data)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="chance_threshold"):
        SPILConfig(chance_threshold=1.5)
    with pytest.raises(ValueError, match="indicator_tau"):
        SPILConfig(indicator_tau=0.0)
    with pytest.raises(ValueError, match="separation_low"):
        SPILConfig(separation_low=0.3)
    with pytest.raises(ValueError, match="kp"):
        SPILConfig(kp=-1.0)
    with pytest.raises(ValueError, match="constraint"):
        SPIL(make_env("SmoothGym/DoubleIntegrator-v0"))
    with pytest.raises(ValueError, match="checkpoint mismatch"):
        a = SPIL(make_env(SINE), config=small_config(), seed=0)
        state = a.state_dict()
        state["config"] = {**state["config"], "kp": 1.0}
        a.load_state_dict(state)


def test_defaults_are_table_10() -> None:
    c = SPILConfig()
    assert (c.prediction_steps, c.tau, c.actor_lr, c.k_lr, c.critic_lr, c.exploration_noise,
            c.batch_size, c.buffer_size, c.learning_starts, c.train_freq) == \
        (10, 0.005, 3e-4, 1e-4, 3e-4, 0.2, 64, 100_000, 1000, 8)


SCALARS = ("p_hat", "multiplier", "multiplier_integral", "reward_weight", "constraint_weight")


def test_training_scalars_reach_progress_csv_and_tensorboard(tmp_path: Path) -> None:
    """Every progress.csv row and TensorBoard ``train/*`` point holds p_hat, lambda, its
    integral and the weights of the agent's state at that step; empty before any update."""
    out = tmp_path / "run"
    assert train_main(["--env", SINE, "--algo", "spil", "--actor", "mlp", "--actor-hidden", "8",
                       "--critic-hidden", "8", "8", "--total-steps", "160", "--seed", "3",
                       "--learning-starts", "32", "--batch-size", "8", "--prediction-steps",
                       "3", "--chance-threshold", "0.25", "--log-every", "8",
                       "--eval-episodes", "0", "--no-progress", "--out", str(out)]) == 0
    # The agent's own state after every iteration, from the same seeded run.
    run = RunConfig.from_dict(json.loads((out / "config.json").read_text()))
    states: dict[int, dict[str, float]] = {}

    def record(agent: SPIL, _finished: object) -> None:
        lam = agent.multiplier.value
        states[agent.global_step] = {
            "n_updates": agent.n_updates, "p_hat": agent.p_hat, "multiplier": lam,
            "multiplier_integral": agent.multiplier.integral, "reward_weight": 1 / (1 + lam),
            "constraint_weight": lam / (1 + lam)}

    make_agent(run).learn(run.total_steps, record)
    assert states[160]["n_updates"] > 0

    with (out / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    cfg = run.algo_config

    def at_row(row: dict[str, str]) -> dict[str, float]:
        """The state after the iteration in which the row's episode ended."""
        return states[-(-int(row["step"]) // cfg.train_freq) * cfg.train_freq]

    # rows before the first update (learning starts at 32) and after it; p* = 0.25 keeps
    # delta_p within the separation bounds, so the integral moves
    assert any(at_row(r)["n_updates"] == 0 for r in rows)
    assert any(at_row(r)["multiplier_integral"] > 0 for r in rows)
    for row in rows:
        state = at_row(row)
        if state["n_updates"] == 0:
            assert all(row[k] == "" for k in SCALARS)
            continue
        logged = {k: float(row[k]) for k in SCALARS}
        assert logged == pytest.approx({k: state[k] for k in SCALARS}, rel=1e-5, abs=1e-9)
        # lambda = clip(Ki I + Kp (p* - p_hat), 0, max) (Kd = 0) from the logged values
        lam = cfg.ki * logged["multiplier_integral"] + cfg.kp * (
            cfg.chance_threshold - logged["p_hat"])
        assert logged["multiplier"] == pytest.approx(min(max(lam, 0.0), cfg.multiplier_max),
                                                     rel=1e-4, abs=1e-4)
        assert 0.0 <= logged["p_hat"] <= 1.0

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tb"))
    events.Reload()
    for key in SCALARS:
        points = events.Scalars(f"train/{key}")
        assert {p.step for p in points} == {s for s, st in states.items() if st["n_updates"]}
        for p in points:
            assert p.value == pytest.approx(states[p.step][key], rel=1e-6, abs=1e-9)


def test_training_scalars_survive_resume() -> None:
    """What a resumed run logs after its first update is what the uninterrupted run logged."""
    cfg = small_config(chance_threshold=0.3)
    opts = {"hidden_sizes": [8]}
    full = SPIL(make_env(SINE), "mlp", opts, cfg, seed=4)
    before = SPIL(make_env(SINE), "mlp", opts, cfg, seed=4)
    assert before.training_scalars() == {}  # nothing before the first update
    logged: dict[int, dict[str, float]] = {}
    full.learn(64, lambda a, _: logged.update({a.global_step: a.training_scalars()}))
    before.learn(40)
    buf = io.BytesIO()
    torch.save(before.state_dict(), buf)
    buf.seek(0)
    resumed = SPIL(make_env(SINE), "mlp", opts, cfg, seed=4)
    resumed.load_state_dict(torch.load(buf, weights_only=False))
    assert resumed.training_scalars() == logged[40] != {}
    resumed.learn(64)
    assert resumed.training_scalars() == logged[64]
    lam = logged[64]["multiplier"]
    assert logged[64]["reward_weight"] == 1 / (1 + lam)
    assert logged[64]["constraint_weight"] == lam / (1 + lam)
