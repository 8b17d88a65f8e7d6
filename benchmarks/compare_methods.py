"""Every smoothing method x 3 seeds on the double integrator: return and fluctuation.

    python benchmarks/compare_methods.py                 # all methods, seeds 0 1 2
    python benchmarks/compare_methods.py --methods caps l2c2 --steps 30000

For each method (and plain TD3 with the MLP actor as the baseline) and seed, the script runs
the command-line tools exactly as a user would:

    python -m agents.train --env SmoothGym/DoubleIntegrator-v0 --method NAME --seed S \\
        --obs-noise paper --total-steps STEPS --out RUNS/NAME__sS ...
    python -m agents.evaluate RUNS/NAME__sS --obs-noise 0 0.2 --episodes E --json ...

i.e. training under the paper's observation noise U(-0.2, 0.2) (LipsNet paper section 4.1)
and a deterministic evaluation from the same seeded starts at noise 0 and 0.2. The table
reports, per method and noise level, the mean ± standard deviation *across seeds* of each
seed's mean over the evaluation episodes, for the return and the action fluctuation ratio
(paper eq. 3, in the env's action units). Raw numbers go to ``--json``.

At most ``--jobs`` trainings run at once (one torch thread each). ``--skip-train`` only
re-evaluates runs already in ``--runs-dir``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
ENV_ID = "SmoothGym/DoubleIntegrator-v0"
#: The baseline (no method) and every built-in method, in the order of docs/methods.md.
METHODS = ("none", "caps", "l2c2", "grad-caps", "lipsnet++", "action-penalty", "action-filter",
           "mlp-sn", "lipsnet-g", "lipsnet-l")
LEVELS = ("0", "0.2")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default=ENV_ID, help=f"env id ({ENV_ID})")
    p.add_argument("--methods", nargs="+", default=list(METHODS),
                   help="method specs ('none' = plain TD3 with the MLP actor)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=100_000, help="env steps per training run")
    p.add_argument("--random-steps", type=int, default=1000)
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes per level")
    p.add_argument("--jobs", type=int, default=2, help="parallel training processes")
    p.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "compare_methods")
    p.add_argument("--json", type=Path,
                   default=REPO / "docs" / "results" / "methods_double_integrator.json")
    p.add_argument("--skip-train", action="store_true", help="evaluate existing runs only")
    return p.parse_args(argv)


def run_dir(args: argparse.Namespace, spec: str, seed: int) -> Path:
    safe = spec.replace(":", "_").replace("=", "-").replace(",", "_").replace("+", "p")
    return args.runs_dir / f"{safe}__s{seed}"


def check_cli() -> None:
    """Fail early, with the reason, if the installed agent has no --method flag."""
    out = subprocess.run([sys.executable, "-m", "agents.train", "--help"],
                         capture_output=True, text=True, cwd=REPO, check=False)
    if "--method" not in out.stdout:
        sys.exit("agents.train has no --method flag: this script needs the TD3 integration of "
                 "agents.methods (python -m agents.train --list-methods)")


def train_and_evaluate(args: argparse.Namespace, spec: str, seed: int) -> dict[str, Any]:
    out = run_dir(args, spec, seed)
    if not args.skip_train:
        cmd = [sys.executable, "-m", "agents.train", "--env", args.env, "--seed", str(seed),
               "--obs-noise", "paper", "--total-steps", str(args.steps),
               "--random-steps", str(args.random_steps), "--eval-episodes", "0",
               "--threads", "1", "--no-progress", "--no-tensorboard", "--out", str(out)]
        if spec != "none":
            cmd += ["--method", spec]
        subprocess.run(cmd, cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    result = out / "compare_methods_eval.json"
    subprocess.run([sys.executable, "-m", "agents.evaluate", str(out), "--obs-noise", *LEVELS,
                    "--episodes", str(args.episodes), "--json", str(result)],
                   cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    # the evaluation payload has its own "seed" (the evaluation seed): the training seed is
    # train_seed
    return {**json.loads(result.read_text()), "method": spec, "train_seed": seed}


def spread(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.pstdev(values) if len(values) > 1 else 0.0


def table(runs: list[dict[str, Any]], methods: list[str]) -> str:
    head = "| method | " + " | ".join(
        f"return (noise {lv}) | fluctuation (noise {lv})" for lv in LEVELS) + " |"
    lines = [head, "|" + "---|" * (1 + 2 * len(LEVELS))]
    for spec in methods:
        mine = [r for r in runs if r["method"] == spec]
        cells = []
        for lv in LEVELS:
            for key in ("return_mean", "fluctuation_mean"):
                mean, std = spread([r["results"][lv][key] for r in mine])
                cells.append(f"{mean:.3g} ± {std:.2g}")
        lines.append(f"| {spec} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.jobs < 1:
        sys.exit(f"--jobs must be >= 1, got {args.jobs}")
    check_cli()
    jobs = [(spec, seed) for spec in args.methods for seed in args.seeds]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        runs = list(pool.map(lambda job: train_and_evaluate(args, *job), jobs))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        "env": args.env, "train_noise": "paper", "levels": list(LEVELS), "steps": args.steps,
        "random_steps": args.random_steps, "episodes": args.episodes, "seeds": args.seeds,
        "runs": runs}, indent=2) + "\n")
    print(f"{args.env}, {len(args.seeds)} seeds, {args.steps} steps, trained at the paper's "
          f"noise; mean ± std across seeds of the per-seed means over {args.episodes} episodes")
    print(table(runs, args.methods))
    return 0


if __name__ == "__main__":
    sys.exit(main())
