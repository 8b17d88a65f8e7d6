"""The LipsNet paper's figures 2 and 14, and a vehicle trajectory plot, from trained run dirs.

    python benchmarks/paper_figures.py fig2 --mlp runs/di-mlp --lipsnet runs/di-lipsnet-l
    python benchmarks/paper_figures.py fig14 runs/sweeps/vehicle --mpc runs/paper42/sine__mpc.json
    python benchmarks/paper_figures.py trajectory --run runs/sine-mlp --run runs/sine-l --mpc
    python benchmarks/paper_figures.py redraw docs/figures/paper42_full/*.npz --out DIR

Each subcommand writes PNGs (and the arrays drawn, as ``.npz`` beside them) under ``--out``
(default ``docs/figures/``); ``redraw`` draws figures again from their ``.npz`` alone (no runs
needed). What each figure shows, and how its numbers are computed:
:mod:`agents.analysis.paper_figures`, which this command line drives.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from agents.analysis.paper_figures import (
    DEFAULT_OUT,
    DOUBLE_INTEGRATOR,
    EVAL_SEED,
    FIG67_NOISE,
    TABLE_11_LEVELS,
    VEHICLE_IDS,
    draw_fig2,
    draw_fig14,
    draw_trajectory,
    fig2_data,
    level_labels,
    load_mpc_reference,
    load_results,
    load_run,
    mpc_controller,
    policy_controller,
    redraw,
    run_trajectory,
    trends,
)

# -- command line -------------------------------------------------------------------------------


def _real(low: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite number, ``>= low`` when ``low`` is given."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or (low is not None and v < low):
            bound = "" if low is None else f" >= {low:g}"
            raise argparse.ArgumentTypeError(f"expected a finite number{bound}, got {text}")
        return v
    return parse


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python benchmarks/paper_figures.py",
                                description="The paper's figures 2 and 14 and a vehicle "
                                            "trajectory plot from trained run directories.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output directory of the PNGs (default {DEFAULT_OUT})")

    f2 = sub.add_parser("fig2", help="figure 2 on the double integrator (section 4.1)")
    f2.add_argument("--mlp", required=True, type=Path, help="run directory of the MLP policy")
    f2.add_argument("--lipsnet", required=True, type=Path,
                    help="run directory of the LipsNet-L policy (lipsnet-l or lipsnet-l-env)")
    f2.add_argument("--start", type=_real(), nargs=2, default=[0.5, 0.5], metavar=("X1", "X2"),
                    help="start state of every rollout (0.5 0.5: a corner of the evaluation "
                         "square U[-0.5, 0.5]^2)")
    f2.add_argument("--noise", type=_real(0.0), default=0.2,
                    help="observation noise U(-S, S) (0.2, section 4.1)")
    f2.add_argument("--rollouts", type=_positive_int, default=30, help="rollouts per policy")
    f2.add_argument("--steps", type=_positive_int, default=None,
                    help="steps per rollout (default: the episode, 200)")
    f2.add_argument("--seed", type=int, default=EVAL_SEED,
                    help=f"rollout i is reset(seed=SEED + i) ({EVAL_SEED})")
    f2.add_argument("--half-width", type=_real(), default=1.0,
                    help="K map over [-H, H]^2 (1: the training square)")
    f2.add_argument("--grid", type=_positive_int, default=101, help="K map points per axis")
    common(f2)

    f14 = sub.add_parser("fig14", help="figure 14's trends on the vehicle tasks (section 4.2)")
    f14.add_argument("sweep_dir", type=Path,
                     help="a sweep directory (agents.sweep; the MPC references that "
                          "benchmarks/paper_4_2.py mpc wrote into it are used)")
    f14.add_argument("--mpc", type=Path, nargs="+", default=[], metavar="MPC_JSON",
                     help="more MPC results (references/mpc__<env>.json of benchmarks/"
                          "paper_4_2.py mpc, or benchmarks/mpc_vehicle.py --json), one per task")
    f14.add_argument("--env", nargs="+", default=None,
                     help="envs to draw (default: every env of the sweep with a table-11 level)")
    f14.add_argument("--levels", type=_real(0.0), nargs="+", default=list(TABLE_11_LEVELS),
                     help="noise levels on the x axis (tables 11/12's)")
    f14.add_argument("--rows", nargs="+", default=None, metavar="ROW",
                     help="the sweep's rows to draw, in this order (default: all)")
    f14.add_argument("--confidence", type=float, default=0.95)
    f14.add_argument("--resamples", type=int, default=2000)
    f14.add_argument("--bootstrap-seed", type=int, default=0)
    f14.add_argument("--setting", default=None, metavar="TEXT",
                     help="what the runs are, for the title (e.g. \"pilot, 6 000 "
                          "iterations\"); without it the title names only the paper's layout")
    common(f14)

    tr = sub.add_parser("trajectory", help="one episode's path and steering (figures 6/7)")
    tr.add_argument("--run", type=Path, action="append", default=[],
                    help="a run directory (repeat for several policies)")
    tr.add_argument("--mpc", action="store_true", help="add MPC (horizon 10, noise-free)")
    tr.add_argument("--mpc-iterations", type=_positive_int, default=None,
                    help="L-BFGS iterations per MPC step (default: agents.MPCConfig's, 30)")
    tr.add_argument("--env", choices=VEHICLE_IDS, default=None,
                    help="the vehicle task (default: the runs' env)")
    tr.add_argument("--noise", type=_real(0.0), default=FIG67_NOISE,
                    help=f"the policies' observation noise U(-S, S) ({FIG67_NOISE}, figures "
                         f"6/7)")
    tr.add_argument("--seed", type=int, default=EVAL_SEED,
                    help=f"the episode is reset(seed=SEED) ({EVAL_SEED})")
    tr.add_argument("--steps", type=_positive_int, default=None,
                    help="steps (default: the episode, 200)")
    common(tr)

    rd = sub.add_parser("redraw", help="draw figures again from their .npz arrays")
    rd.add_argument("npz", type=Path, nargs="+", help="fig2_*, fig14_* or trajectory_*.npz")
    rd.add_argument("--setting", default=None, metavar="TEXT",
                    help="figure 14: the title's setting (default: the one the file keeps)")
    rd.add_argument("--noise", type=_real(0.0), default=FIG67_NOISE,
                    help="trajectory: the policies' noise, for files that do not keep it")
    rd.add_argument("--seed", type=int, default=EVAL_SEED,
                    help="trajectory: the episode's reset seed, for files that do not keep it")
    common(rd)
    return p


def _labels(runs: Sequence[tuple[Path, dict]]) -> list[str]:
    """Legend labels: a sweep point's row (its ``point.json``), else the run's actor; the run
    directory's name is added where two would read the same."""
    names = [_row_label(d) or run["actor"] for d, run in runs]
    return [f"{n} ({d.name})" if names.count(n) > 1 else n
            for n, (d, _) in zip(names, runs, strict=True)]


