"""Command line: ``python -m agents.plot RUN_DIR... [--eval] [--out PNG]``.

Learning curves of any runs (console script ``smoothgym-plot``): return and fluctuation side
by side against env steps, a row per env, one curve per label with the interquartile mean over
its runs (seeds) and a bootstrap confidence band, from the training episodes (``progress.csv``,
a moving mean) or, with ``--eval``, the periodic evaluations (``eval.csv``, runs trained with
``--eval-every``). A RUN_DIR is a run, or a directory holding runs (a sweep, a folder of
seeds); runs are labelled by the network they trained and their methods, or by ``--labels``
(one per RUN_DIR). :mod:`agents.analysis.curves` does the work.

    python -m agents.plot runs/di-mlp-s* runs/di-lipsnet-s* --out di.png
    python -m agents.plot runs/sweeps/actors_double_integrator --eval
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.analysis import stats
from agents.analysis.curves import group_runs, plot_runs
from agents.runs.files import check_output_file

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.plot",
        description="Learning curves of runs: return and fluctuation, IQM and bootstrap CI "
                    "bands over the runs of each label.")
    p.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR",
                   help="a run directory, or a directory holding runs (a sweep, seeds)")
    p.add_argument("--eval", action="store_true",
                   help="the periodic evaluations (eval.csv) instead of the training episodes "
                        "(progress.csv)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="the figure to write; its suffix chooses the format (png, svg, pdf) "
                        "(default: curves.png, eval_curves.png with --eval)")
    p.add_argument("--labels", nargs="+", default=None, metavar="LABEL",
                   help="one label per RUN_DIR (default: the network trained and its methods)")
    p.add_argument("--window", type=int, default=10,
                   help="training curves: moving mean over this many episodes (10)")
    p.add_argument("--points", type=int, default=50, help="points of the step grid (50)")
    p.add_argument("--confidence", type=float, default=stats.CONFIDENCE,
                   help=f"confidence level of the bands ({stats.CONFIDENCE})")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-plot``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.window < 1:
        parser.error(f"--window must be >= 1, got {args.window}")
    if args.points < 2:
        parser.error(f"--points must be >= 2, got {args.points}")
    if not 0 < args.confidence < 1:
        parser.error(f"--confidence must be in (0, 1), got {args.confidence}")
    out = args.out or Path("eval_curves.png" if args.eval else "curves.png")
    try:
        check_output_file(out, "--out")
        groups = group_runs(args.run_dirs, args.labels)
        path = plot_runs(groups, out, source="eval" if args.eval else "train",
                         window=args.window, points=args.points, confidence=args.confidence)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    runs = sum(len(g.run_dirs) for g in groups)
    print(f"wrote {path}: {len(groups)} curve(s) of {runs} run(s)")
    for g in groups:
        print(f"  {g.env}  {g.label}: {len(g.run_dirs)} run(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
