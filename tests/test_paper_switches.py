"""The switches between the paper's text and its original implementation (section 4.1): each
against a hand computation, recorded in config.json, and scored beside the project's choice.

INFADP's reward scale, the alternation of value and policy steps, LipsNet-G's softplus K
init, the original weight initialisation, the best-policy choice after a fifth of the run,
the second evaluation protocol (the double integrator's training square) and the range that
replaces a CI below five seeds.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.analysis import stats
from agents.runs.checkpoint import POLICY_FORMAT, load_file
from agents.runs.evaluate import EvalProtocol, evaluate_policy, evaluate_run
from agents.runs.options import make_run_config
from agents.train import main as train_main

DI = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--env", DI, "--algo", "infadp", "--learning-starts", "16", "--buffer-size", "500",
        "--batch-size", "8", "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress",
        "--no-tensorboard"]


def linear_actor(obs_dim: int, act_dim: int) -> torch.nn.Module:
    """a = W o in normalised units (force / 5): a rollout small enough to write out."""
    lin = torch.nn.Linear(obs_dim, act_dim, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[-0.1, -0.2]]))
    return lin


def small(**kw: object) -> INFADPConfig:
    base = dict(buffer_size=500, learning_starts=16, batch_size=8, critic_hidden_sizes=(8, 8),
                actor_lr=1e-3, critic_lr=1e-3)
    return INFADPConfig(**{**base, **kw})  # type: ignore[arg-type]


# -- INFADP: reward scale and alternation ---------------------------------------------------------


def test_reward_scale_multiplies_every_model_reward_in_both_losses() -> None:
    """n = 2 from x = (0.5, -0.2): target = c (r_0 + gamma r_1) + gamma^2 V'(x_2), by hand."""
    c, gamma, dt = 0.1, 0.99, 0.05
    agent = INFADP(make_env(DI), linear_actor, config=small(prediction_steps=2, reward_scale=c,
                                                            rollout_obs="clean"), seed=0)
    x1, x2 = 0.5, -0.2
    ret = 0.0
    for k in range(2):
        a = 5.0 * (-0.1 * x1 - 0.2 * x2)
        ret += gamma**k * -(2 * x1 * x1 + x2 * x2 + a * a)
        x1, x2 = x1 + dt * x2 + dt * dt * a, x2 + dt * a
    state = torch.tensor([[0.5, -0.2]])
    v2 = float(agent.value_target(torch.tensor([[x1, x2]], dtype=torch.float32)))
    _, target = agent.value_loss(state, state)
    assert float(target) == pytest.approx(c * ret + gamma**2 * v2, rel=1e-5)
    want = c * ret + gamma**2 * v2
    assert float(agent.policy_loss(state, state).detach()) == pytest.approx(-want, rel=1e-5)
    unscaled = INFADP(make_env(DI), linear_actor, config=small(prediction_steps=2,
                                                               rollout_obs="clean"), seed=0)
    assert float(unscaled.rollout(state, state, 2).returns) == pytest.approx(ret, rel=1e-5)
    with pytest.raises(ValueError, match="reward_scale"):
        INFADPConfig(reward_scale=0.0)


def test_alternating_updates_train_the_value_then_the_policy() -> None:
    """Updates 0, 2, ... change only V (and V'), 1, 3, ... only the actor, as the original's
    ``iteration % 2``; without alternation every update changes both."""
    def params(m: torch.nn.Module) -> list[torch.Tensor]:
        return [p.detach().clone() for p in m.parameters()]

    def moved(before: list[torch.Tensor], m: torch.nn.Module) -> bool:
        return any(not torch.equal(a, b) for a, b in zip(before, m.parameters(), strict=True))

    agent = INFADP(make_env(DI), "mlp", {"hidden_sizes": [8]}, small(alternate_updates=True),
                   seed=0)
    agent.collect(32)
    order = []
    for _ in range(4):
        actor, value = params(agent.actor), params(agent.value)
        agent.update(1)
        order.append((moved(value, agent.value), moved(actor, agent.actor)))
    assert order == [(True, False), (False, True), (True, False), (False, True)]
    both = INFADP(make_env(DI), "mlp", {"hidden_sizes": [8]}, small(), seed=0)
    both.collect(32)
    actor, value = params(both.actor), params(both.value)
    both.update(1)
    assert moved(value, both.value) and moved(actor, both.actor)


# -- the actors: softplus K init and the original weights -----------------------------------------


