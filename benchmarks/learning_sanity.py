"""Learning sanity check: TD3 + MLP actor reaches the LQR optimum on the double integrator.

    python benchmarks/learning_sanity.py [--steps 40000] [--seeds 0 1 2] [--figure PATH]

The double integrator (paper section 4.1, appendix E) is linear-quadratic, so its optimal
policy is known: the discounted DARE gain K (about [1.1776, 1.6861] for gamma = 0.99),
a = -K x. The script

1. computes K from the env's discretised dynamics by Riccati iteration
   (:mod:`agents.algorithms.lqr`: A = [[1, dt], [0, 1]], B = [[dt^2], [dt]], Q = diag(2, 1),
   R = 1, dt = 0.05);
2. trains TD3 with the MLP actor for ``--steps`` env steps per seed, evaluating the
   deterministic actor every ``--eval-every`` steps. Paper table 13 defaults except three
   (flags below): 1000 random steps instead of 25,000 (uniform forces in [-5, 5] drive the
   particle far out, to returns of -1e4, and those transitions would dominate the critic), a
   20,000-transition buffer instead of 1e6 (so that the early, far-out transitions leave the
   buffer: with 1e6 the critic's squared error stays in the thousands and neither this TD3
   nor SB3's gets near the optimum), and actor lr 1e-4 instead of 1e-3 (less oscillation);
3. evaluates the trained actor and the LQR policy on the *same* seeded start states
   (``agents.runs.evaluate.evaluate_policy``, same seeds), prints both, and the ratio;
4. draws the learning curves against the LQR line (matplotlib, Agg backend).

Pass criterion (stated budget): after 100,000 env steps the median over the seeds (3 by
default) of the evaluation return is within 10 % of the LQR return; each seed's ratio is
printed too. Results are recorded in docs/results-learning-sanity.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from agents import TD3, TD3Config, evaluate_policy, make_env
from agents.algorithms.lqr import LQR

ROOT = Path(__file__).resolve().parents[1]

ENV_ID = "SmoothGym/DoubleIntegrator-v0"
GAMMA = 0.99


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--random-steps", type=int, default=1_000)
    p.add_argument("--buffer-size", type=int, default=20_000)
    p.add_argument("--actor-lr", type=float, default=1e-4)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--tolerance", type=float, default=0.10)
    p.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" /
                   "learning_sanity.png")
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    lqr = LQR(GAMMA)
    K = lqr.gain.ravel()
    print(f"discounted LQR gain K = [{K[0]:.4f}, {K[1]:.4f}]  (expected: [1.1776, 1.6861])")

    eval_seed = 1_000_000
    lqr_res = evaluate_policy(lqr, ENV_ID, episodes=args.episodes, seed=eval_seed)
    curve_seed = eval_seed + 500  # curve points use other starts than the final comparison
    lqr_curve = evaluate_policy(lqr, ENV_ID, episodes=5, seed=curve_seed)
    print(f"LQR policy: return {lqr_res.return_mean:.3f} ± {lqr_res.return_std:.3f}, "
          f"fluctuation {lqr_res.fluctuation_mean:.4f} ({args.episodes} episodes)")

    cfg = TD3Config(random_steps=args.random_steps, buffer_size=args.buffer_size,
                    actor_lr=args.actor_lr)
    print(f"TD3 settings: {cfg}")
    curves: dict[int, tuple[list[int], list[float]]] = {}
    finals = {}
    for seed in args.seeds:
        agent = TD3(make_env(ENV_ID), "mlp", config=cfg, seed=seed)
        steps, rets = [], []
        t0 = time.perf_counter()
        while agent.global_step < args.steps:
            agent.learn(min(agent.global_step + args.eval_every, args.steps))
            r = evaluate_policy(agent.predict, ENV_ID, episodes=5, seed=curve_seed)
            steps.append(agent.global_step)
            rets.append(r.return_mean)
        minutes = (time.perf_counter() - t0) / 60
        final = evaluate_policy(agent.predict, ENV_ID, episodes=args.episodes, seed=eval_seed)
        curves[seed], finals[seed] = (steps, rets), final
        print(f"seed {seed}: return {final.return_mean:.3f} ± {final.return_std:.3f}, "
              f"fluctuation {final.fluctuation_mean:.4f} ± {final.fluctuation_std:.4f}  "
              f"({args.steps} steps, {minutes:.1f} min)")

    median_ret = float(np.median([f.return_mean for f in finals.values()]))
    ratio = median_ret / lqr_res.return_mean
    ok = abs(ratio - 1.0) <= args.tolerance
    print("\n| policy | return (mean ± std over episodes) | fluctuation |")
    print("|---|---|---|")
    print(f"| LQR a = -Kx | {lqr_res.return_mean:.3f} ± {lqr_res.return_std:.3f} | "
          f"{lqr_res.fluctuation_mean:.4f} ± {lqr_res.fluctuation_std:.4f} |")
    for seed, f in finals.items():
        print(f"| TD3-MLP seed {seed} | {f.return_mean:.3f} ± {f.return_std:.3f} | "
              f"{f.fluctuation_mean:.4f} ± {f.fluctuation_std:.4f} |")
    for seed, f in finals.items():
        print(f"seed {seed}: return / LQR return = {f.return_mean / lqr_res.return_mean:.4f}")
    print(f"\nTD3 median return / LQR return = {ratio:.4f} (pass if within "
          f"{args.tolerance:.0%} of 1): {'PASS' if ok else 'FAIL'}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.analysis.colors import MARKERS, REFERENCE_COLOR, color_of, shades

    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    colors = shades(color_of("mlp"), len(curves))  # seeds of one actor: shades of its colour
    for k, (seed, (steps, rets)) in enumerate(curves.items()):
        ax.plot(steps, rets, color=colors[k], marker=MARKERS[k % len(MARKERS)], ms=3,
                label=f"TD3-MLP, seed {seed}")
    ax.axhline(lqr_curve.return_mean, color=REFERENCE_COLOR, ls="--",
               label="LQR optimum (a = -Kx)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (5 episodes)")
    ax.set_ylim(bottom=max(min(min(r) for _, r in curves.values()), 3 * lqr_curve.return_mean))
    ax.set_title("TD3 on SmoothGym/DoubleIntegrator-v0")
    ax.axvline(args.random_steps, color="grey", lw=0.8, ls=":")
    ax.legend(loc="lower right", fontsize=8)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=120, bbox_inches="tight")
    print(f"figure: {args.figure}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
