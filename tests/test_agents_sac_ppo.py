"""SAC and PPO: their formulas against torch.distributions and hand computations, determinism,
exact continuation from a state dict, and every (algorithm, method) pair on a tiny run."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from agents.algorithms.envs import make_env, make_vec_env
from agents.algorithms.on_policy import gae
from agents.algorithms.ppo import PPO, PPOConfig, gaussian_log_prob
from agents.algorithms.sac import SAC, SACConfig, squashed_sample
from agents.methods import make_methods, method_class, method_names
from agents.networks.normalizer import ObservationNormalizer
from agents.runs import make_run_config

ENV = "SmoothGym/DoubleIntegrator-v0"


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_squashed_log_prob_is_the_tanh_gaussian_density(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    mean = torch.rand((5, 3), generator=g, dtype=torch.float64) * 1.8 - 0.9
    log_std = torch.rand((5, 3), generator=g, dtype=torch.float64) * 2 - 1.5
    eps = torch.randn((5, 3), generator=g, dtype=torch.float64)
    a, logp = squashed_sample(mean, log_std, eps)
    mu = torch.atanh(mean)
    dist = TransformedDistribution(Normal(mu, log_std.exp()), [TanhTransform()])
    torch.testing.assert_close(a, torch.tanh(mu + log_std.exp() * eps))
    torch.testing.assert_close(logp[:, 0], dist.log_prob(a).sum(-1), rtol=1e-6, atol=1e-6)


def test_gaussian_log_prob_is_normal_log_prob() -> None:
    g = torch.Generator().manual_seed(0)
    a, m = torch.randn((4, 2), generator=g), torch.randn((4, 2), generator=g)
    log_std = torch.tensor([0.3, -0.7])
    torch.testing.assert_close(gaussian_log_prob(a, m, log_std),
                               Normal(m, log_std.exp()).log_prob(a).sum(-1))


def test_gae_by_hand() -> None:
    """Two sub-envs, three steps: env 0 truncated at t=1 (bootstraps from V(s'_1)), env 1
    terminated at t=0 (no bootstrap)."""
    gamma, lam = 0.9, 0.5
    r = torch.tensor([[1.0, 2.0], [1.0, 0.0], [0.5, 1.0]])
    v = torch.tensor([[0.2, 0.4], [0.3, 0.1], [0.6, 0.2]])
    nv = torch.tensor([[0.3, 9.0], [0.7, 0.2], [0.4, 0.8]])  # V of the true next obs
    term = torch.tensor([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    done = torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    adv, ret = gae(r, v, nv, term, done, gamma, lam)
    d = r + gamma * (1 - term) * nv - v  # deltas
    want = torch.zeros(3, 2)
    want[2] = d[2]
    want[1, 0] = d[1, 0]  # episode end: the recursion stops
    want[1, 1] = d[1, 1] + gamma * lam * want[2, 1]
    want[0, 0] = d[0, 0] + gamma * lam * want[1, 0]
    want[0, 1] = d[0, 1]  # terminated: no bootstrap and no recursion
    assert d[0, 1] == pytest.approx(2.0 - 0.4)
    torch.testing.assert_close(adv, want)
    torch.testing.assert_close(ret, want + v)


def test_observation_normalizer_matches_the_whole_history() -> None:
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, (n, 2)) for n in (5, 17, 1, 40)]
    norm = ObservationNormalizer(2)
    for part in parts:
        norm.update(torch.as_tensor(part))
    allx = np.concatenate(parts)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-5)
    out = norm(torch.tensor([[3.0, 100.0]]))
    assert out[0, 1] == 10.0  # clipped


def _sac(seed: int = 0) -> SAC:
    cfg = SACConfig(buffer_size=500, learning_starts=50, random_steps=50, batch_size=16,
                    critic_hidden_sizes=(8,), log_std_hidden_sizes=(8,))
    return SAC(make_env(ENV), "mlp", {"hidden_sizes": (8,)}, cfg, seed=seed,
               methods=make_methods(["caps"]))


def _ppo(seed: int = 0) -> PPO:
    cfg = PPOConfig(num_envs=2, num_steps=20, num_minibatches=4, update_epochs=2,
                    critic_hidden_sizes=(8,))
    return PPO(make_vec_env(ENV, 2, 0.1), "mlp", {"hidden_sizes": (8,)}, cfg, seed=seed,
               methods=make_methods(["l2c2"]))


def _weights(agent) -> list[torch.Tensor]:
    nets = [agent.actor, agent.log_std] if isinstance(agent, SAC) else [agent.actor,
                                                                        agent.value]
    out = [p.detach().clone() for n in nets for p in
           (n.parameters() if isinstance(n, torch.nn.Module) else [n])]
    if isinstance(agent, PPO):
        out += [agent.log_std.detach().clone(), agent.obs_normalizer.mean.clone()]
    return out


@pytest.mark.parametrize("make", [_sac, _ppo], ids=["sac", "ppo"])
def test_same_seed_same_run_and_state_dict_continues_exactly(make) -> None:
    total = 160
    a = make().learn(total)
    b = make().learn(total, lambda agent, _: agent.global_step < 80)  # the same lr horizon
    assert b.global_step == 80
    state = b.state_dict()
    c = make(seed=0)
    c.load_state_dict(state)
    c.learn(total)
    assert a.global_step == c.global_step
    for x, y in zip(_weights(a), _weights(c), strict=True):
        assert torch.equal(x, y)
    d = make(seed=1).learn(total)
    assert any(not torch.equal(x, y) for x, y in zip(_weights(a), _weights(d), strict=True))


def test_sac_checkpoint_with_the_temperature_s_own_optimizer_continues_exactly() -> None:
    """A checkpoint of the earlier layout (the temperature's Adam apart, ``alpha_opt``) loads
    and continues as today's: its group and moments move into the actor's optimizer."""
    total = 160
    a = _sac().learn(total)
    b = _sac().learn(total, lambda agent, _: agent.global_step < 80)
    state = b.state_dict()
    groups = state["actor_opt"]["param_groups"]
    (alpha_id,) = groups[-1]["params"]
    assert torch.equal(b.actor_opt.param_groups[-1]["params"][0], b.log_alpha)
    old = {**state, "actor_opt": {
        "state": {k: v for k, v in state["actor_opt"]["state"].items() if k != alpha_id},
        "param_groups": groups[:-1]},
        "alpha_opt": {"state": {0: state["actor_opt"]["state"][alpha_id]},
                      "param_groups": [{**groups[-1], "params": [0]}]}}
    c = _sac()
    c.load_state_dict(old)
    c.learn(total)
    for x, y in zip(_weights(a), _weights(c), strict=True):
        assert torch.equal(x, y)
    assert a.alpha == c.alpha != 1.0


def test_sac_temperature_moves_toward_the_target_entropy() -> None:
    """With a target entropy far above the policy's, alpha grows; far below, it shrinks."""
    for target, grows in ((10.0, True), (-10.0, False)):
        cfg = SACConfig(buffer_size=300, learning_starts=50, random_steps=50, batch_size=16,
                        target_entropy=target, alpha_lr=1e-2, critic_hidden_sizes=(8,))
        agent = SAC(make_env(ENV), "mlp", {"hidden_sizes": (8,)}, cfg).learn(150)
        assert (agent.alpha > 1.0) == grows


def test_ppo_first_epoch_starts_from_ratio_one() -> None:
    """The policy that collected a rollout is the one its update starts from: the first
    minibatch's ratios are exactly 1 (the observation statistics change only after)."""
    agent = _ppo()
    agent.obs_normalizer.update(torch.randn(50, 2) * 3 + 1)  # non-trivial statistics
    rollout, _ = agent.collect(20)
    with torch.no_grad():
        mean = agent.policy_net(rollout.obs)
        logp = gaussian_log_prob(rollout.actions, mean, agent.log_std)
    torch.testing.assert_close(logp, rollout.log_probs)


def test_ppo_native_and_sync_vector_envs_collect_the_same_rollout() -> None:
    cfg = _ppo().config
    native, sync = (PPO(make_vec_env(ENV, 2, native=flag), "mlp", {"hidden_sizes": (8,)}, cfg)
                    for flag in (True, False))
    r1, e1 = native.collect(150)  # crosses no episode end yet: 200-step episodes
    r2, e2 = sync.collect(150)
    torch.testing.assert_close(r1.obs, r2.obs, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(r1.actions, r2.actions)


def test_ppo_rejects_a_next_step_vector_env() -> None:
    envs = gym.make_vec(ENV, 1, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="SAME_STEP"):
        PPO(envs, config=PPOConfig(num_steps=32))


#: the package's own methods (not those other test modules register)
SHIPPED = [name for name in method_names()
           if method_class(name).__module__.startswith("agents.methods.")]
SUPPORTED = [(algo, name) for name in SHIPPED for algo in ("sac", "ppo")
             if algo in method_class(name).algorithms]
TINY = {"sac": ["--random-steps", "50", "--learning-starts", "50", "--batch-size", "16",
                "--buffer-size", "500", "--log-std-hidden-sizes", "8"],
        "ppo": ["--num-envs", "2", "--num-steps", "25", "--num-minibatches", "2",
                "--update-epochs", "1"]}
SPEC = {"lipsnet++": "lipsnet++:history=2,hidden_sizes=(8,)",
        "lipsnet-l": "lipsnet-l:hidden_sizes=(8,),k_hidden_sizes=(4,)",
        "lipsnet-g": "lipsnet-g:hidden_sizes=(8,)", "mlp-sn": "mlp-sn:hidden_sizes=(8,)"}


def test_every_method_declares_sac_and_ppo() -> None:
    assert {name for _, name in SUPPORTED} == set(SHIPPED)
    assert len(SUPPORTED) == 2 * len(SHIPPED) and "lcp" in SHIPPED


def train_args(algo: str, method: str, out: Path) -> list[str]:
    return ["--env", ENV, "--algo", algo, "--total-steps", "100", "--checkpoint-every", "50",
            "--eval-episodes", "1", "--actor-hidden", "8", "--critic-hidden", "8",
            "--method", SPEC.get(method, method), *TINY[algo], "--out", str(out),
            "--no-progress", "--no-tensorboard"]


@pytest.mark.parametrize(("algo", "method"), SUPPORTED)
def test_every_supported_pair_trains_evaluates_and_exports(algo: str, method: str,
                                                           tmp_path: Path) -> None:
    """``python -m agents.train --algo ALGO --method M`` end to end, then the evaluation file
    and an export that matches the Python policy."""
    import json

    from agents.runs import export_run
    from agents.train import main

    assert main(train_args(algo, method, tmp_path / "run")) == 0
    evaluation = json.loads((tmp_path / "run" / "evaluation.json").read_text())
    assert evaluation["step"] == 100
    assert all(math.isfinite(r) for v in evaluation["results"].values() for r in v["returns"])
    assert export_run(tmp_path / "run", tmp_path / "p.pt2", "torch", check=3).matches


@pytest.mark.parametrize("algo", ["infadp", "spil"])
def test_unsupported_pairs_fail_before_any_work(algo: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from agents.train import main

    with pytest.raises(ValueError, match=f"--method caps is not supported by --algo {algo}"):
        make_run_config({"env": ENV, "algo": algo, "method": ["caps"]})
    with pytest.raises(SystemExit) as info:
        main(["--env", ENV, "--algo", algo, "--method", "caps", "--out", str(tmp_path / "run"),
              "--no-progress"])
    assert info.value.code == 2
    assert f"--method caps is not supported by --algo {algo}" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_method_that_declares_fewer_algorithms_is_refused_by_the_agents() -> None:
    from dataclasses import dataclass

    from agents.methods import SmoothingMethod

    @dataclass
    class OnlyTD3(SmoothingMethod):
        name = "only-td3"
        algorithms = frozenset({"td3"})

    with pytest.raises(ValueError, match="--method only-td3 is not supported by --algo sac"):
        SAC(make_env(ENV), methods=[OnlyTD3()])
    with pytest.raises(ValueError, match="--method only-td3 is not supported by --algo ppo"):
        PPO(make_vec_env(ENV, 1), config=PPOConfig(num_steps=32), methods=[OnlyTD3()])
