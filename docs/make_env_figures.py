"""Render the frames shown on the environment pages (``docs/figures/*.png``).

Run: ``python docs/make_env_figures.py`` (needs ``imageio``). Each env is driven by a simple
hand-written feedback law for a few steps so that the frame shows a typical situation.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import smoothgym  # noqa: F401

OUT = Path(__file__).parent / "figures"


def lane_keeping(obs: np.ndarray) -> np.ndarray:
    return np.array([-0.3 * obs[0] - 0.8 * obs[1] - 0.02 * obs[-1]], np.float32)


def main() -> None:
    OUT.mkdir(exist_ok=True)
    env = gym.make("SmoothGym/DoubleIntegrator-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0, options={"state": [-1.5, 0.5]})
    for _ in range(8):
        obs, *_ = env.step(np.array([-(1.1776 * obs[0] + 1.6861 * obs[1])], np.float32))
    iio.imwrite(OUT / "double_integrator.png", env.render())
    for env_id, name, t0 in [("SmoothGym/VehicleSine-v0", "vehicle_sine", 0.5),
                             ("SmoothGym/VehicleDoubleLine-v0", "vehicle_double_line", 4.0)]:
        env = gym.make(env_id, render_mode="rgb_array")
        obs, _ = env.reset(seed=0, options={"t0": t0, "state": [0.4, 0.1, 0.0, 0.0]})
        for _ in range(20):
            obs, *_ = env.step(lane_keeping(obs))
        iio.imwrite(OUT / f"{name}.png", env.render())
    print(f"wrote frames to {OUT}")


if __name__ == "__main__":
    main()