def test_softplus_k_init_is_reachable_and_recorded(tmp_path: Path) -> None:
    """--k-init-softplus: LipsNet-G's K starts at softplus(1) = log(1 + e) = 1.3133 (the
    original's raw parameter), recorded in config.json; without it at exactly K_init 1."""
    out = tmp_path / "g"
    assert train_main([*TINY, "--actor", "lipsnet-g-env", "--k-init-softplus",
                       "--total-steps", "1", "--eval-episodes", "0", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["actor_options"]["k_init_softplus"] is True
    from agents.runs.evaluate import load_policy

    policy, _ = load_policy(out)
    k = float(policy.actor.lipschitz(torch.zeros(1, 2)))
    assert k == pytest.approx(math.log1p(math.e), rel=1e-5)  # 1 step: no update yet
    run = make_run_config({"env": DI, "algo": "infadp", "actor": "lipsnet-g-env"})
    assert run.actor_options["k_init_softplus"] is False


@pytest.mark.parametrize("init", ["original", "default"])
def test_actor_init_gives_the_original_weight_distributions(init: str) -> None:
    """--actor-init original: f's ReLU layers kaiming-normal (std sqrt(2 / fan_in)), its last
    layer and K(x)'s layers (Tanh, Softplus) xavier-normal (std sqrt(2 / (fan_in + fan_out)));
    torch's default (uniform, std 1 / sqrt(3 fan_in)) is 2.4x off. With 65 536 weights the
    sample std is within 1 % of sigma (its relative sd is 1 / sqrt(2 n) = 0.28 %)."""
    run = make_run_config({"env": DI, "algo": "infadp", "actor": "lipsnet-l-env",
                           "actor_init": init, "actor_hidden": [256, 256], "k_hidden": [256]})
    assert run.actor_options["init"] == init
    from agents.networks.actors import make_actor

    torch.manual_seed(0)
    actor = make_actor("lipsnet-l-env", 256, 256, run.actor_options)
    f = [m for m in actor.net.f if isinstance(m, torch.nn.Linear)]
    k = [m for m in actor.net.k_net if isinstance(m, torch.nn.Linear)]
    for layer, relu in ((f[1], True), (f[2], False), (k[0], False)):
        fan_out, fan_in = layer.weight.shape
        want = (math.sqrt(2 / fan_in) if relu else math.sqrt(2 / (fan_in + fan_out))) \
            if init == "original" else 1 / math.sqrt(3 * fan_in)
        assert float(layer.weight.std()) == pytest.approx(want, rel=0.01), (layer, init)


def test_the_double_integrator_table_applies_the_original_where_table_9_is_silent() -> None:
    run = make_run_config({"env": DI, "algo": "infadp", "actor": "lipsnet-l-env"})
    assert (run.algo_config.reward_scale, run.algo_config.alternate_updates) == (0.1, True)
    assert run.actor_options["init"] == "original"
    mine = make_run_config({"env": DI, "algo": "infadp", "actor": "lipsnet-l-env",
                            "reward_scale": 1.0, "alternate_updates": False,
                            "actor_init": "default"})
    assert (mine.algo_config.reward_scale, mine.algo_config.alternate_updates) == (1.0, False)
    assert mine.to_dict()["infadp"]["reward_scale"] == 1.0  # in config.json
    assert INFADPConfig().reward_scale == 1.0  # a config.json without the field: as before


# -- best-policy selection --------------------------------------------------------------------


def test_best_after_keeps_the_best_evaluation_from_that_fraction_on(tmp_path: Path) -> None:
    """--best-after 0.5 of 400 steps: only the evaluations from step 200 on compete (INFADP
    evaluates after the 8-step iteration that reaches each 100: 104, 208, 312); best/ holds the
    one with the highest return among them (the original: after a fifth)."""
    out = tmp_path / "run"
    assert train_main([*TINY, "--actor", "mlp", "--total-steps", "400", "--eval-every", "100",
                       "--eval-episodes", "2", "--best-after", "0.5", "--actor-lr", "3e-3",
                       "--out", str(out)]) == 0
    with (out / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    steps = [int(r["step"]) for r in rows]
    returns = [float(r["return_mean"]) for r in rows]
    assert steps == [104, 208, 312] and rows[0]["best"] == "0"
    pick = max((1, 2), key=lambda i: returns[i])
    saved = load_file(out / "best" / "policy.pt", POLICY_FORMAT)
    assert saved["step"] == steps[pick]
    assert saved["evaluation"]["return_mean"] == pytest.approx(returns[pick], rel=1e-6)
    with pytest.raises(ValueError, match="best-after"):
        make_run_config({"env": DI, "best_after": 1.5})


# -- the second evaluation protocol -------------------------------------------------------------


def test_extra_start_set_is_scored_beside_the_protocol(tmp_path: Path) -> None:
    """Every level again from U[-1, 1]^2, labelled '@train_space', equal to evaluate_policy
    with those gym.make arguments; the first set keeps its own numbers."""
    out = tmp_path / "run"
    assert train_main([*TINY, "--actor", "mlp", "--total-steps", "1", "--eval-episodes", "0",
                       "--out", str(out)]) == 0
    half = {"init_low": -0.5, "init_high": 0.5}
    full = {"init_low": -1.0, "init_high": 1.0}
    protocol = EvalProtocol.from_mapping({"episodes": 3, "obs_noise": [0.0, 0.2],
                                          "env_kwargs": half,
                                          "extra_env_kwargs": {"train_space": full}})
    ev = evaluate_run(out, protocol)
    labels = [label for label, _ in ev.rows]
    assert labels == ["0", "0.2", "0 @train_space", "0.2 @train_space"]
    from agents.runs.evaluate import load_policy

    policy, _ = load_policy(out)
    for label, kwargs, noise in (("0.2", half, 0.2), ("0.2 @train_space", full, 0.2)):
        want = evaluate_policy(policy, DI, episodes=3, obs_noise=noise, seed=protocol.seed,
                               make_kwargs=kwargs)
        assert ev.payload["results"][label]["returns"] == want.returns
    assert ev.payload["extra_env_kwargs"] == {"train_space": full}
    with pytest.raises(ValueError, match="extra-env-kwargs"):
        EvalProtocol(extra_env_kwargs={"bad name": full})


def test_a_sweep_point_reports_both_protocols_and_its_best_policy(tmp_path: Path) -> None:
    from agents import sweep
    from agents.analysis.report import load_sweep
    from agents.sweep.point import run_point, task_of
    from agents.utils import tomllib

    spec = tomllib.loads(f"""
name = "switches"
[grid]
seed = [0]
[train]
env = "{DI}"
algo = "infadp"
total_steps = 200
eval_every = 100
eval_episodes = 2
learning_starts = 16
batch_size = 8
actor_hidden = [8]
critic_hidden = [8]
[eval]
episodes = 2
obs_noise = [0.1]
env_kwargs = {{ init_low = -0.5, init_high = 0.5 }}
extra_env_kwargs = {{ train_space = {{ init_low = -1.0, init_high = 1.0 }} }}
""")
    s = sweep.expand(spec)
    (tmp_path / "sweep.json").write_text(json.dumps(s.to_dict()))
    assert run_point(task_of(s.points[0], tmp_path, s.resources))["state"] == "done"
    data = load_sweep(tmp_path)
    assert not data.missing
    assert data.rows == ["mlp", "mlp (best)"]
    assert data.noise[DI] == ["0.1", "0.1 @train_space"]
    result = json.loads((tmp_path / s.points[0].name / "sweep_eval.json").read_text())
    with (tmp_path / s.points[0].name / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    best = max(rows, key=lambda r: float(r["return_mean"]))
    assert result["best"]["step"] == int(best["step"])  # --best-after 0: every evaluation


# -- statistics -------------------------------------------------------------------------------


def test_permutation_p_value_by_hand_and_against_scipy() -> None:
    """3 against 3, x above every y: the observed split is the most extreme of C(6, 3) = 20,
    p = 1/20. [1, 3] against [0, 2]: of the 6 splits, mean differences -2, -1, 0, 0, 1, 2, and
    two are >= the observed 1: p = 1/3."""
    assert stats.permutation_p_value([3, 4, 5], [0, 1, 2]) == pytest.approx(0.05)
    assert stats.permutation_p_value([3, 4, 5], [0, 1, 2], higher_is_better=False) == 1.0
    assert stats.permutation_p_value([1, 3], [0, 2]) == pytest.approx(1 / 3)
    assert math.isnan(stats.permutation_p_value([1.0], [0.0, 2.0]))  # one score: no test
    assert stats.permutation_p_value([0.1, 0.2], [0.3, 0.4],
                                     higher_is_better=False) == pytest.approx(1 / 6)
    from scipy.stats import permutation_test

    rng = np.random.default_rng(1)
    x, y = rng.normal(0.5, 1, 6), rng.normal(0, 1, 7)
    want = permutation_test((x, y), lambda u, v, axis: np.mean(u, axis) - np.mean(v, axis),
                            vectorized=True, alternative="greater", n_resamples=10**6).pvalue
    assert stats.permutation_p_value(x, y) == pytest.approx(want)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_below_five_scores_the_bootstrap_interval_is_the_range(n: int) -> None:
    """What summarize labels 'range' is what the bootstrap of the IQM gives there."""
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = rng.normal(size=n)
        _, low, high = stats.iqm_ci(x)
        assert (low, high) == pytest.approx((x.min(), x.max()))
        s = stats.summarize(x)
        assert s.interval == "range" and (s.ci_low, s.ci_high) == (x.min(), x.max())
    five = stats.summarize(rng.normal(size=5))
    assert five.interval == "95 % CI"