def _row_label(run_dir: Path) -> str | None:
    from agents.sweep import POINT_FILE

    try:
        return str(json.loads((Path(run_dir) / POINT_FILE).read_text())["label"])
    except (OSError, ValueError, KeyError):
        return None


def cmd_fig2(args: argparse.Namespace) -> list[Path]:
    mlp, mlp_run = load_run(args.mlp, DOUBLE_INTEGRATOR, "mlp")
    lips, lips_run = load_run(args.lipsnet, DOUBLE_INTEGRATOR, "lipsnet")
    if not callable(getattr(lips.actor, "lipschitz", None)):
        raise ValueError(f"--lipsnet {args.lipsnet}: actor {lips_run['actor']!r} has no "
                         f"lipschitz(x) (train lipsnet-l or lipsnet-l-env)")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    d = fig2_data(mlp, lips, start=args.start, noise=args.noise, rollouts=args.rollouts,
                  seed=args.seed, steps=args.steps, half_width=args.half_width,
                  grid=args.grid)
    return [draw_fig2(d, args.out, labels=(mlp_run["actor"], lips_run["actor"]))]


def cmd_fig14(args: argparse.Namespace) -> list[Path]:
    from agents.analysis.report import METRICS

    if not 0 < args.confidence < 1:
        raise ValueError(f"--confidence must be in (0, 1), got {args.confidence}")
    if args.resamples < 100:
        raise ValueError(f"--resamples must be >= 100, got {args.resamples}")
    data, mpc = load_results(args.sweep_dir)
    mpc.update(load_mpc_reference(p) for p in args.mpc)
    envs = args.env or [e for e in data.envs if level_labels(data, e, args.levels)]
    for e in envs:
        if e not in data.envs:
            raise ValueError(f"--env {e}: not in the sweep (envs: {data.envs})")
        if not level_labels(data, e, args.levels):
            raise ValueError(f"{args.sweep_dir}: no evaluation of {e} at the levels "
                             f"{args.levels} (evaluated: {data.noise[e]})")
    if not envs:
        raise ValueError(f"{args.sweep_dir}: no env evaluated at the levels {args.levels}")
    unknown = [r for r in args.rows or () if r not in data.rows]
    if unknown:
        raise ValueError(f"--rows {unknown}: not rows of the sweep (rows: {data.rows})")
    paths = []
    for env in envs:
        lines = {m: trends(data, env, m, levels=args.levels, confidence=args.confidence,
                           n_resamples=args.resamples, seed=args.bootstrap_seed)
                 for m in METRICS}
        if args.rows:
            lines = {m: {r: by_row[r] for r in args.rows if r in by_row}
                     for m, by_row in lines.items()}
        paths.append(draw_fig14(env, lines, args.out, mpc=mpc.get(env),
                                confidence=args.confidence, setting=args.setting))
    return paths


