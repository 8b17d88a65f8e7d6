"""Training speed of agents.TD3 against a lean CleanRL-style TD3 and SB3's TD3, in one run.

    python benchmarks/td3_speed.py [--env SmoothGym/DoubleIntegrator-v0] [--steps 5000]
                                   [--rounds 3]

The CleanRL-style TD3 is written below (``cleanrl_runner``): the update of CleanRL's
``td3_continuous_action.py`` (two ``nn.Linear`` critics, ``qf_loss.backward()``,
``actor_loss.backward()``, ``torch.optim.Adam`` with its defaults, a Polyak loop over the
parameters) on a pre-allocated numpy replay buffer, on our env stack (``agents.make_env`` +
``RescaleAction(-1, 1)``), so only the training loop differs.

Same env, same sizes: [64, 64] ReLU actor and critics, batch 100, 50 env steps then 50
updates per iteration (SB3: train_freq=50, gradient_steps=50), policy delay 2, target noise
0.2 / 0.5, exploration noise 0.1, Adam 1e-3, buffer 1e6, one torch thread for all. Each agent
first takes 1000 warm-up steps (random actions, no updates), then ``--steps`` timed env steps
with updates. Rounds are interleaved (SB3, CleanRL-style, ours-MLP, ours-LipsNet-L, SB3, ...)
so that load on a shared machine hits all of them alike; the table reports each agent's median
env steps per second, per wall-clock second and per CPU second of the process
(``time.process_time``: with one thread this is the work done, insensitive to other processes
on a shared machine), and the CPU-time ratios to SB3's and to the CleanRL-style loop. Our env
stack (also the CleanRL-style loop's) carries RecordActionFluctuation, which SB3's does not.

Stable-Baselines3 is an optional benchmark dependency: ``pip install 'smoothgym[bench]'``.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from agents import TD3, TD3Config, make_env

ROOT = Path(__file__).resolve().parents[1]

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


def cleanrl_runner(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    """CleanRL's TD3 update (td3_continuous_action.py), trained 50 steps / 50 updates."""
    from torch import nn

    from agents.algorithms.envs import normalised_actions

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    env = normalised_actions(make_env(env_id))
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def mlp(n_in: int, n_out: int, tanh: bool) -> nn.Module:
        layers = [nn.Linear(n_in, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(),
                  nn.Linear(64, n_out)]
        return nn.Sequential(*layers, nn.Tanh()) if tanh else nn.Sequential(*layers)

    class QNetwork(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = mlp(obs_dim + act_dim, 1, False)

        def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
            return self.net(torch.cat([x, a], 1))

    actor, qf1, qf2 = mlp(obs_dim, act_dim, True), QNetwork(), QNetwork()
    target_actor, qf1_target, qf2_target = (copy.deepcopy(m) for m in (actor, qf1, qf2))
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=1e-3)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=1e-3)
    cap = 1_000_000
    b_obs = np.zeros((cap, obs_dim), np.float32)
    b_next = np.zeros((cap, obs_dim), np.float32)
    b_act = np.zeros((cap, act_dim), np.float32)
    b_rew = np.zeros((cap, 1), np.float32)
    b_done = np.zeros((cap, 1), np.float32)
    size = 0
    gamma, tau, policy_noise, noise_clip, batch = 0.99, 0.005, 0.2, 0.5, 100
    n_updates = 0

    def train(n: int) -> None:
        nonlocal n_updates
        for _ in range(n):
            idx = rng.integers(0, size, batch)
            obs_b, next_b = torch.as_tensor(b_obs[idx]), torch.as_tensor(b_next[idx])
            act_b, rew_b = torch.as_tensor(b_act[idx]), torch.as_tensor(b_rew[idx])
            done_b = torch.as_tensor(b_done[idx])
            with torch.no_grad():
                clipped_noise = (torch.randn_like(act_b) * policy_noise).clamp(
                    -noise_clip, noise_clip)
                next_actions = (target_actor(next_b) + clipped_noise).clamp(-1.0, 1.0)
                min_next = torch.min(qf1_target(next_b, next_actions),
                                     qf2_target(next_b, next_actions))
                next_q_value = rew_b + (1 - done_b) * gamma * min_next
            qf1_a_values, qf2_a_values = qf1(obs_b, act_b), qf2(obs_b, act_b)
            qf_loss = (nn.functional.mse_loss(qf1_a_values, next_q_value)
                       + nn.functional.mse_loss(qf2_a_values, next_q_value))
            q_optimizer.zero_grad()
            qf_loss.backward()
            q_optimizer.step()
            n_updates += 1
            if n_updates % 2 == 0:
                actor_loss = -qf1(obs_b, actor(obs_b)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                for net, target in ((actor, target_actor), (qf1, qf1_target),
                                    (qf2, qf2_target)):
                    for param, target_param in zip(net.parameters(), target.parameters(),
                                                   strict=True):
                        target_param.data.copy_(tau * param.data + (1 - tau) * target_param.data)

    obs, _ = env.reset(seed=seed)

    def run(n_steps: int, learn: bool) -> None:
        nonlocal obs, size
        for step in range(n_steps):
            if not learn:
                action = rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
            else:
                with torch.no_grad():
                    action = actor(torch.Tensor(obs).unsqueeze(0))[0].numpy()
                action = np.clip(action + rng.normal(0.0, 0.1, act_dim), -1.0, 1.0
                                 ).astype(np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            i = size % cap
            b_obs[i], b_act[i], b_rew[i], b_done[i], b_next[i] = (
                obs, action, reward, float(terminated), next_obs)
            size = min(size + 1, cap)
            obs = env.reset()[0] if terminated or truncated else next_obs
            if learn and (step + 1) % 50 == 0:
                train(50)

    run(WARMUP, learn=False)
    return _timed(lambda: run(steps, learn=True), steps)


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
        "CleanRL-style TD3 (MLP)": cleanrl_runner,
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
    clean = "CleanRL-style TD3 (MLP)"
    clean_w, clean_c = statistics.median(wall[clean]), statistics.median(cpu[clean])
    print(f"| {'agent':<28} | steps/s (wall) | steps/CPU-s | vs SB3 (CPU) | vs CleanRL (CPU) |")
    print(f"|{'-' * 30}|{'-' * 16}|{'-' * 13}|{'-' * 14}|{'-' * 18}|")
    for name in agents:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        print(f"| {name:<28} | {w:14.1f} | {c:11.1f} | {c / base_c:12.2f} | "
              f"{c / clean_c:16.2f} |")
    del base_w, clean_w
    ours_c = statistics.median(cpu["agents.TD3 (MLP)"])
    clean_c = statistics.median(cpu["CleanRL-style TD3 (MLP)"])
    lips_c = statistics.median(cpu["agents.TD3 (LipsNet-L)"])
    print(f"\nCPU time: agents.TD3 (MLP) {ours_c / clean_c:.2f}x the CleanRL-style TD3 "
          f"(bar >= 1.0: {'PASS' if ours_c >= clean_c else 'FAIL'}), {ours_c / base_c:.2f}x "
          f"SB3's (bar >= 1.5: {'PASS' if ours_c >= 1.5 * base_c else 'FAIL'}); "
          f"agents.TD3 (LipsNet-L) {lips_c / clean_c:.2f}x CleanRL-style, "
          f"{lips_c / base_c:.2f}x SB3")
    return 0


if __name__ == "__main__":
    sys.exit(main())
