"""The SB3 kit's smoothing loss terms: equal to agents.methods' on the same batch for SB3's
TD3, SAC and PPO policies, active in SB3's training (and only through the terms), PPO's next
observations by hand, and a save / load round trip."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed "
                                                "(pip install 'smoothgym[sb3]')")
torch = pytest.importorskip("torch")

import smoothgym  # noqa: E402,F401
from agents.methods import UpdateContext, make_method  # noqa: E402
from smoothgym.integrations.sb3 import (  # noqa: E402
    CAPSLoss,
    L2C2Loss,
    LCPLoss,
    SmoothPPO,
    SmoothSAC,
    SmoothTD3,
)
from smoothgym.integrations.sb3_smoothing import SmoothingRolloutBuffer  # noqa: E402

ENV_ID = "SmoothGym/DoubleIntegrator-v0"
KIT = {"caps": CAPSLoss(lambda_t=0.3, lambda_s=0.7, sigma=0.1),
       "l2c2": L2C2Loss(lambda_min=1e-4, lambda_max=1e-2, critic_gain=2.0),
       "lcp": LCPLoss(lambda_gp=0.05)}
OURS = {"caps": {"lambda_t": 0.3, "lambda_s": 0.7, "sigma": 0.1},
        "l2c2": {"lambda_min": 1e-4, "lambda_max": 1e-2, "critic_gain": 2.0},
        "lcp": {"lambda_gp": 0.05}}


def model(cls, smoothing=(), seed=0, **kw):
    env = gym.make(ENV_ID, max_episode_steps=50)
    extra = ({"n_steps": 64, "batch_size": 32, "n_epochs": 2} if cls is SmoothPPO else
             {"learning_starts": 50, "batch_size": 32, "buffer_size": 1000})
    return cls("MlpPolicy", env, smoothing=list(smoothing), seed=seed, device="cpu",
               policy_kwargs={"net_arch": [16, 16]}, **{**extra, **kw})


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("name", ["caps", "l2c2", "lcp"])
@pytest.mark.parametrize("cls", [SmoothTD3, SmoothSAC, SmoothPPO], ids=["td3", "sac", "ppo"])
def test_kit_terms_equal_ours_on_the_same_batch(cls, name: str) -> None:
    m = model(cls)
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(16, 2, generator=g)
    next_obs = obs + 0.1 * torch.randn(16, 2, generator=g)
    actions = torch.rand(16, 1, generator=g) * 2 - 1
    batch = SimpleNamespace(obs=obs, next_obs=next_obs, actions=actions, prev_obs=obs)
    method = make_method(name, OURS[name])
    for hook, ours in (("actor_term", "actor_loss"), ("critic_term", "critic_loss")):
        kit = getattr(KIT[name], hook)(m._policy_mean, m._critic_values, obs, next_obs, actions,
                                       torch.Generator().manual_seed(7))
        ctx = UpdateContext(m._policy_mean, m._critic_values, batch,
                            m._policy_mean(obs) if ours == "actor_loss" else None,
                            torch.Generator().manual_seed(7))
        want = getattr(method, ours)(ctx)
        if want is None:
            assert kit is None
        else:
            assert kit is not None and want.item() != 0.0
            torch.testing.assert_close(kit, want, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("cls", [SmoothTD3, SmoothSAC, SmoothPPO], ids=["td3", "sac", "ppo"])
def test_terms_change_training_and_zero_terms_do_not(cls) -> None:
    def actor_params(m):
        return [p.detach().clone() for p in m.policy.parameters()]

    plain = model(cls).learn(200)
    zero = model(cls, [CAPSLoss(lambda_t=0.0, lambda_s=0.0), LCPLoss(lambda_gp=0.0)]).learn(200)
    smooth = model(cls, [CAPSLoss(lambda_t=5.0, lambda_s=5.0), LCPLoss(lambda_gp=1.0)]
                   ).learn(200)
    for a, b in zip(actor_params(plain), actor_params(zero), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not torch.equal(a, b) for a, b in
               zip(actor_params(plain), actor_params(smooth), strict=True))


def test_rollout_next_observations_by_hand() -> None:
    """s'_t = s_{t+1} of the same sub-env; s_t where an episode or the rollout ends."""
    space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    act = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    buf = SmoothingRolloutBuffer(4, space, act, device="cpu", n_envs=2)
    starts = np.array([[1, 1], [0, 0], [0, 1], [1, 0]], dtype=np.float32)
    for t in range(4):
        buf.add(np.array([[10.0 * t], [10.0 * t + 1]], np.float32), np.zeros((2, 1)),
                np.zeros(2), starts[t], torch.zeros(2), torch.zeros(2))
    buf.compute_returns_and_advantage(torch.zeros(2), np.zeros(2))
    # env 0: 0 -> 10 -> 20 -> (20: an episode starts at t=3), 30 -> 30 (rollout end)
    # env 1: 1 -> 11 -> (11: start at t=2), 21 -> 31 -> 31
    got = buf.next_observations.reshape(2, 4)  # swap_and_flatten: env-major
    np.testing.assert_array_equal(got, [[10, 20, 20, 30], [11, 11, 31, 31]])


def test_save_and_load_keep_the_terms(tmp_path) -> None:
    m = model(SmoothSAC, [CAPSLoss(sigma=0.05)]).learn(60)
    m.save(tmp_path / "m.zip")
    loaded = SmoothSAC.load(tmp_path / "m.zip", env=gym.make(ENV_ID, max_episode_steps=50))
    assert loaded.smoothing == [CAPSLoss(sigma=0.05)]
    loaded.learn(60)  # the hooks are installed again


def test_bad_terms_are_refused() -> None:
    with pytest.raises(TypeError, match="SmoothingLoss"):
        model(SmoothTD3, ["caps"])
    with pytest.raises(ValueError, match="sigma"):
        CAPSLoss(sigma=-1.0)
