"""Training speed of agents.TD3 against Stable-Baselines3's TD3, measured in the same run.

    python benchmarks/td3_speed.py [--env SmoothGym/DoubleIntegrator-v0] [--steps 5000]
                                   [--rounds 3]

Same env, same sizes: [64, 64] ReLU actor and critics, batch 100, 50 env steps then 50 updates
per iteration (SB3: train_freq=50, gradient_steps=50), policy delay 2, target noise 0.2 / 0.5,
exploration noise 0.1, Adam 1e-3, buffer 1e6, one torch thread for both. Each agent first takes
1000 warm-up steps (random actions, no updates: SB3 learning_starts=1000, ours
random_steps=learning_starts=1000), then ``--steps`` timed env steps with updates. Rounds are
interleaved (SB3, ours-MLP, ours-LipsNet-L, SB3, ...) so that load on a shared machine hits all
of them alike; the table reports each agent's median env steps per second, both per wall-clock
second and per CPU second of the process (``time.process_time``: with one thread this is the
work done, insensitive to other processes on a shared machine), and the ratios to SB3's.
Our env stack also carries RecordActionFluctuation, which SB3's does not.

Stable-Baselines3 is an optional benchmark dependency: ``pip install 'smoothgym[bench]'``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents import TD3, TD3Config, make_env  # noqa: E402

WARMUP = 1000


def _timed(fn: Callable[[], object], steps: int) -> tuple[float, float]:
    """(steps per wall-clock second, steps per CPU second of this process)."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return steps / (time.perf_counter() - w0), steps / (time.process_time() - c0)


def sb3_runner(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    import gymnasium as gym
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

    import smoothgym  # noqa: F401

    env = gym.make(env_id)
    n = env.action_space.shape[0]
    model = SB3TD3(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=WARMUP,
        batch_size=100, tau=0.005, gamma=0.99, train_freq=50, gradient_steps=50,
        action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)), policy_delay=2,
        target_policy_noise=0.2, target_noise_clip=0.5,
        policy_kwargs={"net_arch": [64, 64]}, seed=seed, device="cpu", verbose=0)
    model.learn(WARMUP)
    return _timed(lambda: model.learn(steps, reset_num_timesteps=False), steps)


def ours_runner(actor: str) -> Callable[[str, int, int], tuple[float, float]]:
    def run(env_id: str, steps: int, seed: int) -> tuple[float, float]:
        cfg = TD3Config(random_steps=WARMUP, learning_starts=WARMUP)
        agent = TD3(make_env(env_id), actor, {"hidden_sizes": (64, 64)}, cfg, seed=seed)
        agent.learn(WARMUP)
        return _timed(lambda: agent.learn(WARMUP + steps), steps)

    return run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="SmoothGym/DoubleIntegrator-v0")
    p.add_argument("--steps", type=int, default=5000, help="timed env steps per round")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        import stable_baselines3
    except ImportError:
        print("Stable-Baselines3 is not installed: pip install 'smoothgym[bench]'")
        return 2

    agents: dict[str, Callable[[str, int, int], tuple[float, float]]] = {
        f"SB3 {stable_baselines3.__version__} TD3 (MLP)": sb3_runner,
        "agents.TD3 (MLP)": ours_runner("mlp"),
        "agents.TD3 (LipsNet-L)": ours_runner("lipsnet-l"),
    }
    wall: dict[str, list[float]] = {name: [] for name in agents}
    cpu: dict[str, list[float]] = {name: [] for name in agents}
    for r in range(args.rounds):
        for name, run in agents.items():
            w, c = run(args.env, args.steps, r)
            wall[name].append(w)
            cpu[name].append(c)
            print(f"round {r + 1}/{args.rounds}  {name:<28} {w:8.1f} steps/s wall, "
                  f"{c:8.1f} steps/CPU-s", flush=True)
    sb3 = next(iter(agents))
    base_w, base_c = statistics.median(wall[sb3]), statistics.median(cpu[sb3])
    print(f"\n{args.env}: {args.steps} timed env steps x {args.rounds} rounds, "
          f"torch {torch.__version__}, 1 thread; medians over rounds")
    print(f"| {'agent':<28} | steps/s (wall) | ratio | steps/CPU-s | ratio |")
    print(f"|{'-' * 30}|{'-' * 16}|{'-' * 7}|{'-' * 13}|{'-' * 7}|")
    for name in agents:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        print(f"| {name:<28} | {w:14.1f} | {w / base_w:5.2f} | {c:11.1f} | {c / base_c:5.2f} |")
    ratio_w = statistics.median(wall["agents.TD3 (MLP)"]) / base_w
    ratio_c = statistics.median(cpu["agents.TD3 (MLP)"]) / base_c
    print(f"\nMLP actor vs SB3: {ratio_w:.2f}x (wall), {ratio_c:.2f}x (CPU time); target >= 2x: "
          f"{'PASS' if min(ratio_w, ratio_c) >= 2 else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
