"""Learning sanity of SAC and PPO: the LQR optimum on the double integrator, Pendulum-v1's bar.

    python benchmarks/learning_sanity_algos.py --algo sac --env SmoothGym/DoubleIntegrator-v0 \\
        --steps 100000 --set buffer_size=20000 random_steps=1000 learning_starts=1000
    python benchmarks/learning_sanity_algos.py --algo ppo --steps 300000 \\
        --set num_envs=8 num_steps=256 log_std_init=-2.0
    python benchmarks/learning_sanity_algos.py --algo ppo --env Pendulum-v1 --steps 200000 \\
        --set num_envs=4 num_steps=1024 gamma=0.9 actor_lr=1e-3 --bar -400

The TD3 twin of this check is ``benchmarks/learning_sanity.py``. For each seed the script trains
``--algo`` with the MLP actor for ``--steps`` env steps (the algorithm's defaults, SB3's SAC /
CleanRL's PPO, changed only by ``--set``, which the results page states), evaluates the
deterministic policy (the mean action) on ``--episodes`` seeded starts, and on the double
integrator the LQR policy (:mod:`agents.algorithms.lqr`) on the same starts.

Pass criteria: on the double integrator, the median over the seeds of ``return / LQR return``
(a cost ratio: returns are negative costs) is at most ``--ratio`` (1.2); elsewhere the median
return is at least ``--bar``. ``--json DIR`` writes one JSON file per seed (settings, curve,
final scores).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from agents.algorithms import ALGORITHMS
from agents.algorithms.envs import make_env
from agents.algorithms.lqr import LQR
from agents.runs import evaluate_policy

DI = "SmoothGym/DoubleIntegrator-v0"
EVAL_SEED = 1_000_000


def parse_sets(items: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in items:
        key, _, text = item.partition("=")
        try:
            out[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[key] = text
    return out


def make_agent(algo: str, env_id: str, config: object, seed: int) -> object:
    agent_cls, _ = ALGORITHMS[algo].classes()
    maker = getattr(agent_cls, "training_env", None)
    env = maker(env_id, None, config, ()) if maker else make_env(env_id)
    return agent_cls(env, "mlp", config=config, seed=seed)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("sac", "ppo", "td3"), required=True)
    p.add_argument("--env", default=DI)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--ratio", type=float, default=1.2)
    p.add_argument("--bar", type=float, default=None)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    _, config_cls = ALGORITHMS[args.algo].classes()
    config = config_cls(**parse_sets(args.set))
    print(f"{args.algo} on {args.env}, {args.steps} steps, settings: {config}", flush=True)
    lqr = None
    if args.env == DI:
        lqr = evaluate_policy(LQR(), DI, episodes=args.episodes, seed=EVAL_SEED)
        print(f"LQR: return {lqr.return_mean:.3f}, fluctuation {lqr.fluctuation_mean:.4f}")
    finals = {}
    for seed in args.seeds:
        agent = make_agent(args.algo, args.env, config, seed)
        curve: list[tuple[int, float]] = []
        cpu0, t0 = time.process_time(), time.perf_counter()
        next_eval = args.eval_every

        def callback(a: object, _: object, curve: list = curve, seed: int = seed) -> bool:
            nonlocal next_eval
            if a.global_step >= next_eval:
                r = evaluate_policy(a.predict, args.env, episodes=5, seed=EVAL_SEED + 500)
                curve.append((a.global_step, r.return_mean))
                print(f"  seed {seed} step {a.global_step}: return {r.return_mean:.2f}",
                      flush=True)
                next_eval += args.eval_every
            return True

        agent.learn(args.steps, callback)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
        final = evaluate_policy(agent.predict, args.env, episodes=args.episodes,
                                seed=EVAL_SEED)
        finals[seed] = final
        ratio = final.return_mean / lqr.return_mean if lqr else None
        print(f"seed {seed}: return {final.return_mean:.3f} ± {final.return_std:.3f}, "
              f"fluctuation {final.fluctuation_mean:.4f}"
              + (f", return / LQR {ratio:.4f}" if ratio else "")
              + f" ({cpu:.0f} CPU-s, {wall / 60:.1f} min)", flush=True)
        if args.json is not None:
            args.json.mkdir(parents=True, exist_ok=True)
            name = f"sanity_{args.algo}_{args.env.split('/')[-1]}_s{seed}.json"
            (args.json / name).write_text(json.dumps({
                "algo": args.algo, "env": args.env, "steps": args.steps, "seed": seed,
                "settings": config.to_dict(), "overrides": parse_sets(args.set),
                "return_mean": final.return_mean, "return_std": final.return_std,
                "fluctuation_mean": final.fluctuation_mean, "episodes": args.episodes,
                "lqr_return_mean": lqr.return_mean if lqr else None, "ratio": ratio,
                "curve": curve, "cpu_seconds": cpu}, indent=1) + "\n")
    rets = [f.return_mean for f in finals.values()]
    if lqr is not None:
        med = float(np.median([r / lqr.return_mean for r in rets]))
        ok = med <= args.ratio
        print(f"median return / LQR return = {med:.4f} (bar <= {args.ratio}): "
              f"{'PASS' if ok else 'FAIL'}")
    else:
        med = float(np.median(rets))
        ok = args.bar is None or med >= args.bar
        print(f"median return = {med:.2f} (bar >= {args.bar}): {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
