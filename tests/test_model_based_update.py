"""INFADP and SPIL roll the model once per update for both steps: the result must equal a value
step and a policy step that each roll the model themselves (the policy step reading V' after
the value step's soft update). The reference is benchmarks/model_based_update.py's baseline,
so the benchmark times the update this test checks against."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.model_based import ModelBasedAgent
from agents.algorithms.spil import SPIL, SPILConfig

SMALL = dict(buffer_size=500, learning_starts=16, batch_size=8, prediction_steps=3,
             critic_hidden_sizes=(8, 8))


def infadp() -> INFADP:
    return INFADP(make_env("SmoothGym/DoubleIntegrator-v0", 0.1), "mlp",
                  config=INFADPConfig(**SMALL), seed=4)  # type: ignore[arg-type]


def spil() -> SPIL:
    return SPIL(make_env("SmoothGym/VehicleSine-v0", 0.002), "mlp", {"hidden_sizes": [8]},
                SPILConfig(**SMALL), seed=5)  # type: ignore[arg-type]


@pytest.fixture
def two_rollout_update(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    return importlib.import_module("model_based_update").two_rollout_update


@pytest.mark.parametrize("make", [infadp, spil], ids=["infadp", "spil"])
def test_update_equals_the_two_steps_with_their_own_rollouts(
        make: Callable[[], ModelBasedAgent], two_rollout_update: Any) -> None:
    fused, manual = make(), make()
    fused.collect(32)
    manual.collect(32)
    for _ in range(3):
        fused.update(1)
        two_rollout_update(manual, 1)
    if isinstance(fused, SPIL):
        assert fused.multiplier.state_dict() == manual.multiplier.state_dict()
    flat = torch.nn.utils.parameters_to_vector
    for net in ("actor", "value", "value_target"):
        assert torch.equal(flat(getattr(fused, net).parameters()),
                           flat(getattr(manual, net).parameters())), net
