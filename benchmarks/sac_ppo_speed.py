"""Training speed of agents.SAC and agents.PPO against Stable-Baselines3's, in one run.

    python benchmarks/sac_ppo_speed.py [--env SmoothGym/DoubleIntegrator-v0]
                                       [--sac-steps 3000] [--ppo-steps 20480] [--rounds 3]

The same settings on both sides. SAC: [64, 64] ReLU actor, log-std and critics (SB3: one
[64, 64] actor trunk with mean and log-std heads), batch 256, one update per env step, Adam
3e-4, buffer 1e6, temperature auto-tuned from 1.0; each agent first takes 1000 random warm-up
steps (no updates), then ``--sac-steps`` timed steps. Our SAC's log-std is its own [64, 64]
network (its mean is the pluggable actor, whose trunk it cannot share as SB3's head does): about
twice SB3's actor arithmetic per update. The row "state-independent std"
(``log_std_hidden_sizes=()``) measures what that network costs. PPO: one env, 2048 steps per
rollout, minibatches of 64 (32 per epoch), 10 epochs, Adam 3e-4 constant, gamma 0.99, lambda 0.95,
clip 0.2, no value clipping, no entropy bonus, gradient norm 0.5, no observation or reward
normalisation (SB3's defaults); [64, 64] actor (ours ReLU with a tanh output, SB3's tanh)
and tanh value network; ``--ppo-steps`` timed steps. Our PPO on 8 native sub-envs (256 steps
each per rollout: the same 2048-step rollouts) is reported as well.

Rounds are interleaved (SB3 SAC, ours, SB3 PPO, ours, ours x8, SB3 SAC, ...) so that load on a
shared machine hits all alike; the table gives each agent's median env steps per CPU second of
the process (``time.process_time``, one torch thread: the work done) and per wall-clock second,
and the CPU ratio to SB3's. Our env stack carries RecordActionFluctuation, SB3's does not.
Stable-Baselines3 is an optional benchmark dependency: ``pip install 'smoothgym[bench]'``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import torch

from agents.algorithms.envs import make_env, make_vec_env
from agents.algorithms.ppo import PPO, PPOConfig
from agents.algorithms.sac import SAC, SACConfig

WARMUP = 1000


def _timed(fn: Callable[[], object], steps: int) -> tuple[float, float]:
    """(steps per wall-clock second, steps per CPU second of this process)."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return steps / (time.perf_counter() - w0), steps / (time.process_time() - c0)


def sb3_sac(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC

    import smoothgym  # noqa: F401

    model = SB3SAC("MlpPolicy", gym.make(env_id), learning_rate=3e-4, buffer_size=1_000_000,
                   learning_starts=WARMUP, batch_size=256, train_freq=1, gradient_steps=1,
                   policy_kwargs={"net_arch": [64, 64]}, seed=seed, device="cpu", verbose=0)
    model.learn(WARMUP)
    return _timed(lambda: model.learn(steps, reset_num_timesteps=False), steps)


def ours_sac(log_std_hidden_sizes: tuple[int, ...]) -> Callable[[str, int, int],
                                                                  tuple[float, float]]:
    def run(env_id: str, steps: int, seed: int) -> tuple[float, float]:
        cfg = SACConfig(random_steps=WARMUP, learning_starts=WARMUP,
                        log_std_hidden_sizes=log_std_hidden_sizes)
        agent = SAC(make_env(env_id), "mlp", {"hidden_sizes": (64, 64)}, cfg, seed=seed)
        agent.learn(WARMUP)
        return _timed(lambda: agent.learn(WARMUP + steps), steps)

    return run


def sb3_ppo(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    import gymnasium as gym
    from stable_baselines3 import PPO as SB3PPO

    import smoothgym  # noqa: F401

    model = SB3PPO("MlpPolicy", gym.make(env_id), learning_rate=3e-4, n_steps=2048,
                   batch_size=64, n_epochs=10, policy_kwargs={"net_arch": [64, 64]},
                   seed=seed, device="cpu", verbose=0)
    return _timed(lambda: model.learn(steps), steps)


def ours_ppo(num_envs: int) -> Callable[[str, int, int], tuple[float, float]]:
    def run(env_id: str, steps: int, seed: int) -> tuple[float, float]:
        cfg = PPOConfig(num_envs=num_envs, num_steps=2048 // num_envs, num_minibatches=32,
                        lr_schedule="constant", clip_vloss=False, normalize_obs=False,
                        normalize_reward=False)
        agent = PPO(make_vec_env(env_id, num_envs), "mlp", {"hidden_sizes": (64, 64)}, cfg,
                    seed=seed)
        return _timed(lambda: agent.learn(steps), steps)

    return run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="SmoothGym/DoubleIntegrator-v0")
    p.add_argument("--sac-steps", type=int, default=3000)
    p.add_argument("--ppo-steps", type=int, default=20480)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        import stable_baselines3
    except ImportError:
        print("Stable-Baselines3 is not installed: pip install 'smoothgym[bench]'")
        return 2
    v = stable_baselines3.__version__
    agents = {f"SB3 {v} SAC": (sb3_sac, args.sac_steps),
              "agents SAC": (ours_sac((64, 64)), args.sac_steps),
              "agents SAC, state-independent std": (ours_sac(()), args.sac_steps),
              f"SB3 {v} PPO": (sb3_ppo, args.ppo_steps),
              "agents PPO": (ours_ppo(1), args.ppo_steps),
              "agents PPO, 8 native sub-envs": (ours_ppo(8), args.ppo_steps)}
    wall: dict[str, list[float]] = {name: [] for name in agents}
    cpu: dict[str, list[float]] = {name: [] for name in agents}
    for r in range(args.rounds):
        for name, (run, steps) in agents.items():
            w, c = run(args.env, steps, r)
            wall[name].append(w)
            cpu[name].append(c)
            print(f"round {r + 1}/{args.rounds}  {name:<34} {w:8.1f} steps/s wall, "
                  f"{c:8.1f} steps/CPU-s", flush=True)
    print(f"\n{args.env}: SAC {args.sac_steps}, PPO {args.ppo_steps} timed env steps x "
          f"{args.rounds} rounds, torch {torch.__version__}, 1 thread; medians over rounds")
    print(f"| {'agent':<34} | steps/s (wall) | steps/CPU-s | vs SB3 (CPU) |")
    print(f"|{'-' * 36}|{'-' * 16}|{'-' * 13}|{'-' * 14}|")
    med = {name: statistics.median(cpu[name]) for name in agents}
    base = {name: med[f"SB3 {v} {'SAC' if 'SAC' in name else 'PPO'}"] for name in agents}
    for name in agents:
        print(f"| {name:<34} | {statistics.median(wall[name]):14.1f} | {med[name]:11.1f} | "
              f"{med[name] / base[name]:12.2f} |")
    sac, ppo = med["agents SAC"] / base["agents SAC"], med["agents PPO"] / base["agents PPO"]
    print(f"\nCPU time: agents SAC {sac:.2f}x SB3's (bar >= 1.5: "
          f"{'PASS' if sac >= 1.5 else 'FAIL'}), agents PPO {ppo:.2f}x SB3's (bar >= 1.2: "
          f"{'PASS' if ppo >= 1.2 else 'FAIL'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
