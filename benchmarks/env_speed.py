"""Environment speed, as ratios measured in one run (issue 2).

* single env: time per ``step()`` through ``gym.make`` against Gymnasium's ``Pendulum-v1``
  (also made with ``gym.make``); ratio = ours / Pendulum, target <= 1.0;
* native vector env at 4096 envs: per-env-step throughput against the single env's,
  ratio = (4096 / t_vector_step) / (1 / t_single_step), target >= 100.

Run: ``python benchmarks/env_speed.py [--steps 20000] [--num-envs 4096]``.
The baseline and the env under test are timed in alternation, repeat after repeat, and each
timing is the minimum over the repeats (the least disturbed by other load on the machine);
actions are pre-generated so that only ``step`` is timed.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import smoothgym  # noqa: F401  (registers the envs)

ENV_IDS = ("SmoothGym/DoubleIntegrator-v0", "SmoothGym/VehicleSine-v0",
           "SmoothGym/VehicleDoubleLine-v0")


def single_timer(env_id: str, steps: int) -> Callable[[], float]:
    """A function that runs ``steps`` steps and returns the seconds per ``step()`` (resets are
    excluded from the timing)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    space = env.action_space
    rng = np.random.default_rng(0)
    actions = rng.uniform(space.low, space.high, size=(steps, *space.shape)).astype(space.dtype)

    def run() -> float:
        env.reset(seed=0)
        elapsed = 0.0
        for a in actions:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(a)
            elapsed += time.perf_counter() - t0
            if terminated or truncated:
                env.reset()
        return elapsed / steps

    return run


def vector_timer(env_id: str, num_envs: int, steps: int) -> Callable[[], float]:
    """Seconds per batched ``step()`` of the native vector env (autoresets included)."""
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    space = envs.action_space
    rng = np.random.default_rng(0)
    actions = rng.uniform(space.low, space.high, size=(steps, *space.shape)).astype(space.dtype)

    def run() -> float:
        envs.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            envs.step(a)
        return (time.perf_counter() - t0) / steps

    return run


def interleaved_min(timers: list[Callable[[], float]], repeats: int) -> list[float]:
    """Run the timers in alternation ``repeats`` times; the minimum of each."""
    results: list[list[float]] = [[] for _ in timers]
    for _ in range(repeats):
        for out, timer in zip(results, timers, strict=True):
            out.append(timer())
    return [min(r) for r in results]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="single-env steps per repeat")
    parser.add_argument("--vector-steps", type=int, default=400, help="vector steps per repeat")
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    print(f"baseline: Gymnasium Pendulum-v1 through gym.make; {args.repeats} interleaved repeats\n")
    header = (f"{'env':34s} {'single us/step':>15s} {'vs Pendulum':>12s} "
              f"{'vector us/step':>15s} {'vector speed-up':>16s}")
    print(header)
    print("-" * len(header))
    pendulum = single_timer("Pendulum-v1", args.steps)
    for env_id in ENV_IDS:
        base, single, vector = interleaved_min(
            [pendulum, single_timer(env_id, args.steps),
             vector_timer(env_id, args.num_envs, args.vector_steps)],
            args.repeats,
        )
        speedup = (args.num_envs / vector) / (1.0 / single)
        print(f"{env_id:34s} {single * 1e6:15.2f} {single / base:12.2f} "
              f"{vector * 1e6:15.1f} {speedup:15.0f}x")
    print(f"\ntargets: single/Pendulum <= 1.0; vector speed-up at {args.num_envs} envs >= 100x")


if __name__ == "__main__":
    main()
