"""Learning cross-check: our TD3 against Stable-Baselines3's TD3 with the same settings.

    python benchmarks/td3_crosscheck.py --env SmoothGym/CartpoleSwingup-v0 --steps 300000 \\
        --eval-every 25000 --seed 0 --json docs/results/td3_crosscheck_cartpole_s0.json

Both train with the paper's table 13 (an MLP actor and critics of [64, 64] ReLU, batch 100,
Adam 1e-3, buffer 1e6, 25 000 uniformly random steps, then exploration noise 0.1, 50 env steps
then 50 updates per iteration, policy delay 2, target noise 0.2 clipped at 0.5, tau 0.005,
gamma 0.99). SB3 makes no update before its random steps end (``learning_starts`` is both);
table 13 starts the updates after a 1000-transition warm-up, during the random steps:
``--learning-starts 25000`` gives our TD3 SB3's schedule, so that the two differ in nothing
but their code on the same env (``agents.make_env``: SmoothGym's setup behind the
action-rescaling SB3 also needs), and both are scored every ``--eval-every`` steps by the same
deterministic evaluation (``agents.runs.evaluate.evaluate_policy``, ``--episodes`` episodes
from ``reset(seed=SEED + i)``). A learning curve of our TD3 far below SB3's on the same seed
would point at a defect of ours; two curves alike say the outcome belongs to the settings.

Stable-Baselines3 is an optional benchmark dependency: ``pip install 'smoothgym[bench]'``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents import TD3, TD3Config, evaluate_policy, make_env
from agents.algorithms.envs import normalised_actions
from smoothgym import validation


def _sb3(env_id: str, seed: int) -> Any:
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

    env = normalised_actions(make_env(env_id))
    act_dim = env.action_space.shape[0]
    return SB3TD3(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=25_000,
        batch_size=100, tau=0.005, gamma=0.99, train_freq=50, gradient_steps=50,
        action_noise=NormalActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim)),
        policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5,
        policy_kwargs={"net_arch": [64, 64]}, seed=seed, device="cpu", verbose=0)


def _curve(name: str, learn_to: Any, policy: Any, env_id: str, steps: int, every: int,
           episodes: int, eval_seed: int) -> list[dict[str, float]]:
    rows = []
    t0 = time.perf_counter()
    for step in range(every, steps + 1, every):
        learn_to(step)
        r = evaluate_policy(policy, env_id, episodes=episodes, seed=eval_seed)
        rows.append({"step": step, "return": r.return_mean, "fluctuation": r.fluctuation_mean})
        print(f"{name:>5} {step:>8} return {r.return_mean:8.1f}  fluctuation "
              f"{r.fluctuation_mean:.3f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="SmoothGym/CartpoleSwingup-v0")
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--eval-every", type=int, default=25_000)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seed", type=int, default=500_000)
    p.add_argument("--learning-starts", type=int, default=1000,
                   help="transitions before the first update: table 13's buffer warm-up "
                        "(1000; ours updates during the random steps from there) or 25000 "
                        "(no update before the random steps end, SB3's learning_starts)")
    p.add_argument("--only", choices=("ours", "sb3"), default=None, help="run one of the two")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    for name in ("steps", "eval_every", "episodes"):
        validation.positive_int(getattr(args, name), f"--{name.replace('_', '-')}")
    torch.set_num_threads(1)
    out: dict[str, Any] = {"env": args.env, "seed": args.seed, "steps": args.steps,
                           "learning_starts": args.learning_starts,
                           "eval_seed": args.eval_seed, "episodes": args.episodes,
                           "settings": "paper table 13, MLP [64, 64]"}
    if args.only in (None, "ours"):
        ours = TD3(make_env(args.env), "mlp",
                   config=TD3Config(learning_starts=args.learning_starts), seed=args.seed)
        out["ours"] = _curve("ours", lambda n: ours.learn(n), ours.predict, args.env,
                             args.steps, args.eval_every, args.episodes, args.eval_seed)
    if args.only in (None, "sb3"):
        sb3 = _sb3(args.env, args.seed)
        env = normalised_actions(make_env(args.env))
        low, high = env.action_space.low, env.action_space.high
        base = make_env(args.env).action_space

        def sb3_policy(obs: np.ndarray) -> np.ndarray:
            a, _ = sb3.predict(obs, deterministic=True)
            return base.low + (np.clip(a, low, high) + 1.0) * 0.5 * (base.high - base.low)

        def sb3_learn(n: int) -> None:
            sb3.learn(n - sb3.num_timesteps, reset_num_timesteps=False)

        out["sb3"] = _curve("sb3", sb3_learn, sb3_policy, args.env, args.steps,
                            args.eval_every, args.episodes, args.eval_seed)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
