"""Command line: ``python -m agents.report SWEEP_DIR [--format md|csv|json]``.

Tables (IQM with bootstrap CIs, mean ± std), probability of improvement and figures of a sweep
written by ``agents.sweep``: :func:`agents.analysis.report.write_report`, which documents them.
``--copy-results DIR`` copies instead the small files the numbers are made of into ``DIR``
(:func:`agents.sweep.state.copy_results`), a directory to commit and report on later, with the
LipsNet runs' K over training beside them (:func:`agents.analysis.k_traces.keep_k_traces`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.analysis import stats
from agents.analysis.k_traces import keep_k_traces
from agents.analysis.report import write_report
from agents.sweep.state import copy_results

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.report",
        description="Tables (IQM with bootstrap CIs, mean ± std), probability of improvement "
                    "and figures of a sweep written by agents.sweep.")
    p.add_argument("sweep_dir", type=Path, help="the sweep directory")
    p.add_argument("--format", choices=("md", "csv", "json"), default="md",
                   help="md: report.md and its figures; csv / json: every number")
    p.add_argument("--out", type=Path, default=None,
                   help="output file (SWEEP_DIR/report/report.<format>)")
    p.add_argument("--baseline", default=None,
                   help="row compared with (the spec's baseline, else mlp)")
    p.add_argument("--confidence", type=float, default=stats.CONFIDENCE,
                   help="confidence level of the intervals (0.95)")
    p.add_argument("--resamples", type=int, default=stats.N_RESAMPLES,
                   help=f"bootstrap resamples ({stats.N_RESAMPLES})")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (0)")
    p.add_argument("--no-figures", dest="figures", action="store_false",
                   help="Markdown without figures")
    p.add_argument("--copy-results", type=Path, default=None, metavar="DIR",
                   help="instead of a report, copy sweep.json and each finished point's "
                        "status, evaluation, config and eval.csv (a few KiB, no weights) into "
                        "DIR, which this command and the paper scripts read as the sweep, "
                        "and the LipsNet runs' K over training (k_traces.json)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``smoothgym-report``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 0 < args.confidence < 1:
        parser.error(f"--confidence must be in (0, 1), got {args.confidence}")
    if args.resamples < 100:
        parser.error(f"--resamples must be >= 100, got {args.resamples}")
    try:
        if args.copy_results is not None:
            copied = copy_results(args.sweep_dir, args.copy_results)
            print(f"copied the results of {len(copied)} finished point(s) to {args.copy_results}")
            kept = keep_k_traces(args.sweep_dir, args.copy_results, names=copied)
            if kept is not None:
                print(f"kept their LipsNet runs' K over training in {kept}")
            return 0
        out = write_report(args.sweep_dir, fmt=args.format, out=args.out,
                           baseline=args.baseline, confidence=args.confidence,
                           n_resamples=args.resamples, seed=args.seed, figures=args.figures)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
