"""INFADP and SPIL roll the model once per update for both steps: the result must equal a value
step and a policy step that each roll the model themselves (the policy step reading V' after
the value step's soft update)."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from agents.envs import make_env
from agents.infadp import INFADP, INFADPConfig
from agents.model_based import ModelBasedAgent
from agents.spil import SPIL, SPILConfig

SMALL = dict(buffer_size=500, learning_starts=16, batch_size=8, prediction_steps=3,
             critic_hidden_sizes=(8, 8))


def infadp() -> INFADP:
    return INFADP(make_env("SmoothGym/DoubleIntegrator-v0", 0.1), "mlp",
                  config=INFADPConfig(**SMALL), seed=4)  # type: ignore[arg-type]


def spil() -> SPIL:
    return SPIL(make_env("SmoothGym/VehicleSine-v0", 0.002), "mlp", {"hidden_sizes": [8]},
                SPILConfig(**SMALL), seed=5)  # type: ignore[arg-type]


def infadp_steps(agent: INFADP, obs: torch.Tensor, state: torch.Tensor) -> None:
    agent.critic_step(agent.value_loss(obs, state)[0])
    agent.actor_step(agent.policy_loss(obs, state))


def spil_steps(agent: SPIL, obs: torch.Tensor, state: torch.Tensor) -> None:
    loss_v, _, agent.p_hat = agent.value_loss_and_safety(obs, state)
    agent.critic_step(loss_v)
    w_r, w_c = agent.multiplier.update(agent.p_hat)
    agent.actor_step(agent.policy_loss(obs, state, w_r, w_c))


@pytest.mark.parametrize(("make", "steps"), [(infadp, infadp_steps), (spil, spil_steps)],
                         ids=["infadp", "spil"])
def test_update_equals_the_two_steps_with_their_own_rollouts(
        make: Callable[[], ModelBasedAgent], steps: Callable[..., None]) -> None:
    fused, manual = make(), make()
    fused.collect(32)
    manual.collect(32)
    for _ in range(3):
        fused.update(1)
        obs, state = manual.buffer.sample(manual.config.batch_size, manual.gen)
        steps(manual, obs, state)
    if isinstance(fused, SPIL):
        assert fused.multiplier.state_dict() == manual.multiplier.state_dict()
    flat = torch.nn.utils.parameters_to_vector
    for net in ("actor", "value", "value_target"):
        assert torch.equal(flat(getattr(fused, net).parameters()),
                           flat(getattr(manual, net).parameters())), net