def cmd_trajectory(args: argparse.Namespace) -> list[Path]:
    if not args.run and not args.mpc:
        raise ValueError("give at least one --run or --mpc")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    loaded = [load_run(d, args.env, "run") for d in args.run]
    env_id = args.env or (loaded[0][1]["env"] if loaded else None)
    if env_id is None:
        raise ValueError("--env is needed without --run")
    if env_id not in VEHICLE_IDS:
        raise ValueError(f"the runs trained on {env_id}; the trajectory plot is for "
                         f"{VEHICLE_IDS}")
    for d, (_, run) in zip(args.run, loaded, strict=True):
        if run["env"] != env_id:
            raise ValueError(f"--run {d}: the run trained on {run['env']}, expected {env_id}")
    trajs = {}
    for label, (policy, _) in zip(_labels([(d, r) for d, (_, r) in zip(args.run, loaded,
                                                                         strict=True)]),
                                  loaded, strict=True):
        trajs[label] = run_trajectory(policy_controller(policy), env_id, seed=args.seed,
                                      noise=args.noise, steps=args.steps,
                                      methods=policy.methods)
    if args.mpc:
        trajs["MPC"] = run_trajectory(mpc_controller(env_id, args.mpc_iterations), env_id,
                                      seed=args.seed, noise=0.0, steps=args.steps)
    return [draw_trajectory(env_id, trajs, args.out, noise=args.noise, seed=args.seed)]


def cmd_redraw(args: argparse.Namespace) -> list[Path]:
    missing = [str(p) for p in args.npz if not p.is_file()]
    if missing:
        raise ValueError(f"no such file: {', '.join(missing)}")
    other = [str(p) for p in args.npz if p.suffix != ".npz"
             or p.stem.partition("_")[0] not in ("fig2", "fig14", "trajectory")]
    if other:
        raise ValueError(f"not the arrays of a figure (fig2_*, fig14_*, trajectory_*.npz): "
                         f"{', '.join(other)}")
    return [redraw(p, args.out, setting=args.setting, noise=args.noise, seed=args.seed)
            for p in args.npz]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from agents.runs.files import check_output_dir

    commands = {"fig2": cmd_fig2, "fig14": cmd_fig14, "trajectory": cmd_trajectory,
                "redraw": cmd_redraw}
    try:
        check_output_dir(args.out, "--out")
        paths = commands[args.command](args)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    for path in paths:
        print(f"wrote {path} (arrays: {path.with_suffix('.npz').name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
