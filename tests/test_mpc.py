"""MPC: the solver against a grid search, tracking with the constraint, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import smoothgym  # noqa: F401
from agents.algorithms.mpc import MPC, MPCConfig
from smoothgym.dynamics.models import DoubleIntegratorModel, VehicleTrackingModel


def test_two_step_solution_matches_a_grid_search() -> None:
    model = VehicleTrackingModel("sine", preview=0)
    mpc = MPC(model, MPCConfig(horizon=2, iterations=100))
    x = torch.tensor([[0.4, 0.1, 0.05, -0.02, 3.0]], dtype=torch.float64)
    z = mpc.solve(x, torch.zeros(1, 2, dtype=torch.float64), 100)
    # the cost of every plan on a 241 x 241 grid of z, written out (one batch)
    grid = torch.linspace(-3.0, 3.0, 241, dtype=torch.float64)
    zz = torch.cartesian_prod(grid, grid)
    total = torch.zeros(len(zz), dtype=torch.float64)
    state = x.expand(len(zz), -1)
    with torch.no_grad():
        for k in range(2):
            out = model.step(state, (0.4 * torch.tanh(zz[:, k])).unsqueeze(1))
            state = out.next_state
            total = total - out.reward + mpc.config.constraint_weight * torch.relu(
                model.constraint(state)).square()
    assert mpc.last_cost <= float(total.min()) + 1e-7
    assert float(mpc.cost(x, z)) == pytest.approx(mpc.last_cost)


def test_tracks_the_sine_inside_the_constraint() -> None:
    env = gym.make("SmoothGym/VehicleSine-v0", init_errors=(0.0, 0.0, 0.0, 0.0))
    model = VehicleTrackingModel("sine", preview=10)
    mpc = MPC(model, MPCConfig(iterations=15))
    obs, info = env.reset(seed=1)
    for _ in range(15):
        a = mpc.act(model.state_from_env(obs, info))
        assert a.shape == (1,) and abs(a[0]) <= 0.4
        obs, _, terminated, _, info = env.step(a.astype(np.float32))
        assert abs(obs[0]) < 0.1 and not terminated


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="horizon"):
        MPCConfig(horizon=0)
    with pytest.raises(ValueError, match="constraint_weight"):
        MPCConfig(constraint_weight=-1.0)
    with pytest.raises(ValueError, match="constraint"):
        MPC(DoubleIntegratorModel())
    with pytest.raises(TypeError, match="MPCConfig"):
        MPC(VehicleTrackingModel(), config={"horizon": 3})  # type: ignore[arg-type]
